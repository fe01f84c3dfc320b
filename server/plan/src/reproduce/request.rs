//! The request: what to plan ([`ReproduceParams`], [`Method`]), the planner
//! constants ([`Tuning`]) and the validation of both against the model.

use crate::{Obstacle, PlanError};
use lfd_learn::TrainedModel;
use serde::{Deserialize, Serialize};

/// Avoidance method.
///
/// * [`Method::Adaptive`] (default): the paper's component adjustment
///   (sec. 4.3) with our modified repulsion law, localisation and a final
///   guard. Only components whose ellipse comes within d_th of an obstacle
///   (grown by the tool radius) are moved (Fig. 2); each violated obstacle
///   pushes all of them in one direction n_o across the path, away from it
///   (the across direction with the least squared shift to clear). Because
///   the GMR mean is linear in the spatial means (Eq. 6:
///   ∂x̂(s)/∂μ_s,i = h_i(s)), moving the means by a_i n_o moves the
///   reference by D(s) n_o, D(s) = Σ_i h_i(s) a_i. The default law of the
///   modified APF (sec. 4.4) chooses a by least squares against the needed
///   lift, regularised by each component's stiffness 1/σ_i² along n_o
///   (σ_i² = n_oᵀ Σ_ss,i n_o): where the demonstrations varied (large σ) a
///   component moves freely, where they agreed it resists. The change is
///   localised by weights w_j = min(1, t_j / D(s_j)) (t_j: the shift point j
///   needs), widened by a smoothstep envelope of [`Tuning::fade_length`], so
///   the path equals the unadjusted reference away from obstacles; each
///   point's push leans towards the obstacle's outward normal where that
///   normal points to n_o's side. The push is iterated until the recomputed,
///   localised reference clears by margin + [`Tuning::plan_epsilon`] +
///   [`Tuning::overshoot`], followed by Eq. 28 with a short repulsion range,
///   and guarded by projecting waypoints and swept segments out to the
///   planned clearance (start and goal pinned). If obstacles of a narrow
///   passage push against each other and the result fails verification, it
///   is redone with close obstacles passed on one side.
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
/// geometry (millimetre-scale tools and margins), not fitted to scenarios.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Tuning {
    /// d_th of sec. 4.3 beyond the tool radius: a component is affected when
    /// its ellipse comes within this distance of an obstacle, metres.
    pub d_th: f64,
    /// Planned clearance beyond the margin, so that an independent check with
    /// slightly different geometry still sees the margin kept, metres.
    pub plan_epsilon: f64,
    /// Overshoot of each push beyond the planned clearance, metres.
    pub overshoot: f64,
    /// Most push iterations.
    pub max_iterations: usize,
    /// Points whose clearance is below the planned one plus this are kept at
    /// full adjustment (localisation window), metres.
    pub window_buffer: f64,
    /// Arc length over which the adjustment fades back to the reference, metres.
    pub fade_length: f64,
    /// Fraction of the phase over which a new start or goal is absorbed.
    pub end_blend: f64,
    /// Repulsion range of the following step (Eq. 28) beyond the planned clearance, metres.
    pub follow_range: f64,
    /// Passes of the final guard.
    pub guard_passes: usize,
    /// Lean each point's push direction towards the obstacle's outward normal where it points to the push side.
    pub radial_blend: bool,
    /// Localisation weight min(1, t_j/D_j) (true) or t_j/T (false), see `weights`.
    pub exact_weights: bool,
    /// Relative weight λ of the components' stiffness 1/σ² in the push (modified APF default law).
    pub stiffness: f64,
    /// The push loop leaves violations smaller than this to the final guard, metres.
    pub guard_residual: f64,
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
}

impl Default for Tuning {
    fn default() -> Self {
        Self {
            d_th: 0.003,
            plan_epsilon: 5e-5,
            overshoot: 5e-5,
            max_iterations: 80,
            window_buffer: 0.002,
            fade_length: 0.004,
            end_blend: 0.15,
            follow_range: 5e-5,
            guard_passes: 12,
            radial_blend: true,
            exact_weights: true,
            stiffness: 1e-3,
            guard_residual: 3e-4,
            apf_d0: 0.006,
            apf_k: 2e-12,
            apf_eta: 0.5,
            apf_substeps: 8,
            apf_max_step: 0.002,
            eq27_k: 7.5e-12,
            eq27_max_push: 0.02,
            goal_tolerance: 0.002,
        }
    }
}

/// Largest number of waypoints accepted.
pub const MAX_STEPS: usize = 100_000;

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
    }
    Ok(())
}

/// Validates the request against the model.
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
    if params.steps < 2 || params.steps > MAX_STEPS {
        return Err(PlanError::InvalidParameter {
            name: "steps",
            problem: format!("must be between 2 and {MAX_STEPS}, got {}", params.steps),
        });
    }
    if !(params.tool_radius.is_finite() && params.tool_radius >= 0.0) {
        return Err(PlanError::InvalidParameter {
            name: "tool_radius",
            problem: format!(
                "must be a finite number ≥ 0 (metres), got {}",
                params.tool_radius
            ),
        });
    }
    if !(params.margin.is_finite() && params.margin >= 0.0) {
        return Err(PlanError::InvalidParameter {
            name: "margin",
            problem: format!(
                "must be a finite number ≥ 0 (metres), got {}",
                params.margin
            ),
        });
    }
    if !(params.confidence.is_finite() && params.confidence > 0.0) {
        return Err(PlanError::InvalidParameter {
            name: "confidence",
            problem: format!(
                "must be a finite number > 0 (standard deviations), got {}",
                params.confidence
            ),
        });
    }
    check_point("start", &params.start, dim)?;
    check_point("goal", &params.goal, dim)?;
    for o in &params.obstacles {
        o.validate(dim)?;
    }
    Ok(())
}
