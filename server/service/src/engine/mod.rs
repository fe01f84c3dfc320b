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
//!
//! Files: [`types`] (requests and answers), `cancel` (cancellation),
//! `skills` (create, read, list, delete, rollback, aliases), `upload`,
//! `demos` (listing with outlier flags, removal by id),
//! `train`, `reproduce` (with the model cache), `track` (re-planning over a
//! stream of scene updates, coalesced), `validate` (checks of request
//! parameters) and `observe` (the spans of a training's phases).
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use lfd_store::{SkillHead, SkillStore};
use tokio::sync::Semaphore;

use crate::EngineError;
use crate::names::SkillName;

mod cancel;
mod demos;
mod observe;
mod reproduce;
mod skills;
mod track;
mod train;
pub mod types;
mod upload;
mod validate;

pub use cancel::CancelToken;
pub use demos::{DeleteOutcome, DemonstrationInfo, DemonstrationListing};
pub use track::{TrackOpen, TrackReply};
pub use types::*;
pub use upload::Upload;
pub use validate::split_flat_hulls;

use reproduce::ModelCache;

pub(crate) struct Inner {
    pub(crate) store: Arc<dyn SkillStore>,
    pub(crate) limits: Limits,
    pub(crate) train_slots: Arc<Semaphore>,
    pub(crate) plan_slots: Arc<Semaphore>,
    pub(crate) cache: ModelCache,
    /// Track streams open now (bounded by `limits.max_track_streams`).
    pub(crate) track_streams: Arc<std::sync::atomic::AtomicUsize>,
    /// Training and reproduction metrics (None = not recorded).
    pub(crate) metrics: Option<Arc<crate::metrics::Metrics>>,
}

/// The skill engine. Cheap to clone (shared state).
#[derive(Clone)]
pub struct Engine {
    pub(crate) inner: Arc<Inner>,
}

impl std::fmt::Debug for Engine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Engine")
            .field("limits", &self.inner.limits)
            .finish()
    }
}

impl Engine {
    /// An engine over `store` with `limits`.
    pub fn new(store: Arc<dyn SkillStore>, limits: Limits) -> Self {
        Self::with_metrics(store, limits, None)
    }

    /// [`Engine::new`], recording training and reproduction figures into `metrics`.
    pub fn with_metrics(
        store: Arc<dyn SkillStore>,
        limits: Limits,
        metrics: Option<Arc<crate::metrics::Metrics>>,
    ) -> Self {
        let train = limits.max_concurrent_training.max(1);
        let plan = limits.max_concurrent_reproduce.max(1);
        Self {
            inner: Arc::new(Inner {
                store,
                limits,
                train_slots: Arc::new(Semaphore::new(train)),
                plan_slots: Arc::new(Semaphore::new(plan)),
                cache: Mutex::new(HashMap::new()),
                track_streams: Arc::default(),
                metrics,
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

    pub(crate) fn store_ref(&self) -> &dyn SkillStore {
        self.inner.store.as_ref()
    }

    /// The revision that `name` (with its alias) and `revision` (0 = latest)
    /// point at, with the skill's head.
    pub(crate) async fn resolve(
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
}

/// The error for a write that carries a stale etag.
pub(crate) fn stale(id: &str, given: &str, current: &str) -> EngineError {
    EngineError::Aborted(format!(
        "etag mismatch for skill {id}: given {}, current is {current}; re-read the skill and retry",
        crate::names::quote(given)
    ))
}
