//! The engine's request and answer types, on domain types only.
use lfd_learn::TrainEvent;
use lfd_plan::{ReproduceParams, Reproduction};
use lfd_store::{RobotBinding, SkillRecord, SkillSummary};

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
    /// Most Track streams open at once (default 256). Each has its own
    /// planning thread; a stream beyond the bound is refused with
    /// `RESOURCE_EXHAUSTED` when it opens.
    pub max_track_streams: usize,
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
            max_track_streams: 256,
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

/// What a training run does beyond the learner's own options.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TrainOptions {
    /// Train on the demonstrations that are not outliers
    /// (`lfd_learn::consistency`); the report names the ones left out.
    pub exclude_outliers: bool,
    /// Continue EM from the newest model the skill has (same K) on the
    /// current demonstrations.
    pub warm_start: bool,
}

/// Result of a training run.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainOutcome {
    /// The trained skill (the new revision).
    pub record: SkillRecord,
    /// Wall time of the fit, seconds.
    pub train_seconds: f64,
}

/// Result of a reproduction.
#[derive(Debug, Clone, PartialEq)]
pub struct ReproduceOutcome {
    /// The planner's answer.
    pub reproduction: Reproduction,
    /// Whole-arm plan (when asked): the joint trajectory and per-link clearances.
    pub arm: Option<lfd_plan::whole_arm::ArmPlan>,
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
    /// Also plan the robot's joints keeping every link clear (skills with a robot binding).
    pub whole_arm: bool,
    /// Whole-arm requests of 2-D skills: each obstacle's height above the
    /// table (parallel to `params.obstacles`; missing = the default height).
    pub heights: Vec<Option<f64>>,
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
pub fn state_of(record: &SkillSummary) -> SkillState {
    if record.trained() {
        SkillState::Trained
    } else if record.demonstrations == 0 {
        SkillState::Empty
    } else {
        SkillState::Untrained
    }
}
