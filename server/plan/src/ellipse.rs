//! Covariance ellipses of the GMM components (paper sec. 4.1, Eq. 22-23) and
//! the exact point-to-ellipse distance (replacing the sampled Eq. 24-26).
//!
//! The ellipse of component m at confidence scale k (standard deviations) is
//! the set { x : (x − μ_s)ᵀ Σ_ss⁻¹ (x − μ_s) ≤ k² }: centre μ_s, axes the
//! eigenvectors V of Σ_ss, semi-axes k·sqrt(λ) (Eq. 22 in the eigen-frame),
//! orientation φ = atan2(V_y, V_x) of the largest eigenvector (Eq. 23).
//!
//! Distances use D. Eberly, "Distance from a point to an ellipse, an
//! ellipsoid, or a hyperellipsoid" (Geometric Tools, 2013): the closest point
//! is x_i = e_i² y_i / (t + e_i²) with t the root of a monotone function,
//! found by bisection in a robust normalisation. Sampling the parametric form
//! (Eq. 26) overestimates the distance for elongated components, because the
//! samples are sparse exactly where the ellipse is flattest.

use crate::geometry::V3;
use lfd_learn::Component;
use nalgebra::{DMatrix, SymmetricEigen};
use serde::{Deserialize, Serialize};

/// Ellipse (2-D) or ellipsoid (3-D) of one component's spatial covariance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Ellipse {
    /// Centre μ_s.
    pub center: Vec<f64>,
    /// Unit axes (eigenvectors of Σ_ss), largest first.
    pub axes: Vec<Vec<f64>>,
    /// Semi-axis lengths k·sqrt(λ_i), largest first.
    pub semi_axes: Vec<f64>,
    /// Orientation φ of the largest axis towards the x-axis (Eq. 23), radians.
    pub orientation: f64,
    /// The matrix M = k² Σ_ss: the ellipse is { x : (x−c)ᵀ M⁻¹ (x−c) ≤ 1 }.
    #[serde(skip)]
    pub(crate) shape_matrix: DMatrix<f64>,
}

impl Ellipse {
    /// Builds the ellipse of a spatial covariance `sigma_ss` (D×D) around
    /// `center` at `confidence` standard deviations (Eq. 22-23).
    pub fn from_covariance(center: &[f64], sigma_ss: &DMatrix<f64>, confidence: f64) -> Self {
        let d = center.len();
        let sym = (sigma_ss + sigma_ss.transpose()) * 0.5;
        let eig = SymmetricEigen::new(sym.clone());
        let mut idx: Vec<usize> = (0..d).collect();
        idx.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let axes: Vec<Vec<f64>> = idx
            .iter()
            .map(|&i| eig.eigenvectors.column(i).iter().copied().collect())
            .collect();
        let semi_axes: Vec<f64> = idx
            .iter()
            .map(|&i| confidence * eig.eigenvalues[i].max(1e-30).sqrt())
            .collect();
        let orientation = axes[0][1].atan2(axes[0][0]);
        Self {
            center: center.to_vec(),
            axes,
            semi_axes,
            orientation,
            shape_matrix: sym * (confidence * confidence),
        }
    }

    /// Ellipse of a GMM component over `[phase, x, y(, z)]`: the spatial block.
    pub fn of_component(c: &Component, confidence: f64) -> Self {
        let n = c.mean.len();
        let center: Vec<f64> = c.mean.iter().skip(1).copied().collect();
        let s = c.covariance.view((1, 1), (n - 1, n - 1)).into_owned();
        Self::from_covariance(&center, &s, confidence)
    }

    /// Centre padded to 3 coordinates.
    pub(crate) fn center3(&self) -> V3 {
        V3::from_fn(|i, _| self.center.get(i).copied().unwrap_or(0.0))
    }

    /// Signed Euclidean distance from `p` to the ellipse boundary: positive
    /// outside, negative inside (minus the distance to the boundary).
    pub fn signed_distance_to_point(&self, p: &[f64]) -> f64 {
        let d = self.center.len();
        // coordinates in the eigen-frame, absolute values (symmetry)
        let mut y = [0.0; 3];
        for (k, axis) in self.axes.iter().enumerate() {
            y[k] = (0..d)
                .map(|i| (p[i] - self.center[i]) * axis[i])
                .sum::<f64>()
                .abs();
        }
        let e = &self.semi_axes;
        let inside = (0..d).map(|k| (y[k] / e[k]).powi(2)).sum::<f64>() < 1.0;
        let dist = if d == 2 {
            eberly_ellipse(e[0], e[1], y[0], y[1])
        } else {
            eberly_ellipsoid(e[0], e[1], e[2], y[0], y[1], y[2])
        };
        if inside { -dist } else { dist }
    }
}

/// Ellipses of all components of a model (index = component index).
pub fn component_ellipses(components: &[Component], confidence: f64) -> Vec<Ellipse> {
    components
        .iter()
        .map(|c| Ellipse::of_component(c, confidence))
        .collect()
}

const MAX_BISECT: usize = 1100;

fn robust_len2(a: f64, b: f64) -> f64 {
    a.hypot(b)
}

fn robust_len3(a: f64, b: f64, c: f64) -> f64 {
    let m = a.abs().max(b.abs()).max(c.abs());
    if m == 0.0 {
        return 0.0;
    }
    let (a, b, c) = (a / m, b / m, c / m);
    m * (a * a + b * b + c * c).sqrt()
}

/// Root of G(s) = (r0 z0/(s+r0))² + (z1/(s+1))² − 1 by bisection (Eberly).
fn get_root2(r0: f64, z0: f64, z1: f64, mut g: f64) -> f64 {
    let n0 = r0 * z0;
    let mut s0 = z1 - 1.0;
    let mut s1 = if g < 0.0 {
        0.0
    } else {
        robust_len2(n0, z1) - 1.0
    };
    let mut s = 0.0;
    for _ in 0..MAX_BISECT {
        s = 0.5 * (s0 + s1);
        if s == s0 || s == s1 {
            break;
        }
        let ratio0 = n0 / (s + r0);
        let ratio1 = z1 / (s + 1.0);
        g = ratio0 * ratio0 + ratio1 * ratio1 - 1.0;
        if g > 0.0 {
            s0 = s;
        } else if g < 0.0 {
            s1 = s;
        } else {
            break;
        }
    }
    s
}

/// Distance from (y0, y1), y ≥ 0, to the ellipse with semi-axes e0 ≥ e1 > 0
/// (Eberly's `DistancePointEllipse`).
pub(crate) fn eberly_ellipse(e0: f64, e1: f64, y0: f64, y1: f64) -> f64 {
    if y1 > 0.0 {
        if y0 > 0.0 {
            let z0 = y0 / e0;
            let z1 = y1 / e1;
            let g = z0 * z0 + z1 * z1 - 1.0;
            if g != 0.0 {
                let r0 = (e0 / e1) * (e0 / e1);
                let sbar = get_root2(r0, z0, z1, g);
                let x0 = r0 * y0 / (sbar + r0);
                let x1 = y1 / (sbar + 1.0);
                ((x0 - y0).powi(2) + (x1 - y1).powi(2)).sqrt()
            } else {
                0.0
            }
        } else {
            (y1 - e1).abs()
        }
    } else {
        let numer0 = e0 * y0;
        let denom0 = e0 * e0 - e1 * e1;
        if numer0 < denom0 {
            let xde0 = numer0 / denom0;
            let x0 = e0 * xde0;
            let x1 = e1 * (1.0 - xde0 * xde0).max(0.0).sqrt();
            ((x0 - y0).powi(2) + x1 * x1).sqrt()
        } else {
            (y0 - e0).abs()
        }
    }
}

fn get_root3(r0: f64, r1: f64, z0: f64, z1: f64, z2: f64, mut g: f64) -> f64 {
    let n0 = r0 * z0;
    let n1 = r1 * z1;
    let mut s0 = z2 - 1.0;
    let mut s1 = if g < 0.0 {
        0.0
    } else {
        robust_len3(n0, n1, z2) - 1.0
    };
    let mut s = 0.0;
    for _ in 0..MAX_BISECT {
        s = 0.5 * (s0 + s1);
        if s == s0 || s == s1 {
            break;
        }
        let ratio0 = n0 / (s + r0);
        let ratio1 = n1 / (s + r1);
        let ratio2 = z2 / (s + 1.0);
        g = ratio0 * ratio0 + ratio1 * ratio1 + ratio2 * ratio2 - 1.0;
        if g > 0.0 {
            s0 = s;
        } else if g < 0.0 {
            s1 = s;
        } else {
            break;
        }
    }
    s
}

/// Distance from y ≥ 0 to the ellipsoid with semi-axes e0 ≥ e1 ≥ e2 > 0
/// (Eberly's `DistancePointEllipsoid`).
pub(crate) fn eberly_ellipsoid(e0: f64, e1: f64, e2: f64, y0: f64, y1: f64, y2: f64) -> f64 {
    if y2 > 0.0 {
        if y1 > 0.0 {
            if y0 > 0.0 {
                let z0 = y0 / e0;
                let z1 = y1 / e1;
                let z2 = y2 / e2;
                let g = z0 * z0 + z1 * z1 + z2 * z2 - 1.0;
                if g != 0.0 {
                    let r0 = (e0 / e2) * (e0 / e2);
                    let r1 = (e1 / e2) * (e1 / e2);
                    let sbar = get_root3(r0, r1, z0, z1, z2, g);
                    let x0 = r0 * y0 / (sbar + r0);
                    let x1 = r1 * y1 / (sbar + r1);
                    let x2 = y2 / (sbar + 1.0);
                    ((x0 - y0).powi(2) + (x1 - y1).powi(2) + (x2 - y2).powi(2)).sqrt()
                } else {
                    0.0
                }
            } else {
                eberly_ellipse(e1, e2, y1, y2)
            }
        } else if y0 > 0.0 {
            eberly_ellipse(e0, e2, y0, y2)
        } else {
            (y2 - e2).abs()
        }
    } else {
        let denom0 = e0 * e0 - e2 * e2;
        let denom1 = e1 * e1 - e2 * e2;
        let numer0 = e0 * y0;
        let numer1 = e1 * y1;
        if numer0 < denom0 && numer1 < denom1 {
            let xde0 = numer0 / denom0;
            let xde1 = numer1 / denom1;
            let discr = 1.0 - xde0 * xde0 - xde1 * xde1;
            if discr > 0.0 {
                let x0 = e0 * xde0;
                let x1 = e1 * xde1;
                let x2 = e2 * discr.sqrt();
                return ((x0 - y0).powi(2) + (x1 - y1).powi(2) + x2 * x2).sqrt();
            }
        }
        eberly_ellipse(e0, e1, y0, y1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn sampled_2d(e0: f64, e1: f64, y0: f64, y1: f64) -> f64 {
        let n = 200_000;
        (0..n)
            .map(|i| {
                let th = i as f64 / n as f64 * std::f64::consts::TAU;
                ((e0 * th.cos() - y0).powi(2) + (e1 * th.sin() - y1).powi(2)).sqrt()
            })
            .fold(f64::INFINITY, f64::min)
    }

    fn sampled_3d(e: [f64; 3], y: [f64; 3]) -> f64 {
        let n = 600;
        let mut best = f64::INFINITY;
        for i in 0..=n {
            let th = i as f64 / n as f64 * std::f64::consts::PI;
            for j in 0..(2 * n) {
                let ph = j as f64 / (2 * n) as f64 * std::f64::consts::TAU;
                let x = [
                    e[0] * th.sin() * ph.cos(),
                    e[1] * th.sin() * ph.sin(),
                    e[2] * th.cos(),
                ];
                let d =
                    ((x[0] - y[0]).powi(2) + (x[1] - y[1]).powi(2) + (x[2] - y[2]).powi(2)).sqrt();
                best = best.min(d);
            }
        }
        best
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 48, rng_seed: proptest::test_runner::RngSeed::Fixed(0x5a3f), ..ProptestConfig::default() })]
        #[test]
        fn eberly_2d_matches_dense_sampling(a in 0.001f64..0.03, ratio in 0.02f64..1.0, y0 in -0.05f64..0.05, y1 in -0.05f64..0.05) {
            let b = a * ratio;
            let d = eberly_ellipse(a, b, y0.abs(), y1.abs());
            let s = sampled_2d(a, b, y0, y1);
            // sampling can only overestimate; its error is ≤ the chord sagitta
            prop_assert!(d <= s + 1e-12, "eberly {d} > sampled {s}");
            prop_assert!(s - d < 1e-6 * a.max(1e-3) + 1e-9, "eberly {d} vs sampled {s}");
        }

        #[test]
        fn eberly_3d_matches_dense_sampling(a in 0.002f64..0.03, r1 in 0.1f64..1.0, r2 in 0.1f64..1.0, y in prop::array::uniform3(-0.04f64..0.04)) {
            let b = a * r1;
            let c = b * r2;
            let d = eberly_ellipsoid(a, b, c, y[0].abs(), y[1].abs(), y[2].abs());
            let s = sampled_3d([a, b, c], y);
            prop_assert!(d <= s + 1e-12, "eberly {d} > sampled {s}");
            // the grid's own error: the closest surface point lies in a cell of
            // at most π/600 · a on a side, so some grid point is within half its
            // diagonal, π/600 · a / √2 < 3.8e-3 a (triangle inequality)
            prop_assert!(s - d < 3.8e-3 * a + 1e-9, "eberly {d} vs sampled {s}");
        }

        #[test]
        fn inside_points_have_nonpositive_distance(a in 0.001f64..0.03, ratio in 0.02f64..1.0, phi in -3.2f64..3.2, u in 0.0f64..0.999, th in 0.0f64..6.3) {
            let b = a * ratio;
            let (c, s) = (phi.cos(), phi.sin());
            // Σ with eigenvectors (c, s), (−s, c) and std devs a/2, b/2 at confidence 2
            let r = nalgebra::Matrix2::new(c, -s, s, c);
            let dmat = nalgebra::Matrix2::new((a / 2.0).powi(2), 0.0, 0.0, (b / 2.0).powi(2));
            let sig = r * dmat * r.transpose();
            let sigma = DMatrix::from_row_slice(2, 2, sig.as_slice());
            let e = Ellipse::from_covariance(&[0.01, -0.02], &sigma, 2.0);
            let lx = u * a * th.cos();
            let ly = u * b * th.sin();
            let p = [0.01 + c * lx - s * ly, -0.02 + s * lx + c * ly];
            prop_assert!(e.signed_distance_to_point(&p) <= 1e-15);
        }
    }

    #[test]
    fn orientation_follows_largest_eigenvector() {
        let sigma = DMatrix::from_row_slice(2, 2, &[1.0, 0.9, 0.9, 1.0]);
        let e = Ellipse::from_covariance(&[0.0, 0.0], &sigma, 1.0);
        let phi = e.orientation.rem_euclid(std::f64::consts::PI);
        assert!((phi - std::f64::consts::FRAC_PI_4).abs() < 1e-9, "{phi}");
        assert!((e.semi_axes[0] - 1.9f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn sampled_eq26_overestimates_elongated() {
        // thin, long component: the point sits across from the flat side
        let (a, b) = (0.02, 0.0005);
        let exact = eberly_ellipse(a, b, 0.0017, 0.001);
        let coarse = (0..36)
            .map(|i| {
                let th = i as f64 / 36.0 * std::f64::consts::TAU;
                ((a * th.cos() - 0.0017).powi(2) + (b * th.sin() - 0.001).powi(2)).sqrt()
            })
            .fold(f64::INFINITY, f64::min);
        assert!((exact - 0.0005).abs() < 1e-5, "{exact}");
        assert!(coarse > exact + 1e-3, "coarse {coarse} exact {exact}");
    }
}
