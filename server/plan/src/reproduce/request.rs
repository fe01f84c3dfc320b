//! The request: what to plan ([`ReproduceParams`], [`Method`]), the planner
//! constants ([`Tuning`]) and the validation of both against the model.

use crate::obstacle::MAX_COORDINATE;
use crate::{Obstacle, PlanError};
use lfd_learn::TrainedModel;
use serde::{Deserialize, Serialize};

/// Avoidance method.
///
/// * [`Method::Adaptive`] (default): the paper's component adjustment
///   (sec. 4.3) chooses each obstacle's pass side and moves the affected
///   components' means by one closed-form least-squares push (the modified
///   APF's default law: each component resists by its stiffness 1/σ²
///   along the push); GMR of the adjusted GMM is the smooth backbone. A
///   trajectory optimisation then finds the path closest to the reference
///   with a bounded displacement acceleration (Σ|e|² + λΣ|Δ²e|²) that keeps
///   the tool's swept clearance by margin + [`Tuning::plan_epsilon`]
///   (linearised half-spaces, Convex Feasible Set iterations; see the
///   `smooth` module). The answer is C², equals the reference far from
///   obstacles up to an exponentially decaying tail, and is timed by the
///   demonstration, stretched locally where the detour is longer. If
///   obstacles of a narrow passage push against each other and the result
///   fails verification, it is redone with close obstacles passed on one
///   side.
/// * [`Method::PaperEq27`]: the paper literally: one push of each affected
///   component mean by the negative gradient of Eq. 27,
///   Û = ½k(1/d_min − 1/d_th)² − e^{σ_i²}. The −e^{σ_i²} term does not depend on
///   position, so its gradient (and its contribution to the force) is zero;
///   the push is k(1/d_min − 1/d_th)/d_min² along the direction from the
///   obstacle to the component centre. Then GMR is recomputed and followed
///   under Eq. 28 with the classic repulsion (Eq. 18).
/// * [`Method::ClassicApf`]: Khatib's APF on the tool point: attraction
///   (Eq. 14-16) to the reference point of the current time, repulsion
///   (Eq. 17-18) from each obstacle within d_0, summed (Eq. 20-21).
/// * [`Method::Modulation`]: the dynamical-system modulation peer (Huber,
///   Billard & Slotine 2019, reference-direction variant) tracking the same
///   reference; see the `modulation` module.
/// * [`Method::None`]: the plain GMR reference.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub enum Method {
    /// Component adjustment + modified APF with our default law.
    #[default]
    Adaptive,
    /// The paper's Eq. 27 taken literally.
    PaperEq27,
    /// Classic APF (Khatib) on the tool point.
    ClassicApf,
    /// Dynamical-system modulation (Huber, Billard & Slotine 2019), the peer.
    Modulation,
    /// Plain GMR mean, no avoidance.
    None,
}

/// A reproduction request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReproduceParams {
    /// Start (None = the model's mean start).
    pub start: Option<Vec<f64>>,
    /// Goal (None = the model's mean goal).
    pub goal: Option<Vec<f64>>,
    /// Obstacles.
    pub obstacles: Vec<Obstacle>,
    /// Tool radius, metres.
    pub tool_radius: f64,
    /// Required clearance beyond touching, metres.
    pub margin: f64,
    /// Number of waypoints (start and goal included).
    pub steps: usize,
    /// Method.
    pub method: Method,
    /// Ellipse confidence scale, standard deviations.
    pub confidence: f64,
}

impl Default for ReproduceParams {
    fn default() -> Self {
        Self {
            start: None,
            goal: None,
            obstacles: vec![],
            tool_radius: 0.004,
            margin: 0.001,
            steps: 200,
            method: Method::Adaptive,
            confidence: 2.0,
        }
    }
}

/// Constants of the planner. The defaults are fixed by reasoning about the
/// geometry (millimetre-scale tools and margins) and the demonstrated
/// timing, not fitted to scenarios.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Tuning {
    /// d_th of sec. 4.3 beyond the tool radius: a component is affected when
    /// its ellipse comes within this distance of an obstacle, metres.
    pub d_th: f64,
    /// Planned clearance beyond the margin, so that an independent check with
    /// slightly different geometry still sees the margin kept, metres.
    pub plan_epsilon: f64,
    /// Shortest fraction of the phase over which a new start or goal is
    /// absorbed (and over which the obstacle field fades at the ends).
    pub end_blend: f64,
    /// Longest such fraction: a far start or goal is absorbed over a longer
    /// window, up to this, so that the reference does not hook.
    pub max_end_blend: f64,
    /// A blend window is long enough when the reference in it turns at most
    /// this much more than the GMR mean there, radians.
    pub blend_turn_slack: f64,
    /// ... and whose total turning exceeds the GMR mean's there by at most
    /// this, radians.
    pub blend_total_turn_slack: f64,
    /// Relative weight λ of the components' stiffness 1/σ² in the push (modified APF default law).
    pub stiffness: f64,
    /// Largest factor by which a push is scaled to reach every needed lift.
    pub max_raise: f64,
    /// Smoothing length ℓ of the trajectory optimisation, as a fraction of
    /// the phase: λ = (ℓ (steps − 1))⁴ weighs the displacement's second
    /// differences against its size (more where the reference is slow).
    pub smoothing_length: f64,
    /// Shorter smoothing lengths tried while the answer fails verification:
    /// ℓ (1 − k/4) for k = 1 ..= this (at most 3).
    pub smoothing_retries: usize,
    /// Points within this distance of the planned clearance (at the
    /// current iterate or on the reference) carry a clearance constraint, metres.
    pub constraint_band: f64,
    /// Least progress κ of every chord along the reference chord (Δr̂ · Δx ≥ κ |Δr|).
    pub progress: f64,
    /// Most convex iterations of the trajectory optimisation.
    pub max_iterations: usize,
    /// The iterations stop when no waypoint moves by more than this, metres.
    pub converged: f64,
    /// Classic APF: influence distance d_0 beyond the tool radius, metres.
    pub apf_d0: f64,
    /// Classic APF: repulsive gain k of Eq. 17-18, m⁴ per step.
    pub apf_k: f64,
    /// Classic APF: attractive gain η of Eq. 14-16 per sub-step (fraction of the gap closed).
    pub apf_eta: f64,
    /// Classic APF: sub-steps per waypoint.
    pub apf_substeps: usize,
    /// Largest move of an APF sub-step, metres.
    pub apf_max_step: f64,
    /// Paper Eq. 27: gain k (m⁴) of the single push.
    pub eq27_k: f64,
    /// Paper Eq. 27: largest single push, metres.
    pub eq27_max_push: f64,
    /// An APF follower that ends farther than this from the goal has stalled, metres.
    pub goal_tolerance: f64,
    /// Modulation peer: tracking gain k of f = ṙ + k (r − x), per demonstrated duration.
    pub modulation_gain: f64,
}

impl Default for Tuning {
    fn default() -> Self {
        Self {
            d_th: 0.003,
            plan_epsilon: 5e-5,
            end_blend: 0.15,
            max_end_blend: 1.0,
            blend_turn_slack: 10f64.to_radians(),
            blend_total_turn_slack: 0.8,
            stiffness: 1e-3,
            max_raise: 3.0,
            smoothing_length: 0.04,
            smoothing_retries: 2,
            constraint_band: 0.004,
            progress: 0.25,
            max_iterations: 30,
            converged: 1e-4,
            apf_d0: 0.006,
            apf_k: 2e-12,
            apf_eta: 0.5,
            apf_substeps: 8,
            apf_max_step: 0.002,
            eq27_k: 7.5e-12,
            eq27_max_push: 0.02,
            goal_tolerance: 0.002,
            modulation_gain: 20.0,
        }
    }
}

/// Largest number of waypoints accepted.
pub const MAX_STEPS: usize = 100_000;

/// Largest accepted tool radius, metres.
pub const MAX_TOOL_RADIUS: f64 = 1.0;

/// Largest accepted margin, metres.
pub const MAX_MARGIN: f64 = 1.0;

/// Largest accepted ellipse confidence scale, standard deviations.
pub const MAX_CONFIDENCE: f64 = 10.0;

fn check_point(name: &'static str, v: &Option<Vec<f64>>, dim: usize) -> Result<(), PlanError> {
    if let Some(v) = v {
        if v.len() != dim {
            return Err(PlanError::InvalidParameter {
                name,
                problem: format!(
                    "expected {dim} numbers (the skill is {dim}-D), got {}",
                    v.len()
                ),
            });
        }
        if v.iter().any(|x| !x.is_finite()) {
            return Err(PlanError::InvalidParameter {
                name,
                problem: "all coordinates must be finite numbers".into(),
            });
        }
        if let Some(i) = v.iter().position(|x| x.abs() > MAX_COORDINATE) {
            return Err(PlanError::InvalidParameter {
                name,
                problem: format!(
                    "coordinate {i} is {}, beyond the accepted range ±{MAX_COORDINATE} m",
                    v[i]
                ),
            });
        }
    }
    Ok(())
}

/// Validates the request against the model: the model's shape, then
/// [`ReproduceParams::validate`] for its dimension.
pub fn validate_params(model: &TrainedModel, params: &ReproduceParams) -> Result<(), PlanError> {
    let dim = model.dim;
    if dim != 2 && dim != 3 || model.gmm.dim() != dim + 1 {
        return Err(PlanError::InvalidParameter {
            name: "model",
            problem: format!(
                "the model must be a GMM over [phase, {dim} coordinates] with dim 2 or 3"
            ),
        });
    }
    params.validate(dim)
}

impl ReproduceParams {
    /// Checks every parameter for a `dim`-D skill, before any model is read:
    /// the ranges of `steps`, `tool_radius`, `margin` and `confidence`, the
    /// start and goal points, each obstacle ([`Obstacle::validate`]) and that
    /// obstacle ids are distinct. The one place these rules live: the service
    /// adds only its own limits (how many steps and obstacles it serves).
    pub fn validate(&self, dim: usize) -> Result<(), PlanError> {
        if self.steps < 2 || self.steps > MAX_STEPS {
            return Err(PlanError::InvalidParameter {
                name: "steps",
                problem: format!("must be between 2 and {MAX_STEPS}, got {}", self.steps),
            });
        }
        if !(self.tool_radius.is_finite() && (0.0..=MAX_TOOL_RADIUS).contains(&self.tool_radius)) {
            return Err(PlanError::InvalidParameter {
                name: "tool_radius",
                problem: format!(
                    "must be a finite number in [0, {MAX_TOOL_RADIUS}] (metres), got {}",
                    self.tool_radius
                ),
            });
        }
        if !(self.margin.is_finite() && (0.0..=MAX_MARGIN).contains(&self.margin)) {
            return Err(PlanError::InvalidParameter {
                name: "margin",
                problem: format!(
                    "must be a finite number in [0, {MAX_MARGIN}] (metres), got {}",
                    self.margin
                ),
            });
        }
        if !(self.confidence.is_finite()
            && self.confidence > 0.0
            && self.confidence <= MAX_CONFIDENCE)
        {
            return Err(PlanError::InvalidParameter {
                name: "confidence",
                problem: format!(
                    "must be a finite number in (0, {MAX_CONFIDENCE}] (standard deviations), got {}",
                    self.confidence
                ),
            });
        }
        check_point("start", &self.start, dim)?;
        check_point("goal", &self.goal, dim)?;
        let mut seen = std::collections::HashSet::new();
        for o in &self.obstacles {
            if !seen.insert(o.id.as_str()) {
                return Err(PlanError::InvalidParameter {
                    name: "obstacles",
                    problem: format!(
                        "id {:?} is used twice; give every obstacle a distinct id",
                        o.id
                    ),
                });
            }
            o.validate(dim)?;
        }
        Ok(())
    }
}
