//! Demonstration management: listing with the consistency figures
//! (`lfd_learn::consistency`), and removal by id as a new revision.
use std::collections::HashSet;

use lfd_learn::consistency::{self, DemonstrationAssessment};
use lfd_learn::{AlignConfig, Demonstration};
use lfd_store::SkillRecord;

use super::{Engine, stale};
use crate::EngineError;
use crate::names;

/// One stored demonstration with how far it lies from the others.
#[derive(Debug, Clone, PartialEq)]
pub struct DemonstrationInfo {
    /// The figures (id, samples, duration, path length, DTW distance, score, outlier).
    pub assessment: DemonstrationAssessment,
    /// Whether it was uploaded in joint space.
    pub joint_space: bool,
}

/// Result of [`Engine::list_demonstrations`].
#[derive(Debug, Clone, PartialEq)]
pub struct DemonstrationListing {
    /// Skill id.
    pub id: String,
    /// Revision listed.
    pub revision: u64,
    /// Etag of that revision.
    pub etag: String,
    /// The demonstrations, in upload order.
    pub demonstrations: Vec<DemonstrationInfo>,
}

/// Result of [`Engine::delete_demonstrations`].
#[derive(Debug, Clone, PartialEq)]
pub struct DeleteOutcome {
    /// The skill after the change (the new revision).
    pub record: SkillRecord,
    /// The ids removed, in the order given.
    pub deleted: Vec<String>,
}

/// Longest list of ids accepted in one deletion.
const MAX_DELETE_IDS: usize = lfd_learn::demo::MAX_DEMONSTRATIONS;

/// The consistency figures of `demos` under `align` (CPU work: call it off
/// the async workers). An empty set has none.
pub(super) fn assess(
    demos: &[Demonstration],
    align: &AlignConfig,
) -> Result<Vec<DemonstrationAssessment>, EngineError> {
    if demos.is_empty() {
        return Ok(vec![]);
    }
    consistency::assess(demos, align).map_err(EngineError::from)
}

impl Engine {
    /// Lists the demonstrations of `name` (`skills/{id}`, `{id}` or
    /// `skills/{id}@{alias}`) at `revision` (0 = latest or the alias target),
    /// each with its DTW distance to the time-aligned mean of the set and
    /// its outlier flag, under the default training alignment.
    pub async fn list_demonstrations(
        &self,
        name: &str,
        revision: u64,
    ) -> Result<DemonstrationListing, EngineError> {
        let record = self.get_skill(name, revision).await?;
        let demos: Vec<Demonstration> = record
            .demonstrations
            .iter()
            .map(|d| d.demo.clone())
            .collect();
        let figures = tokio::task::spawn_blocking(move || assess(&demos, &AlignConfig::default()))
            .await
            .map_err(|e| EngineError::Internal(format!("assessment task failed: {e}")))??;
        Ok(DemonstrationListing {
            id: record.id,
            revision: record.revision,
            etag: record.etag,
            demonstrations: figures
                .into_iter()
                .zip(&record.demonstrations)
                .map(|(assessment, d)| DemonstrationInfo {
                    assessment,
                    joint_space: d.joint_space,
                })
                .collect(),
        })
    }

    /// Removes the demonstrations `ids` from skill `name` as one new
    /// revision, untrained (as an upload leaves it). All or nothing: an
    /// unknown id is `NOT_FOUND` naming it, a stale `etag` is `ABORTED`, and
    /// removing every demonstration is `FAILED_PRECONDITION`.
    pub async fn delete_demonstrations(
        &self,
        name: &str,
        ids: &[String],
        etag: Option<&str>,
    ) -> Result<DeleteOutcome, EngineError> {
        let name = names::parse(name, false)?;
        let etag = etag.filter(|e| !e.is_empty());
        if ids.is_empty() {
            return Err(EngineError::InvalidArgument(
                "no demonstration ids given; name at least one demonstration to remove (ListDemonstrations lists them)".into(),
            ));
        }
        if ids.len() > MAX_DELETE_IDS {
            return Err(EngineError::InvalidArgument(format!(
                "{} ids given; at most {MAX_DELETE_IDS} per request",
                ids.len()
            )));
        }
        let mut seen = HashSet::new();
        for id in ids {
            if id.is_empty() {
                return Err(EngineError::InvalidArgument(
                    "an empty demonstration id was given; name each demonstration to remove".into(),
                ));
            }
            if !seen.insert(id.as_str()) {
                return Err(EngineError::InvalidArgument(format!(
                    "demonstration id {} is given twice; name each demonstration once",
                    names::quote(id)
                )));
            }
        }
        let record = self.store_ref().get(&name.id, None).await?;
        if let Some(e) = etag
            && e != record.etag
        {
            return Err(stale(&name.id, e, &record.etag));
        }
        let stored: HashSet<&str> = record.demonstrations.iter().map(|d| d.demo.id()).collect();
        let unknown: Vec<String> = ids
            .iter()
            .filter(|i| !stored.contains(i.as_str()))
            .map(|i| names::quote(i))
            .collect();
        if !unknown.is_empty() {
            let shown = unknown
                .iter()
                .take(5)
                .cloned()
                .collect::<Vec<_>>()
                .join(", ");
            let more = if unknown.len() > 5 {
                format!(" and {} more", unknown.len() - 5)
            } else {
                String::new()
            };
            return Err(EngineError::NotFound(format!(
                "demonstration {shown}{more} not found in skill {} (revision {}); nothing was removed",
                record.id, record.revision
            )));
        }
        if ids.len() == record.demonstrations.len() {
            return Err(EngineError::FailedPrecondition(format!(
                "removing all {} demonstrations of skill {} would leave it empty; keep at least one, or delete the skill, or upload with replace",
                ids.len(),
                record.id
            )));
        }
        let mut next = record;
        next.demonstrations.retain(|d| !seen.contains(d.demo.id()));
        next.model = None;
        next.train_seconds = 0.0;
        let stored = self.store_ref().put(next, etag).await?;
        Ok(DeleteOutcome {
            record: stored,
            deleted: ids.to_vec(),
        })
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use lfd_learn::{ComponentChoice, TrainConfig};

    use super::*;
    use crate::engine::{CancelToken, DemoChunk, Limits, NewSkill, SampleSpace, TrainOptions};

    /// A sweep with a bump, shifted `dy` metres.
    fn chunk(id: &str, n: usize, dy: f64) -> DemoChunk {
        DemoChunk {
            demonstration_id: id.into(),
            space: SampleSpace::Task,
            joint_names: vec![],
            samples: (0..n)
                .map(|i| {
                    let s = i as f64 / (n - 1) as f64;
                    let wobble = 0.001 * ((id.len() + n) as f64 * s).sin();
                    (
                        2.0 * s,
                        vec![
                            0.2 * s,
                            0.03 * (std::f64::consts::PI * s).sin() + dy + wobble,
                        ],
                    )
                })
                .collect(),
        }
    }

    async fn engine_with(demos: Vec<DemoChunk>) -> (Engine, tempfile::TempDir) {
        let dir = tempfile::tempdir().unwrap();
        let store = lfd_store::embedded::EmbeddedStore::open(dir.path().join("s.redb")).unwrap();
        let engine = Engine::new(Arc::new(store), Limits::default());
        engine
            .create_skill(NewSkill {
                id: "s".into(),
                dimension: 2,
                ..Default::default()
            })
            .await
            .unwrap();
        engine
            .upload_demonstrations("s", None, false, demos)
            .await
            .unwrap();
        (engine, dir)
    }

    fn set() -> Vec<DemoChunk> {
        vec![
            chunk("a", 80, 0.0),
            chunk("bb", 90, 0.0),
            chunk("ccc", 100, 0.0),
            chunk("off", 85, 0.05),
        ]
    }

    fn fixed(k: usize) -> TrainConfig {
        TrainConfig {
            components: ComponentChoice::Fixed(k),
            ..TrainConfig::default()
        }
    }

    async fn train(
        e: &Engine,
        cfg: TrainConfig,
        o: TrainOptions,
    ) -> Result<SkillRecord, EngineError> {
        e.train_skill_with("s", None, cfg, o, |_| {}, CancelToken::new())
            .await
            .map(|o| o.record)
    }

    #[tokio::test]
    async fn listing_flags_the_shifted_demonstration() {
        let (e, _d) = engine_with(set()).await;
        let l = e.list_demonstrations("skills/s", 0).await.unwrap();
        assert_eq!(l.revision, 2);
        let flagged: Vec<&str> = l
            .demonstrations
            .iter()
            .filter(|d| d.assessment.outlier)
            .map(|d| d.assessment.id.as_str())
            .collect();
        assert_eq!(flagged, ["off"], "{l:#?}");
        assert!(l.demonstrations.iter().all(|d| !d.joint_space));
    }

    #[tokio::test]
    async fn deletion_is_all_or_nothing_and_untrains() {
        let (e, _d) = engine_with(set()).await;
        let trained = train(&e, fixed(3), TrainOptions::default()).await.unwrap();
        assert!(trained.model.is_some());
        let ids = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        for (bad, code) in [
            (ids(&[]), "InvalidArgument"),
            (ids(&["off", "zzz"]), "NotFound"),
            (ids(&["off", "off"]), "InvalidArgument"),
            (ids(&["a", "bb", "ccc", "off"]), "FailedPrecondition"),
        ] {
            let err = e.delete_demonstrations("s", &bad, None).await.unwrap_err();
            assert!(format!("{err:?}").starts_with(code), "{bad:?}: {err:?}");
            let now = e.get_skill("s", 0).await.unwrap();
            assert_eq!(now.revision, trained.revision, "{bad:?}");
            assert!(now.model.is_some() && now.demonstrations.len() == 4);
        }
        let err = e
            .delete_demonstrations("s", &ids(&["off"]), Some("9-stale"))
            .await
            .unwrap_err();
        assert!(matches!(err, EngineError::Aborted(_)), "{err:?}");
        let out = e
            .delete_demonstrations("s", &ids(&["off"]), Some(&trained.etag))
            .await
            .unwrap();
        assert_eq!(out.deleted, ["off"]);
        assert_eq!(out.record.revision, trained.revision + 1);
        assert!(out.record.model.is_none());
        let left: Vec<&str> = out
            .record
            .demonstrations
            .iter()
            .map(|d| d.demo.id())
            .collect();
        assert_eq!(left, ["a", "bb", "ccc"]);
    }

    #[tokio::test]
    async fn exclusion_and_warm_start_are_reported() {
        let (e, _d) = engine_with(set()).await;
        let warm = TrainOptions {
            warm_start: true,
            ..TrainOptions::default()
        };
        // No model anywhere yet.
        let err = train(&e, TrainConfig::default(), warm).await.unwrap_err();
        assert!(matches!(err, EngineError::FailedPrecondition(_)), "{err:?}");
        let excl = TrainOptions {
            exclude_outliers: true,
            ..TrainOptions::default()
        };
        let r = train(&e, fixed(4), excl).await.unwrap();
        let rep = &r.model.as_ref().unwrap().report;
        assert_eq!(rep.excluded_demonstration_ids, ["off"]);
        assert_eq!(rep.demonstration_ids, ["a", "bb", "ccc"]);
        assert!(!rep.warm_started && rep.warm_start_revision.is_none());
        let trained_rev = r.revision;
        // An upload leaves the new revision untrained; the warm start finds
        // the model two revisions back.
        e.upload_demonstrations("s", None, false, vec![chunk("dddd", 95, 0.0)])
            .await
            .unwrap();
        e.delete_demonstrations("s", &["off".to_string()], None)
            .await
            .unwrap();
        let w = train(&e, TrainConfig::default(), warm).await.unwrap();
        let rep = &w.model.as_ref().unwrap().report;
        assert!(rep.warm_started);
        assert_eq!(rep.warm_start_revision, Some(trained_rev));
        assert_eq!(rep.components, 4);
        assert_eq!(rep.demonstration_ids, ["a", "bb", "ccc", "dddd"]);
        // The latest revision has a model now: a warm start continues from it.
        let w2 = train(&e, TrainConfig::default(), warm).await.unwrap();
        assert_eq!(
            w2.model.unwrap().report.warm_start_revision,
            Some(w.revision)
        );
    }
}
