//! Baselines the adaptive method is compared with: Khatib's classic APF on
//! the tool point (Eq. 14-21) and the paper's Eq. 27 taken literally (one
//! push of each affected component, then the classic follower).

use super::reference::reference_path;
use super::scene::{Ctx, Prepared};
use crate::geometry::V3;
use lfd_learn::Gmm;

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

/// Displacement of the following step (Eq. 28 with a short-range repulsion: a point at clearance c is lifted towards c₀): (c₀ − c)·f(c) with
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
pub(crate) fn apf_follow(ctx: &Ctx, reference: &[V3], start: &V3, goal: &V3) -> (Vec<V3>, f64) {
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
            for o in &ctx.scene {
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

/// [`super::Method::PaperEq27`]: each affected component mean is pushed once
/// by the negative gradient of Eq. 27 (see `Method`), GMR is recomputed from
/// the moved means and the classic follower tracks it. Returns the path, the
/// moved components and the follower's goal error.
pub(crate) fn paper_eq27(p: &Prepared, gmm0: &Gmm) -> (Vec<V3>, Vec<usize>, f64) {
    let ctx = &p.ctx;
    let tuning = ctx.tuning;
    let mut gmm = gmm0.clone();
    let mut adjusted = vec![];
    for (i, (c, e)) in p.components.iter().zip(&p.ellipses).enumerate() {
        let mut push = V3::zeros();
        for o in &ctx.scene {
            let d = o.geom.signed_ellipse(o.obstacle, e) - ctx.r;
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
            for k in 0..ctx.dim {
                m[k + 1] += push[k];
            }
            gmm = gmm.with_mean(i, m);
            adjusted.push(i);
        }
    }
    let (r2, _) = reference_path(&gmm, &p.phases, &p.start, &p.goal, tuning);
    let (t, ge) = apf_follow(ctx, &r2, &p.start, &p.goal);
    (t, adjusted, ge)
}

#[cfg(test)]
mod tests {
    use super::{classic_attraction, classic_repulsion, follow_displacement};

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
}
