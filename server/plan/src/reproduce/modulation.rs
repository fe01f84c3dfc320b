//! The dynamical-system modulation peer ([`super::Method::Modulation`]):
//! L. Huber, A. Billard, J.-J. Slotine, "Avoidance of Convex and Concave
//! Obstacles With Convergence Ensured Through Contraction", IEEE RA-L 2019,
//! reference-direction variant, applied to the same GMR reference.
//!
//! The nominal dynamics track the reference, f(x, t) = ṙ(t) + k (r(t) − x),
//! and each obstacle modulates them, ẋ = M(x) f with M = E D E⁻¹:
//! E = [r̂, e₁, (e₂)] holds the reference direction r̂ = (x − x_ref)/|x − x_ref|
//! (x_ref: the obstacle's centre) and an orthonormal basis of the tangent
//! hyperplane ⊥ n (n: outward normal of the grown obstacle),
//! D = diag(1 − 1/Γ, 1 + 1/Γ, …) with Γ = 1 + d/R (d: distance beyond tool
//! and margin, R: the obstacle's bounding radius plus tool and margin), and
//! no modulation where f already points away (n · f ≥ 0, no tail effect).
//! Several obstacles are combined as in the paper: weights
//! w_o = Π_{o'≠o} (Γ_{o'} − 1)/((Γ_o − 1) + (Γ_{o'} − 1)), the speed is the
//! weighted sum of the modulated speeds and the direction the weighted mean
//! of the modulated directions (the paper's κ-space mean, to first order).
//! Integrated by explicit Euler sub-steps between the waypoint times.
use super::scene::Ctx;
use crate::geometry::V3;
use nalgebra::Matrix3;

/// Modulated velocity of the nominal velocity `f` at `x`.
fn modulate(ctx: &Ctx, x: &V3, f: &V3) -> V3 {
    let rho = ctx.r + ctx.planned();
    let mut gammas: Vec<(f64, V3)> = Vec::with_capacity(ctx.scene.len());
    for o in &ctx.scene {
        let (d, n) = o.geom.signed_point(x);
        let scale = o.radius + rho;
        let gamma = (1.0 + (d - rho) / scale).max(1.0 + 1e-9);
        let leaving = n.dot(f) >= 0.0;
        let v = if leaving {
            *f
        } else {
            let rdir = {
                let w = x - o.center;
                if w.norm() > 1e-12 { w.normalize() } else { n }
            };
            let (e1, e2) = tangent_basis(&n, ctx.dim);
            let e = Matrix3::from_columns(&[rdir, e1, e2]);
            let inv = 1.0 / gamma;
            let dm = Matrix3::from_diagonal(&V3::new(
                1.0 - inv,
                1.0 + inv,
                if ctx.dim == 2 { 1.0 } else { 1.0 + inv },
            ));
            match e.try_inverse() {
                Some(ei) => e * dm * ei * f,
                None => *f,
            }
        };
        gammas.push((gamma, v));
    }
    match gammas.len() {
        0 => *f,
        1 => gammas[0].1,
        m => {
            let mut speed = 0.0;
            let mut dir = V3::zeros();
            let mut wsum = 0.0;
            for a in 0..m {
                let ga = gammas[a].0 - 1.0;
                let mut w = 1.0;
                for b in 0..m {
                    if a != b {
                        let gb = gammas[b].0 - 1.0;
                        w *= gb / (ga + gb).max(1e-300);
                    }
                }
                let v = gammas[a].1;
                speed += w * v.norm();
                if v.norm() > 1e-15 {
                    dir += v.normalize() * w;
                }
                wsum += w;
            }
            if wsum <= 0.0 || dir.norm() < 1e-12 {
                return gammas
                    .iter()
                    .min_by(|a, b| a.0.total_cmp(&b.0))
                    .map(|g| g.1)
                    .unwrap_or(*f);
            }
            dir.normalize() * (speed / wsum)
        }
    }
}

/// Orthonormal basis of the plane ⊥ n (2-D: the in-plane normal and z).
fn tangent_basis(n: &V3, dim: usize) -> (V3, V3) {
    if dim == 2 {
        (V3::new(-n.y, n.x, 0.0), V3::z())
    } else {
        let a = if n.x.abs() < 0.9 { V3::x() } else { V3::y() };
        let u = n.cross(&a).normalize();
        (u, n.cross(&u))
    }
}

/// Integrates the modulated DS along the reference at the waypoint times
/// `times`; returns the path (last waypoint pinned to the goal) and the
/// distance from the goal at which the integration ended.
pub(crate) fn modulation_follow(
    ctx: &Ctx,
    reference: &[V3],
    times: &[f64],
    goal: &V3,
) -> (Vec<V3>, f64) {
    let n = reference.len();
    let total = times.last().copied().unwrap_or(1.0).max(1e-9);
    let gain = ctx.tuning.modulation_gain / total;
    let sub = ctx.tuning.apf_substeps.max(1) * 2;
    let mut x = reference[0];
    let mut out = Vec::with_capacity(n);
    out.push(x);
    for j in 0..n - 1 {
        let dt = (times[j + 1] - times[j]).max(1e-12);
        let rdot = (reference[j + 1] - reference[j]) / dt;
        let h = dt / sub as f64;
        for s in 0..sub {
            let a = (s as f64 + 0.5) / sub as f64;
            let r = reference[j] + (reference[j + 1] - reference[j]) * a;
            let f = rdot + (r - x) * gain;
            x += modulate(ctx, &x, &f) * h;
        }
        out.push(x);
    }
    let ge = (x - goal).norm();
    out[n - 1] = *goal;
    (out, ge)
}
