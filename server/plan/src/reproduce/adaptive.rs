//! The adaptive method ([`super::Method::Adaptive`]): the paper's component
//! adjustment (sec. 4.3) gives the pass side of every obstacle and a smooth
//! backbone (GMR of the adjusted GMM), and the smoothing stage
//! ([`super::smooth`]) turns it into the closest C² path that keeps the
//! swept clearance.
//!
//! Adjustment, one closed-form push per obstacle (or group of close
//! obstacles passed on one side):
//! 1. the affected components are those whose ellipse (Eq. 22-23) comes
//!    within d_th of the obstacle grown by the tool (exact distances);
//! 2. the pass direction n_o, among the directions across the path at its
//!    deepest point, is the one with the least squared lift
//!    Σ_j t_j(n)², t_j(n) = max(0, h_O(n) + ρ − n · r_j) over the reference
//!    points inside the grown obstacle (h_O the support function);
//! 3. GMR is linear in the spatial means (Eq. 6: ∂x̂(s)/∂μ_s,i = h_i(s)), so
//!    moving the means by a_i n_o moves the reference by D(s) n_o,
//!    D(s) = Σ_i h_i(s) a_i. The modified APF's default law picks a by least
//!    squares against the lifts t_j, regularised by each component's
//!    stiffness 1/σ_i² along n_o (σ_i² = n_oᵀ Σ_ss,i n_o: where the
//!    demonstrations varied a component moves freely), then scales it so
//!    that D reaches every lift.
use super::answer::Verification;
use super::reference::blend_weights;
use super::scene::{Ctx, Prepared, SceneObstacle};
use super::smooth::{smooth_path, smoothing_weights};
use super::verify::{extent, verify};
use crate::geometry::V3;

/// The result of the adaptive method.
pub(crate) struct AdaptiveOutcome {
    /// The answer.
    pub(crate) path: Vec<V3>,
    /// Moved components.
    pub(crate) moved: Vec<usize>,
    /// Mean shift Δμ_i of every component.
    pub(crate) dmu: Vec<V3>,
    /// The answer's verification (with no goal error and no adjusted
    /// components filled in), when the method had to verify it to choose it.
    pub(crate) verification: Option<Verification>,
}

/// Runs the method with each obstacle on its own side; if the result fails
/// verification, again with close obstacles passed on one side (narrow
/// passages), keeping the better of the two (success first, then the least
/// deviation beyond the skill's extent, then clearance).
/// Each runs the smoothing at [`Tuning::smoothing_length`] first and, while
/// the answer fails verification, at the shorter lengths of
/// [`smoothing_ladder`]: a long smoothing length gives the gentlest detour,
/// a shorter one fits a narrow gap the long one cannot.
///
/// [`Tuning::smoothing_length`]: super::Tuning::smoothing_length
pub(crate) fn adaptive_best(p: &Prepared) -> AdaptiveOutcome {
    let (ctx, reference, start, goal) = (&p.ctx, &p.reference, &p.start, &p.goal);
    // success first, then the least deviation beyond the skill's extent,
    // then clearance: a failed answer shows the obstacle that blocks the
    // skill, not a detour around the whole scene
    let size = extent(reference).max(1e-12);
    let score = |v: &Verification| {
        let beyond = (v.max_deviation / size - 1.0).max(0.0);
        (v.success, -beyond, v.min_clearance)
    };
    let check = |mut o: AdaptiveOutcome| {
        let v = verify(ctx, &o.path, reference, start, goal, 0.0, vec![]);
        let s = score(&v);
        o.verification = Some(v);
        (s, o)
    };
    // a start or goal inside a grown obstacle fails every answer: no retry
    // can mend it, so the first answer is the one shown
    let hopeless = ctx
        .scene
        .iter()
        .any(|o| ctx.inside_grown(o, start).is_some() || ctx.inside_grown(o, goal).is_some());
    let ladder = smoothing_ladder(ctx.tuning);
    let ladder = if hopeless { &ladder[..1] } else { &ladder[..] };
    let run = |grouping: bool| {
        let adjusted = adjust(p, grouping);
        let first = smooth_adjusted(p, &adjusted, ladder[0]);
        if adjusted.untouched {
            return ((true, 0.0, f64::INFINITY), first);
        }
        let mut best = check(first);
        for &length in &ladder[1..] {
            if best.0.0 {
                break;
            }
            let out = check(smooth_adjusted(p, &adjusted, length));
            if out.0 > best.0 {
                best = out;
            }
        }
        best
    };
    let (v1, first) = run(false);
    if ctx.scene.len() < 2 || v1.0 || hopeless {
        return first;
    }
    let (v2, second) = run(true);
    if v2 > v1 { second } else { first }
}

/// Smoothing lengths tried in turn: ℓ, then ℓ (1 − k/4) for k = 1 ..=
/// [`Tuning::smoothing_retries`](super::Tuning::smoothing_retries) (never
/// below a quarter of ℓ).
pub(crate) fn smoothing_ladder(tu: &super::Tuning) -> Vec<f64> {
    let ell = tu.smoothing_length;
    (0..=tu.smoothing_retries.min(3))
        .map(|k| ell * (1.0 - 0.25 * k as f64))
        .collect()
}

/// Groups of obstacles passed on one side: with `grouping`, obstacles whose
/// gap is narrower than 2.5 (tool radius + planned clearance) share a group.
fn groups(ctx: &Ctx, grouping: bool) -> Vec<usize> {
    let no = ctx.scene.len();
    let mut group: Vec<usize> = (0..no).collect();
    if !grouping {
        return group;
    }
    let close = 2.5 * (ctx.r + ctx.planned());
    for a in 0..no {
        for b in a + 1..no {
            let (sa, sb) = (&ctx.scene[a], &ctx.scene[b]);
            if (sa.center - sb.center).norm() - sa.radius - sb.radius < close
                && sa.geom.signed_distance_to(&sb.geom) < close
            {
                let (ga, gb) = (group[a], group[b]);
                for g in group.iter_mut() {
                    if *g == gb {
                        *g = ga;
                    }
                }
            }
        }
    }
    group
}

/// Lift along `n` that point `x` needs to clear the grown obstacle's
/// support plane (0 when the point is clear of the grown obstacle).
fn lift(o: &SceneObstacle, x: &V3, n: &V3, rho: f64, clear: bool) -> f64 {
    if clear {
        0.0
    } else {
        (o.geom.support_value(n) + rho - n.dot(x)).max(0.0)
    }
}

/// The component adjustment's result: the backbone (reference moved by the
/// adjusted components), each obstacle's pass side, the moved components.
struct Adjusted {
    backbone: Vec<V3>,
    sides: Vec<V3>,
    moved: Vec<usize>,
    dmu: Vec<V3>,
    /// No obstacle (or too few waypoints): the answer is the reference.
    untouched: bool,
}

/// The smoothing stage on an adjustment, at smoothing length `length`.
fn smooth_adjusted(p: &Prepared, adj: &Adjusted, length: f64) -> AdaptiveOutcome {
    let path = if adj.untouched {
        p.reference.clone()
    } else {
        let lambda = smoothing_weights(&p.reference, length);
        smooth_path(&p.ctx, &p.reference, &adj.backbone, &adj.sides, &lambda)
    };
    AdaptiveOutcome {
        path,
        moved: adj.moved.clone(),
        dmu: adj.dmu.clone(),
        verification: None,
    }
}

/// The component adjustment with or without grouping (see the module docs).
fn adjust(p: &Prepared, grouping: bool) -> Adjusted {
    let ctx = &p.ctx;
    let reference = &p.reference[..];
    let (h, ell, comps) = (&p.h, &p.ellipses, p.components);
    let n = reference.len();
    let k = comps.len();
    let no = ctx.scene.len();
    let tu = ctx.tuning;
    let rho = ctx.r + ctx.planned();
    if no == 0 || n < 3 {
        return Adjusted {
            backbone: reference.to_vec(),
            sides: vec![],
            moved: vec![],
            dmu: vec![V3::zeros(); k],
            untouched: true,
        };
    }
    // which reference points violate which obstacle
    let inside: Vec<Vec<bool>> = ctx
        .scene
        .iter()
        .map(|o| {
            reference
                .iter()
                .map(|x| o.point_lower_bound(x) < rho && o.geom.signed_point(x).0 < rho)
                .collect()
        })
        .collect();
    // pass side per group: least squared lift over the group's violating points
    let group = groups(ctx, grouping);
    let mut sides: Vec<V3> = vec![V3::zeros(); no];
    for g in 0..no {
        let members: Vec<usize> = (0..no).filter(|&o| group[o] == g).collect();
        if members.is_empty() {
            continue;
        }
        // deepest violating point of the group: its tangent spans the candidates
        let mut deepest: Option<(usize, f64)> = None;
        for &o in &members {
            for j in 0..n {
                if inside[o][j] {
                    let d = ctx.scene[o].geom.signed_point(&reference[j]).0;
                    if deepest.is_none_or(|(_, dd)| d < dd) {
                        deepest = Some((j, d));
                    }
                }
            }
        }
        let Some((jd, _)) = deepest else {
            // no violation: the side is the outward normal at the closest point
            for &o in &members {
                let j = (0..n)
                    .min_by(|&a, &b| {
                        let da = ctx.scene[o].geom.signed_point(&reference[a]).0;
                        let db = ctx.scene[o].geom.signed_point(&reference[b]).0;
                        da.total_cmp(&db)
                    })
                    .unwrap_or(0);
                sides[o] = ctx.scene[o].geom.signed_point(&reference[j]).1;
            }
            continue;
        };
        let tangent = {
            let a = jd.saturating_sub(1);
            let b = (jd + 1).min(n - 1);
            let t = reference[b] - reference[a];
            if t.norm() > 1e-12 {
                t.normalize()
            } else {
                V3::x()
            }
        };
        let mut best: Option<(f64, V3)> = None;
        for d in candidates(ctx, &tangent) {
            let cost: f64 = (0..n)
                .map(|j| {
                    members
                        .iter()
                        .map(|&o| lift(&ctx.scene[o], &reference[j], &d, rho, !inside[o][j]))
                        .fold(0.0, f64::max)
                        .powi(2)
                })
                .sum();
            if best.is_none_or(|(c, _)| cost < c) {
                best = Some((cost, d));
            }
        }
        let side = best.map(|b| b.1).unwrap_or(V3::x());
        for &o in &members {
            sides[o] = side;
        }
    }
    // one closed-form push per obstacle
    let dim = ctx.dim;
    let mut dmu = vec![V3::zeros(); k];
    let mut moved = vec![false; k];
    let mut field = vec![0.0; n];
    let mut backbone = reference.to_vec();
    let eb = tu.end_blend;
    for (oi, o) in ctx.scene.iter().enumerate() {
        let side = sides[oi];
        let t: Vec<f64> = (0..n)
            .map(|j| lift(o, &reference[j], &side, rho, !inside[oi][j]))
            .collect();
        let tmax = t.iter().copied().fold(0.0, f64::max);
        if tmax <= 0.0 {
            continue;
        }
        // candidates: affected by the ellipse test, or carrying the violation
        let tsum: f64 = t.iter().sum();
        let cand: Vec<usize> = (0..k)
            .filter(|&i| {
                o.geom.signed_ellipse(o.obstacle, &ell[i]) - ctx.r <= tu.d_th
                    || (0..n).map(|j| t[j] * h.row(j)[i]).sum::<f64>() / tsum > 0.05
            })
            .collect();
        let m = cand.len();
        if m == 0 {
            continue;
        }
        let mut ata = nalgebra::DMatrix::<f64>::zeros(m, m);
        let mut atb = nalgebra::DVector::<f64>::zeros(m);
        for j in 0..n {
            if t[j] <= 0.0 {
                continue;
            }
            let hj = h.row(j);
            for (u, &iu) in cand.iter().enumerate() {
                atb[u] += hj[iu] * t[j];
                for (v, &iv) in cand.iter().enumerate() {
                    ata[(u, v)] += hj[iu] * hj[iv];
                }
            }
        }
        let s2: Vec<f64> = cand
            .iter()
            .map(|&i| {
                let c = &comps[i].covariance;
                let mut q = 0.0;
                for a in 0..dim {
                    for b in 0..dim {
                        q += side[a] * c[(a + 1, b + 1)] * side[b];
                    }
                }
                q.max(1e-12)
            })
            .collect();
        let s2max = s2.iter().copied().fold(0.0, f64::max);
        let tr = (0..m).map(|u| ata[(u, u)]).sum::<f64>().max(1e-12);
        let lambda = tu.stiffness * tr / m as f64;
        for u in 0..m {
            ata[(u, u)] += lambda * s2max / s2[u];
        }
        let Some(sol) = ata.cholesky().map(|c| c.solve(&atb)) else {
            continue;
        };
        let mut a = vec![0.0; k];
        for (u, &i) in cand.iter().enumerate() {
            a[i] = sol[u].clamp(0.0, 2.0 * tmax);
        }
        for j in 0..n {
            field[j] = h.row(j).iter().zip(&a).map(|(h, a)| h * a).sum();
        }
        // scale so that the moved reference reaches every lift
        let raise = (0..n)
            .filter(|&j| t[j] > 0.0)
            .map(|j| t[j] / field[j].max(1e-9))
            .fold(1.0, f64::max)
            .min(tu.max_raise);
        for i in 0..k {
            if a[i] != 0.0 {
                a[i] *= raise;
                dmu[i] += side * a[i];
                moved[i] = true;
            }
        }
        let (d0, d1) = (field[0] * raise, field[n - 1] * raise);
        for j in 1..n - 1 {
            let (w0, w1) = blend_weights(p.phases[j], eb);
            backbone[j] += side * (field[j] * raise - w0 * d0 - w1 * d1);
        }
    }
    Adjusted {
        backbone,
        sides,
        moved: (0..k).filter(|&i| moved[i]).collect(),
        dmu,
        untouched: false,
    }
}

/// Candidate pass directions across the tangent `t`: in 2-D both normals,
/// each also tilted by ±30° towards the tangent; in 3-D twelve directions
/// around it.
fn candidates(ctx: &Ctx, t: &V3) -> Vec<V3> {
    let mut out = vec![];
    for a in ctx.across(t) {
        if ctx.dim == 2 {
            for ang in [-30.0f64, 0.0, 30.0] {
                let r = ang.to_radians();
                out.push((a * r.cos() + t * r.sin()).normalize());
            }
        } else {
            out.push(a);
        }
    }
    out
}
