//! The time law of an answer: waypoints keep the demonstrated timing
//! t = s · T wherever the path is the reference's length, and time is
//! stretched locally where the detour is longer, so the speed along the
//! path stays the demonstrated one. Velocities and accelerations per
//! waypoint come from the C² cubic spline through (t_j, x_j).
use crate::geometry::V3;

/// Smooth maximum of 1 and q: 1 + u² / (u + δ) for u = q − 1 > 0, else 1.
/// Continuously differentiable (slope 0 at q = 1), never below 1 and never
/// below q − δ: a path shorter than the reference never runs faster than
/// demonstrated, a longer one keeps the demonstrated speed along it.
fn stretch(q: f64, delta: f64) -> f64 {
    let u = q - 1.0;
    if u > 0.0 {
        1.0 + u * u / (u + delta)
    } else {
        1.0
    }
}

/// Time stamps of `path` given the `reference` at the phases and the
/// demonstrated `duration`: dt_j = T Δs_j · σ(|Δx_j| / |Δr_j|), σ a smooth
/// max(1, ·) (see `stretch`). Equal to s · T where the path is the reference.
pub(crate) fn time_stamps(
    path: &[V3],
    reference: &[V3],
    phases: &[f64],
    duration: f64,
) -> Vec<f64> {
    let n = path.len();
    let mut t = Vec::with_capacity(n);
    t.push(0.0);
    // a floor on the chord lengths (a tenth of the mean reference chord)
    // keeps the ratio finite where the reference rests
    let total: f64 = reference.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
    let floor = 0.1 * total / (n.max(2) - 1) as f64;
    let eps2 = (floor * floor).max(1e-18);
    for j in 0..n.saturating_sub(1) {
        let lx = ((path[j + 1] - path[j]).norm_squared() + eps2).sqrt();
        let lr = ((reference[j + 1] - reference[j]).norm_squared() + eps2).sqrt();
        let q = lx / lr;
        let s = stretch(q, 0.02);
        let dt = duration * (phases[j + 1] - phases[j]) * s;
        t.push(t[j] + dt);
    }
    t
}

/// Velocities and accelerations at the knots of the C² cubic spline through
/// (t_j, x_j), with end velocities from second-order one-sided differences.
pub(crate) fn spline_derivatives(t: &[f64], x: &[V3]) -> (Vec<V3>, Vec<V3>) {
    let n = x.len();
    if n < 3 {
        let v = if n == 2 && t[1] > t[0] {
            (x[1] - x[0]) / (t[1] - t[0])
        } else {
            V3::zeros()
        };
        return (vec![v; n], vec![V3::zeros(); n]);
    }
    let hs: Vec<f64> = (0..n - 1).map(|j| t[j + 1] - t[j]).collect();
    let one_sided = |a: usize, b: usize, c: usize, h1: f64, h2: f64, sign: f64| -> V3 {
        // derivative at a from a, b, c with spacings h1 (a-b), h2 (b-c)
        let w = h1 + h2;
        let ca = -(2.0 * h1 + h2) / (h1 * w);
        let cb = w / (h1 * h2);
        let cc = -h1 / (h2 * w);
        (x[a] * ca + x[b] * cb + x[c] * cc) * sign
    };
    let v0 = one_sided(0, 1, 2, hs[0], hs[1], 1.0);
    let vn = one_sided(n - 1, n - 2, n - 3, hs[n - 2], hs[n - 3], -1.0);
    // clamped spline: solve for the second derivatives M_j (tridiagonal)
    let mut a = vec![0.0; n];
    let mut b = vec![0.0; n];
    let mut c = vec![0.0; n];
    let mut d = vec![V3::zeros(); n];
    b[0] = 2.0 * hs[0];
    c[0] = hs[0];
    d[0] = ((x[1] - x[0]) / hs[0] - v0) * 6.0;
    for j in 1..n - 1 {
        a[j] = hs[j - 1];
        b[j] = 2.0 * (hs[j - 1] + hs[j]);
        c[j] = hs[j];
        d[j] = ((x[j + 1] - x[j]) / hs[j] - (x[j] - x[j - 1]) / hs[j - 1]) * 6.0;
    }
    a[n - 1] = hs[n - 2];
    b[n - 1] = 2.0 * hs[n - 2];
    d[n - 1] = (vn - (x[n - 1] - x[n - 2]) / hs[n - 2]) * 6.0;
    // Thomas algorithm
    for j in 1..n {
        let w = a[j] / b[j - 1];
        b[j] -= w * c[j - 1];
        let dj = d[j - 1] * w;
        d[j] -= dj;
    }
    let mut m = vec![V3::zeros(); n];
    m[n - 1] = d[n - 1] / b[n - 1];
    for j in (0..n - 1).rev() {
        m[j] = (d[j] - m[j + 1] * c[j]) / b[j];
    }
    let mut v = Vec::with_capacity(n);
    for j in 0..n - 1 {
        v.push((x[j + 1] - x[j]) / hs[j] - (m[j] * 2.0 + m[j + 1]) * (hs[j] / 6.0));
    }
    v.push((x[n - 1] - x[n - 2]) / hs[n - 2] + (m[n - 2] + m[n - 1] * 2.0) * (hs[n - 2] / 6.0));
    (v, m)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_spline_is_exact_on_a_cubic() {
        // x(t) = t³ − t on uneven knots: a cubic is reproduced exactly up to
        // the end-derivative estimates, so interior values are close
        let t: Vec<f64> = (0..40).map(|i| (i as f64 * 0.05).powf(1.1)).collect();
        let x: Vec<V3> = t
            .iter()
            .map(|&s| V3::new(s * s * s - s, 2.0 * s, 0.0))
            .collect();
        let (v, a) = spline_derivatives(&t, &x);
        for j in 5..35 {
            let s = t[j];
            assert!((v[j].x - (3.0 * s * s - 1.0)).abs() < 1e-3, "v {j}");
            assert!(
                (a[j].x - 6.0 * s).abs() < 2e-2,
                "a {j}: {} vs {}",
                a[j].x,
                6.0 * s
            );
            assert!((v[j].y - 2.0).abs() < 1e-9);
        }
    }

    #[test]
    fn unchanged_paths_keep_the_demonstrated_timing() {
        let r: Vec<V3> = (0..11)
            .map(|i| V3::new(i as f64 * 0.01, 0.0, 0.0))
            .collect();
        let s: Vec<f64> = (0..11).map(|i| i as f64 / 10.0).collect();
        let t = time_stamps(&r, &r, &s, 3.0);
        for (a, b) in t.iter().zip(&s) {
            assert!((a - 3.0 * b).abs() < 1e-12);
        }
        // a longer path takes longer, only where it is longer
        let mut x = r.clone();
        x[5].y = 0.01;
        let t2 = time_stamps(&x, &r, &s, 3.0);
        assert!(t2[10] > 3.0);
        assert!((t2[4] - t[4]).abs() < 1e-12);
        assert!(t2.windows(2).all(|w| w[1] > w[0]));
        // a shorter path (a corner of the reference cut) never runs faster
        // than demonstrated: each step keeps at least its demonstrated time
        let bent: Vec<V3> = (0..11)
            .map(|i| V3::new(i as f64 * 0.01, 0.005 - (i as f64 - 5.0).abs() * 0.001, 0.0))
            .collect();
        let t3 = time_stamps(&r, &bent, &s, 3.0);
        for j in 0..10 {
            assert!(
                t3[j + 1] - t3[j] >= 3.0 * (s[j + 1] - s[j]) * (1.0 - 1e-12),
                "step {j}"
            );
        }
        assert!((t3[10] - 3.0).abs() < 1e-12);
    }

    #[test]
    fn the_stretch_is_a_smooth_maximum_of_one_and_the_ratio() {
        let d = 0.02;
        assert_eq!(stretch(0.5, d), 1.0);
        assert_eq!(stretch(1.0, d), 1.0);
        for q in [1.001, 1.01, 1.1, 2.0, 5.0] {
            let s = stretch(q, d);
            assert!(s > 1.0 && s <= q && s >= q - d, "q {q}: {s}");
        }
        // slope 0 at q = 1 from both sides, and no jump
        let h = 1e-6;
        assert!((stretch(1.0 + h, d) - 1.0) / h < 1e-3);
    }
}
