//! Skill lifecycle: create, read, list, delete, revisions, rollback, aliases.
use lfd_store::{SkillRecord, SkillSummary};

use super::validate::{check_page_token, validate_robot};
use super::{Engine, NewSkill, stale};
use crate::EngineError;
use crate::names;

impl Engine {
    /// Creates a skill (revision 1). `ALREADY_EXISTS` if the id is taken.
    pub async fn create_skill(&self, new: NewSkill) -> Result<SkillRecord, EngineError> {
        let name = names::parse(&new.id, false)?;
        if new.dimension != 2 && new.dimension != 3 {
            return Err(EngineError::InvalidArgument(format!(
                "skill dimension must be 2 (table plane) or 3, got {}",
                new.dimension
            )));
        }
        if let Some(r) = &new.robot {
            validate_robot(r, new.dimension)?;
        }
        let record = SkillRecord {
            id: name.id,
            revision: 0,
            etag: String::new(),
            create_time_ms: 0,
            update_time_ms: 0,
            description: new.description,
            dimension: new.dimension,
            robot: new.robot,
            demonstrations: vec![],
            model: None,
            train_seconds: 0.0,
            aliases: Default::default(),
        };
        Ok(self.store_ref().create(record).await?)
    }

    /// Reads a skill: `skills/{id}`, `{id}` or `skills/{id}@{alias}`, at
    /// `revision` (0 = latest or the alias target).
    pub async fn get_skill(&self, name: &str, revision: u64) -> Result<SkillRecord, EngineError> {
        let name = names::parse(name, true)?;
        if name.alias.is_none() && revision == 0 {
            return Ok(self.store_ref().get(&name.id, None).await?);
        }
        let (_, rev) = self.resolve(&name, revision).await?;
        Ok(self.store_ref().get(&name.id, Some(rev)).await?)
    }

    /// Lists skills in id order. `page_size` 0 means 50; larger than 1000 is
    /// treated as 1000.
    pub async fn list_skills(
        &self,
        page_size: usize,
        page_token: Option<&str>,
    ) -> Result<lfd_store::Page<SkillSummary>, EngineError> {
        let size = if page_size == 0 {
            50
        } else {
            page_size.min(1000)
        };
        check_page_token(page_token)?;
        Ok(self
            .store_ref()
            .list(size, page_token.filter(|t| !t.is_empty()))
            .await?)
    }

    /// Lists revisions of a skill, newest first.
    pub async fn list_revisions(
        &self,
        name: &str,
        page_size: usize,
        page_token: Option<&str>,
    ) -> Result<lfd_store::Page<SkillSummary>, EngineError> {
        let name = names::parse(name, false)?;
        let size = if page_size == 0 {
            50
        } else {
            page_size.min(1000)
        };
        check_page_token(page_token)?;
        Ok(self
            .store_ref()
            .revisions(&name.id, size, page_token.filter(|t| !t.is_empty()))
            .await?)
    }

    /// Deletes a skill and all its revisions (if `etag` matches, when given).
    pub async fn delete_skill(&self, name: &str, etag: Option<&str>) -> Result<(), EngineError> {
        let name = names::parse(name, false)?;
        self.store_ref()
            .delete(&name.id, etag.filter(|e| !e.is_empty()))
            .await?;
        self.inner
            .cache
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .retain(|k, _| k.0 != name.id);
        Ok(())
    }

    /// Makes a new revision with the content (demonstrations, model,
    /// description, robot) of `revision`; aliases stay as they are now.
    pub async fn rollback(
        &self,
        name: &str,
        revision: u64,
        etag: Option<&str>,
    ) -> Result<SkillRecord, EngineError> {
        let name = names::parse(name, false)?;
        let etag = etag.filter(|e| !e.is_empty());
        if revision == 0 {
            return Err(EngineError::InvalidArgument(
                "rollback needs the revision to restore (>= 1)".into(),
            ));
        }
        let head = self.store_ref().head(&name.id).await?;
        if let Some(e) = etag
            && e != head.etag
        {
            return Err(stale(&name.id, e, &head.etag));
        }
        if revision > head.revision {
            return Err(EngineError::NotFound(format!(
                "revision {revision} of skill {} not found; the latest is {}",
                name.id, head.revision
            )));
        }
        let mut next = self.store_ref().get(&name.id, Some(revision)).await?;
        next.revision = head.revision;
        next.aliases = head.aliases;
        Ok(self.store_ref().put(next, etag).await?)
    }

    /// Points `alias` at `revision` (0 removes it). A new revision is written.
    pub async fn set_alias(
        &self,
        name: &str,
        alias: &str,
        revision: u64,
        etag: Option<&str>,
    ) -> Result<SkillRecord, EngineError> {
        let name = names::parse(name, false)?;
        names::validate_alias(alias)?;
        let etag = etag.filter(|e| !e.is_empty());
        let mut next = self.store_ref().get(&name.id, None).await?;
        if let Some(e) = etag
            && e != next.etag
        {
            return Err(stale(&name.id, e, &next.etag));
        }
        if revision == 0 {
            if next.aliases.remove(alias).is_none() {
                return Err(EngineError::NotFound(format!(
                    "alias {alias:?} of skill {} not found",
                    name.id
                )));
            }
        } else {
            if revision > next.revision {
                return Err(EngineError::NotFound(format!(
                    "revision {revision} of skill {} not found; the latest is {}",
                    name.id, next.revision
                )));
            }
            next.aliases.insert(alias.to_string(), revision);
        }
        Ok(self.store_ref().put(next, etag).await?)
    }
}
