//! The adaptive method ([`super::Method::Adaptive`]): component adjustment
//! (sec. 4.3) with the modified APF's default law, localisation, the
//! following step (Eq. 28) and the final guard.

use super::reference::smooth;
use super::scene::{Ctx, Prepared, SceneObstacle};
use super::verify::verify;
use crate::geometry::V3;

/// Runs [`adaptive`] with each obstacle on its own side first; if that path
/// fails verification, again with close obstacles grouped onto one side
/// (narrow passages whose fields would push against each other), keeping
/// the better of the two (success first, then clearance).
pub(crate) fn adaptive_best(p: &Prepared) -> (Vec<V3>, Vec<usize>, Vec<V3>) {
    let (ctx, reference, start, goal) = (&p.ctx, &p.reference, &p.start, &p.goal);
    let first = adaptive(p, false);
    let v1 = verify(ctx, &first.0, reference, start, goal, 0.0, vec![]);
    if v1.success || ctx.scene.len() < 2 {
        return first;
    }
    let second = adaptive(p, true);
    let v2 = verify(ctx, &second.0, reference, start, goal, 0.0, vec![]);
    if (v2.success, v2.min_clearance) > (v1.success, v1.min_clearance) {
        second
    } else {
        first
    }
}

/// Adaptive method (see [`super::Method::Adaptive`]). Returns the path and the
/// moved components.
///
/// Each violated obstacle o owns a push a_{o,i} ≥ 0 of the affected
/// components along its direction n_o; the mean shift of component i is
/// Δμ_i = Σ_o a_{o,i} n_o, and the recomputed GMR reference moves by
/// D_o(s) = Σ_i h_i(s) a_{o,i} along n_o (Eq. 6 is linear in μ_s). The
/// change is localised by a weight that follows the obstacle's profile:
/// t_{o,j} is the shift along n_o that reference point j needs to clear o
/// (0 where it is clear), p_{o,j} = t_{o,j} / max_j t_{o,j}, widened by a
/// smoothstep envelope over [`super::Tuning::fade_length`] of arc length. The path
/// is x_j = r_j + Σ_o p_{o,j} D_o(s_j) n_o, so it equals the unadjusted
/// reference away from the obstacles; the push is iterated until every point
/// clears (the worst point of each obstacle is lifted per iteration).
fn adaptive(p: &Prepared, grouping: bool) -> (Vec<V3>, Vec<usize>, Vec<V3>) {
    let (ctx, reference, h, ell, comps) =
        (&p.ctx, &p.reference[..], &p.h, &p.ellipses, p.components);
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
        for o in &ctx.scene {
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
            for o in &ctx.scene {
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
            for o in &ctx.scene {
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
