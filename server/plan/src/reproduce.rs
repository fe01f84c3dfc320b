//! Reproduction and verification.
//!
//! The pipeline of [`reproduce`]:
//!
//! 1. **Reference.** The GMR mean x̂(s) (Eq. 5-7) at `steps` evenly spaced
//!    phases s ∈ [0, 1] (t = s · duration). A new start or goal is absorbed
//!    near the ends only: x_ref(s) = x̂(s) + w₀(s)(start − x̂(0)) + w₁(s)(goal − x̂(1)),
//!    w₀ falling from 1 to 0 and w₁ rising from 0 to 1 over
//!    [`Tuning::end_blend`] of the phase (quintic smoothstep). This is the
//!    "unadjusted reference" every deviation is measured against, and the
//!    answer of [`Method::None`].
//! 2. **Avoidance**, by [`Method`] (see there for the maths).
//! 3. **Verification** of the answer ([`Verification`]): the tool (a disc or
//!    ball of `tool_radius`) is swept along every segment of the piecewise
//!    linear path and its surface-to-surface clearance to every obstacle is
//!    computed exactly (capsule of the segment vs obstacle with parry's
//!    GJK/EPA, signed). Success requires clearance ≥ margin (1e-9 slack) and
//!    the goal reached. A colliding path is never reported as a success.
#![allow(clippy::needless_range_loop)] // index-heavy numerics read clearer with indices
use crate::ellipse::{Ellipse, component_ellipses};
use crate::geometry::{Geometry, V3};
use crate::{Obstacle, PlanError};
use lfd_learn::{Gmm, TrainedModel};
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

/// A time-stamped position.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Waypoint {
    /// Seconds from the start.
    pub t: f64,
    /// Position.
    pub position: Vec<f64>,
}

/// Clearance to one obstacle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObstacleClearance {
    /// Obstacle id.
    pub obstacle_id: String,
    /// Smallest tool-surface to obstacle-surface distance over the swept path.
    pub clearance: f64,
}

/// The planner's verification of its own answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Verification {
    /// Collision-free with margin and at the goal.
    pub success: bool,
    /// Minimum clearance over the swept path (negative = penetration); +inf
    /// with no obstacles (JSON: see [`crate::scenario::reproduction_json`]).
    pub min_clearance: f64,
    /// Distance from the goal at which the method ended before the last
    /// waypoint was pinned to the goal (0 for the adaptive method and plain
    /// GMR, whose paths end at the goal by construction; the APF followers
    /// can stall in a local minimum).
    pub goal_error: f64,
    /// Max deviation from the unadjusted reference.
    pub max_deviation: f64,
    /// RMS deviation from the unadjusted reference.
    pub rms_deviation: f64,
    /// Components moved.
    pub adjusted_components: Vec<usize>,
    /// Why it failed (None on success).
    pub reason: Option<String>,
    /// Per-obstacle clearances.
    pub clearances: Vec<ObstacleClearance>,
}

/// Answer of [`reproduce`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reproduction {
    /// Waypoints, start first, goal last.
    pub trajectory: Vec<Waypoint>,
    /// Unadjusted reference at the same times.
    pub reference: Vec<Waypoint>,
    /// Verification.
    pub verification: Verification,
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

/// Plans a verified reproduction of `model` among `params.obstacles`
/// with the default [`Tuning`].
pub fn reproduce(
    model: &TrainedModel,
    params: &ReproduceParams,
) -> Result<Reproduction, PlanError> {
    reproduce_with(model, params, &Tuning::default())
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

fn v3(p: &[f64]) -> V3 {
    V3::from_fn(|i, _| p.get(i).copied().unwrap_or(0.0))
}

/// Quintic smoothstep on [0, 1].
fn smooth(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * x * (x * (x * 6.0 - 15.0) + 10.0)
}

/// Compiled obstacle with its request data.
pub(crate) struct SceneObstacle<'a> {
    pub(crate) obstacle: &'a Obstacle,
    pub(crate) geom: Geometry,
    center: V3,
    radius: f64,
}

impl SceneObstacle<'_> {
    /// Cheap lower bound of the distance from segment a-b to the obstacle.
    fn segment_lower_bound(&self, a: &V3, b: &V3) -> f64 {
        crate::geometry::point_segment_distance(&self.center, a, b) - self.radius
    }
    /// Cheap lower bound of the distance from point p to the obstacle.
    fn point_lower_bound(&self, p: &V3) -> f64 {
        (p - self.center).norm() - self.radius
    }
}

pub(crate) fn compile<'a>(
    obstacles: &'a [Obstacle],
    dim: usize,
) -> Result<Vec<SceneObstacle<'a>>, PlanError> {
    obstacles
        .iter()
        .map(|o| {
            let geom = Geometry::new(o, dim).ok_or_else(|| PlanError::InvalidObstacle {
                id: o.id.clone(),
                problem: "points: degenerate convex hull".into(),
            })?;
            let (center, radius) = geom.bounding_ball();
            Ok(SceneObstacle {
                obstacle: o,
                geom,
                center,
                radius,
            })
        })
        .collect()
}

/// Responsibilities h_i(s) of each component for phase s (Eq. 9 on the time
/// marginal): row j holds the K weights at phase j.
fn phase_responsibilities(gmm: &Gmm, phases: &[f64]) -> Vec<Vec<f64>> {
    let comps = gmm.components();
    let pre: Vec<(f64, f64, f64)> = comps
        .iter()
        .map(|c| {
            let var = c.covariance[(0, 0)].max(1e-300);
            (
                c.weight.max(1e-300).ln() - 0.5 * (std::f64::consts::TAU * var).ln(),
                c.mean[0],
                var,
            )
        })
        .collect();
    phases
        .iter()
        .map(|&s| {
            let l: Vec<f64> = pre
                .iter()
                .map(|&(lw, m, v)| lw - 0.5 * (s - m) * (s - m) / v)
                .collect();
            let mx = l.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let e: Vec<f64> = l.iter().map(|x| (x - mx).exp()).collect();
            let z: f64 = e.iter().sum();
            e.into_iter().map(|x| x / z).collect()
        })
        .collect()
}

/// GMR mean at the phases, with start/goal offsets absorbed near the ends.
fn reference_path(
    gmm: &Gmm,
    phases: &[f64],
    start: &V3,
    goal: &V3,
    end_blend: f64,
) -> (Vec<V3>, Vec<V3>) {
    let cond = gmm.regress_phase(phases);
    let raw: Vec<V3> = cond.iter().map(|c| v3(c.mean.as_slice())).collect();
    let n = raw.len();
    let ds = start - raw[0];
    let dg = goal - raw[n - 1];
    let eb = end_blend.max(1e-9);
    let mut r: Vec<V3> = phases
        .iter()
        .zip(&raw)
        .map(|(&s, x)| x + ds * (1.0 - smooth(s / eb)) + dg * smooth((s - (1.0 - eb)) / eb))
        .collect();
    r[0] = *start;
    r[n - 1] = *goal;
    (r, raw)
}

/// What both entry points ([`reproduce_with`], [`adjusted_gmm`]) start from:
/// validated parameters, the compiled scene, the phase grid, start, goal and
/// the unadjusted reference at those phases.
struct Prepared<'a> {
    dim: usize,
    scene: Vec<SceneObstacle<'a>>,
    phases: Vec<f64>,
    start: V3,
    goal: V3,
    reference: Vec<V3>,
}

fn prepare<'a>(
    model: &TrainedModel,
    params: &'a ReproduceParams,
    tuning: &Tuning,
) -> Result<Prepared<'a>, PlanError> {
    validate_params(model, params)?;
    let dim = model.dim;
    let n = params.steps;
    let scene = compile(&params.obstacles, dim)?;
    let phases: Vec<f64> = (0..n).map(|j| j as f64 / (n - 1) as f64).collect();
    let start = v3(params.start.as_deref().unwrap_or(&model.start));
    let goal = v3(params.goal.as_deref().unwrap_or(&model.goal));
    let (reference, _) = reference_path(&model.gmm, &phases, &start, &goal, tuning.end_blend);
    Ok(Prepared {
        dim,
        scene,
        phases,
        start,
        goal,
        reference,
    })
}

/// Plans with explicit [`Tuning`].
pub fn reproduce_with(
    model: &TrainedModel,
    params: &ReproduceParams,
    tuning: &Tuning,
) -> Result<Reproduction, PlanError> {
    let Prepared {
        dim,
        scene,
        phases,
        start,
        goal,
        reference,
    } = prepare(model, params, tuning)?;
    let ctx = Ctx {
        scene: &scene,
        r: params.tool_radius,
        margin: params.margin,
        tuning,
        dim,
    };

    let (traj, adjusted, goal_error) = match params.method {
        Method::None => (reference.clone(), vec![], 0.0),
        Method::Adaptive => {
            let h = phase_responsibilities(&model.gmm, &phases);
            let ell = component_ellipses(model.gmm.components(), params.confidence);
            let (t, a, _) = adaptive_best(
                &ctx,
                &reference,
                &h,
                &ell,
                model.gmm.components(),
                &start,
                &goal,
            );
            (t, a, 0.0)
        }
        Method::ClassicApf => {
            let (t, ge) = apf_follow(&ctx, &reference, &start, &goal);
            (t, vec![], ge)
        }
        Method::PaperEq27 => {
            let ell = component_ellipses(model.gmm.components(), params.confidence);
            let mut gmm = model.gmm.clone();
            let mut adjusted = vec![];
            for (i, (c, e)) in model.gmm.components().iter().zip(&ell).enumerate() {
                let mut push = V3::zeros();
                for o in &scene {
                    let d = o.geom.signed_ellipse(o.obstacle, e) - params.tool_radius;
                    let dth = tuning.d_th;
                    if d <= dth {
                        let dm = d.max(1e-4);
                        let mag = tuning.eq27_k * (1.0 / dm - 1.0 / dth) / (dm * dm);
                        let (_, u) = o.geom.signed_point(&e.center3());
                        push += u * mag;
                    }
                }
                if push.norm() > 0.0 {
                    if push.norm() > tuning.eq27_max_push {
                        push *= tuning.eq27_max_push / push.norm();
                    }
                    let mut m = c.mean.clone();
                    for k in 0..dim {
                        m[k + 1] += push[k];
                    }
                    gmm = gmm.with_mean(i, m);
                    adjusted.push(i);
                }
            }
            let (r2, _) = reference_path(&gmm, &phases, &start, &goal, tuning.end_blend);
            let (t, ge) = apf_follow(&ctx, &r2, &start, &goal);
            (t, adjusted, ge)
        }
    };
    let verification = verify(&ctx, &traj, &reference, &start, &goal, goal_error, adjusted);
    let wp = |p: &Vec<V3>| -> Vec<Waypoint> {
        p.iter()
            .zip(&phases)
            .map(|(x, &s)| Waypoint {
                t: s * model.duration,
                position: x.as_slice()[..dim].to_vec(),
            })
            .collect()
    };
    Ok(Reproduction {
        trajectory: wp(&traj),
        reference: wp(&reference),
        verification,
    })
}

/// The component adjustment of [`Method::Adaptive`] alone (sec. 4.3): the
/// model's GMM with the moved spatial means (Δμ_i = Σ_o a_{o,i} n_o) and the
/// moved component indices. Every other component is bit-identical.
pub fn adjusted_gmm(
    model: &TrainedModel,
    params: &ReproduceParams,
    tuning: &Tuning,
) -> Result<(Gmm, Vec<usize>), PlanError> {
    let Prepared {
        dim,
        scene,
        phases,
        start,
        goal,
        reference,
    } = prepare(model, params, tuning)?;
    let ctx = Ctx {
        scene: &scene,
        r: params.tool_radius,
        margin: params.margin,
        tuning,
        dim,
    };
    let h = phase_responsibilities(&model.gmm, &phases);
    let ell = component_ellipses(model.gmm.components(), params.confidence);
    let (_, moved, dmu) = adaptive_best(
        &ctx,
        &reference,
        &h,
        &ell,
        model.gmm.components(),
        &start,
        &goal,
    );
    let mut g = model.gmm.clone();
    for &i in &moved {
        let mut m = g.components()[i].mean.clone();
        for d in 0..dim {
            m[d + 1] += dmu[i][d];
        }
        g = g.with_mean(i, m);
    }
    Ok((g, moved))
}

pub(crate) struct Ctx<'a, 'b> {
    pub(crate) scene: &'a [SceneObstacle<'b>],
    pub(crate) r: f64,
    pub(crate) margin: f64,
    pub(crate) tuning: &'a Tuning,
    pub(crate) dim: usize,
}

impl Ctx<'_, '_> {
    fn planned(&self) -> f64 {
        self.margin + self.tuning.plan_epsilon
    }

    /// Clearance of the tool at p to obstacle o and the outward direction.
    fn clearance(&self, o: &SceneObstacle, p: &V3) -> (f64, V3) {
        let (d, n) = o.geom.signed_point(p);
        (d - self.r, n)
    }

    /// Unit directions across the tangent t to try as push directions.
    fn across(&self, t: &V3) -> Vec<V3> {
        if self.dim == 2 {
            let p = V3::new(-t.y, t.x, 0.0);
            vec![p, -p]
        } else {
            // orthonormal basis of the plane ⊥ t, 12 directions
            let a = if t.x.abs() < 0.9 { V3::x() } else { V3::y() };
            let u = t.cross(&a).normalize();
            let w = t.cross(&u);
            (0..12)
                .map(|k| {
                    let th = k as f64 * std::f64::consts::TAU / 12.0;
                    u * th.cos() + w * th.sin()
                })
                .collect()
        }
    }
}

/// Runs [`adaptive`] with each obstacle on its own side first; if that path
/// fails verification, again with close obstacles grouped onto one side
/// (narrow passages whose fields would push against each other), keeping
/// the better of the two (success first, then clearance).
fn adaptive_best(
    ctx: &Ctx,
    reference: &[V3],
    h: &[Vec<f64>],
    ell: &[Ellipse],
    comps: &[lfd_learn::Component],
    start: &V3,
    goal: &V3,
) -> (Vec<V3>, Vec<usize>, Vec<V3>) {
    let first = adaptive(ctx, reference, h, ell, comps, false);
    let v1 = verify(ctx, &first.0, reference, start, goal, 0.0, vec![]);
    if v1.success || ctx.scene.len() < 2 {
        return first;
    }
    let second = adaptive(ctx, reference, h, ell, comps, true);
    let v2 = verify(ctx, &second.0, reference, start, goal, 0.0, vec![]);
    if (v2.success, v2.min_clearance) > (v1.success, v1.min_clearance) {
        second
    } else {
        first
    }
}

/// Adaptive method (see [`Method::Adaptive`]). Returns the path and the
/// moved components.
///
/// Each violated obstacle o owns a push a_{o,i} ≥ 0 of the affected
/// components along its direction n_o; the mean shift of component i is
/// Δμ_i = Σ_o a_{o,i} n_o, and the recomputed GMR reference moves by
/// D_o(s) = Σ_i h_i(s) a_{o,i} along n_o (Eq. 6 is linear in μ_s). The
/// change is localised by a weight that follows the obstacle's profile:
/// t_{o,j} is the shift along n_o that reference point j needs to clear o
/// (0 where it is clear), p_{o,j} = t_{o,j} / max_j t_{o,j}, widened by a
/// smoothstep envelope over [`Tuning::fade_length`] of arc length. The path
/// is x_j = r_j + Σ_o p_{o,j} D_o(s_j) n_o, so it equals the unadjusted
/// reference away from the obstacles; the push is iterated until every point
/// clears (the worst point of each obstacle is lifted per iteration).
fn adaptive(
    ctx: &Ctx,
    reference: &[V3],
    h: &[Vec<f64>],
    ell: &[Ellipse],
    comps: &[lfd_learn::Component],
    grouping: bool,
) -> (Vec<V3>, Vec<usize>, Vec<V3>) {
    let n = reference.len();
    let k = comps.len();
    let no = ctx.scene.len();
    let tu = ctx.tuning;
    let planned = ctx.planned();
    let goal_target = planned + tu.overshoot;
    if no == 0 {
        return (reference.to_vec(), vec![], vec![V3::zeros(); k]);
    }
    // affected components per obstacle (sec. 4.3): ellipse within d_th of the grown obstacle
    let affected: Vec<Vec<bool>> = ctx
        .scene
        .iter()
        .map(|o| {
            ell.iter()
                .map(|e| o.geom.signed_ellipse(o.obstacle, e) - ctx.r <= tu.d_th)
                .collect()
        })
        .collect();
    let dim = ctx.dim;
    let sig: Vec<nalgebra::Matrix3<f64>> = comps
        .iter()
        .map(|c| {
            nalgebra::Matrix3::from_fn(|a, b| {
                if a < dim && b < dim {
                    c.covariance[(a + 1, b + 1)]
                } else {
                    0.0
                }
            })
        })
        .collect();
    let fade = tu.fade_length.max(1e-9);
    let mut arc = vec![0.0; n];
    for j in 1..n {
        arc[j] = arc[j - 1] + (reference[j] - reference[j - 1]).norm();
    }
    let mut push: Vec<Vec<f64>> = vec![vec![0.0; k]; no];
    let mut dirs: Vec<Option<V3>> = vec![None; no];
    let mut prof: Vec<Vec<f64>> = vec![vec![0.0; n]; no];
    let mut needs: Vec<Vec<f64>> = vec![vec![0.0; n]; no];
    let mut height: Vec<f64> = vec![0.0; no];
    let mut x = reference.to_vec();
    // obstacles whose gap is narrower than 1.25 tool diameters (with the
    // planned clearance on both sides) are passed on the same
    // side: they share one push direction, and their displacements along it
    // combine by the maximum (not the sum)
    let mut group: Vec<usize> = (0..no).collect();
    let close = 2.5 * (ctx.r + planned);
    for a in 0..no {
        for b in a + 1..no {
            let (ca, ra) = (ctx.scene[a].center, ctx.scene[a].radius);
            let (cb, rb) = (ctx.scene[b].center, ctx.scene[b].radius);
            if grouping
                && (ca - cb).norm() - ra - rb < close
                && ctx.scene[a].geom.signed_distance_to(&ctx.scene[b].geom) < close
            {
                let (ga, gb) = (group[a], group[b]);
                for gi in group.iter_mut() {
                    if *gi == gb {
                        *gi = ga;
                    }
                }
            }
        }
    }
    let mut gdir: Vec<Option<V3>> = vec![None; no];
    let mut pdir: Vec<Vec<V3>> = vec![vec![]; no];
    let compose = |push: &[Vec<f64>],
                   dirs: &[Option<V3>],
                   gdir: &[Option<V3>],
                   pdir: &[Vec<V3>],
                   prof: &[Vec<f64>],
                   x: &mut Vec<V3>| {
        let mut gmax = vec![0.0f64; no];
        for j in 1..n - 1 {
            gmax.iter_mut().for_each(|v| *v = 0.0);
            let mut d = V3::zeros();
            for o in 0..no {
                if dirs[o].is_none() {
                    continue;
                }
                let w = prof[o][j];
                if w > 0.0 {
                    let s: f64 = (0..k).map(|i| h[j][i] * push[o][i]).sum();
                    if grouping {
                        gmax[group[o]] = gmax[group[o]].max(w * s);
                    } else {
                        d += pdir[o][j] * (w * s);
                    }
                }
            }
            for o in 0..no {
                if let Some(dir) = gdir[o] {
                    d += dir * gmax[o];
                }
            }
            x[j] = reference[j] + d;
        }
    };
    // the push of obstacle o's affected components that lifts the recomputed
    // reference to `height` over the profile's support (least squares weighted
    // by the profile), regularised by the stiffness 1/σ_i² of each component
    // along n_o: minimise Σ_j p_j (Σ_i h_ij a_i − T)² + λ Σ_i a_i²/σ_i²
    let solve = |oi: usize, dir: &V3, p: &[f64], t: f64| -> Vec<f64> {
        let cand: Vec<usize> = {
            let mut c: Vec<usize> = (0..k).filter(|&i| affected[oi][i]).collect();
            // components carrying the support that the ellipse test missed
            for i in 0..k {
                let m: f64 = (0..n).map(|j| p[j] * h[j][i]).sum();
                let tot: f64 = p.iter().sum::<f64>().max(1e-12);
                if m / tot > 0.05 && !c.contains(&i) {
                    c.push(i);
                }
            }
            c
        };
        let m = cand.len();
        let mut out = vec![0.0; k];
        if m == 0 {
            return out;
        }
        let mut ata = nalgebra::DMatrix::<f64>::zeros(m, m);
        let mut atb = nalgebra::DVector::<f64>::zeros(m);
        for j in 0..n {
            if p[j] <= 0.0 {
                continue;
            }
            for (u, &iu) in cand.iter().enumerate() {
                atb[u] += p[j] * h[j][iu] * t;
                for (v, &iv) in cand.iter().enumerate() {
                    ata[(u, v)] += p[j] * h[j][iu] * h[j][iv];
                }
            }
        }
        let s2: Vec<f64> = cand
            .iter()
            .map(|&i| (dir.transpose() * sig[i] * dir)[(0, 0)].max(1e-12))
            .collect();
        let s2max = s2.iter().copied().fold(0.0, f64::max);
        let tr = (0..m).map(|u| ata[(u, u)]).sum::<f64>().max(1e-12);
        let lambda = tu.stiffness * tr / m as f64;
        for u in 0..m {
            ata[(u, u)] += lambda * s2max / s2[u];
        }
        if let Some(sol) = ata.cholesky().map(|c| c.solve(&atb)) {
            // a component never moves farther than twice the lift asked for
            for (u, &i) in cand.iter().enumerate() {
                out[i] = sol[u].clamp(-2.0 * t, 2.0 * t);
            }
        }
        out
    };
    for _ in 0..tu.max_iterations {
        compose(&push, &dirs, &gdir, &pdir, &prof, &mut x);
        let mut any = false;
        for (oi, o) in ctx.scene.iter().enumerate() {
            let mut worst: Option<(usize, f64, V3)> = None;
            let mut violating: Vec<(usize, f64)> = vec![];
            for j in 1..n - 1 {
                if o.point_lower_bound(&x[j]) - ctx.r >= planned {
                    continue;
                }
                let (c, nrm) = ctx.clearance(o, &x[j]);
                if c < planned {
                    violating.push((j, c));
                    if worst.as_ref().is_none_or(|(_, wc, _)| c < *wc) {
                        worst = Some((j, c, nrm));
                    }
                }
            }
            let Some((j, c, nrm)) = worst else { continue };
            if dirs[oi].is_none() {
                // across the path, to the side with the least to clear:
                // minimise the squared shifts over the across directions,
                // for the whole group of close obstacles
                let g = group[oi];
                let dir = if let Some(d) = gdir[g] {
                    d
                } else {
                    let a = j.saturating_sub(1);
                    let b = (j + 1).min(n - 1);
                    let t = reference[b] - reference[a];
                    let t = if t.norm() > 1e-12 {
                        t.normalize()
                    } else {
                        V3::x()
                    };
                    let members: Vec<&SceneObstacle> = (0..no)
                        .filter(|&q| group[q] == g)
                        .map(|q| &ctx.scene[q])
                        .collect();
                    let d = best_direction(ctx, &members, &x, &t, goal_target).unwrap_or(nrm);
                    // the group's direction lives at its root index
                    gdir[g] = Some(d);
                    d
                };
                // per-point direction: n_o, leaning towards the outward normal
                // where that already points to n_o's side (shorter way out,
                // never splitting: the lean vanishes where the normal turns away)
                pdir[oi] = x
                    .iter()
                    .map(|p| {
                        if grouping
                            || !tu.radial_blend
                            || o.point_lower_bound(p) - ctx.r >= goal_target + fade
                        {
                            return dir;
                        }
                        let (_, r) = ctx.clearance(o, p);
                        let c = r.dot(&dir);
                        if c > 0.0 {
                            (dir + r * c).normalize()
                        } else {
                            dir
                        }
                    })
                    .collect();
                let (nd, tmax) = profile(ctx, o, &x, &pdir[oi], goal_target);
                dirs[oi] = Some(dir);
                needs[oi] = nd;
                height[oi] = tmax;
                let lsw = weights(&needs[oi], &[], tmax, false, &arc, fade);
                push[oi] = solve(oi, &dir, &lsw, height[oi]);
                let field: Vec<f64> = (0..n)
                    .map(|j| (0..k).map(|i| h[j][i] * push[oi][i]).sum())
                    .collect();
                prof[oi] = weights(&needs[oi], &field, tmax, tu.exact_weights, &arc, fade);
                any = true;
                continue;
            }
            if planned - c < tu.guard_residual {
                continue; // small residual: left to the guard
            }
            let Some(dir) = dirs[oi] else { continue };
            any = true;
            // add the missing shift t_j along n_o where the path still
            // violates; lift the push when a weight would exceed 1
            let mut field: Vec<f64> = (0..n)
                .map(|j| (0..k).map(|i| h[j][i] * push[oi][i]).sum())
                .collect();
            for &(j, c) in &violating {
                if planned - c < tu.guard_residual {
                    continue;
                }
                let dj = pdir[oi][j];
                let tmax = o.geom.support_value(&dj) + ctx.r + goal_target + 1e-4;
                let t = need_along(ctx, o, &x[j], &dj, goal_target, tmax, 26);
                // current localised displacement of this obstacle at j
                needs[oi][j] = needs[oi][j].max(prof[oi][j] * field[j]) + t;
            }
            let raise = (0..n)
                .filter(|&j| needs[oi][j] > 0.0)
                .map(|j| needs[oi][j] / field[j].max(1e-9))
                .fold(1.0, f64::max);
            if raise > 1.0 + 1e-9 {
                let cap = 2.0 * (o.radius + ctx.r + planned + tu.window_buffer);
                height[oi] = (height[oi] * raise).min(cap);
                let lsw = weights(&needs[oi], &[], height[oi], false, &arc, fade);
                push[oi] = solve(oi, &dir, &lsw, height[oi]);
                field = (0..n)
                    .map(|j| (0..k).map(|i| h[j][i] * push[oi][i]).sum())
                    .collect();
            }
            prof[oi] = weights(&needs[oi], &field, height[oi], tu.exact_weights, &arc, fade);
        }
        if !any {
            break;
        }
    }
    compose(&push, &dirs, &gdir, &pdir, &prof, &mut x);
    follow(ctx, &mut x);
    guard(ctx, &mut x);
    let moved: Vec<usize> = (0..k)
        .filter(|&i| (0..no).any(|o| push[o][i] != 0.0))
        .collect();
    let dmu: Vec<V3> = (0..k)
        .map(|i| {
            (0..no)
                .filter_map(|o| dirs[o].map(|d| d * push[o][i]))
                .sum()
        })
        .collect();
    (x, moved, dmu)
}

/// Push direction of one obstacle: among the directions across the path
/// tangent `t` (both sides; in 2-D also tilted by ±30° towards the
/// tangent), the one whose straight shift of the path clears the obstacle
/// with the least squared displacement Σ_j t_j².
fn best_direction(
    ctx: &Ctx,
    group: &[&SceneObstacle],
    x: &[V3],
    t: &V3,
    target: f64,
) -> Option<V3> {
    let mut cands = vec![];
    for a in ctx.across(t) {
        if ctx.dim == 2 {
            for ang in [-30.0f64, 0.0, 30.0] {
                let r = ang.to_radians();
                cands.push((a * r.cos() + t * r.sin()).normalize());
            }
        } else {
            cands.push(a);
        }
    }
    let near: Vec<&V3> = x
        .iter()
        .filter(|p| {
            group
                .iter()
                .any(|o| o.point_lower_bound(p) - ctx.r < target && ctx.clearance(o, p).0 < target)
        })
        .collect();
    cands
        .into_iter()
        .map(|d| {
            let cost: f64 = near
                .iter()
                .map(|p| {
                    group
                        .iter()
                        .map(|o| {
                            let tmax = o.geom.support_value(&d) + ctx.r + target + 1e-4;
                            need_along(ctx, o, p, &d, target, tmax, 14)
                        })
                        .fold(0.0, f64::max)
                        .powi(2)
                })
                .sum();
            (cost, d)
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, d)| d)
}

/// Shift along `dir` that point `p` needs to reach clearance `target` from
/// obstacle `o` (bisection: the clearance along a line is convex).
fn need_along(
    ctx: &Ctx,
    o: &SceneObstacle,
    p: &V3,
    dir: &V3,
    target: f64,
    tmax: f64,
    iters: usize,
) -> f64 {
    if ctx.clearance(o, p).0 >= target {
        return 0.0;
    }
    let (mut lo, mut hi) = (0.0, (tmax - p.dot(dir)).max(0.0));
    for _ in 0..iters {
        let mid = 0.5 * (lo + hi);
        if ctx.clearance(o, &(p + dir * mid)).0 >= target {
            hi = mid
        } else {
            lo = mid
        }
    }
    hi
}

/// Raises profile value at `j` to `v` and its neighbours by the smoothstep envelope.
fn spread(p: &mut [f64], j: usize, v: f64, arc: &[f64], fade: f64) {
    let n = p.len();
    p[j] = p[j].max(v);
    for kk in (0..j).rev() {
        let d = arc[j] - arc[kk];
        if d >= fade {
            break;
        }
        p[kk] = p[kk].max(v * (1.0 - smooth(d / fade)));
    }
    for kk in j + 1..n {
        let d = arc[kk] - arc[j];
        if d >= fade {
            break;
        }
        p[kk] = p[kk].max(v * (1.0 - smooth(d / fade)));
    }
}

/// Localisation profile of one obstacle (see [`adaptive`]): the normalised
/// shift each point needs along `dir` to reach clearance `target`, widened by
/// a smoothstep envelope of arc-length half-width `fade`.
fn profile(ctx: &Ctx, o: &SceneObstacle, x: &[V3], dirs: &[V3], target: f64) -> (Vec<f64>, f64) {
    let need: Vec<f64> = x
        .iter()
        .zip(dirs)
        .map(|(p, dir)| {
            if o.point_lower_bound(p) - ctx.r >= target {
                0.0
            } else {
                let tmax = o.geom.support_value(dir) + ctx.r + target + 1e-4;
                need_along(ctx, o, p, dir, target, tmax, 26)
            }
        })
        .collect();
    let tm = need.iter().copied().fold(0.0, f64::max);
    (need, tm)
}

/// Localisation weights from the needed shifts: w_j = min(1, t_j / D_j)
/// (exact: the localised displacement equals the need where the adjusted
/// reference moved far enough), or t_j / T (proportional), widened by the
/// smoothstep envelope. The weights never exceed 1: the adjusted reference's
/// change is only ever faded, never amplified.
fn weights(
    need: &[f64],
    field: &[f64],
    height: f64,
    exact: bool,
    arc: &[f64],
    fade: f64,
) -> Vec<f64> {
    let n = need.len();
    if !exact || field.len() != n {
        let p: Vec<f64> = need
            .iter()
            .map(|&t| {
                if t <= 0.0 {
                    0.0
                } else {
                    (t / height.max(1e-12)).min(1.0)
                }
            })
            .collect();
        let mut out = p.clone();
        for j in 0..n {
            if p[j] > 0.0 {
                spread(&mut out, j, p[j], arc, fade);
            }
        }
        return out;
    }
    // envelope of the displacement magnitudes (never of the weights, so a
    // large field next to the obstacle cannot turn a small weight into a
    // large move), then w_j = min(1, m_j / D_j)
    let m: Vec<f64> = (0..n)
        .map(|j| {
            if need[j] > 0.0 && field[j] > 0.0 {
                need[j].min(field[j])
            } else {
                0.0
            }
        })
        .collect();
    let mut env = m.clone();
    for j in 0..n {
        if m[j] > 0.0 {
            spread(&mut env, j, m[j], arc, fade);
        }
    }
    (0..n)
        .map(|j| {
            if env[j] > 0.0 && field[j] > 1e-12 {
                (env[j] / field[j]).min(1.0)
            } else {
                0.0
            }
        })
        .collect()
}

/// Following step (Eq. 28) with a short-range repulsion: each waypoint is
/// displaced along the outward direction by
/// δ(c) = (c₀ − c) · (1/c − 1/c₀)/(1/c_p − 1/c₀), clipped to [0, c₀ − c],
/// the Eq. 17 profile normalised so that a point at the planned clearance c_p
/// is lifted to c₀ = c_p + follow_range.
fn follow(ctx: &Ctx, x: &mut [V3]) {
    let n = x.len();
    let cp = ctx.planned().max(1e-6);
    let c0 = cp + ctx.tuning.follow_range;
    for p in x.iter_mut().take(n - 1).skip(1) {
        for o in ctx.scene {
            if o.point_lower_bound(p) - ctx.r >= c0 {
                continue;
            }
            let (c, nrm) = ctx.clearance(o, p);
            *p += nrm * follow_displacement(c, cp, c0);
        }
    }
}

/// Final guard: project waypoints and swept segments out to the planned
/// clearance; start and goal stay pinned.
fn guard(ctx: &Ctx, x: &mut [V3]) {
    let n = x.len();
    let planned = ctx.planned();
    let tiny = 1e-7;
    for _ in 0..ctx.tuning.guard_passes {
        let mut changed = false;
        for j in 1..n - 1 {
            for o in ctx.scene {
                if o.point_lower_bound(&x[j]) - ctx.r >= planned {
                    continue;
                }
                let (c, nrm) = ctx.clearance(o, &x[j]);
                if c < planned {
                    x[j] += nrm * (planned - c + tiny);
                    changed = true;
                }
            }
        }
        for j in 0..n - 1 {
            for o in ctx.scene {
                if o.segment_lower_bound(&x[j], &x[j + 1]) - ctx.r >= planned {
                    continue;
                }
                let (d, nrm) = o.geom.signed_segment(&x[j], &x[j + 1]);
                let c = d - ctx.r;
                if c < planned - 0.5 * ctx.tuning.plan_epsilon {
                    let push = nrm * (planned - c + tiny);
                    if j > 0 {
                        x[j] += push;
                    }
                    if j + 1 < n - 1 {
                        x[j + 1] += push;
                    }
                    changed = true;
                }
            }
        }
        if !changed {
            break;
        }
    }
}

/// Magnitude of the classic repulsive force (Eq. 18) at clearance `c`:
/// k (1/c − 1/d₀) / c² for c ≤ d₀, else 0 (c is clamped to ≥ 0.1 mm so that
/// the force stays finite when the tool touches or penetrates).
pub fn classic_repulsion(c: f64, d0: f64, k: f64) -> f64 {
    if c >= d0 {
        return 0.0;
    }
    let c = c.max(1e-4);
    k * (1.0 / c - 1.0 / d0) / (c * c)
}

/// Classic attractive force (Eq. 16): η ρ towards the goal, as a vector η (goal − x).
pub fn classic_attraction(x: &[f64], goal: &[f64], eta: f64) -> Vec<f64> {
    x.iter().zip(goal).map(|(a, g)| eta * (g - a)).collect()
}

/// Displacement of the following step (see `follow`): (c₀ − c)·f(c) with
/// f = 1 for c ≤ c_p, f = (1/c − 1/c₀)/(1/c_p − 1/c₀) between, 0 for c ≥ c₀.
pub fn follow_displacement(c: f64, cp: f64, c0: f64) -> f64 {
    if c >= c0 {
        return 0.0;
    }
    let f = if c <= cp {
        1.0
    } else {
        ((1.0 / c - 1.0 / c0) / (1.0 / cp - 1.0 / c0)).clamp(0.0, 1.0)
    };
    ((c0 - c) * f).max(0.0)
}

/// Classic APF follower (Eq. 14-21) tracking the moving reference point.
/// Returns the path (last waypoint pinned to the goal) and the distance from
/// the goal at which the follower ended.
fn apf_follow(ctx: &Ctx, reference: &[V3], start: &V3, goal: &V3) -> (Vec<V3>, f64) {
    let tu = ctx.tuning;
    let n = reference.len();
    let mut x = *start;
    let mut out = Vec::with_capacity(n);
    out.push(*start);
    for target in reference.iter().skip(1) {
        for _ in 0..tu.apf_substeps.max(1) {
            // Eq. 16: attraction towards the reference point of this time
            let mut step = (target - x) * tu.apf_eta;
            // Eq. 18 summed over obstacles (Eq. 20-21)
            for o in ctx.scene {
                if o.point_lower_bound(&x) - ctx.r >= tu.apf_d0 {
                    continue;
                }
                let (c, nrm) = ctx.clearance(o, &x);
                step += nrm * classic_repulsion(c, tu.apf_d0, tu.apf_k);
            }
            let len = step.norm();
            if len > tu.apf_max_step {
                step *= tu.apf_max_step / len;
            }
            x += step;
        }
        out.push(x);
    }
    let ge = (x - goal).norm();
    out[n - 1] = *goal;
    (out, ge)
}

/// Verifies any path (positions of dimension `dim`) against obstacles: the
/// same check [`reproduce`] applies to its own answers. `goal` is the goal
/// the path must end at; `reference` (same length) gives the deviations.
pub fn verify_path(
    dim: usize,
    path: &[Vec<f64>],
    reference: &[Vec<f64>],
    goal: &[f64],
    obstacles: &[Obstacle],
    tool_radius: f64,
    margin: f64,
) -> Result<Verification, PlanError> {
    if path.is_empty() || path.len() != reference.len() {
        return Err(PlanError::InvalidParameter {
            name: "path",
            problem: "path and reference must be non-empty and of equal length".into(),
        });
    }
    for o in obstacles {
        o.validate(dim)?;
    }
    let scene = compile(obstacles, dim)?;
    let tuning = Tuning::default();
    let ctx = Ctx {
        scene: &scene,
        r: tool_radius,
        margin,
        tuning: &tuning,
        dim,
    };
    let p: Vec<V3> = path.iter().map(|q| v3(q)).collect();
    let r: Vec<V3> = reference.iter().map(|q| v3(q)).collect();
    Ok(verify(&ctx, &p, &r, &p[0].clone(), &v3(goal), 0.0, vec![]))
}

/// Verifies a path: swept clearance per obstacle, goal error, deviation from
/// the reference (point by point at the same times), success and reason.
pub(crate) fn verify(
    ctx: &Ctx,
    traj: &[V3],
    reference: &[V3],
    start: &V3,
    goal: &V3,
    goal_error: f64,
    adjusted: Vec<usize>,
) -> Verification {
    let n = traj.len();
    let mut clearances = Vec::with_capacity(ctx.scene.len());
    let mut min_clearance = f64::INFINITY;
    let mut reasons: Vec<String> = vec![];
    let mut worst_segment = vec![0usize; ctx.scene.len()];
    for (oi, o) in ctx.scene.iter().enumerate() {
        // exact signed swept clearance, segments visited by increasing lower bound
        let mut lb: Vec<(f64, usize)> = (0..n.saturating_sub(1))
            .map(|j| (o.segment_lower_bound(&traj[j], &traj[j + 1]), j))
            .collect();
        if n == 1 {
            lb.push((o.point_lower_bound(&traj[0]), 0));
        }
        lb.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut best = f64::INFINITY;
        for (l, j) in lb {
            if l - ctx.r >= best {
                break;
            }
            let b = if n == 1 { traj[0] } else { traj[j + 1] };
            let (d, _) = o.geom.signed_segment(&traj[j], &b);
            if d - ctx.r < best {
                best = d - ctx.r;
                worst_segment[oi] = j;
            }
        }
        min_clearance = min_clearance.min(best);
        clearances.push(ObstacleClearance {
            obstacle_id: o.obstacle.id.clone(),
            clearance: best,
        });
    }
    let slack = 1e-9;
    for (oi, o) in ctx.scene.iter().enumerate() {
        let (cg, _) = ctx.clearance(o, goal);
        if cg < ctx.margin - slack {
            reasons.push(format!(
                "goal is inside obstacle {} grown by tool radius + margin (clearance {:.6} m < margin {:.6} m): move the goal or the obstacle",
                o.obstacle.id, cg, ctx.margin
            ));
        }
        let (cs, _) = ctx.clearance(o, start);
        if cs < ctx.margin - slack {
            reasons.push(format!("start is inside obstacle {} grown by tool radius + margin (clearance {:.6} m < margin {:.6} m)", o.obstacle.id, cs, ctx.margin));
        }
        let c = clearances[oi].clearance;
        if c < ctx.margin - slack {
            let what = if c < 0.0 {
                "collision with"
            } else {
                "margin not kept to"
            };
            reasons.push(format!(
                "{what} obstacle {}: swept clearance {:.6} m < margin {:.6} m on segment {}",
                o.obstacle.id, c, ctx.margin, worst_segment[oi]
            ));
        }
    }
    let end_error = (traj[n - 1] - goal).norm();
    let goal_error = goal_error.max(end_error);
    if goal_error > ctx.tuning.goal_tolerance || end_error > 1e-12 {
        reasons.push(format!("goal not reached: the path ended {goal_error:.6} m from the goal (local minimum of the potential field)"));
    }
    let mut max_dev: f64 = 0.0;
    let mut sum2 = 0.0;
    for (a, b) in traj.iter().zip(reference) {
        let d = (a - b).norm();
        max_dev = max_dev.max(d);
        sum2 += d * d;
    }
    let success = reasons.is_empty() && traj.iter().all(|p| p.iter().all(|v| v.is_finite()));
    if !success && reasons.is_empty() {
        reasons.push("path has non-finite coordinates".into());
    }
    Verification {
        success,
        min_clearance,
        goal_error,
        max_deviation: max_dev,
        rms_deviation: (sum2 / n as f64).sqrt(),
        adjusted_components: adjusted,
        reason: if success {
            None
        } else {
            Some(reasons.join("; "))
        },
        clearances,
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::Shape;
    use lfd_learn::{Component, TrainingReport};
    use nalgebra::{DMatrix, DVector};
    use proptest::prelude::*;

    /// A hand-made 2-D skill: K components along the line (0,0) → (0.12, 0.10),
    /// long along the path and thin across it, as trained skills are.
    pub(crate) fn line_model(k: usize, dim: usize) -> TrainedModel {
        let end = [0.12, 0.10, 0.03];
        let mut comps = vec![];
        let len: f64 = end[..dim].iter().map(|e| e * e).sum::<f64>().sqrt();
        let u: Vec<f64> = end[..dim].iter().map(|e| e / len).collect();
        for i in 0..k {
            let s = (i as f64 + 0.5) / k as f64;
            let mut mean = vec![s];
            mean.extend(end[..dim].iter().map(|e| e * s));
            let d = dim + 1;
            let mut cov = DMatrix::<f64>::zeros(d, d);
            let st = 0.5 / k as f64;
            cov[(0, 0)] = st * st;
            // position follows time: x = s·end (slope), plus across noise
            for a in 0..dim {
                cov[(0, a + 1)] = st * st * end[a];
                cov[(a + 1, 0)] = st * st * end[a];
                for b in 0..dim {
                    let along = st * st * end[a] * end[b];
                    let across = if a == b { 1e-6 } else { 0.0 } - 1e-6 * u[a] * u[b];
                    cov[(a + 1, b + 1)] = along + across + if a == b { 1e-8 } else { 0.0 };
                }
            }
            comps.push(Component {
                weight: 1.0 / k as f64,
                mean: DVector::from_vec(mean),
                covariance: cov,
            });
        }
        let gmm = Gmm::new(comps).expect("valid model");
        TrainedModel {
            gmm,
            dim,
            duration: 4.0,
            start: vec![0.0; dim],
            goal: end[..dim].to_vec(),
            report: TrainingReport {
                components: k,
                criterion: None,
                table: vec![],
                log_likelihood: 0.0,
                mean_log_likelihood: 0.0,
                iterations: 0,
                converged: true,
                seed: 0,
                demonstration_ids: vec![],
                samples: 0,
                effective_samples: 0.0,
            },
        }
    }

    fn disc(id: &str, c: [f64; 2], r: f64) -> Obstacle {
        Obstacle {
            id: id.into(),
            shape: Shape::Sphere {
                center: c.to_vec(),
                radius: r,
            },
        }
    }

    fn params(obstacles: Vec<Obstacle>, method: Method) -> ReproduceParams {
        ReproduceParams {
            obstacles,
            method,
            ..ReproduceParams::default()
        }
    }

    #[test]
    fn repulsion_is_zero_beyond_its_range() {
        for c in [0.006, 0.0061, 0.01, 1.0] {
            assert_eq!(classic_repulsion(c, 0.006, 2e-12), 0.0);
            assert_eq!(follow_displacement(c, 0.00105, 0.006), 0.0);
        }
        assert!(classic_repulsion(0.001, 0.006, 2e-12) > 0.0);
        assert!(classic_repulsion(0.001, 0.006, 2e-12) > classic_repulsion(0.002, 0.006, 2e-12));
        assert!((follow_displacement(0.0005, 0.00105, 0.00115) - 0.00065).abs() < 1e-15);
        assert_eq!(
            classic_attraction(&[0.0, 1.0], &[1.0, 1.0], 2.0),
            vec![2.0, 0.0]
        );
    }

    #[test]
    fn plain_gmr_collides_and_says_so() {
        let m = line_model(6, 2);
        let r = reproduce(
            &m,
            &params(vec![disc("o1", [0.06, 0.05], 0.01)], Method::None),
        )
        .unwrap();
        assert!(!r.verification.success);
        assert!(r.verification.min_clearance < 0.0);
        assert!(r.verification.reason.as_deref().unwrap().contains("o1"));
        assert_eq!(r.verification.rms_deviation, 0.0);
    }

    #[test]
    fn adaptive_clears_a_disc_on_the_path_and_keeps_far_part() {
        let m = line_model(6, 2);
        let p = params(vec![disc("o1", [0.06, 0.05], 0.01)], Method::Adaptive);
        let r = reproduce(&m, &p).unwrap();
        let v = &r.verification;
        assert!(v.success, "{:?}", v.reason);
        assert!(v.min_clearance >= p.margin);
        assert!(
            !v.adjusted_components.is_empty() && v.adjusted_components.len() < 6,
            "{:?}",
            v.adjusted_components
        );
        // far from the obstacle the path is the reference, bit for bit
        let far = r.trajectory.iter().zip(&r.reference).filter(|(_, b)| {
            ((b.position[0] - 0.06).powi(2) + (b.position[1] - 0.05).powi(2)).sqrt() > 0.04
        });
        for (a, b) in far {
            assert_eq!(a.position, b.position);
        }
    }

    #[test]
    fn unaffected_components_are_bit_identical() {
        let m = line_model(8, 2);
        let p = params(vec![disc("o1", [0.03, 0.026], 0.006)], Method::Adaptive);
        let (g, moved) = adjusted_gmm(&m, &p, &Tuning::default()).unwrap();
        assert!(!moved.is_empty());
        for i in 0..8 {
            let (a, b) = (&g.components()[i], &m.gmm.components()[i]);
            if moved.contains(&i) {
                assert_ne!(a.mean, b.mean);
            } else {
                assert_eq!(a, b, "component {i} changed");
            }
            assert_eq!(a.covariance, b.covariance);
            assert_eq!(a.weight.to_bits(), b.weight.to_bits());
            assert_eq!(a.mean[0].to_bits(), b.mean[0].to_bits());
        }
    }

    #[test]
    fn thin_capsule_across_the_path() {
        let m = line_model(6, 2);
        // a 3 mm thick bar lying across the path, off-centre
        let cap = Obstacle {
            id: "bar".into(),
            shape: Shape::Capsule {
                a: vec![0.045, 0.07],
                b: vec![0.075, 0.035],
                radius: 0.0015,
            },
        };
        let r = reproduce(&m, &params(vec![cap], Method::Adaptive)).unwrap();
        assert!(r.verification.success, "{:?}", r.verification.reason);
        // and a box in 3-D with an orientation
        let m3 = line_model(6, 3);
        let q = nalgebra::UnitQuaternion::from_euler_angles(0.3, 0.2, 0.9);
        let b = Obstacle {
            id: "b".into(),
            shape: Shape::Box {
                center: vec![0.06, 0.05, 0.015],
                half_extents: vec![0.006, 0.01, 0.004],
                yaw: 0.0,
                orientation: Some([q.i, q.j, q.k, q.w]),
            },
        };
        let r = reproduce(&m3, &params(vec![b], Method::Adaptive)).unwrap();
        assert!(r.verification.success, "{:?}", r.verification.reason);
    }

    #[test]
    fn convex_hulls_in_2d_and_3d() {
        let m = line_model(6, 2);
        let hull = Obstacle {
            id: "h".into(),
            shape: Shape::ConvexHull {
                points: vec![
                    vec![0.05, 0.035],
                    vec![0.07, 0.045],
                    vec![0.06, 0.06],
                    vec![0.052, 0.05],
                ],
            },
        };
        let r = reproduce(&m, &params(vec![hull], Method::Adaptive)).unwrap();
        assert!(r.verification.success, "{:?}", r.verification.reason);
        let m3 = line_model(6, 3);
        let tet = Obstacle {
            id: "t".into(),
            shape: Shape::ConvexHull {
                points: vec![
                    vec![0.05, 0.04, 0.005],
                    vec![0.07, 0.045, 0.01],
                    vec![0.06, 0.06, 0.012],
                    vec![0.06, 0.05, 0.03],
                ],
            },
        };
        let cap = Obstacle {
            id: "c".into(),
            shape: Shape::Capsule {
                a: vec![0.09, 0.06, 0.0],
                b: vec![0.09, 0.09, 0.04],
                radius: 0.003,
            },
        };
        let r = reproduce(&m3, &params(vec![tet, cap], Method::Adaptive)).unwrap();
        assert!(r.verification.success, "{:?}", r.verification.reason);
        assert_eq!(r.verification.clearances.len(), 2);
    }

    #[test]
    fn goal_inside_an_obstacle_fails_with_that_reason() {
        let m = line_model(6, 2);
        let r = reproduce(
            &m,
            &params(vec![disc("dustpan", [0.12, 0.10], 0.002)], Method::Adaptive),
        )
        .unwrap();
        assert!(!r.verification.success);
        assert!(
            r.verification
                .reason
                .as_deref()
                .unwrap()
                .contains("goal is inside obstacle dustpan")
        );
        assert_eq!(r.trajectory.last().unwrap().position, vec![0.12, 0.10]);
    }

    #[test]
    fn invalid_requests_name_the_parameter() {
        let m = line_model(4, 2);
        let mut p = params(vec![], Method::Adaptive);
        p.steps = 1;
        assert!(reproduce(&m, &p).unwrap_err().to_string().contains("steps"));
        p.steps = 10;
        p.goal = Some(vec![0.0, 0.0, 0.0]);
        assert!(reproduce(&m, &p).unwrap_err().to_string().contains("goal"));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        #[test]
        fn start_and_goal_are_exact(sx in -0.01f64..0.01, sy in -0.01f64..0.01, gx in 0.10f64..0.14, gy in 0.08f64..0.12, steps in 2usize..300, mi in 0usize..4) {
            let m = line_model(5, 2);
            let method = [Method::Adaptive, Method::None, Method::ClassicApf, Method::PaperEq27][mi];
            let mut p = params(vec![disc("o1", [0.06, 0.05], 0.008)], method);
            p.start = Some(vec![sx, sy]);
            p.goal = Some(vec![gx, gy]);
            p.steps = steps;
            let r = reproduce(&m, &p).unwrap();
            prop_assert_eq!(r.trajectory.len(), steps);
            prop_assert_eq!(r.reference.len(), steps);
            prop_assert_eq!(&r.trajectory[0].position, &vec![sx, sy]);
            prop_assert_eq!(&r.trajectory[steps - 1].position, &vec![gx, gy]);
            prop_assert_eq!(r.trajectory[0].t, 0.0);
            prop_assert_eq!(r.trajectory[steps - 1].t, m.duration);
        }

        /// An independent check (dense samples of every segment, analytic
        /// distance to discs and capsules) never sees a violation the
        /// verification called a success.
        #[test]
        fn verification_never_passes_a_penetrating_path(
            pts in prop::collection::vec((-0.05f64..0.05, -0.05f64..0.05), 2..12),
            obs in prop::collection::vec((-0.04f64..0.04, -0.04f64..0.04, 0.001f64..0.02, 0.0f64..0.03, -3.2f64..3.2, prop::bool::ANY), 1..4),
        ) {
            let path: Vec<Vec<f64>> = pts.iter().map(|&(x, y)| vec![x, y]).collect();
            let obstacles: Vec<Obstacle> = obs.iter().enumerate().map(|(i, &(x, y, r, l, a, cap))| {
                let shape = if cap {
                    Shape::Capsule { a: vec![x, y], b: vec![x + l * a.cos(), y + l * a.sin()], radius: r }
                } else {
                    Shape::Sphere { center: vec![x, y], radius: r }
                };
                Obstacle { id: format!("o{i}"), shape }
            }).collect();
            let (tool, margin) = (0.004, 0.001);
            let v = verify_path(2, &path, &path, path.last().unwrap(), &obstacles, tool, margin).unwrap();
            // independent brute force
            let seg_d = |p: [f64; 2], a: [f64; 2], b: [f64; 2]| {
                let ab = [b[0] - a[0], b[1] - a[1]];
                let l2 = ab[0] * ab[0] + ab[1] * ab[1];
                let t = if l2 > 0.0 { (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / l2).clamp(0.0, 1.0) } else { 0.0 };
                ((a[0] + t * ab[0] - p[0]).powi(2) + (a[1] + t * ab[1] - p[1]).powi(2)).sqrt()
            };
            let mut brute = f64::INFINITY;
            for w in path.windows(2) {
                for s in 0..=200 {
                    let t = s as f64 / 200.0;
                    let p = [w[0][0] + t * (w[1][0] - w[0][0]), w[0][1] + t * (w[1][1] - w[0][1])];
                    for o in &obstacles {
                        let d = match &o.shape {
                            Shape::Sphere { center, radius } => ((p[0] - center[0]).powi(2) + (p[1] - center[1]).powi(2)).sqrt() - radius,
                            Shape::Capsule { a, b, radius } => seg_d(p, [a[0], a[1]], [b[0], b[1]]) - radius,
                            _ => unreachable!(),
                        };
                        brute = brute.min(d - tool);
                    }
                }
            }
            // exact swept clearance is never above the sampled one
            prop_assert!(v.min_clearance <= brute + 1e-9, "verify {} > brute {}", v.min_clearance, brute);
            if brute < margin - 1e-9 {
                prop_assert!(!v.success);
                prop_assert!(v.reason.is_some());
            }
            if v.success {
                prop_assert!(brute >= margin - 1e-9);
            }
        }

        /// Ellipse-to-obstacle distance by GJK on the ellipse's support map
        /// agrees with Eberly's exact point distance (a capsule of zero length is a disc).
        #[test]
        fn gjk_ellipse_distance_matches_eberly(cx in -0.03f64..0.03, cy in -0.03f64..0.03, r in 0.001f64..0.01, phi in -3.2f64..3.2, a in 0.002f64..0.02, ratio in 0.05f64..1.0) {
            let (c, s) = (phi.cos(), phi.sin());
            let b = a * ratio;
            let rm = nalgebra::Matrix2::new(c, -s, s, c);
            let sig = rm * nalgebra::Matrix2::new(a * a / 4.0, 0.0, 0.0, b * b / 4.0) * rm.transpose();
            let e = Ellipse::from_covariance(&[0.0, 0.0], &DMatrix::from_row_slice(2, 2, sig.as_slice()), 2.0);
            let exact = e.signed_distance_to_point(&[cx, cy]) - r;
            prop_assume!(exact > 1e-5); // EPA on overlap is approximate; compare separated pairs
            let o = Obstacle { id: "c".into(), shape: Shape::Capsule { a: vec![cx, cy], b: vec![cx, cy], radius: r } };
            let g = Geometry::new(&o, 2).unwrap();
            let gjk = g.signed_ellipse(&o, &e);
            prop_assert!((gjk - exact).abs() < 1e-7 + 1e-4 * exact, "gjk {gjk} eberly {exact}");
        }
    }
}
