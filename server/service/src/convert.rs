//! The one module where protobuf (`lfd_proto::v1`) meets domain types. Every
//! conversion from the wire validates what the domain types cannot express
//! (enum values, oneofs, ranges of optional fields) and applies the documented
//! defaults (0 / unset = default).
use lfd_learn::{
    AlignConfig, ComponentChoice, Criterion, TrainConfig, TrainEvent, TrainedModel, TrainingReport,
};
use lfd_plan::track::{self, SceneUpdate};
use lfd_plan::{Method, Obstacle, ReproduceParams, Reproduction, Shape, Waypoint};
use lfd_proto::v1 as pb;
use lfd_store::{RobotBinding, SkillRecord, SkillSummary};

use crate::EngineError;
use crate::engine::{
    self, DemoChunk, NewSkill, ReproduceOutcome, SampleSpace, SkillState, TrainProgress,
    UploadOutcome,
};
use crate::names::skill_name;

fn invalid(m: impl Into<String>) -> EngineError {
    EngineError::InvalidArgument(m.into())
}

/// Milliseconds since the epoch -> protobuf timestamp.
pub fn timestamp(ms: i64) -> prost_types::Timestamp {
    prost_types::Timestamp {
        seconds: ms.div_euclid(1000),
        nanos: (ms.rem_euclid(1000) * 1_000_000) as i32,
    }
}

/// Robot binding from the wire.
pub fn robot_from_pb(r: Option<pb::RobotBinding>) -> Result<Option<RobotBinding>, EngineError> {
    let Some(r) = r else { return Ok(None) };
    let table = match r.table {
        None => None,
        Some(t) => {
            if t.origin.len() != 3 {
                return Err(invalid(format!(
                    "robot.table.origin needs 3 numbers (x, y, z in metres), got {}",
                    t.origin.len()
                )));
            }
            Some(([t.origin[0], t.origin[1], t.origin[2]], t.yaw))
        }
    };
    let tip_frame = if r.tip_frame.is_empty() {
        "right_hand".to_string()
    } else {
        r.tip_frame
    };
    Ok(Some(RobotBinding {
        model: r.model,
        urdf: r.urdf,
        tip_frame,
        table,
    }))
}

/// Robot binding to the wire.
pub fn robot_to_pb(r: &RobotBinding) -> pb::RobotBinding {
    pb::RobotBinding {
        model: r.model.clone(),
        urdf: r.urdf.clone(),
        tip_frame: r.tip_frame.clone(),
        table: r.table.map(|(o, yaw)| pb::TableFrame {
            origin: o.to_vec(),
            yaw,
        }),
    }
}

/// CreateSkill request -> new skill.
pub fn new_skill_from_pb(req: pb::CreateSkillRequest) -> Result<NewSkill, EngineError> {
    let skill = req.skill.unwrap_or_default();
    let id = if req.skill_id.is_empty() {
        skill.name.clone()
    } else {
        req.skill_id
    };
    if skill.dimension < 0 {
        return Err(invalid(format!(
            "skill.dimension must be 2 or 3, got {}",
            skill.dimension
        )));
    }
    Ok(NewSkill {
        id,
        description: skill.description,
        dimension: skill.dimension as usize,
        robot: robot_from_pb(skill.robot)?,
    })
}

fn criterion_to_pb(c: Option<Criterion>) -> i32 {
    match c {
        None => pb::Criterion::Unspecified as i32,
        Some(Criterion::Bic) => pb::Criterion::Bic as i32,
        Some(Criterion::Aic) => pb::Criterion::Aic as i32,
    }
}

/// Criterion score to the wire.
pub fn score_to_pb(s: &lfd_learn::CriterionScore) -> pb::CriterionScore {
    pb::CriterionScore {
        components: s.components as i32,
        log_likelihood: s.log_likelihood,
        bic: s.bic,
        aic: s.aic,
        iterations: s.iterations as i32,
        converged: s.converged,
    }
}

/// Model parameters to the wire (covariances row-major).
pub fn model_to_pb(m: &TrainedModel) -> pb::Model {
    pb::Model {
        dimension: m.dim as i32,
        duration: m.duration,
        components: m
            .gmm
            .components()
            .iter()
            .map(|c| {
                let n = c.covariance.nrows();
                let mut cov = Vec::with_capacity(n * n);
                for r in 0..n {
                    for k in 0..c.covariance.ncols() {
                        cov.push(c.covariance[(r, k)]);
                    }
                }
                pb::Component {
                    weight: c.weight,
                    mean: c.mean.iter().copied().collect(),
                    covariance: cov,
                }
            })
            .collect(),
        start: m.start.clone(),
        goal: m.goal.clone(),
    }
}

fn report_to_pb(r: &TrainingReport, train_seconds: f64) -> pb::TrainingReport {
    pb::TrainingReport {
        components: r.components as i32,
        criterion: criterion_to_pb(r.criterion),
        scores: r.table.iter().map(score_to_pb).collect(),
        log_likelihood: r.log_likelihood,
        mean_log_likelihood: r.mean_log_likelihood,
        iterations: r.iterations as i32,
        converged: r.converged,
        seed: r.seed,
        demonstration_ids: r.demonstration_ids.clone(),
        samples: r.samples as i32,
        effective_samples: r.effective_samples,
        train_seconds,
        excluded_demonstration_ids: r.excluded_demonstration_ids.clone(),
        warm_started: r.warm_started,
        warm_start_revision: r.warm_start_revision.unwrap_or(0),
    }
}

/// The wire's sample space of a stored demonstration.
fn space_to_pb(joint_space: bool) -> i32 {
    if joint_space {
        pb::SampleSpace::Joint as i32
    } else {
        pb::SampleSpace::Task as i32
    }
}

/// A listed revision to the wire: no demonstration summaries, no model
/// parameters (ListSkills, ListSkillRevisions).
pub fn summary_to_pb(r: &SkillSummary) -> pb::Skill {
    let state = match engine::state_of(r) {
        SkillState::Empty => pb::SkillState::Empty,
        SkillState::Untrained => pb::SkillState::Untrained,
        SkillState::Trained => pb::SkillState::Trained,
    };
    pb::Skill {
        name: skill_name(&r.id),
        description: r.description.clone(),
        dimension: r.dimension as i32,
        revision: r.revision,
        etag: r.etag.clone(),
        create_time: Some(timestamp(r.create_time_ms)),
        update_time: Some(timestamp(r.update_time_ms)),
        state: state as i32,
        demonstrations: vec![],
        model: None,
        training_report: r.report.as_ref().map(|m| report_to_pb(m, r.train_seconds)),
        robot: r.robot.as_ref().map(robot_to_pb),
        aliases: r.aliases.iter().map(|(k, v)| (k.clone(), *v)).collect(),
    }
}

/// A whole skill revision to the wire, with demonstration summaries and model
/// parameters (GetSkill and writes).
pub fn skill_to_pb(r: &SkillRecord) -> pb::Skill {
    pb::Skill {
        demonstrations: r
            .demonstrations
            .iter()
            .map(|d| pb::DemonstrationSummary {
                id: d.demo.id().to_string(),
                samples: d.demo.len() as i32,
                duration: d.demo.duration(),
                space: space_to_pb(d.joint_space),
            })
            .collect(),
        model: r.model.as_ref().map(model_to_pb),
        ..summary_to_pb(&r.summary())
    }
}

/// Upload chunk from the wire.
pub fn chunk_from_pb(c: pb::DemonstrationChunk) -> Result<DemoChunk, EngineError> {
    let space = match pb::SampleSpace::try_from(c.space) {
        Ok(pb::SampleSpace::Unspecified | pb::SampleSpace::Task) => SampleSpace::Task,
        Ok(pb::SampleSpace::Joint) => SampleSpace::Joint,
        Err(_) => {
            return Err(invalid(format!(
                "demonstration {}: unknown sample space {}; use SAMPLE_SPACE_TASK or SAMPLE_SPACE_JOINT",
                c.demonstration_id, c.space
            )));
        }
    };
    Ok(DemoChunk {
        demonstration_id: c.demonstration_id,
        space,
        joint_names: c.joint_names,
        samples: c.samples.into_iter().map(|s| (s.t, s.values)).collect(),
    })
}

/// Upload outcome to the wire.
pub fn upload_to_pb(o: &UploadOutcome) -> pb::UploadDemonstrationsResponse {
    pb::UploadDemonstrationsResponse {
        skill: Some(skill_to_pb(&o.record)),
        demonstrations_received: o.demonstrations_received as i32,
        samples_received: o.samples_received as i64,
    }
}

fn criterion_from_pb(v: i32) -> Result<Criterion, EngineError> {
    match pb::Criterion::try_from(v) {
        Ok(pb::Criterion::Unspecified | pb::Criterion::Bic) => Ok(Criterion::Bic),
        Ok(pb::Criterion::Aic) => Ok(Criterion::Aic),
        Err(_) => Err(invalid(format!(
            "unknown criterion {v}; use CRITERION_BIC or CRITERION_AIC"
        ))),
    }
}

fn nonneg(name: &str, v: i32) -> Result<usize, EngineError> {
    usize::try_from(v).map_err(|_| invalid(format!("{name} must be >= 0, got {v}")))
}

/// Training options from the wire (0 / unset = the documented default).
pub fn train_config_from_pb(c: Option<pb::TrainingConfig>) -> Result<TrainConfig, EngineError> {
    let d = TrainConfig::default();
    let Some(c) = c else { return Ok(d) };
    let components = match c.components {
        None => d.components,
        Some(pb::training_config::Components::FixedComponents(k)) => {
            if k < 1 {
                return Err(invalid(format!("fixed_components must be >= 1, got {k}")));
            }
            ComponentChoice::Fixed(k as usize)
        }
        Some(pb::training_config::Components::Selection(s)) => {
            let min = nonneg("selection.min_components", s.min_components)?;
            let max = nonneg("selection.max_components", s.max_components)?;
            ComponentChoice::Select {
                criterion: criterion_from_pb(s.criterion)?,
                min: if min == 0 { 1 } else { min },
                max: if max == 0 { 10 } else { max },
            }
        }
    };
    let or = |v: usize, dflt: usize| if v == 0 { dflt } else { v };
    let orf = |v: f64, dflt: f64| if v == 0.0 { dflt } else { v };
    Ok(TrainConfig {
        components,
        align: AlignConfig {
            resample_points: or(
                nonneg("resample_points", c.resample_points)?,
                d.align.resample_points,
            ),
            window: orf(c.dtw_window, d.align.window),
        },
        max_iter: or(nonneg("max_iterations", c.max_iterations)?, d.max_iter),
        tolerance: c.tolerance.unwrap_or(d.tolerance),
        reg_covar: c.regularization.unwrap_or(d.reg_covar),
        restarts: or(nonneg("restarts", c.restarts)?, d.restarts),
        seed: c.seed,
    })
}

/// The options of a training run beyond the learner's (`exclude_outliers`,
/// `warm_start`). A warm start keeps the model's K and runs EM once, so it
/// refuses `fixed_components`, `selection` and `restarts` above 1.
pub fn train_options_from_pb(
    c: Option<&pb::TrainingConfig>,
) -> Result<engine::TrainOptions, EngineError> {
    let Some(c) = c else {
        return Ok(engine::TrainOptions::default());
    };
    if c.warm_start {
        if c.components.is_some() {
            return Err(invalid(
                "warm_start continues from the skill's model with its number of components; leave fixed_components and selection unset",
            ));
        }
        if c.restarts > 1 {
            return Err(invalid(format!(
                "warm_start runs EM once from the skill's model; restarts must be 0 or 1, got {}",
                c.restarts
            )));
        }
    }
    Ok(engine::TrainOptions {
        exclude_outliers: c.exclude_outliers,
        warm_start: c.warm_start,
    })
}

/// A demonstration listing to the wire.
pub fn listing_to_pb(l: &engine::DemonstrationListing) -> pb::ListDemonstrationsResponse {
    pb::ListDemonstrationsResponse {
        name: skill_name(&l.id),
        revision: l.revision,
        etag: l.etag.clone(),
        demonstrations: l
            .demonstrations
            .iter()
            .map(|d| {
                let a = &d.assessment;
                pb::DemonstrationStatistics {
                    id: a.id.clone(),
                    samples: a.samples as i32,
                    duration_s: a.duration,
                    path_length: a.path_length,
                    dtw_distance: a.dtw_distance,
                    outlier: a.outlier,
                    outlier_score: a.score,
                    space: space_to_pb(d.joint_space),
                }
            })
            .collect(),
        outlier_threshold: lfd_learn::consistency::OUTLIER_SCORE,
    }
}

/// Turns training progress into wire messages with an overall fraction.
#[derive(Debug, Clone)]
pub struct ProgressTracker {
    candidates: usize,
    first_k: usize,
    max_iter: usize,
    done: usize,
}

impl ProgressTracker {
    /// A tracker for a run with `config`.
    pub fn new(config: &TrainConfig) -> Self {
        let (first_k, candidates) = match &config.components {
            ComponentChoice::Fixed(k) => (*k, 1),
            ComponentChoice::Select { min, max, .. } => (*min, max.saturating_sub(*min) + 1),
        };
        Self {
            candidates: candidates.max(1),
            first_k,
            max_iter: config.max_iter.max(1),
            done: 0,
        }
    }

    /// A tracker for a run with `config` and `options`: a warm start fits
    /// one K (the model's), whatever `config.components` says.
    pub fn for_run(config: &TrainConfig, options: &engine::TrainOptions) -> Self {
        let mut t = Self::new(config);
        if options.warm_start {
            t.candidates = 1;
        }
        t
    }

    /// The wire message of one progress event.
    pub fn message(&mut self, p: &TrainProgress) -> pb::TrainingProgress {
        let n = self.candidates as f64;
        match p {
            TrainProgress::Learn(TrainEvent::Aligned { rows }) => pb::TrainingProgress {
                stage: pb::TrainingStage::Alignment as i32,
                fraction: 0.0,
                message: format!("aligned demonstrations: {rows} samples"),
                ..Default::default()
            },
            TrainProgress::Learn(TrainEvent::EmIteration {
                components,
                iteration,
                mean_log_likelihood,
            }) => {
                let within = (*iteration as f64 / self.max_iter as f64).min(1.0);
                let idx = components
                    .saturating_sub(self.first_k)
                    .min(self.candidates - 1);
                let done = self.done.max(idx) as f64;
                pb::TrainingProgress {
                    stage: pb::TrainingStage::Em as i32,
                    components: *components as i32,
                    iteration: *iteration as i32,
                    mean_log_likelihood: *mean_log_likelihood,
                    fraction: ((done + within) / n).min(0.99),
                    message: format!(
                        "EM K={components} iteration {iteration}: mean log-likelihood {mean_log_likelihood:.4}"
                    ),
                    score: None,
                }
            }
            TrainProgress::Learn(TrainEvent::CandidateDone(s)) => {
                self.done += 1;
                pb::TrainingProgress {
                    stage: pb::TrainingStage::CandidateDone as i32,
                    components: s.components as i32,
                    iteration: s.iterations as i32,
                    mean_log_likelihood: 0.0,
                    fraction: (self.done as f64 / n).min(0.99),
                    message: format!(
                        "K={} done: log-likelihood {:.3}, BIC {:.3}, AIC {:.3}",
                        s.components, s.log_likelihood, s.bic, s.aic
                    ),
                    score: Some(score_to_pb(s)),
                }
            }
            TrainProgress::Storing => pb::TrainingProgress {
                stage: pb::TrainingStage::Storing as i32,
                fraction: 0.99,
                message: "storing the model".into(),
                ..Default::default()
            },
        }
    }
}

fn point(what: &str, v: Vec<f64>) -> Result<Vec<f64>, EngineError> {
    if v.is_empty() {
        return Err(invalid(format!("{what} is missing")));
    }
    Ok(v)
}

/// Longest accepted obstacle id, bytes (ids are echoed in answers and errors).
pub const MAX_OBSTACLE_ID_BYTES: usize = 128;

/// Obstacle `index` from the wire (empty id -> `obstacle-{index}`).
pub fn obstacle_from_pb(index: usize, o: pb::Obstacle) -> Result<Obstacle, EngineError> {
    if o.id.len() > MAX_OBSTACLE_ID_BYTES {
        return Err(invalid(format!(
            "obstacles[{index}].id {} is longer than {MAX_OBSTACLE_ID_BYTES} bytes; use a short id",
            crate::names::quote(&o.id)
        )));
    }
    let id = if o.id.is_empty() {
        format!("obstacle-{index}")
    } else {
        o.id
    };
    let shape = match o.shape {
        None => {
            return Err(invalid(format!(
                "obstacle {id}: no shape; set one of sphere, box, capsule, convex_hull"
            )));
        }
        Some(pb::obstacle::Shape::Sphere(s)) => Shape::Sphere {
            center: point(&format!("obstacle {id}: sphere.center"), s.center)?,
            radius: s.radius,
        },
        Some(pb::obstacle::Shape::Box(b)) => Shape::Box {
            center: point(&format!("obstacle {id}: box.center"), b.center)?,
            half_extents: point(&format!("obstacle {id}: box.half_extents"), b.half_extents)?,
            yaw: b.yaw,
            orientation: match b.orientation.len() {
                0 => None,
                4 => Some([
                    b.orientation[0],
                    b.orientation[1],
                    b.orientation[2],
                    b.orientation[3],
                ]),
                n => {
                    return Err(invalid(format!(
                        "obstacle {id}: box.orientation needs 4 numbers (x, y, z, w) or none, got {n}"
                    )));
                }
            },
        },
        Some(pb::obstacle::Shape::Capsule(c)) => Shape::Capsule {
            a: point(&format!("obstacle {id}: capsule.a"), c.a)?,
            b: point(&format!("obstacle {id}: capsule.b"), c.b)?,
            radius: c.radius,
        },
        Some(pb::obstacle::Shape::ConvexHull(h)) => {
            // The dimension is not known here: the flat list travels as one
            // "point" and the engine splits it once it knows the skill's D.
            Shape::ConvexHull {
                points: vec![h.points],
            }
        }
    };
    Ok(Obstacle { id, shape })
}

/// Reproduce request from the wire, with the documented defaults.
pub fn reproduce_from_pb(r: pb::ReproduceRequest) -> Result<engine::ReproduceRequest, EngineError> {
    let method = match pb::PlanningMethod::try_from(r.method) {
        Ok(pb::PlanningMethod::Unspecified | pb::PlanningMethod::Adaptive) => Method::Adaptive,
        Ok(pb::PlanningMethod::PaperEq27) => Method::PaperEq27,
        Ok(pb::PlanningMethod::ClassicApf) => Method::ClassicApf,
        Ok(pb::PlanningMethod::None) => Method::None,
        Err(_) => return Err(invalid(format!("unknown planning method {}", r.method))),
    };
    let heights: Vec<Option<f64>> = r.obstacles.iter().map(|o| o.height).collect();
    let params = plan_params(
        "",
        PlanFields {
            start: r.start,
            goal: r.goal,
            obstacles: r.obstacles,
            tool_radius: r.tool_radius,
            margin: r.margin,
            steps: r.steps,
            confidence: r.confidence,
        },
        method,
    )?;
    Ok(engine::ReproduceRequest {
        name: r.name,
        revision: r.revision,
        params,
        whole_arm: r.whole_arm,
        heights: if heights.iter().any(Option::is_some) {
            heights
        } else {
            vec![]
        },
    })
}

/// Waypoints to the wire, moving their vectors (no copy per waypoint).
fn waypoints(w: Vec<Waypoint>) -> Vec<pb::Waypoint> {
    w.into_iter()
        .map(|p| pb::Waypoint {
            t: p.t,
            position: p.position,
            velocity: p.velocity,
            acceleration: p.acceleration,
        })
        .collect()
}

/// Reproduction to the wire (taking the answer, whose waypoints move).
pub fn reproduction_to_pb(o: ReproduceOutcome) -> pb::ReproduceResponse {
    let ReproduceOutcome {
        reproduction:
            Reproduction {
                trajectory,
                reference,
                verification: v,
            },
        arm,
        revision,
        train_seconds,
        reproduce_seconds,
    } = o;
    let mut verification = verification_to_pb(&v);
    if let Some(a) = &arm {
        verification
            .clearances
            .extend(a.clearances.iter().map(|c| pb::ObstacleClearance {
                obstacle_id: c.obstacle_id.clone(),
                clearance: c.clearance,
                link: c.link.clone(),
            }));
        verification.arm_min_clearance = Some(a.min_clearance);
        verification.worst_link = a.worst_link.clone();
        verification.worst_obstacle = a.worst_obstacle.clone();
    }
    pb::ReproduceResponse {
        trajectory: waypoints(trajectory),
        reference: waypoints(reference),
        verification: Some(verification),
        timing: Some(pb::Timing {
            train_s: train_seconds,
            reproduce_s: reproduce_seconds,
        }),
        revision,
        joint_trajectory: arm.map(|a| pb::JointTrajectory {
            joint_names: a.joint_names,
            points: a
                .points
                .into_iter()
                .map(|p| pb::JointTrajectoryPoint {
                    t: p.t,
                    positions: p.positions,
                    velocities: p.velocities,
                })
                .collect(),
            max_tool_tilt: a.max_tool_tilt,
            bent_for_link: a.bent_for_link,
            bent_for_obstacle: a.bent_for_obstacle,
            executed_duration: a.executed_duration,
        }),
    }
}

/// Obstacle velocities from the wire; `what` names the message in errors.
fn velocities_from_pb(
    what: &str,
    v: Vec<pb::ObstacleVelocity>,
) -> Result<Vec<track::ObstacleVelocity>, EngineError> {
    v.into_iter()
        .map(|v| {
            if v.obstacle_id.is_empty() {
                return Err(invalid(format!(
                    "{what}: a velocity without obstacle_id; name the obstacle it belongs to"
                )));
            }
            Ok(track::ObstacleVelocity {
                id: v.obstacle_id,
                velocity: v.velocity,
                estimated: false,
            })
        })
        .collect()
}

fn positive_opt(name: &str, v: Option<f64>) -> Result<Option<f64>, EngineError> {
    match v {
        Some(x) if !(x.is_finite() && x > 0.0) => Err(invalid(format!(
            "open.{name} must be a positive finite number when set, got {x}"
        ))),
        _ => Ok(v),
    }
}

/// The planning fields that Reproduce and the opening of Track share.
struct PlanFields {
    start: Vec<f64>,
    goal: Vec<f64>,
    obstacles: Vec<pb::Obstacle>,
    tool_radius: Option<f64>,
    margin: Option<f64>,
    steps: i32,
    confidence: f64,
}

/// Planning parameters from the wire with the documented defaults: empty
/// start or goal = the demonstrations' mean, unset tool radius or margin =
/// the default (a set 0 is a point tool / no margin), steps 0 = 200,
/// confidence 0 = 2. `field` prefixes the field names in messages (`open.`
/// for a Track opening).
fn plan_params(field: &str, f: PlanFields, method: Method) -> Result<ReproduceParams, EngineError> {
    let d = ReproduceParams::default();
    if f.steps < 0 {
        return Err(invalid(format!(
            "{field}steps is {}; give a positive number of waypoints (0 = the default 200)",
            f.steps
        )));
    }
    let obstacles = f
        .obstacles
        .into_iter()
        .enumerate()
        .map(|(i, o)| obstacle_from_pb(i, o))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(ReproduceParams {
        start: (!f.start.is_empty()).then_some(f.start),
        goal: (!f.goal.is_empty()).then_some(f.goal),
        obstacles,
        tool_radius: f.tool_radius.unwrap_or(d.tool_radius),
        margin: f.margin.unwrap_or(d.margin),
        steps: if f.steps == 0 {
            d.steps
        } else {
            f.steps as usize
        },
        method,
        confidence: if f.confidence == 0.0 {
            d.confidence
        } else {
            f.confidence
        },
    })
}

/// The opening of a Track stream from the wire, with the documented defaults.
pub fn track_open_from_pb(o: pb::TrackOpen) -> Result<engine::TrackOpen, EngineError> {
    let params = plan_params(
        "open.",
        PlanFields {
            start: o.start,
            goal: o.goal,
            obstacles: o.obstacles,
            tool_radius: o.tool_radius,
            margin: o.margin,
            steps: o.steps,
            confidence: o.confidence,
        },
        Method::Adaptive,
    )?;
    let velocities = velocities_from_pb("open", o.velocities)?;
    Ok(engine::TrackOpen {
        name: o.name,
        revision: o.revision,
        setup: track::TrackSetup {
            params,
            velocities,
            max_speed: positive_opt("max_speed", o.max_speed)?,
            max_acceleration: positive_opt("max_acceleration", o.max_acceleration)?,
            control_period: positive_opt("control_period", o.control_period)?,
            horizon: positive_opt("horizon", o.horizon)?,
        },
    })
}

/// Message `n` (counted from 1 after the opening) of a Track stream: a scene update.
pub fn track_update_from_pb(n: usize, m: pb::TrackRequest) -> Result<SceneUpdate, EngineError> {
    let u = match m.request {
        Some(pb::track_request::Request::Update(u)) => u,
        Some(pb::track_request::Request::Open(_)) => {
            return Err(invalid(format!(
                "message {n} of the Track stream is a second `open`; open a new stream to track another skill"
            )));
        }
        None => {
            return Err(invalid(format!(
                "message {n} of the Track stream is empty; set `update`"
            )));
        }
    };
    let what = format!("update {n}");
    let obstacles = u
        .obstacles
        .into_iter()
        .enumerate()
        .map(|(i, o)| obstacle_from_pb(i, o).map_err(|e| invalid(format!("{what}: {e}"))))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(SceneUpdate {
        t: u.t,
        obstacles,
        velocities: velocities_from_pb(&what, u.velocities)?,
        position: (!u.position.is_empty()).then_some(u.position),
    })
}

fn track_status_to_pb(s: track::TrackStatus) -> pb::TrackStatus {
    match s {
        track::TrackStatus::Following => pb::TrackStatus::Following,
        track::TrackStatus::Slowing => pb::TrackStatus::Slowing,
        track::TrackStatus::Waiting => pb::TrackStatus::Waiting,
        track::TrackStatus::Stopping => pb::TrackStatus::Stopping,
        track::TrackStatus::Arrived => pb::TrackStatus::Arrived,
    }
}

/// A verification to the wire: the tool's figures and clearances (the
/// whole-arm fields empty; a whole-arm answer adds them).
fn verification_to_pb(v: &lfd_plan::Verification) -> pb::Verification {
    pb::Verification {
        success: v.success,
        min_clearance: v.min_clearance,
        goal_error: v.goal_error,
        max_deviation: v.max_deviation,
        rms_deviation: v.rms_deviation,
        adjusted_components: v.adjusted_components.iter().map(|&i| i as i32).collect(),
        adjusted_means: v.adjusted_means.iter().flatten().copied().collect(),
        reason: v.reason.clone().unwrap_or_default(),
        clearances: clearances_to_pb(&v.clearances),
        arm_min_clearance: None,
        worst_link: String::new(),
        worst_obstacle: String::new(),
        max_turn: v.max_turn,
        peak_acceleration: v.peak_acceleration,
        peak_jerk: v.peak_jerk,
        duration_ratio: v.duration_ratio,
    }
}

fn clearances_to_pb(c: &[lfd_plan::ObstacleClearance]) -> Vec<pb::ObstacleClearance> {
    c.iter()
        .map(|c| pb::ObstacleClearance {
            obstacle_id: c.obstacle_id.clone(),
            clearance: c.clearance,
            link: String::new(),
        })
        .collect()
}

/// One Track answer to the wire.
pub fn track_reply_to_pb(r: engine::TrackReply) -> pb::TrackResponse {
    let mut a = r.answer;
    let trajectory = waypoints(std::mem::take(&mut a.trajectory));
    let v = &a.verification;
    pb::TrackResponse {
        sequence: r.sequence,
        update_t: r.update_t,
        splice_t: a.splice_t,
        trajectory,
        status: track_status_to_pb(a.status) as i32,
        stopped: a.status == track::TrackStatus::Stopping,
        rate: a.rate,
        verification: Some(verification_to_pb(v)),
        predicted_clearance: a.predicted_clearance,
        predicted_clearances: clearances_to_pb(&a.predicted_clearances),
        velocities: a
            .velocities
            .iter()
            .map(|v| pb::ObstacleVelocity {
                obstacle_id: v.id.clone(),
                velocity: v.velocity.clone(),
                estimated: v.estimated,
            })
            .collect(),
        replanned_path: a.replanned_path,
        limits: Some(pb::TrackLimits {
            max_speed: a.limits.max_speed,
            max_acceleration: a.limits.max_acceleration,
            control_period: a.limits.control_period,
            horizon: a.limits.horizon,
        }),
        superseded: r.superseded,
        latency_s: r.latency_s,
        revision: r.revision,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_warm_start_reports_progress_over_one_candidate() {
        let cfg = TrainConfig::default(); // BIC over 1..=10
        let warm = engine::TrainOptions {
            warm_start: true,
            ..Default::default()
        };
        let done = TrainProgress::Learn(TrainEvent::CandidateDone(lfd_learn::select::score(
            6, 3, 100.0, 300, 200.0, 4, true,
        )));
        let mut t = ProgressTracker::for_run(&cfg, &warm);
        assert_eq!(t.message(&done).fraction, 0.99);
        let mut cold = ProgressTracker::for_run(&cfg, &engine::TrainOptions::default());
        assert!((cold.message(&done).fraction - 0.1).abs() < 1e-12);
    }

    #[test]
    fn train_options_and_their_conflicts() {
        assert_eq!(
            train_options_from_pb(None).unwrap(),
            engine::TrainOptions::default()
        );
        let o = train_options_from_pb(Some(&pb::TrainingConfig {
            warm_start: true,
            exclude_outliers: true,
            restarts: 1,
            ..Default::default()
        }))
        .unwrap();
        assert!(o.warm_start && o.exclude_outliers);
        let e = train_options_from_pb(Some(&pb::TrainingConfig {
            warm_start: true,
            components: Some(pb::training_config::Components::FixedComponents(3)),
            ..Default::default()
        }))
        .unwrap_err();
        assert!(e.to_string().contains("fixed_components"), "{e}");
        let e = train_options_from_pb(Some(&pb::TrainingConfig {
            warm_start: true,
            restarts: 4,
            ..Default::default()
        }))
        .unwrap_err();
        assert!(e.to_string().contains("restarts"), "{e}");
        // Without warm_start, K and restarts are free.
        assert!(
            train_options_from_pb(Some(&pb::TrainingConfig {
                exclude_outliers: true,
                restarts: 4,
                components: Some(pb::training_config::Components::FixedComponents(3)),
                ..Default::default()
            }))
            .is_ok()
        );
    }

    #[test]
    fn timestamps_split_ms() {
        let t = timestamp(1_500);
        assert_eq!((t.seconds, t.nanos), (1, 500_000_000));
        let t = timestamp(-1);
        assert_eq!((t.seconds, t.nanos), (-1, 999_000_000));
    }

    #[test]
    fn train_defaults_apply() {
        let c = train_config_from_pb(Some(pb::TrainingConfig::default())).unwrap();
        assert_eq!(c, TrainConfig::default());
        let c = train_config_from_pb(Some(pb::TrainingConfig {
            components: Some(pb::training_config::Components::FixedComponents(0)),
            ..Default::default()
        }));
        assert!(matches!(c, Err(EngineError::InvalidArgument(_))));
    }

    #[test]
    fn zero_tool_radius_and_margin_are_values_not_defaults() {
        let d = ReproduceParams::default();
        let unset = reproduce_from_pb(pb::ReproduceRequest::default()).unwrap();
        assert_eq!(unset.params.tool_radius, d.tool_radius);
        assert_eq!(unset.params.margin, d.margin);
        let point = reproduce_from_pb(pb::ReproduceRequest {
            tool_radius: Some(0.0),
            margin: Some(0.0),
            ..Default::default()
        })
        .unwrap();
        assert_eq!((point.params.tool_radius, point.params.margin), (0.0, 0.0));
        let c = train_config_from_pb(Some(pb::TrainingConfig {
            tolerance: Some(0.0),
            regularization: Some(0.0),
            ..Default::default()
        }))
        .unwrap();
        assert_eq!((c.tolerance, c.reg_covar), (0.0, 0.0));
    }

    #[test]
    fn obstacles_need_a_shape_and_hulls_split() {
        assert!(obstacle_from_pb(0, pb::Obstacle::default()).is_err());
        let mut o = vec![
            obstacle_from_pb(
                3,
                pb::Obstacle {
                    id: String::new(),
                    height: None,
                    shape: Some(pb::obstacle::Shape::ConvexHull(pb::ConvexHull {
                        points: vec![0.0, 0.0, 1.0, 0.0, 0.0, 1.0],
                    })),
                },
            )
            .unwrap(),
        ];
        assert_eq!(o[0].id, "obstacle-3");
        crate::engine::split_flat_hulls(&mut o, 2).unwrap();
        assert!(matches!(&o[0].shape, Shape::ConvexHull { points } if points.len() == 3));
    }
}
