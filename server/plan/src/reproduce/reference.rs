//! The unadjusted reference: the GMR mean (Eq. 5-7) at the phase grid with a
//! new start and goal absorbed near the ends, and the phase responsibilities
//! h_i(s) (Eq. 9) through which the reference depends on the component means.

use super::scene::v3;
use crate::geometry::V3;
use lfd_learn::Gmm;

/// Quintic smoothstep on [0, 1].
pub(crate) fn smooth(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * x * (x * (x * 6.0 - 15.0) + 10.0)
}

/// End-blend weights (w₀, w₁) at phase s: w₀ falls from 1 to 0 over the
/// first `end_blend` of the phase, w₁ rises from 0 to 1 over the last.
pub(crate) fn blend_weights(s: f64, end_blend: f64) -> (f64, f64) {
    let eb = end_blend.max(1e-9);
    (1.0 - smooth(s / eb), smooth((s - (1.0 - eb)) / eb))
}

/// Responsibilities h_i(s) of each component for phase s (Eq. 9 on the time
/// marginal): row j holds the K weights at phase j.
pub(crate) fn phase_responsibilities(gmm: &Gmm, phases: &[f64]) -> Vec<Vec<f64>> {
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
pub(crate) fn reference_path(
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
