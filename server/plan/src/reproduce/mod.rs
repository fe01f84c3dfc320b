//! Reproduction and verification.
//!
//! The pipeline of [`reproduce`], one idea per file:
//!
//! 1. **Request** (`request`): [`ReproduceParams`], [`Method`], the
//!    planner constants [`Tuning`] and their validation.
//! 2. **Scene preparation** (`scene`): obstacles compiled to exact
//!    geometry, the phase grid, start and goal, the reference and the
//!    component data, built once in `prepare` for every caller.
//! 3. **Reference** (`reference`): the GMR mean x̂(s) (Eq. 5-7) at `steps`
//!    evenly spaced phases s ∈ [0, 1] (t = s · duration). A new start or goal
//!    is absorbed near the ends only:
//!    x_ref(s) = x̂(s) + w₀(s)(start − x̂(0)) + w₁(s)(goal − x̂(1)),
//!    w₀ falling from 1 to 0 and w₁ rising from 0 to 1 (quintic
//!    smoothstep) over a window of the phase: [`Tuning::end_blend`] for a
//!    near start or goal, longer (up to [`Tuning::max_end_blend`]) for a far
//!    one, so that the offset does not bend the reference into a hook. This
//!    is the "unadjusted reference" every deviation is measured against, and
//!    the answer of [`Method::None`].
//! 4. **Avoidance**, by [`Method`] (see there for the maths): the adaptive
//!    method (`adaptive`) or a baseline (`baselines`: classic APF and
//!    the paper's Eq. 27 taken literally).
//! 5. **Verification** of the answer (`verify`, [`Verification`]): the tool
//!    (a disc or ball of `tool_radius`) is swept along every segment of the
//!    piecewise linear path and its surface-to-surface clearance to every
//!    obstacle is computed exactly (capsule of the segment vs obstacle with
//!    parry's GJK/EPA, signed). Success requires clearance ≥ margin (1e-9
//!    slack) and the goal reached. A colliding path is never reported as a
//!    success.
//!
//! The answer types are in `answer`.
#![allow(clippy::needless_range_loop)] // index-heavy numerics read clearer with indices

mod adaptive;
mod answer;
mod band;
mod baselines;
mod modulation;
mod qp;
mod reference;
mod request;
mod scene;
mod smooth;
mod smoothness;
mod timing;
mod verify;

#[cfg(test)]
pub(crate) mod tests;

pub use answer::{ObstacleClearance, Reproduction, Verification, Waypoint};
pub use baselines::{classic_attraction, classic_repulsion, follow_displacement};
pub use request::{
    MAX_CONFIDENCE, MAX_MARGIN, MAX_STEPS, MAX_TOOL_RADIUS, Method, ReproduceParams, Tuning,
    validate_params,
};
pub use smoothness::{Smoothness, TURN_CHORD, path_smoothness};
pub use verify::verify_path;

use crate::PlanError;
use crate::geometry::V3;
use lfd_learn::{Gmm, TrainedModel};
use scene::{Prepared, prepare};

/// Plans a verified reproduction of `model` among `params.obstacles`
/// with the default [`Tuning`].
pub fn reproduce(
    model: &TrainedModel,
    params: &ReproduceParams,
) -> Result<Reproduction, PlanError> {
    reproduce_with(model, params, &Tuning::default())
}

/// Plans with explicit [`Tuning`].
pub fn reproduce_with(
    model: &TrainedModel,
    params: &ReproduceParams,
    tuning: &Tuning,
) -> Result<Reproduction, PlanError> {
    let p = prepare(model, params, tuning)?;
    let dim = p.ctx.dim;
    let mut adjusted_means = vec![];
    let mut chosen = None;
    let (traj, adjusted, goal_error) = match params.method {
        Method::None => (p.reference.clone(), vec![], 0.0),
        Method::Adaptive => {
            let out = adaptive::adaptive_best(&p);
            adjusted_means = out
                .moved
                .iter()
                .map(|&i| {
                    let mu = &model.gmm.components()[i].mean;
                    (0..dim).map(|d| mu[d + 1] + out.dmu[i][d]).collect()
                })
                .collect();
            chosen = out.verification;
            (out.path, out.moved, 0.0)
        }
        Method::ClassicApf => {
            let (t, ge) = baselines::apf_follow(&p.ctx, &p.reference, &p.start, &p.goal);
            (t, vec![], ge)
        }
        Method::PaperEq27 => baselines::paper_eq27(&p, &model.gmm),
        Method::Modulation => {
            let times: Vec<f64> = p.phases.iter().map(|s| s * model.duration).collect();
            let (t, ge) = modulation::modulation_follow(&p.ctx, &p.reference, &times, &p.goal);
            (t, vec![], ge)
        }
    };
    // the adaptive method verified its answer to choose it (goal error 0)
    let mut verification = match chosen {
        Some(mut v) => {
            v.adjusted_components = adjusted;
            v
        }
        None => verify::verify(
            &p.ctx,
            &traj,
            &p.reference,
            &p.start,
            &p.goal,
            goal_error,
            adjusted,
        ),
    };
    verification.adjusted_means = adjusted_means;
    // the demonstrated timing, stretched locally where the path is longer
    let times = timing::time_stamps(&traj, &p.reference, &p.phases, model.duration);
    let ref_times: Vec<f64> = p.phases.iter().map(|s| s * model.duration).collect();
    let s = smoothness::smoothness_v3(&times, &traj);
    verification.max_turn = s.max_turn;
    verification.peak_acceleration = s.peak_acceleration;
    verification.peak_jerk = s.peak_jerk;
    verification.duration_ratio = if model.duration > 0.0 {
        times.last().copied().unwrap_or(0.0) / model.duration
    } else {
        1.0
    };
    let wp = |path: &[V3], t: &[f64]| -> Vec<Waypoint> {
        let (v, a) = timing::spline_derivatives(t, path);
        path.iter()
            .zip(t)
            .zip(v.iter().zip(&a))
            .map(|((x, &t), (v, a))| Waypoint {
                t,
                position: x.as_slice()[..dim].to_vec(),
                velocity: v.as_slice()[..dim].to_vec(),
                acceleration: a.as_slice()[..dim].to_vec(),
            })
            .collect()
    };
    let out = Reproduction {
        trajectory: wp(&traj, &times),
        reference: wp(&p.reference, &ref_times),
        verification,
    };
    check_finite(&out)?;
    Ok(out)
}

/// The final check of every answer: a non-finite time, position, velocity
/// or acceleration is an error, never part of an answer. Bounded inputs
/// never produce one (the debug assertion says so in tests).
fn check_finite(r: &Reproduction) -> Result<(), PlanError> {
    for (which, path) in [("trajectory", &r.trajectory), ("reference", &r.reference)] {
        for (i, w) in path.iter().enumerate() {
            let bad = [
                ("time", std::slice::from_ref(&w.t)),
                ("position", &w.position[..]),
                ("velocity", &w.velocity[..]),
                ("acceleration", &w.acceleration[..]),
            ]
            .into_iter()
            .find(|(_, v)| v.iter().any(|x| !x.is_finite()));
            if let Some((field, _)) = bad {
                debug_assert!(false, "non-finite {which} {field} at waypoint {i}");
                return Err(PlanError::NonFinite {
                    what: format!("{which} {field} at waypoint {i}"),
                });
            }
        }
    }
    Ok(())
}

/// The component adjustment of [`Method::Adaptive`] alone (sec. 4.3): the
/// model's GMM with the moved spatial means (Δμ_i = Σ_o a_{o,i} n_o) and the
/// moved component indices. Every other component is bit-identical.
pub fn adjusted_gmm(
    model: &TrainedModel,
    params: &ReproduceParams,
    tuning: &Tuning,
) -> Result<(Gmm, Vec<usize>), PlanError> {
    let p: Prepared = prepare(model, params, tuning)?;
    let out = adaptive::adaptive_best(&p);
    let (moved, dmu) = (out.moved, out.dmu);
    let mut g = model.gmm.clone();
    for &i in &moved {
        let mut m = g.components()[i].mean.clone();
        for d in 0..p.ctx.dim {
            m[d + 1] += dmu[i][d];
        }
        g = g.with_mean(i, m);
    }
    Ok((g, moved))
}
