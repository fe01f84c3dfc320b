//! The tracker: state kept between updates and the answer to each.
use super::path::{Path, SMOOTHSTEP_MAX_CURVATURE};
use super::scene::{Tracked, VelocityEstimator, first_violation, min_clearance};
use super::timing::{Sample, Timing};
use super::*;
use crate::geometry::V3;
use crate::reproduce::validate_params;
use crate::{Method, PlanError, Shape, reproduce};
use lfd_learn::TrainedModel;
use std::sync::Arc;

/// Static obstacles are planned around with this much beyond the margin,
/// so that moves below the re-planning threshold keep the margin, metres.
const STATIC_BUFFER: f64 = 3e-4;
/// A static obstacle that moved by more than this triggers a new path, metres.
const REPLAN_MOVE: f64 = 1.5e-4;
/// Clearance kept from a moving obstacle beyond the margin: this, plus its
/// speed times [`REACTION_S`], metres.
const MOVING_BUFFER: f64 = 5e-4;
/// Time the prediction may be off by before the next updates correct it, seconds.
const REACTION_S: f64 = 0.05;
/// Speed rates tried, fastest first.
const RATES: [f64; 4] = [1.0, 0.6, 0.3, 0.0];
/// Largest clearance reported exactly; beyond it the answer says +∞, metres.
const REPORT_RANGE: f64 = 10.0;

/// Tracks one skill execution (see the module documentation).
#[derive(Debug, Clone)]
pub struct Tracker {
    model: Arc<TrainedModel>,
    params: ReproduceParams,
    dim: usize,
    limits: Limits,
    floor: f64,
    reference: Path,
    goal: V3,
    /// The path being followed and the static obstacles it was planned for.
    path: Path,
    planned_for: Vec<Obstacle>,
    /// The plan being executed, from its first tick.
    plan: Vec<Sample>,
    /// The sample before `plan[0]` (for the speed at the splice).
    before: Option<Sample>,
    estimator: VelocityEstimator,
    last_t: f64,
}

fn v3(p: &[f64]) -> V3 {
    V3::from_fn(|i, _| p.get(i).copied().unwrap_or(0.0))
}

fn invalid(name: &'static str, problem: String) -> PlanError {
    PlanError::InvalidParameter { name, problem }
}

/// Largest coordinate difference between two obstacles (∞ if their kinds differ).
fn moved(a: &Obstacle, b: &Obstacle) -> f64 {
    fn d(x: &[f64], y: &[f64]) -> f64 {
        if x.len() != y.len() {
            return f64::INFINITY;
        }
        x.iter()
            .zip(y)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
    }
    match (&a.shape, &b.shape) {
        (
            Shape::Sphere {
                center: c1,
                radius: r1,
            },
            Shape::Sphere {
                center: c2,
                radius: r2,
            },
        ) => d(c1, c2).max((r1 - r2).abs()),
        (
            Shape::Box {
                center: c1,
                half_extents: h1,
                yaw: y1,
                orientation: o1,
            },
            Shape::Box {
                center: c2,
                half_extents: h2,
                yaw: y2,
                orientation: o2,
            },
        ) => {
            let h = d(c1, c2).max(d(h1, h2));
            // a rotation moves the box's corners by about |angle| × size
            let size = h1.iter().map(|x| x * x).sum::<f64>().sqrt();
            let rot = match (o1, o2) {
                (Some(q1), Some(q2)) => d(q1, q2) * 2.0 * size,
                (None, None) => 0.0,
                _ => f64::INFINITY,
            };
            h.max((y1 - y2).abs() * size).max(rot)
        }
        (
            Shape::Capsule {
                a: a1,
                b: b1,
                radius: r1,
            },
            Shape::Capsule {
                a: a2,
                b: b2,
                radius: r2,
            },
        ) => d(a1, a2).max(d(b1, b2)).max((r1 - r2).abs()),
        (Shape::ConvexHull { points: p1 }, Shape::ConvexHull { points: p2 }) => {
            if p1.len() != p2.len() {
                return f64::INFINITY;
            }
            p1.iter().zip(p2).map(|(x, y)| d(x, y)).fold(0.0, f64::max)
        }
        _ => f64::INFINITY,
    }
}

fn positive(
    name: &'static str,
    v: Option<f64>,
    default: f64,
    lo: f64,
    hi: f64,
) -> Result<f64, PlanError> {
    let x = v.unwrap_or(default);
    if !(x.is_finite() && x >= lo && x <= hi) {
        return Err(invalid(
            name,
            format!("must be between {lo} and {hi}, got {x}"),
        ));
    }
    Ok(x)
}

impl Tracker {
    /// Opens a tracker and plans the motion from the start at rest (t = 0).
    pub fn start(
        model: Arc<TrainedModel>,
        setup: &TrackSetup,
    ) -> Result<(Self, TrackAnswer), PlanError> {
        validate_params(&model, &setup.params)?;
        let dim = model.dim;
        let mut params = setup.params.clone();
        params.obstacles = vec![];
        params.method = Method::None;
        let reference = reproduce(&model, &params)?;
        params.method = setup.params.method;
        let n = reference.trajectory.len();
        let phases: Vec<f64> = (0..n).map(|j| j as f64 / (n - 1) as f64).collect();
        let reference = Path::new(
            phases,
            reference
                .trajectory
                .iter()
                .map(|w| v3(&w.position))
                .collect(),
        );
        let duration = model.duration.max(1e-6);
        let control_period = positive(
            "control_period",
            setup.control_period,
            DEFAULT_CONTROL_PERIOD,
            1e-3,
            0.1,
        )?;
        let max_acceleration = positive(
            "max_acceleration",
            setup.max_acceleration,
            DEFAULT_MAX_ACCELERATION,
            1e-3,
            1e3,
        )?;
        let horizon = positive("horizon", setup.horizon, DEFAULT_HORIZON, 0.1, 60.0)?;
        let max_speed = match setup.max_speed {
            Some(v) => positive("max_speed", Some(v), 0.0, 1e-4, 100.0)?,
            None => (DEFAULT_SPEED_FACTOR * chord_peak(&reference, duration)).max(1e-3),
        };
        let limits = Limits {
            max_speed,
            max_acceleration,
            control_period,
            horizon,
        };
        let goal = reference.end();
        let mut tracker = Tracker {
            model,
            dim,
            floor: 0.3 * reference.length() / duration,
            goal,
            path: reference.clone(),
            reference,
            planned_for: vec![],
            plan: vec![],
            before: None,
            estimator: VelocityEstimator::default(),
            last_t: 0.0,
            limits,
            params,
        };
        let scene = tracker.scene(&SceneUpdate {
            t: 0.0,
            obstacles: setup.params.obstacles.clone(),
            velocities: setup.velocities.clone(),
            position: None,
        })?;
        let replanned = tracker.replan_path(&scene, 0.0)?;
        let start = Sample {
            t: 0.0,
            s: 0.0,
            p: tracker.path.p[0],
        };
        let answer = tracker.answer(&scene, start, None, 0.0, replanned);
        Ok((tracker, answer))
    }

    /// The limits in force.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// Answers a scene update: the plan from one control period after it on.
    pub fn update(&mut self, u: &SceneUpdate) -> Result<TrackAnswer, PlanError> {
        if !u.t.is_finite() || u.t < self.last_t {
            return Err(invalid(
                "t",
                format!(
                    "update times must be finite and non-decreasing: got {} after {}",
                    u.t, self.last_t
                ),
            ));
        }
        if let Some(p) = &u.position
            && (p.len() != self.dim || p.iter().any(|x| !x.is_finite()))
        {
            return Err(invalid(
                "position",
                format!("expected {} finite numbers, got {}", self.dim, p.len()),
            ));
        }
        let scene = self.scene(u)?;
        self.last_t = u.t;
        let dt = self.limits.control_period;
        // the splice point: the executing plan one control period on
        let t0 = self.plan[0].t;
        let i = (((u.t + dt - t0) / dt).round().max(0.0)) as usize;
        let (splice, prev) = if i < self.plan.len() {
            let prev = if i > 0 {
                Some(self.plan[i - 1])
            } else {
                self.before
            };
            (self.plan[i], prev)
        } else {
            // past the end of the plan: holding at its last point
            let last = self.plan[self.plan.len() - 1];
            (
                Sample {
                    t: t0 + i as f64 * dt,
                    ..last
                },
                Some(Sample {
                    t: t0 + (i - 1) as f64 * dt,
                    ..last
                }),
            )
        };
        let splice = Sample {
            t: t0 + i as f64 * dt,
            ..splice
        };
        let replanned = self.replan_path(&scene, splice.s)?;
        Ok(self.answer(&scene, splice, prev, u.t, replanned))
    }

    /// The scene of an update: every obstacle compiled, with its velocity.
    fn scene(&mut self, u: &SceneUpdate) -> Result<Vec<Tracked>, PlanError> {
        if u.obstacles.len() > 256 {
            return Err(invalid(
                "obstacles",
                format!("at most 256, got {}", u.obstacles.len()),
            ));
        }
        let mut ids = std::collections::HashSet::new();
        for v in &u.velocities {
            if v.velocity.len() != self.dim || v.velocity.iter().any(|x| !x.is_finite()) {
                return Err(invalid(
                    "velocities",
                    format!(
                        "obstacle {}: expected {} finite numbers, got {}",
                        v.id,
                        self.dim,
                        v.velocity.len()
                    ),
                ));
            }
            if !u.obstacles.iter().any(|o| o.id == v.id) {
                return Err(invalid(
                    "velocities",
                    format!("no obstacle with id {:?} in this update", v.id),
                ));
            }
        }
        // every obstacle is compiled (and so validated) before any pose
        // enters the estimator's history: a rejected update leaves no trace
        let mut out = Vec::with_capacity(u.obstacles.len());
        for o in &u.obstacles {
            if !ids.insert(o.id.as_str()) {
                return Err(PlanError::InvalidObstacle {
                    id: o.id.clone(),
                    problem: "duplicate obstacle id in one update".into(),
                });
            }
            out.push(Tracked::new(o.clone(), self.dim, V3::zeros(), true)?);
        }
        for (t, o) in out.iter_mut().zip(&u.obstacles) {
            let id = o.id.as_str();
            let estimate = self.estimator.observe(o, u.t);
            (t.velocity, t.estimated) = match u.velocities.iter().find(|v| v.id == id) {
                Some(v) => (v3(&v.velocity), false),
                None => (estimate, true),
            };
            self.estimator.classify(id, t);
        }
        self.estimator.keep(&ids.into_iter().collect::<Vec<_>>());
        Ok(out)
    }

    /// Recomputes the path if the static obstacles changed, and blends it
    /// in from phase `s0`. Returns whether it did.
    fn replan_path(&mut self, scene: &[Tracked], s0: f64) -> Result<bool, PlanError> {
        let statics: Vec<Obstacle> = scene
            .iter()
            .filter(|o| o.is_static())
            .map(|o| o.obstacle.clone())
            .collect();
        let same = statics.len() == self.planned_for.len()
            && statics.iter().all(|o| {
                self.planned_for
                    .iter()
                    .find(|p| p.id == o.id)
                    .is_some_and(|p| moved(p, o) <= REPLAN_MOVE)
            });
        if same {
            return Ok(false);
        }
        let new = if statics.is_empty() {
            self.reference.clone()
        } else {
            let mut params = self.params.clone();
            params.obstacles = statics.clone();
            params.margin += STATIC_BUFFER;
            let r = reproduce(&self.model, &params)?;
            Path::new(
                self.reference.s.clone(),
                r.trajectory.iter().map(|w| v3(&w.position)).collect(),
            )
        };
        // blend window: long enough that the lateral acceleration of the
        // blend, ≤ w″max·gap·v²/ℓ², stays within half the limit at full speed
        let gap = self.path.max_gap(&new, s0, (s0 + 0.15).min(1.0));
        let window = if gap < 1e-9 {
            0.0
        } else {
            let l = (self.limits.max_speed
                * (SMOOTHSTEP_MAX_CURVATURE * gap / (0.5 * self.limits.max_acceleration)).sqrt())
            .clamp(0.003, 0.15);
            let ls = new.ell_at(s0);
            (new.at_length(ls + l).1 - s0).max(1e-4)
        };
        self.path = Path::blend(&self.path, &new, s0, window);
        self.planned_for = statics;
        Ok(true)
    }

    /// Chooses the fastest safe timing from `splice` and makes the answer.
    fn answer(
        &mut self,
        scene: &[Tracked],
        splice: Sample,
        prev: Option<Sample>,
        t_now: f64,
        replanned: bool,
    ) -> TrackAnswer {
        let dt = self.limits.control_period;
        let horizon = self.limits.horizon;
        let path = self.path.tail_from(splice.s);
        let v0 = prev.map(|p| (splice.p - p.p).norm() / dt).unwrap_or(0.0);
        let need: Vec<f64> = scene
            .iter()
            .map(|o| {
                if o.is_static() {
                    self.params.margin + 1e-6
                } else {
                    self.params.margin + MOVING_BUFFER + o.velocity.norm() * REACTION_S
                }
            })
            .collect();
        let t_end = t_now + horizon;
        let tool = self.params.tool_radius;
        let arrived = (splice.p - self.goal).norm() < 1e-9 && v0 < 1e-9;
        let mut chosen = None;
        if !arrived {
            for rate in RATES {
                let tm = Timing {
                    path: &path,
                    duration: self.model.duration.max(1e-6),
                    rate,
                    floor: self.floor,
                    limits: &self.limits,
                };
                let mut plan = tm.parameterize(0.0, v0, splice.t, horizon);
                plan[0] = splice;
                if first_violation(&plan, scene, &need, t_now, t_end, tool).is_none() {
                    chosen = Some((rate, plan));
                    break;
                }
            }
        }
        let (status, rate, plan) = match chosen {
            _ if arrived => (TrackStatus::Arrived, 0.0, vec![splice]),
            Some((r, p)) if r >= 1.0 => (TrackStatus::Following, r, p),
            Some((r, p)) if r > 0.0 => (TrackStatus::Slowing, r, p),
            Some((r, p)) => (TrackStatus::Waiting, r, p),
            None => {
                let tm = Timing {
                    path: &path,
                    duration: self.model.duration.max(1e-6),
                    rate: 0.0,
                    floor: self.floor,
                    limits: &self.limits,
                };
                let mut p = tm.parameterize(0.0, v0, splice.t, horizon);
                p[0] = splice;
                (TrackStatus::Stopping, 0.0, p)
            }
        };
        let answer = self.describe(scene, &plan, prev, t_now, status, rate, replanned);
        self.plan = plan;
        self.before = prev;
        answer
    }

    #[allow(clippy::too_many_arguments)]
    fn describe(
        &self,
        scene: &[Tracked],
        plan: &[Sample],
        prev: Option<Sample>,
        t_now: f64,
        status: TrackStatus,
        rate: f64,
        replanned: bool,
    ) -> TrackAnswer {
        let dim = self.dim;
        let dt = self.limits.control_period;
        let cut = |v: V3| v.as_slice()[..dim].to_vec();
        let n = plan.len();
        let trajectory = (0..n)
            .map(|k| {
                let p = plan[k].p;
                let a = if k > 0 {
                    Some(plan[k - 1].p)
                } else {
                    prev.map(|s| s.p)
                };
                let b = if k + 1 < n { plan[k + 1].p } else { p };
                let a = a.unwrap_or(p);
                Waypoint {
                    t: plan[k].t,
                    position: cut(p),
                    velocity: cut((b - a) / (2.0 * dt)),
                    acceleration: cut((b - 2.0 * p + a) / (dt * dt)),
                }
            })
            .collect();
        let tool = self.params.tool_radius;
        let t_end = t_now + self.limits.horizon;
        let mut clearances = vec![];
        let mut predicted = vec![];
        for o in scene {
            let now = min_clearance(plan, o, t_now, t_now, f64::INFINITY, tool, REPORT_RANGE);
            let pred = min_clearance(plan, o, t_now, t_end, t_end, tool, REPORT_RANGE);
            clearances.push(ObstacleClearance {
                obstacle_id: o.obstacle.id.clone(),
                clearance: now,
            });
            predicted.push(ObstacleClearance {
                obstacle_id: o.obstacle.id.clone(),
                clearance: pred,
            });
        }
        let min_clearance = clearances
            .iter()
            .map(|c| c.clearance)
            .fold(f64::INFINITY, f64::min);
        let predicted_clearance = predicted
            .iter()
            .map(|c| c.clearance)
            .fold(f64::INFINITY, f64::min);
        let (mut max_dev, mut sum2) = (0.0f64, 0.0);
        for s in plan {
            let d = (s.p - self.reference.at_phase(s.s)).norm();
            max_dev = max_dev.max(d);
            sum2 += d * d;
        }
        let end = plan[n - 1].p;
        let goal_error = (end - self.goal).norm();
        let mut reasons = vec![];
        for c in &clearances {
            if c.clearance < self.params.margin - 1e-9 {
                reasons.push(format!(
                    "against obstacle {} where it is now the plan's clearance is {:.6} m < margin {:.6} m",
                    c.obstacle_id, c.clearance, self.params.margin
                ));
            }
        }
        match status {
            TrackStatus::Stopping => reasons.insert(
                0,
                "no collision-free continuation within the horizon: stopping".into(),
            ),
            TrackStatus::Waiting => {
                reasons.insert(0, "waiting for a moving obstacle to pass".into())
            }
            _ => {}
        }
        if goal_error > 1e-9 && matches!(status, TrackStatus::Following | TrackStatus::Slowing) {
            reasons.push(format!("the plan ends {goal_error:.6} m from the goal"));
        }
        let success = reasons.is_empty();
        TrackAnswer {
            splice_t: plan[0].t,
            trajectory,
            status,
            rate,
            verification: Verification {
                success,
                min_clearance,
                goal_error,
                max_deviation: max_dev,
                rms_deviation: (sum2 / n as f64).sqrt(),
                adjusted_components: vec![],
                adjusted_means: vec![],
                reason: if success {
                    None
                } else {
                    Some(reasons.join("; "))
                },
                clearances,
                // Smoothness figures of the executed path are not computed
                // here (0 = absent, as in the JSON).
                max_turn: 0.0,
                peak_acceleration: 0.0,
                peak_jerk: 0.0,
                duration_ratio: 0.0,
            },
            predicted_clearance,
            predicted_clearances: predicted,
            velocities: scene
                .iter()
                .map(|o| ObstacleVelocity {
                    id: o.obstacle.id.clone(),
                    velocity: cut(o.velocity),
                    estimated: o.estimated,
                })
                .collect(),
            horizon: self.limits.horizon,
            replanned_path: replanned,
            limits: self.limits.clone(),
        }
    }
}

/// Peak speed of a phase path at nominal timing over 0.2 s chords.
fn chord_peak(path: &Path, duration: f64) -> f64 {
    let n = path.p.len();
    let mut peak: f64 = 0.0;
    let mut k = 0;
    for j in 0..n {
        while k < n && (path.s[k] - path.s[j]) * duration < 0.2 {
            k += 1;
        }
        if k >= n {
            break;
        }
        let dt = (path.s[k] - path.s[j]) * duration;
        peak = peak.max((path.p[k] - path.p[j]).norm() / dt);
    }
    if peak == 0.0 && n > 1 {
        peak = path.length() / duration;
    }
    peak
}

#[cfg(test)]
#[path = "tracker_tests.rs"]
mod tests;
