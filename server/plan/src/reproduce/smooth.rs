//! The smoothing stage: a trajectory optimisation over the waypoint
//! displacements e_j = x_j − r_j from the reference,
//!
//! minimise Σ_j |e_j|² + λ Σ_j |Δ²e_j|²
//! subject to   n · x_j ≥ h_O(n) + tool + margin + ε  (per obstacle, near points)
//!
//! with e_0 = e_{n−1} = 0 (start and goal exact) and no second difference
//! at the two ends: the ends are simply supported, so the displacement may
//! leave the start (and reach the goal) at a slope. An obstacle next to an
//! end then tilts the path's first (last) chord instead of putting a sharp
//! turn one waypoint after the start, where the robot is already moving;
//! the start and the goal are where an executor (the Sawyer bridge's time
//! parameterisation runs rest to rest) sets off and stops.
//! Δ² is the second difference over the phase grid, so the penalty is the
//! displacement's acceleration at the demonstrated timing; λ = (ℓ (n − 1))⁴
//! for a smoothing length ℓ in phase units, independent of `steps`. The
//! answer is a discrete elastic beam on an elastic foundation: C² in the
//! limit, with the displacement decaying exponentially away from contact.
//!
//! The clearance constraints are linearised as in the Convex Feasible Set
//! algorithm (C. Liu, C.-Y. Lin, M. Tomizuka, "The Convex Feasible Set
//! Algorithm for Real Time Optimization in Motion Planning", SIAM J. Control
//! Optim. 2018): for a convex obstacle O and any unit n, the half-space
//! n · y ≥ h_O(n) + ρ (h_O the support function) lies at distance ≥ ρ from
//! O, so every point satisfying it is clear. n is the outward normal at the
//! point's closest obstacle point (the tightest such half-space, and the
//! current iterate satisfies it when it is clear), or, for points inside
//! the grown obstacle on the wrong side, the obstacle's pass side chosen by
//! the component adjustment (so a thin obstacle is never split). Segments
//! are checked exactly after each solve; a segment that violates gets the
//! half-space of its own closest pair on both end points (the segment is
//! the convex hull of its ends, so it is then clear as a whole). A chord
//! that runs backwards along the reference (Δr̂ · Δx < κ |Δr|) gets that
//! progress constraint, so the answer never reverses where the reference
//! does not. The iteration stops when nothing moves by more than
//! [`Tuning::converged`](super::Tuning::converged) (0.1 mm); every iterate
//! it may stop at has passed the exact swept check.
use super::band::{BAND, BandCholesky};
use super::qp::{Constraint, DualQp};
use super::scene::{Ctx, SceneObstacle};
use crate::geometry::V3;

/// Hessian W + DᵀΛD over the interior waypoints 1..n−2 (band form), with
/// the weight `lambda[j]` on the second difference at waypoint j.
pub(crate) fn hessian(lambda: &[f64]) -> Option<BandCholesky> {
    let n = lambda.len();
    let m = n.saturating_sub(2);
    if m == 0 {
        return None;
    }
    let mut h = vec![[0.0; BAND + 1]; m];
    for row in h.iter_mut() {
        row[0] = 1.0;
    }
    // second-difference rows at the interior waypoints; e_0 = e_{n-1} = 0
    // and no row at the ends (simply supported)
    let mut add_row = |w: f64, terms: &[(isize, f64)]| {
        for &(a, ca) in terms {
            for &(b, cb) in terms {
                if a >= b && a - b <= BAND as isize {
                    h[a as usize][(a - b) as usize] += w * ca * cb;
                }
            }
        }
    };
    let u = |j: usize| j as isize - 1; // grid index -> unknown index
    for j in 1..n - 1 {
        let mut t: Vec<(isize, f64)> = Vec::with_capacity(3);
        for (k, c) in [(j - 1, 1.0), (j, -2.0), (j + 1, 1.0)] {
            if k >= 1 && k <= n - 2 {
                t.push((u(k), c));
            }
        }
        add_row(lambda[j], &t);
    }
    BandCholesky::new(h)
}

/// Weights of the second differences: λ = (ℓ (n − 1))⁴ everywhere, raised
/// to λ (c̄ / c_j)⁴ where the reference moves slower than on average (c_j:
/// its local chord, c̄: the mean chord; at most ×10⁴), so that the
/// displacement is smooth along the path's length as well as in time.
pub(crate) fn smoothing_weights(reference: &[V3], length: f64) -> Vec<f64> {
    let n = reference.len();
    let base = (length * (n.max(2) - 1) as f64).powi(4);
    let chord = |j: usize| (reference[j + 1] - reference[j]).norm();
    let total: f64 = (0..n.saturating_sub(1)).map(chord).sum();
    let mean = total / (n.max(2) - 1) as f64;
    (0..n)
        .map(|j| {
            let a = if j > 0 { chord(j - 1) } else { chord(0) };
            let b = if j + 1 < n { chord(j) } else { a };
            let c = 0.5 * (a + b);
            let r = (mean / c.max(1e-300)).powi(4).clamp(1.0, 1e4);
            base * r
        })
        .collect()
}

/// The half-space a · y ≥ b that keeps `p` clear of `o` by `rho` (see the
/// module docs); `side` is the obstacle's pass direction.
fn half_space(o: &SceneObstacle, p: &V3, rho: f64, side: &V3) -> (V3, f64) {
    let (d, nrm) = o.geom.signed_point(p);
    let a = if d >= rho || (d > 0.0 && nrm.dot(side) >= 0.0) {
        nrm
    } else {
        *side
    };
    (a, o.geom.support_value(&a) + rho)
}

fn segment_half_space(o: &SceneObstacle, p: &V3, q: &V3, rho: f64, side: &V3) -> (V3, f64) {
    let (d, nrm) = o.geom.signed_segment(p, q);
    let a = if nrm.norm() > 0.5 && (d >= rho || (d > 0.0 && nrm.dot(side) >= 0.0)) {
        nrm
    } else {
        *side
    };
    (a, o.geom.support_value(&a) + rho)
}

/// Runs the smoothing stage from `init` (the adjusted GMR path) towards the
/// reference; `sides[o]` is the pass direction of obstacle o, `lambda` the
/// weights of the second differences ([`smoothing_weights`]).
pub(crate) fn smooth_path(
    ctx: &Ctx,
    reference: &[V3],
    init: &[V3],
    sides: &[V3],
    lambda: &[f64],
) -> Vec<V3> {
    let n = reference.len();
    let Some(h) = hessian(lambda) else {
        return reference.to_vec();
    };
    let tu = ctx.tuning;
    let planned = ctx.planned();
    let rho = ctx.r + planned;
    let band = tu.constraint_band;
    let near = |o: &SceneObstacle, p: &V3| {
        o.point_lower_bound(p) - rho < band && o.geom.signed_point(p).0 - rho < band
    };
    let mut x = init.to_vec();
    let mut e = vec![V3::zeros(); n - 2];
    let mut qp = DualQp::new(h);
    let mut cons: Vec<Constraint> = Vec::new();
    // identities of the constraints (kind, obstacle, waypoint) for warm starts
    let mut keys: Vec<u64> = Vec::new();
    let mut active: Vec<u64> = Vec::new();
    let mut warm: Vec<bool> = Vec::new();
    let key = |kind: u64, o: usize, j: usize| (kind << 60) | ((o as u64) << 32) | j as u64;
    let mut segs: Vec<(usize, usize)> = Vec::new();
    let mut chords: Vec<usize> = Vec::new();
    let kappa = tu.progress;
    let mut best: Option<Vec<V3>> = None;
    for _ in 0..tu.max_iterations {
        cons.clear();
        keys.clear();
        for (oi, o) in ctx.scene.iter().enumerate() {
            for j in 1..n - 1 {
                if near(o, &x[j]) || near(o, &reference[j]) {
                    let (a, b) = half_space(o, &x[j], rho, &sides[oi]);
                    cons.push(Constraint {
                        terms: [(j - 1, 1.0), (j - 1, 0.0)],
                        a,
                        beta: b - a.dot(&reference[j]),
                    });
                    keys.push(key(0, oi, j));
                }
            }
        }
        for &(oi, j) in &segs {
            let o = &ctx.scene[oi];
            let (a, b) = segment_half_space(o, &x[j], &x[j + 1], rho, &sides[oi]);
            for k in [j, j + 1] {
                if k >= 1 && k <= n - 2 {
                    cons.push(Constraint {
                        terms: [(k - 1, 1.0), (k - 1, 0.0)],
                        a,
                        beta: b - a.dot(&reference[k]),
                    });
                    keys.push(key(if k == j { 1 } else { 2 }, oi, j));
                }
            }
        }
        for &j in &chords {
            // progress along the reference chord: Δr̂ · Δx ≥ κ |Δr|
            let dr = reference[j + 1] - reference[j];
            let len = dr.norm();
            let a = dr / len;
            let mut terms = [(0, 0.0), (0, 0.0)];
            let mut t = 0;
            if j >= 1 {
                terms[t] = (j - 1, -1.0);
                t += 1;
            }
            if j < n - 2 {
                terms[t] = (j, 1.0);
            }
            cons.push(Constraint {
                terms,
                a,
                beta: (kappa - 1.0) * len,
            });
            keys.push(key(3, 0, j));
        }
        warm.clear();
        warm.extend(keys.iter().map(|k| active.binary_search(k).is_ok()));
        let st = qp.solve(&cons, &warm, &mut e, 1e-12);
        active.clear();
        active.extend(
            keys.iter()
                .zip(&qp.y)
                .filter(|(_, y)| **y > 0.0)
                .map(|(k, _)| *k),
        );
        active.sort_unstable();
        if st.violation > 1e-7 {
            // the linearised constraints contradict each other (obstacles
            // squeezing the path from two sides)
            break;
        }
        let mut delta: f64 = 0.0;
        for j in 1..n - 1 {
            let nx = reference[j] + e[j - 1];
            delta = delta.max((nx - x[j]).norm());
            x[j] = nx;
        }
        // progress: no chord may run backwards along the reference
        let mut clean = true;
        for j in 0..n - 1 {
            let dr = reference[j + 1] - reference[j];
            let len = dr.norm();
            if len > 1e-9 && dr.dot(&(x[j + 1] - x[j])) < (kappa * len - 1e-9) * len {
                clean = false;
                if !chords.contains(&j) {
                    chords.push(j);
                }
            }
        }
        // exact swept check
        for (oi, o) in ctx.scene.iter().enumerate() {
            for j in 0..n - 1 {
                if o.segment_lower_bound(&x[j], &x[j + 1]) - ctx.r >= planned {
                    continue;
                }
                let (d, _) = o.geom.signed_segment(&x[j], &x[j + 1]);
                if d - ctx.r < planned - 0.5 * tu.plan_epsilon {
                    clean = false;
                    if !segs.contains(&(oi, j)) {
                        segs.push((oi, j));
                    }
                }
            }
        }
        if clean {
            best = Some(x.clone());
            if delta < tu.converged {
                break;
            }
        }
    }
    // the last iterate that passed every check; else the last one (the
    // verification then says what is wrong)
    best.unwrap_or(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_hessian_is_positive_definite_and_smooths() {
        // a unit load in the middle of the beam decays away from it
        let n = 101;
        let h = hessian(&vec![1e3; n]).unwrap();
        let mut b = vec![0.0; n - 2];
        b[49] = 1.0;
        h.solve(&mut b);
        assert!(b[49] > 0.0);
        assert!(b[0].abs() < 1e-3 * b[49]);
        assert!(b[98].abs() < 1e-3 * b[49]);
        assert!(hessian(&[1.0, 1.0]).is_none());
    }
}
