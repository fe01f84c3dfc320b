//! The skill store.
//!
//! A skill is a sequence of immutable revisions. Every write names the etag it
//! expects (optional); a stale etag is refused with [`StoreError::Aborted`] and
//! nothing changes. Backends: [`embedded`] (redb, one file, ACID; the default)
//! and [`postgres`] (many server replicas on one database).
#![warn(missing_docs)]
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]

pub mod conformance;
pub mod embedded;
mod layout;
pub mod postgres;
pub mod postgres_tls;

use async_trait::async_trait;
use lfd_learn::{Demonstration, TrainedModel, TrainingReport};
use serde::{Deserialize, Serialize};

/// Where a skill's demonstrations are expressed and which robot it is taught on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct RobotBinding {
    /// Built-in model name (`sawyer`) or empty when `urdf` is given.
    pub model: String,
    /// URDF text overriding the built-in model (empty = built-in).
    pub urdf: String,
    /// Tool link.
    pub tip_frame: String,
    /// 2-D skills: task-frame origin (x, y, z) and yaw in the base frame.
    pub table: Option<([f64; 3], f64)>,
}

/// A stored demonstration with where it came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StoredDemonstration {
    /// Task-space demonstration (validated).
    pub demo: Demonstration,
    /// Whether it was uploaded in joint space (and mapped by FK).
    pub joint_space: bool,
}

/// The content of one revision of a skill.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SkillRecord {
    /// Skill id (the `{skill}` of `skills/{skill}`).
    pub id: String,
    /// Revision, from 1.
    pub revision: u64,
    /// Etag of this revision.
    pub etag: String,
    /// Creation time, ms since the Unix epoch.
    pub create_time_ms: i64,
    /// Time of this revision, ms since the Unix epoch.
    pub update_time_ms: i64,
    /// Free text.
    pub description: String,
    /// Spatial dimension (2 or 3).
    pub dimension: usize,
    /// Robot binding.
    pub robot: Option<RobotBinding>,
    /// Demonstrations.
    pub demonstrations: Vec<StoredDemonstration>,
    /// Trained model, if trained on the current demonstrations.
    pub model: Option<TrainedModel>,
    /// Training wall time, seconds.
    pub train_seconds: f64,
    /// Aliases -> revision.
    pub aliases: std::collections::BTreeMap<String, u64>,
}

impl SkillRecord {
    /// Everything but the demonstrations and the model: what listings show.
    pub fn summary(&self) -> SkillSummary {
        SkillSummary {
            id: self.id.clone(),
            revision: self.revision,
            etag: self.etag.clone(),
            create_time_ms: self.create_time_ms,
            update_time_ms: self.update_time_ms,
            description: self.description.clone(),
            dimension: self.dimension,
            robot: self.robot.clone(),
            demonstrations: self.demonstrations.len(),
            samples: self.demonstrations.iter().map(|d| d.demo.len()).sum(),
            report: self.model.as_ref().map(|m| m.report.clone()),
            train_seconds: self.train_seconds,
            aliases: self.aliases.clone(),
        }
    }
}

/// One revision without its demonstrations and model: a few hundred bytes,
/// what [`SkillStore::list`] and [`SkillStore::revisions`] return.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SkillSummary {
    /// Skill id.
    pub id: String,
    /// Revision, from 1.
    pub revision: u64,
    /// Etag of this revision.
    pub etag: String,
    /// Creation time of the skill, ms since the Unix epoch.
    pub create_time_ms: i64,
    /// Time of this revision, ms since the Unix epoch.
    pub update_time_ms: i64,
    /// Free text.
    pub description: String,
    /// Spatial dimension (2 or 3).
    pub dimension: usize,
    /// Robot binding.
    pub robot: Option<RobotBinding>,
    /// Number of demonstrations.
    pub demonstrations: usize,
    /// Samples over all demonstrations.
    pub samples: usize,
    /// Training report of the model, if trained.
    pub report: Option<TrainingReport>,
    /// Training wall time, seconds.
    pub train_seconds: f64,
    /// Aliases -> revision.
    pub aliases: std::collections::BTreeMap<String, u64>,
}

impl SkillSummary {
    /// Whether the revision has a model.
    pub fn trained(&self) -> bool {
        self.report.is_some()
    }
}

/// What a store holds, for benchmarks, tests and operators.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StoreStats {
    /// Skills.
    pub skills: u64,
    /// Revisions over all skills.
    pub revisions: u64,
    /// Distinct blobs (demonstration sets and models).
    pub blobs: u64,
    /// Bytes of those blobs.
    pub blob_bytes: u64,
    /// Bytes the whole store takes on disk: the blocks the file system has
    /// given the embedded file, or the PostgreSQL database with its indexes
    /// and TOAST.
    pub disk_bytes: u64,
    /// Length of the embedded store file. The embedded engine doubles the
    /// file's length when it runs out of pages (below 4 GiB), and the part
    /// not yet written takes no blocks on disk (a sparse file), so the length
    /// can exceed `disk_bytes` by up to the whole store. PostgreSQL: equal to
    /// `disk_bytes`.
    pub file_bytes: u64,
}

/// What can go wrong in the store.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// No such skill (or revision / alias).
    #[error("{0} not found")]
    NotFound(String),
    /// The skill id is taken.
    #[error("skill {0} already exists")]
    AlreadyExists(String),
    /// The caller's etag is stale.
    #[error(
        "etag mismatch for skill {id}: expected {expected}, current is {current}; re-read the skill and retry"
    )]
    Aborted {
        /// Skill id.
        id: String,
        /// The etag the caller sent.
        expected: String,
        /// The current etag.
        current: String,
    },
    /// The backend is temporarily unreachable (retry later).
    #[error("store unavailable: {0}")]
    Unavailable(String),
    /// Anything else (corruption, I/O).
    #[error("store error: {0}")]
    Internal(String),
    /// A malformed request to the store (e.g. a page token it did not issue).
    #[error("{0}")]
    InvalidArgument(String),
}

/// Version of the stored layout. Backends store it, migrate data written with
/// an older version when they open it, and refuse data of a newer one.
///
/// - 1: every revision one JSON record with its demonstrations and model.
/// - 2: rows and content-addressed blobs (the `layout` module).
pub const SCHEMA_VERSION: u32 = 2;

/// The cheap-to-read head of a skill: what the latest revision is, without its
/// demonstrations or model. Used to resolve `skills/x` and `skills/x@alias` to
/// a revision and to validate cached models.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SkillHead {
    /// Skill id.
    pub id: String,
    /// Latest revision.
    pub revision: u64,
    /// Etag of the latest revision.
    pub etag: String,
    /// Creation time of the skill, ms since the Unix epoch (distinguishes a
    /// deleted-and-recreated skill from the old one).
    pub create_time_ms: i64,
    /// Aliases of the latest revision -> revision.
    pub aliases: std::collections::BTreeMap<String, u64>,
}

impl SkillHead {
    /// The head of `record` (taken as the latest revision).
    pub fn of(record: &SkillRecord) -> Self {
        Self {
            id: record.id.clone(),
            revision: record.revision,
            etag: record.etag.clone(),
            create_time_ms: record.create_time_ms,
            aliases: record.aliases.clone(),
        }
    }

    /// The head of the latest revision's summary.
    pub fn of_summary(summary: &SkillSummary) -> Self {
        Self {
            id: summary.id.clone(),
            revision: summary.revision,
            etag: summary.etag.clone(),
            create_time_ms: summary.create_time_ms,
            aliases: summary.aliases.clone(),
        }
    }
}

/// A fresh etag for `revision`: `"{revision}-{random}"`, unique across skills
/// and recreations.
pub fn new_etag(revision: u64) -> String {
    format!("{revision}-{}", uuid::Uuid::new_v4().simple())
}

/// Now, ms since the Unix epoch.
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

/// One page of a listing.
#[derive(Debug, Clone, PartialEq)]
pub struct Page<T> {
    /// Items.
    pub items: Vec<T>,
    /// Token of the next page, None at the end.
    pub next_page_token: Option<String>,
}

/// A skill store. Implementations are safe for many concurrent callers.
///
/// Semantics every backend keeps (the service and the e2e tests rely on them):
/// - Revisions are immutable once written; revision numbers are 1, 2, 3, ...
///   per skill; each revision has a fresh, unique etag ([`new_etag`]).
/// - `create` refuses an existing id with [`StoreError::AlreadyExists`].
/// - `put` and `delete` are compare-and-swap inside one transaction: they
///   check `expected_etag` (if given) against the latest revision's etag and
///   `next.revision` against the latest revision number, and on mismatch
///   return [`StoreError::Aborted`] with nothing changed. So no update is lost.
/// - A committed write survives a crash of the process (durable commit).
/// - Unknown ids (or revisions) are [`StoreError::NotFound`] naming them.
/// - Page tokens are opaque strings issued by the same backend; a token the
///   backend cannot parse is [`StoreError::InvalidArgument`].
#[async_trait]
pub trait SkillStore: Send + Sync + 'static {
    /// Creates revision 1 of a new skill. `record.revision`/`etag`/times are set by the store.
    async fn create(&self, record: SkillRecord) -> Result<SkillRecord, StoreError>;
    /// Reads a revision (None = latest).
    async fn get(&self, id: &str, revision: Option<u64>) -> Result<SkillRecord, StoreError>;
    /// Lists the latest revisions in id order (summaries: no blob is read).
    async fn list(
        &self,
        page_size: usize,
        page_token: Option<&str>,
    ) -> Result<Page<SkillSummary>, StoreError>;
    /// Lists revisions of one skill, newest first (summaries).
    async fn revisions(
        &self,
        id: &str,
        page_size: usize,
        page_token: Option<&str>,
    ) -> Result<Page<SkillSummary>, StoreError>;
    /// Writes a new revision: `next` is the full new content (its revision,
    /// etag and update time are set by the store). Refused with `Aborted` if
    /// `expected_etag` is given and stale, or if the latest revision is no
    /// longer `next.revision` (someone wrote in between).
    async fn put(
        &self,
        next: SkillRecord,
        expected_etag: Option<&str>,
    ) -> Result<SkillRecord, StoreError>;
    /// Deletes a skill and all its revisions.
    async fn delete(&self, id: &str, expected_etag: Option<&str>) -> Result<(), StoreError>;
    /// Whether the backend is reachable now (health checks).
    async fn ping(&self) -> Result<(), StoreError>;
    /// Counts of skills, revisions and blobs.
    async fn stats(&self) -> Result<StoreStats, StoreError>;
    /// The head of a skill (latest revision number, etag, aliases), without
    /// reading demonstrations or the model. The default reads the latest
    /// record; backends should override it with a cheap lookup.
    async fn head(&self, id: &str) -> Result<SkillHead, StoreError> {
        self.get(id, None).await.map(|r| SkillHead::of(&r))
    }
}

/// Page tokens shared by the backends: `s` + the hex of the last id listed, so
/// both backends issue and accept the same opaque tokens.
pub(crate) mod token {
    use crate::StoreError;

    /// Hex of the bytes of `s`.
    pub(crate) fn hex(s: &str) -> String {
        s.bytes().map(|b| format!("{b:02x}")).collect()
    }

    /// Inverse of [`hex`]; None when `s` is not hex of UTF-8.
    pub(crate) fn unhex(s: &str) -> Option<String> {
        if !s.len().is_multiple_of(2) {
            return None;
        }
        let bytes: Option<Vec<u8>> = (0..s.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(s.get(i..i + 2)?, 16).ok())
            .collect();
        String::from_utf8(bytes?).ok()
    }

    /// The error for a token this server did not issue.
    pub(crate) fn bad_token(token: &str) -> StoreError {
        StoreError::InvalidArgument(format!(
            "page_token {token:?} was not issued by this server; omit it to start from the first page"
        ))
    }
}
