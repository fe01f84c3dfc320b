//! The unadjusted reference: the GMR mean (Eq. 5-7) at the phase grid with a
//! new start and goal absorbed near the ends, and the phase responsibilities
//! h_i(s) (Eq. 9) through which the reference depends on the component means.

use super::request::Tuning;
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

/// Responsibilities h_i(s_j) of the components at the phases of a grid
/// (Eq. 9 on the time marginal), one row of K weights per phase, in one
/// buffer.
pub(crate) struct Responsibilities {
    k: usize,
    h: Vec<f64>,
}

impl Responsibilities {
    /// The K weights at phase j (they sum to 1).
    pub(crate) fn row(&self, j: usize) -> &[f64] {
        &self.h[j * self.k..(j + 1) * self.k]
    }
}

/// Responsibilities h_i(s) of each component for phase s (Eq. 9 on the time
/// marginal): row j holds the K weights at phase j.
pub(crate) fn phase_responsibilities(gmm: &Gmm, phases: &[f64]) -> Responsibilities {
    let comps = gmm.components();
    let k = comps.len();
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
    let mut h = vec![0.0; phases.len() * k];
    for (&s, row) in phases.iter().zip(h.chunks_exact_mut(k.max(1))) {
        for (l, &(lw, m, v)) in row.iter_mut().zip(&pre) {
            *l = lw - 0.5 * (s - m) * (s - m) / v;
        }
        let mx = row.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        for x in row.iter_mut() {
            *x = (*x - mx).exp();
        }
        let z: f64 = row.iter().sum();
        for x in row.iter_mut() {
            *x /= z;
        }
    }
    Responsibilities { k, h }
}

/// Largest vertex turn and total turning (radians) of the chords
/// x̂_{j+1} − x̂_j + d (w_{j+1} − w_j) for j in `range`: the turns of the GMR
/// mean with the offset `d` blended in by the weights `w` (or of the mean
/// alone when `d` is zero).
fn window_turn(raw: &[V3], w: &[f64], d: &V3, range: std::ops::Range<usize>) -> (f64, f64) {
    let chord = |j: usize| raw[j + 1] - raw[j] + d * (w[j + 1] - w[j]);
    let (mut worst, mut total) = (0.0f64, 0.0);
    let mut prev: Option<V3> = None;
    for j in range {
        let c = chord(j);
        let len = c.norm();
        if len < 1e-12 {
            continue;
        }
        if let Some(p) = prev {
            let turn = (p.dot(&c) / (p.norm() * len)).clamp(-1.0, 1.0).acos();
            worst = worst.max(turn);
            total += turn;
        }
        prev = Some(c);
    }
    (worst, total)
}

/// The shortest blend window in [`Tuning::end_blend`, `Tuning::max_end_blend`]
/// (widened by half each time) whose reference turns at most
/// `Tuning::blend_turn_slack` more at any vertex, and at most
/// `Tuning::blend_total_turn_slack` more in all, than the GMR mean in the same
/// window; if none does, the one that exceeds them least. A far goal absorbed over a short
/// window would hook the reference (and every answer that follows it) near
/// the goal; a longer window spreads the offset where the mean moves enough
/// to carry it.
fn end_window(raw: &[V3], phases: &[f64], d: &V3, at_goal: bool, tuning: &Tuning) -> f64 {
    let base = tuning.end_blend.max(1e-9);
    if d.norm() == 0.0 {
        return base;
    }
    let n = raw.len();
    let top = tuning.max_end_blend.max(base);
    let mut best = (f64::INFINITY, base);
    let mut eb = base;
    loop {
        let w: Vec<f64> = phases
            .iter()
            .map(|&s| {
                if at_goal {
                    smooth((s - (1.0 - eb)) / eb)
                } else {
                    1.0 - smooth(s / eb)
                }
            })
            .collect();
        let range = if at_goal {
            let first = phases.iter().position(|&s| s >= 1.0 - eb).unwrap_or(0);
            first.saturating_sub(1)..n - 1
        } else {
            let last = phases.iter().rposition(|&s| s <= eb).unwrap_or(n - 1);
            0..(last + 1).min(n - 1)
        };
        let turn = window_turn(raw, &w, d, range.clone());
        let own = window_turn(raw, &w, &V3::zeros(), range);
        if turn.0 <= own.0 + tuning.blend_turn_slack
            && turn.1 <= own.1 + tuning.blend_total_turn_slack
        {
            return eb;
        }
        let excess = (turn.0 - own.0).max(0.0) + (turn.1 - own.1).max(0.0);
        if excess < best.0 {
            best = (excess, eb);
        }
        if eb >= top {
            return best.1;
        }
        eb = (eb * 1.5).min(top);
    }
}

/// GMR mean at the phases, with start/goal offsets absorbed near the ends
/// over windows chosen by [`end_window`].
pub(crate) fn reference_path(
    gmm: &Gmm,
    phases: &[f64],
    start: &V3,
    goal: &V3,
    tuning: &Tuning,
) -> (Vec<V3>, Vec<V3>) {
    let (mut means, mut covs) = (Vec::new(), Vec::new());
    gmm.regress_phase_into(phases, &mut means, &mut covs);
    let q = gmm.dim() - 1;
    let raw: Vec<V3> = means.chunks_exact(q).map(v3).collect();
    let n = raw.len();
    let ds = start - raw[0];
    let dg = goal - raw[n - 1];
    // the fractions of the phase over which each offset is absorbed
    let eb_start = end_window(&raw, phases, &ds, false, tuning);
    let eb_goal = end_window(&raw, phases, &dg, true, tuning);
    let mut r: Vec<V3> = phases
        .iter()
        .zip(&raw)
        .map(|(&s, x)| {
            x + ds * (1.0 - smooth(s / eb_start)) + dg * smooth((s - (1.0 - eb_goal)) / eb_goal)
        })
        .collect();
    r[0] = *start;
    r[n - 1] = *goal;
    (r, raw)
}

#[cfg(test)]
mod tests {
    use super::{end_window, smooth, window_turn};
    use crate::geometry::V3;
    use crate::reproduce::Tuning;

    /// A demonstrated mean along x that slows into its goal, at `n` phases.
    fn line(n: usize) -> (Vec<f64>, Vec<V3>) {
        let phases: Vec<f64> = (0..n).map(|j| j as f64 / (n - 1) as f64).collect();
        let raw = phases
            .iter()
            .map(|&s| V3::new(0.1 * smooth(s), 0.0, 0.0))
            .collect();
        (phases, raw)
    }

    fn blended_turn(raw: &[V3], phases: &[f64], d: &V3, eb: f64) -> f64 {
        let w: Vec<f64> = phases
            .iter()
            .map(|&s| smooth((s - (1.0 - eb)) / eb))
            .collect();
        window_turn(raw, &w, d, 0..raw.len() - 1).0
    }

    /// Rows of the flat buffer against the learning crate's GMR weights
    /// (its own implementation of Eq. 9 on the phase marginal).
    #[test]
    fn the_responsibilities_are_the_gmr_weights_row_by_row() {
        use lfd_learn::{Component, Gmm};
        use nalgebra::{DMatrix, DVector};
        let comps = (0..5)
            .map(|i| {
                let f = i as f64;
                Component {
                    weight: 0.1 + 0.05 * f,
                    mean: DVector::from_vec(vec![0.2 * f, 0.01 * f, -0.02 * f]),
                    covariance: DMatrix::from_diagonal(&DVector::from_vec(vec![
                        0.004 + 0.002 * f,
                        1e-4,
                        2e-4,
                    ])),
                }
            })
            .collect();
        let gmm = Gmm::new(comps).unwrap();
        let phases: Vec<f64> = (0..37).map(|j| j as f64 / 36.0).collect();
        let h = super::phase_responsibilities(&gmm, &phases);
        let want = gmm.phase_responsibilities(&phases);
        for (j, w) in want.iter().enumerate() {
            let row = h.row(j);
            assert_eq!(row.len(), 5);
            assert!((row.iter().sum::<f64>() - 1.0).abs() < 1e-12, "row {j}");
            for (a, b) in row.iter().zip(w) {
                assert!((a - b).abs() < 1e-12, "phase {j}: {row:?} vs {w:?}");
            }
        }
    }

    #[test]
    fn a_near_goal_keeps_the_shortest_window() {
        let (phases, raw) = line(200);
        let tu = Tuning::default();
        let eb = end_window(&raw, &phases, &V3::new(0.0, 1e-4, 0.0), true, &tu);
        assert_eq!(eb, tu.end_blend);
        assert_eq!(
            end_window(&raw, &phases, &V3::zeros(), false, &tu),
            tu.end_blend
        );
    }

    #[test]
    fn a_far_goal_is_absorbed_over_a_longer_window_without_a_hook() {
        let (phases, raw) = line(200);
        let tu = Tuning::default();
        for d in [
            V3::new(0.0, 0.04, 0.0),
            V3::new(-0.03, 0.03, 0.0),
            V3::new(-0.04, 0.0, 0.0),
        ] {
            let short = blended_turn(&raw, &phases, &d, tu.end_blend);
            let eb = end_window(&raw, &phases, &d, true, &tu);
            let long = blended_turn(&raw, &phases, &d, eb);
            assert!(eb > tu.end_blend, "{d:?}: window {eb}");
            assert!(
                long < short,
                "{d:?}: turn {long} with {eb}, {short} with the shortest"
            );
            assert!(
                long < std::f64::consts::FRAC_PI_2,
                "{d:?}: a reversal ({long} rad)"
            );
        }
    }

    #[test]
    fn the_start_window_mirrors_the_goal_window() {
        let (phases, raw) = line(200);
        let tu = Tuning::default();
        let mirrored: Vec<V3> = raw
            .iter()
            .rev()
            .map(|p| V3::new(0.1 - p.x, 0.0, 0.0))
            .collect();
        let d = V3::new(0.0, 0.03, 0.0);
        let at_goal = end_window(&raw, &phases, &d, true, &tu);
        let at_start = end_window(&mirrored, &phases, &d, false, &tu);
        assert!(
            (at_goal - at_start).abs() < 1e-12,
            "{at_goal} against {at_start}"
        );
    }
}
