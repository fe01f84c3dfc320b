//! The skill engine: every operation of the service on domain types, over any
//! [`SkillStore`]. The gRPC handlers (`grpc.rs`) and the CLI's in-process mode
//! call it; it knows nothing of protobuf.
//!
//! - Validation happens before any write, so a rejected request changes nothing.
//! - Every stored change is one `put` (a new immutable revision) with
//!   compare-and-swap on the revision read and the caller's etag.
//! - Training and planning run on tokio's blocking pool, bounded by
//!   semaphores, never on the async workers.
//! - Trained models are cached by (skill, creation time, revision); a
//!   Reproduce costs one cheap head lookup plus the planning itself.
use std::collections::HashMap;
use std::panic::AssertUnwindSafe;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use lfd_learn::{ComponentChoice, Demonstration, TrainConfig, TrainEvent, TrainedModel};
use lfd_plan::{Obstacle, ReproduceParams, Reproduction, Shape};
use lfd_store::{RobotBinding, SkillHead, SkillRecord, SkillStore, StoredDemonstration};
use tokio::sync::Semaphore;

use crate::EngineError;
use crate::names::{self, SkillName};

/// Configurable limits. Exceeding a size limit is `RESOURCE_EXHAUSTED`,
/// a parameter outside its range is `INVALID_ARGUMENT`.
#[derive(Debug, Clone, PartialEq)]
pub struct Limits {
    /// Largest decoded gRPC message, bytes (default 4 MiB).
    pub max_message_bytes: usize,
    /// Most samples in one upload stream (default 1,000,000).
    pub max_upload_samples: usize,
    /// Most samples stored per skill (default 2,000,000).
    pub max_skill_samples: usize,
    /// Most demonstrations per skill (default [`lfd_learn::demo::MAX_DEMONSTRATIONS`]).
    pub max_demonstrations: usize,
    /// Most obstacles per Reproduce (default 256).
    pub max_obstacles: usize,
    /// Most waypoints per Reproduce (default 10,000; the least is 2).
    pub max_steps: usize,
    /// Most trainings running at once (default: number of CPUs).
    pub max_concurrent_training: usize,
    /// Most reproductions planning at once (default: 2 x number of CPUs).
    pub max_concurrent_reproduce: usize,
    /// Models kept in the reproduce cache (default 256).
    pub model_cache_entries: usize,
}

impl Default for Limits {
    fn default() -> Self {
        let cpus = std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(2);
        Self {
            max_message_bytes: 4 * 1024 * 1024,
            max_upload_samples: 1_000_000,
            max_skill_samples: 2_000_000,
            max_demonstrations: lfd_learn::demo::MAX_DEMONSTRATIONS,
            max_obstacles: 256,
            max_steps: 10_000,
            max_concurrent_training: cpus,
            max_concurrent_reproduce: 2 * cpus,
            model_cache_entries: 256,
        }
    }
}

/// Fields of a new skill.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct NewSkill {
    /// Skill id (or `skills/{id}`).
    pub id: String,
    /// Free text.
    pub description: String,
    /// 2 or 3.
    pub dimension: usize,
    /// Robot binding (needed for joint-space uploads and whole-arm checks).
    pub robot: Option<RobotBinding>,
}

/// Space of uploaded samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SampleSpace {
    /// Positions (x, y[, z]) in metres.
    #[default]
    Task,
    /// Joint angles in radians, in `joint_names` order.
    Joint,
}

/// A piece of a demonstration (chunks with the same id are concatenated).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DemoChunk {
    /// Demonstration id; empty = generated (`demo-{n}`).
    pub demonstration_id: String,
    /// Space of `samples`.
    pub space: SampleSpace,
    /// Joint space: names of the joints, one per value.
    pub joint_names: Vec<String>,
    /// `(t, values)` samples in time order.
    pub samples: Vec<(f64, Vec<f64>)>,
}

/// Result of an upload.
#[derive(Debug, Clone, PartialEq)]
pub struct UploadOutcome {
    /// The skill after the upload (the new revision).
    pub record: SkillRecord,
    /// Demonstrations in this upload.
    pub demonstrations_received: usize,
    /// Samples in this upload.
    pub samples_received: usize,
}

/// Progress of a training run, as passed to the progress callback.
#[derive(Debug, Clone, PartialEq)]
pub enum TrainProgress {
    /// An event of the learner (alignment, EM iteration, candidate done).
    Learn(TrainEvent),
    /// Training finished; the model is being stored.
    Storing,
}

/// Result of a training run.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainOutcome {
    /// The trained skill (the new revision).
    pub record: SkillRecord,
    /// Wall time of the fit, seconds.
    pub train_seconds: f64,
}

/// Cancellation of a long operation: set by the caller (client gone) or by a
/// deadline. Cheap to clone; all clones share the flag.
#[derive(Debug, Clone, Default)]
pub struct CancelToken {
    flag: Arc<AtomicBool>,
    deadline: Option<Instant>,
}

impl CancelToken {
    /// A token that is never cancelled unless [`CancelToken::cancel`] is called.
    pub fn new() -> Self {
        Self::default()
    }
    /// A token that also expires after `timeout`.
    pub fn with_timeout(timeout: Option<Duration>) -> Self {
        Self {
            flag: Arc::default(),
            deadline: timeout.map(|t| Instant::now() + t),
        }
    }
    /// Cancels.
    pub fn cancel(&self) {
        self.flag.store(true, Ordering::SeqCst);
    }
    /// Why the operation must stop, if it must.
    pub fn check(&self) -> Result<(), EngineError> {
        if self.flag.load(Ordering::SeqCst) {
            return Err(EngineError::Cancelled(
                "the request was cancelled (client went away); nothing was stored".into(),
            ));
        }
        if self.deadline.is_some_and(|d| Instant::now() >= d) {
            return Err(EngineError::DeadlineExceeded(
                "the request's deadline passed before it finished; nothing was stored; retry with a longer deadline".into(),
            ));
        }
        Ok(())
    }
}

/// Result of a reproduction.
#[derive(Debug, Clone, PartialEq)]
pub struct ReproduceOutcome {
    /// The planner's answer.
    pub reproduction: Reproduction,
    /// Whole-arm check (when asked): smallest link-to-obstacle distance and the link.
    pub arm: Option<(f64, String)>,
    /// Revision of the skill used.
    pub revision: u64,
    /// Training time of the model, seconds.
    pub train_seconds: f64,
    /// Planning time, seconds.
    pub reproduce_seconds: f64,
}

/// A reproduction request on domain types.
#[derive(Debug, Clone, PartialEq)]
pub struct ReproduceRequest {
    /// `skills/{id}`, `{id}` or `skills/{id}@{alias}`.
    pub name: String,
    /// Revision (0 = latest or the alias target).
    pub revision: u64,
    /// Planner parameters (`steps` must be 2..=max_steps; the caller applies defaults).
    pub params: ReproduceParams,
    /// Also check every robot link (skills with a robot binding).
    pub whole_arm: bool,
}

/// Lifecycle state of a skill revision.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SkillState {
    /// No demonstrations.
    Empty,
    /// Demonstrations, no model on them.
    Untrained,
    /// Trained on the current demonstrations.
    Trained,
}

/// The state of `record`.
pub fn state_of(record: &SkillRecord) -> SkillState {
    if record.model.is_some() {
        SkillState::Trained
    } else if record.demonstrations.is_empty() {
        SkillState::Empty
    } else {
        SkillState::Untrained
    }
}

#[derive(Debug)]
struct CachedModel {
    model: Arc<TrainedModel>,
    train_seconds: f64,
    #[allow(dead_code)] // used by the whole-arm check (robot.rs)
    robot: Option<RobotBinding>,
}

type CacheKey = (String, i64, u64);

struct Inner {
    store: Arc<dyn SkillStore>,
    limits: Limits,
    train_slots: Arc<Semaphore>,
    plan_slots: Arc<Semaphore>,
    cache: Mutex<HashMap<CacheKey, Arc<CachedModel>>>,
}

/// The skill engine. Cheap to clone (shared state).
#[derive(Clone)]
pub struct Engine {
    inner: Arc<Inner>,
}

impl std::fmt::Debug for Engine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Engine")
            .field("limits", &self.inner.limits)
            .finish()
    }
}

/// Marker payload used to unwind out of the learner when cancelled.
struct CancelUnwind;

fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "unknown panic".into()
    }
}

fn finite(x: f64) -> bool {
    x.is_finite()
}

impl Engine {
    /// An engine over `store` with `limits`.
    pub fn new(store: Arc<dyn SkillStore>, limits: Limits) -> Self {
        let train = limits.max_concurrent_training.max(1);
        let plan = limits.max_concurrent_reproduce.max(1);
        Self {
            inner: Arc::new(Inner {
                store,
                limits,
                train_slots: Arc::new(Semaphore::new(train)),
                plan_slots: Arc::new(Semaphore::new(plan)),
                cache: Mutex::new(HashMap::new()),
            }),
        }
    }

    /// The limits in force.
    pub fn limits(&self) -> &Limits {
        &self.inner.limits
    }

    /// The store.
    pub fn store(&self) -> &Arc<dyn SkillStore> {
        &self.inner.store
    }

    fn store_ref(&self) -> &dyn SkillStore {
        self.inner.store.as_ref()
    }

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

    async fn resolve(
        &self,
        name: &SkillName,
        revision: u64,
    ) -> Result<(SkillHead, u64), EngineError> {
        let head = self.store_ref().head(&name.id).await?;
        let rev = match (&name.alias, revision) {
            (Some(a), 0) => *head.aliases.get(a).ok_or_else(|| {
                EngineError::NotFound(format!(
                    "alias {a:?} of skill {} not found; set it with SetSkillAlias",
                    name.id
                ))
            })?,
            (Some(a), r) => {
                return Err(EngineError::InvalidArgument(format!(
                    "give either an alias (@{a}) or a revision ({r}), not both"
                )));
            }
            (None, 0) => head.revision,
            (None, r) if r > head.revision => {
                return Err(EngineError::NotFound(format!(
                    "revision {r} of skill {} not found; the latest is {}",
                    name.id, head.revision
                )));
            }
            (None, r) => r,
        };
        Ok((head, rev))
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
    ) -> Result<lfd_store::Page<SkillRecord>, EngineError> {
        let size = if page_size == 0 {
            50
        } else {
            page_size.min(1000)
        };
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
    ) -> Result<lfd_store::Page<SkillRecord>, EngineError> {
        let name = names::parse(name, false)?;
        let size = if page_size == 0 {
            50
        } else {
            page_size.min(1000)
        };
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

    /// Starts an upload into skill `name`. Push chunks with [`Upload::push`],
    /// then [`Upload::commit`]: all or nothing.
    pub async fn begin_upload(
        &self,
        name: &str,
        etag: Option<String>,
        replace: bool,
    ) -> Result<Upload, EngineError> {
        let name = names::parse(name, false)?;
        let head = self.store_ref().head(&name.id).await?;
        if let Some(e) = etag.as_deref().filter(|e| !e.is_empty())
            && e != head.etag
        {
            return Err(stale(&name.id, e, &head.etag));
        }
        Ok(Upload {
            engine: self.clone(),
            id: name.id,
            etag: etag.filter(|e| !e.is_empty()),
            replace,
            demos: vec![],
            samples: 0,
        })
    }

    /// Uploads whole demonstrations in one atomic write.
    pub async fn upload_demonstrations(
        &self,
        name: &str,
        etag: Option<String>,
        replace: bool,
        demos: Vec<DemoChunk>,
    ) -> Result<UploadOutcome, EngineError> {
        let mut up = self.begin_upload(name, etag, replace).await?;
        for d in demos {
            up.push(d)?;
        }
        up.commit().await
    }

    /// Trains a skill on its demonstrations and stores the model as a new
    /// revision. `progress` is called from a blocking thread. Cancelled (and
    /// nothing stored) as soon as `cancel` says so.
    pub async fn train_skill(
        &self,
        name: &str,
        etag: Option<&str>,
        config: TrainConfig,
        progress: impl FnMut(TrainProgress) + Send + 'static,
        cancel: CancelToken,
    ) -> Result<TrainOutcome, EngineError> {
        let name = names::parse(name, false)?;
        let etag = etag.filter(|e| !e.is_empty());
        let record = self.store_ref().get(&name.id, None).await?;
        if let Some(e) = etag
            && e != record.etag
        {
            return Err(stale(&name.id, e, &record.etag));
        }
        if record.demonstrations.is_empty() {
            return Err(EngineError::FailedPrecondition(format!(
                "skill {} has no demonstrations; upload some with UploadDemonstrations before training",
                record.id
            )));
        }
        validate_train_config(&config, &record)?;
        // Wait for a training slot, watching the cancellation.
        let permit = loop {
            cancel.check()?;
            tokio::select! {
                p = self.inner.train_slots.clone().acquire_owned() => {
                    break p.map_err(|e| EngineError::Internal(e.to_string()))?;
                }
                _ = tokio::time::sleep(Duration::from_millis(25)) => {}
            }
        };
        let demos: Vec<Demonstration> = record
            .demonstrations
            .iter()
            .map(|d| d.demo.clone())
            .collect();
        let token = cancel.clone();
        let progress = Arc::new(Mutex::new(progress));
        let progress2 = progress.clone();
        let cfg = config.clone();
        let started = Instant::now();
        let result = tokio::task::spawn_blocking(move || {
            let _permit = permit;
            std::panic::catch_unwind(AssertUnwindSafe(|| {
                let mut cb = |ev: TrainEvent| {
                    if token.check().is_err() {
                        std::panic::resume_unwind(Box::new(CancelUnwind));
                    }
                    if let Ok(mut p) = progress2.lock() {
                        (p)(TrainProgress::Learn(ev));
                    }
                };
                lfd_learn::train(&demos, &cfg, &mut cb)
            }))
        })
        .await
        .map_err(|e| EngineError::Internal(format!("training task failed: {e}")))?;
        let train_seconds = started.elapsed().as_secs_f64();
        let model = match result {
            Ok(r) => r?,
            Err(p) if p.is::<CancelUnwind>() => {
                cancel.check()?;
                return Err(EngineError::Cancelled("training was cancelled".into()));
            }
            Err(p) => {
                return Err(EngineError::Internal(format!(
                    "training failed unexpectedly: {}",
                    panic_message(p.as_ref())
                )));
            }
        };
        cancel.check()?;
        if let Ok(mut p) = progress.lock() {
            (p)(TrainProgress::Storing);
        }
        let base = record.revision;
        let mut next = record;
        next.model = Some(model);
        next.train_seconds = train_seconds;
        let stored = self.store_ref().put(next, etag).await.map_err(|e| match e {
            lfd_store::StoreError::Aborted { id, current, .. } => EngineError::Aborted(format!(
                "skill {id} changed while it was being trained (trained revision {base}, now {current}); nothing was stored; train again"
            )),
            e => e.into(),
        })?;
        Ok(TrainOutcome {
            record: stored,
            train_seconds,
        })
    }

    /// Plans a reproduction of a trained skill.
    pub async fn reproduce(&self, req: ReproduceRequest) -> Result<ReproduceOutcome, EngineError> {
        let name = names::parse(&req.name, true)?;
        let (head, rev) = self.resolve(&name, req.revision).await?;
        let cached = self.cached_model(&head, rev).await?;
        let model = cached.model.clone();
        let mut params = req.params;
        split_flat_hulls(&mut params.obstacles, model.dim)?;
        validate_reproduce(&params, model.dim, &self.inner.limits)?;
        let model_dim = model.dim;
        if req.whole_arm {
            if cached.robot.is_none() {
                return Err(EngineError::FailedPrecondition(format!(
                    "skill {} has no robot binding; whole_arm checks need one (set `robot` at CreateSkill)",
                    head.id
                )));
            }
        }
        // Whole-arm check (helper C, crate::robot): obstacles kept for after planning.
        let arm_request = if req.whole_arm {
            cached.robot.clone().map(|r| (r, params.obstacles.clone()))
        } else {
            None
        };
        let permit = self
            .inner
            .plan_slots
            .clone()
            .acquire_owned()
            .await
            .map_err(|e| EngineError::Internal(e.to_string()))?;
        let started = Instant::now();
        let result = tokio::task::spawn_blocking(move || {
            let _permit = permit;
            std::panic::catch_unwind(AssertUnwindSafe(|| lfd_plan::reproduce(&model, &params)))
        })
        .await
        .map_err(|e| EngineError::Internal(format!("planning task failed: {e}")))?;
        let reproduce_seconds = started.elapsed().as_secs_f64();
        let reproduction = match result {
            Ok(r) => r?,
            Err(p) => {
                return Err(EngineError::Internal(format!(
                    "planning failed unexpectedly: {}",
                    panic_message(p.as_ref())
                )));
            }
        };
        let arm = match arm_request {
            Some((robot, obstacles)) => Some(
                crate::robot::whole_arm_check(
                    &robot,
                    model_dim,
                    &reproduction.trajectory,
                    &obstacles,
                )
                .map_err(EngineError::FailedPrecondition)?,
            ),
            None => None,
        };
        Ok(ReproduceOutcome {
            reproduction,
            arm,
            revision: rev,
            train_seconds: cached.train_seconds,
            reproduce_seconds,
        })
    }

    /// The trained model of a skill revision (cached).
    pub async fn model(&self, name: &str, revision: u64) -> Result<Arc<TrainedModel>, EngineError> {
        let name = names::parse(name, true)?;
        let (head, rev) = self.resolve(&name, revision).await?;
        Ok(self.cached_model(&head, rev).await?.model.clone())
    }

    async fn cached_model(
        &self,
        head: &SkillHead,
        rev: u64,
    ) -> Result<Arc<CachedModel>, EngineError> {
        let key = (head.id.clone(), head.create_time_ms, rev);
        if let Some(c) = self
            .inner
            .cache
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .get(&key)
        {
            return Ok(c.clone());
        }
        let record = self.store_ref().get(&head.id, Some(rev)).await?;
        let Some(model) = record.model else {
            let what = if record.demonstrations.is_empty() {
                "has no demonstrations; upload demonstrations and train it first"
            } else {
                "is not trained on its current demonstrations; call TrainSkill first"
            };
            return Err(EngineError::FailedPrecondition(format!(
                "skill {} revision {} {what}",
                record.id, record.revision
            )));
        };
        let entry = Arc::new(CachedModel {
            model: Arc::new(model),
            train_seconds: record.train_seconds,
            robot: record.robot,
        });
        let mut cache = self.inner.cache.lock().unwrap_or_else(|p| p.into_inner());
        if cache.len() >= self.inner.limits.model_cache_entries.max(1)
            && let Some(k) = cache.keys().next().cloned()
        {
            cache.remove(&k);
        }
        cache.insert(key, entry.clone());
        Ok(entry)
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

    fn demonstration_from_chunk(
        &self,
        robot: Option<&RobotBinding>,
        dimension: usize,
        chunk: DemoChunk,
    ) -> Result<StoredDemonstration, EngineError> {
        let id = chunk.demonstration_id;
        for (i, (t, values)) in chunk.samples.iter().enumerate() {
            if !finite(*t) {
                return Err(EngineError::InvalidArgument(format!(
                    "demonstration {id} sample {i}: time {t} is not a finite number"
                )));
            }
            if let Some(j) = values.iter().position(|v| !finite(*v)) {
                return Err(EngineError::InvalidArgument(format!(
                    "demonstration {id} sample {i}: value {j} is {} (NaN and infinities are not allowed)",
                    values[j]
                )));
            }
            if i > 0 && *t <= chunk.samples[i - 1].0 {
                return Err(EngineError::InvalidArgument(format!(
                    "demonstration {id} sample {i}: time {t} s is not after the previous sample's {} s; times must strictly increase",
                    chunk.samples[i - 1].0
                )));
            }
        }
        if chunk.samples.len() < lfd_learn::demo::MIN_SAMPLES {
            return Err(EngineError::InvalidArgument(format!(
                "demonstration {id} has {} samples; at least {} are needed",
                chunk.samples.len(),
                lfd_learn::demo::MIN_SAMPLES
            )));
        }
        match chunk.space {
            SampleSpace::Task => {
                if !chunk.joint_names.is_empty() {
                    return Err(EngineError::InvalidArgument(format!(
                        "demonstration {id}: joint_names are given but the space is task; set space to joint or drop joint_names"
                    )));
                }
                for (i, (_, values)) in chunk.samples.iter().enumerate() {
                    if values.len() != dimension {
                        return Err(EngineError::InvalidArgument(format!(
                            "demonstration {id} sample {i}: has {} values but the skill is {dimension}-D; send exactly {dimension} coordinates per sample",
                            values.len()
                        )));
                    }
                }
                let times = chunk.samples.iter().map(|s| s.0).collect();
                let positions = chunk.samples.into_iter().map(|s| s.1).collect();
                let demo = Demonstration::new(id, times, positions)?;
                Ok(StoredDemonstration {
                    demo,
                    joint_space: false,
                })
            }
            SampleSpace::Joint => {
                let Some(robot) = robot else {
                    return Err(EngineError::FailedPrecondition(format!(
                        "demonstration {id} is in joint space but the skill has no robot binding; create the skill with `robot` set, or upload task-space samples"
                    )));
                };
                if chunk.joint_names.is_empty() {
                    return Err(EngineError::InvalidArgument(format!(
                        "demonstration {id}: joint-space samples need joint_names (e.g. right_j0..right_j6)"
                    )));
                }
                for (i, (_, values)) in chunk.samples.iter().enumerate() {
                    if values.len() != chunk.joint_names.len() {
                        return Err(EngineError::InvalidArgument(format!(
                            "demonstration {id} sample {i}: has {} values for {} joint_names",
                            values.len(),
                            chunk.joint_names.len()
                        )));
                    }
                }
                let demo = crate::robot::joint_samples_to_task(
                    robot,
                    dimension,
                    &id,
                    &chunk.joint_names,
                    &chunk.samples,
                )
                .map_err(|e| EngineError::InvalidArgument(format!("demonstration {id}: {e}")))?;
                Ok(StoredDemonstration {
                    demo,
                    joint_space: true,
                })
            }
        }
    }
}

fn stale(id: &str, given: &str, current: &str) -> EngineError {
    EngineError::Aborted(format!(
        "etag mismatch for skill {id}: given {given}, current is {current}; re-read the skill and retry"
    ))
}

fn validate_robot(r: &RobotBinding, dimension: usize) -> Result<(), EngineError> {
    if r.model.is_empty() && r.urdf.is_empty() {
        return Err(EngineError::InvalidArgument(
            "robot binding needs a built-in model name (`sawyer`) or URDF text".into(),
        ));
    }
    if !r.model.is_empty() && r.urdf.is_empty() && r.model != "sawyer" {
        return Err(EngineError::InvalidArgument(format!(
            "unknown robot model {:?}; the built-in model is `sawyer`, or pass URDF text",
            r.model
        )));
    }
    if let Some((origin, yaw)) = &r.table {
        if dimension != 2 {
            return Err(EngineError::InvalidArgument(
                "a table frame only applies to 2-D skills".into(),
            ));
        }
        if !origin.iter().all(|v| v.is_finite()) || !yaw.is_finite() {
            return Err(EngineError::InvalidArgument(
                "table frame origin and yaw must be finite numbers".into(),
            ));
        }
    }
    Ok(())
}

/// Checks training options against their ranges and the data.
fn validate_train_config(c: &TrainConfig, record: &SkillRecord) -> Result<(), EngineError> {
    let bad = |m: String| Err(EngineError::InvalidArgument(m));
    let (kmin, kmax) = match &c.components {
        ComponentChoice::Fixed(k) => (*k, *k),
        ComponentChoice::Select { min, max, .. } => (*min, *max),
    };
    if kmin == 0 || kmin > kmax {
        return bad(format!(
            "components: need 1 <= min <= max, got min {kmin}, max {kmax}"
        ));
    }
    if kmax > 100 {
        return bad(format!("components: at most 100, got {kmax}"));
    }
    if c.max_iter == 0 || c.max_iter > 100_000 {
        return bad(format!(
            "max_iterations must be 1..=100000, got {}",
            c.max_iter
        ));
    }
    if !(c.tolerance.is_finite() && c.tolerance > 0.0) {
        return bad(format!(
            "tolerance must be a positive number, got {}",
            c.tolerance
        ));
    }
    if !(c.reg_covar.is_finite() && c.reg_covar > 0.0) {
        return bad(format!(
            "regularization must be a positive number, got {}",
            c.reg_covar
        ));
    }
    if c.restarts == 0 || c.restarts > 100 {
        return bad(format!("restarts must be 1..=100, got {}", c.restarts));
    }
    if c.align.resample_points < 2 || c.align.resample_points > 100_000 {
        return bad(format!(
            "resample_points must be 2..=100000, got {}",
            c.align.resample_points
        ));
    }
    if !(c.align.window.is_finite() && c.align.window > 0.0 && c.align.window <= 1.0) {
        return bad(format!(
            "dtw_window must be in (0, 1], got {}",
            c.align.window
        ));
    }
    let rows = record.demonstrations.len() * c.align.resample_points;
    if kmax > rows {
        return bad(format!(
            "components: {kmax} components need at least {kmax} samples, but the skill has {} demonstrations x {} resampled points = {rows}; use fewer components or upload more demonstrations",
            record.demonstrations.len(),
            c.align.resample_points
        ));
    }
    Ok(())
}

fn check_point(what: &str, v: &[f64], dim: usize) -> Result<(), EngineError> {
    if v.len() != dim {
        return Err(EngineError::InvalidArgument(format!(
            "{what}: has {} numbers, the skill is {dim}-D",
            v.len()
        )));
    }
    if !v.iter().all(|x| x.is_finite()) {
        return Err(EngineError::InvalidArgument(format!(
            "{what}: every number must be finite"
        )));
    }
    Ok(())
}

fn check_size(what: &str, r: f64) -> Result<(), EngineError> {
    if !(r.is_finite() && r > 0.0) {
        return Err(EngineError::InvalidArgument(format!(
            "{what} must be a positive finite number (metres), got {r}"
        )));
    }
    Ok(())
}

/// Obstacle checks live with the obstacle type (`lfd_plan::Obstacle::validate`:
/// lengths, finiteness, positive sizes, non-degenerate hulls); the message names
/// the obstacle and the field.
fn validate_obstacle(o: &Obstacle, dim: usize) -> Result<(), EngineError> {
    o.validate(dim)
        .map_err(|e| EngineError::InvalidArgument(e.to_string()))
}

/// Splits convex hulls given as one flat list of numbers (as they come off
/// the wire) into points of dimension `dim`.
pub fn split_flat_hulls(obstacles: &mut [Obstacle], dim: usize) -> Result<(), EngineError> {
    for o in obstacles {
        if let Shape::ConvexHull { points } = &mut o.shape
            && points.len() == 1
            && points[0].len() != dim
        {
            let flat = std::mem::take(&mut points[0]);
            if flat.len() % dim != 0 {
                return Err(EngineError::InvalidArgument(format!(
                    "obstacle {}: convex_hull.points has {} numbers, not a multiple of the dimension {dim}",
                    o.id,
                    flat.len()
                )));
            }
            *points = flat.chunks(dim).map(|c| c.to_vec()).collect();
        }
    }
    Ok(())
}

/// Checks Reproduce parameters for a `dim`-D skill.
fn validate_reproduce(p: &ReproduceParams, dim: usize, limits: &Limits) -> Result<(), EngineError> {
    if p.steps < 2 || p.steps > limits.max_steps {
        return Err(EngineError::InvalidArgument(format!(
            "steps must be 2..={}, got {}",
            limits.max_steps, p.steps
        )));
    }
    if p.obstacles.len() > limits.max_obstacles {
        return Err(EngineError::InvalidArgument(format!(
            "at most {} obstacles per request, got {}",
            limits.max_obstacles,
            p.obstacles.len()
        )));
    }
    if let Some(s) = &p.start {
        check_point("start", s, dim)?;
    }
    if let Some(g) = &p.goal {
        check_point("goal", g, dim)?;
    }
    if !(p.tool_radius.is_finite() && p.tool_radius >= 0.0) {
        return Err(EngineError::InvalidArgument(format!(
            "tool_radius must be a finite number >= 0 (metres), got {}",
            p.tool_radius
        )));
    }
    if !(p.margin.is_finite() && p.margin >= 0.0) {
        return Err(EngineError::InvalidArgument(format!(
            "margin must be a finite number >= 0 (metres), got {}",
            p.margin
        )));
    }
    check_size("confidence", p.confidence)?;
    let mut seen = std::collections::HashSet::new();
    for o in &p.obstacles {
        if !seen.insert(o.id.as_str()) {
            return Err(EngineError::InvalidArgument(format!(
                "obstacle id {:?} is used twice; give every obstacle a distinct id",
                o.id
            )));
        }
        validate_obstacle(o, dim)?;
    }
    Ok(())
}

/// An upload in progress (see [`Engine::begin_upload`]). Nothing is stored
/// until [`Upload::commit`]; dropping it discards everything.
pub struct Upload {
    engine: Engine,
    id: String,
    etag: Option<String>,
    replace: bool,
    demos: Vec<DemoChunk>,
    samples: usize,
}

impl std::fmt::Debug for Upload {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Upload")
            .field("id", &self.id)
            .field("samples", &self.samples)
            .finish()
    }
}

impl Upload {
    /// Adds a chunk. A chunk with the same demonstration id as the previous
    /// one continues it; a new id starts a new demonstration; an id that was
    /// used earlier in the stream (not just before) is an error.
    pub fn push(&mut self, chunk: DemoChunk) -> Result<(), EngineError> {
        let limits = &self.engine.inner.limits;
        self.samples += chunk.samples.len();
        if self.samples > limits.max_upload_samples {
            return Err(EngineError::ResourceExhausted(format!(
                "upload exceeds the limit of {} samples per upload (max_upload_samples); split it into several uploads",
                limits.max_upload_samples
            )));
        }
        if let Some(last) = self.demos.last_mut() {
            let continues = !chunk.demonstration_id.is_empty()
                && chunk.demonstration_id == last.demonstration_id;
            if continues {
                if chunk.space != last.space
                    || (!chunk.joint_names.is_empty() && chunk.joint_names != last.joint_names)
                {
                    return Err(EngineError::InvalidArgument(format!(
                        "demonstration {}: a later chunk changes the sample space or joint names",
                        chunk.demonstration_id
                    )));
                }
                last.samples.extend(chunk.samples);
                return Ok(());
            }
        }
        if !chunk.demonstration_id.is_empty() {
            if chunk.demonstration_id.len() > 128 {
                return Err(EngineError::InvalidArgument(format!(
                    "demonstration id {:?}... is longer than 128 characters",
                    &chunk.demonstration_id[..32]
                )));
            }
            if self
                .demos
                .iter()
                .any(|d| d.demonstration_id == chunk.demonstration_id)
            {
                return Err(EngineError::InvalidArgument(format!(
                    "demonstration id {:?} appears twice in the upload (its chunks must be consecutive); use a distinct id per demonstration",
                    chunk.demonstration_id
                )));
            }
        }
        if self.demos.len() >= limits.max_demonstrations {
            return Err(EngineError::ResourceExhausted(format!(
                "upload has more than {} demonstrations (max_demonstrations)",
                limits.max_demonstrations
            )));
        }
        self.demos.push(chunk);
        Ok(())
    }

    /// Validates everything and stores it as one new revision, or changes nothing.
    pub async fn commit(self) -> Result<UploadOutcome, EngineError> {
        let Upload {
            engine,
            id,
            etag,
            replace,
            demos,
            samples,
        } = self;
        if demos.is_empty() {
            return Err(EngineError::InvalidArgument(
                "the upload holds no demonstrations; send at least one chunk with samples".into(),
            ));
        }
        let record = engine.store_ref().get(&id, None).await?;
        if let Some(e) = &etag
            && *e != record.etag
        {
            return Err(stale(&id, e, &record.etag));
        }
        let limits = engine.inner.limits.clone();
        let kept: Vec<StoredDemonstration> = if replace {
            vec![]
        } else {
            record.demonstrations.clone()
        };
        let total: usize = kept.iter().map(|d| d.demo.len()).sum::<usize>() + samples;
        if total > limits.max_skill_samples {
            return Err(EngineError::ResourceExhausted(format!(
                "skill {id} would hold {total} samples, over the limit of {} per skill (max_skill_samples); replace old demonstrations instead of appending",
                limits.max_skill_samples
            )));
        }
        if kept.len() + demos.len() > limits.max_demonstrations {
            return Err(EngineError::ResourceExhausted(format!(
                "skill {id} would hold {} demonstrations, over the limit of {} (max_demonstrations)",
                kept.len() + demos.len(),
                limits.max_demonstrations
            )));
        }
        let mut used: std::collections::HashSet<String> =
            kept.iter().map(|d| d.demo.id().to_string()).collect();
        let received = demos.len();
        let robot = record.robot.clone();
        let dimension = record.dimension;
        // Validation (and FK for joint space) is CPU work: off the runtime.
        let eng = engine.clone();
        let converted = tokio::task::spawn_blocking(move || {
            let mut out = Vec::with_capacity(demos.len());
            let mut n = used.len();
            for mut d in demos {
                if d.demonstration_id.is_empty() {
                    loop {
                        n += 1;
                        let cand = format!("demo-{n}");
                        if !used.contains(&cand) {
                            d.demonstration_id = cand;
                            break;
                        }
                    }
                } else if used.contains(&d.demonstration_id) {
                    return Err(EngineError::InvalidArgument(format!(
                        "demonstration id {:?} is already stored in skill {}; use a new id or upload with replace",
                        d.demonstration_id, record.id
                    )));
                }
                used.insert(d.demonstration_id.clone());
                out.push(eng.demonstration_from_chunk(robot.as_ref(), dimension, d)?);
            }
            Ok::<_, EngineError>((out, record))
        })
        .await
        .map_err(|e| EngineError::Internal(format!("validation task failed: {e}")))?;
        let (new_demos, record) = converted?;
        let mut next = record;
        next.demonstrations = kept;
        next.demonstrations.extend(new_demos);
        next.model = None;
        next.train_seconds = 0.0;
        let stored = engine.store_ref().put(next, etag.as_deref()).await?;
        Ok(UploadOutcome {
            record: stored,
            demonstrations_received: received,
            samples_received: samples,
        })
    }
}
