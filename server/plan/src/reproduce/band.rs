//! The banded Cholesky factor of the smoothing stage's Hessian and the
//! columns of its inverse.
//!
//! H = W + λ DᵀD is symmetric positive definite with half-bandwidth
//! [`BAND`] (second differences couple waypoints two apart), so
//! H = L Lᵀ costs O(n) and a column of G = H⁻¹ one forward and one backward
//! substitution. The substitutions are first-order recurrences whose speed
//! is bounded by the latency of each step, not by the arithmetic; the
//! factor is therefore kept in unit-diagonal form (no divide or scaling on
//! the chain, the newest value entering each step last) and
//! [`BandCholesky::unit_columns`] runs four independent recurrences side
//! by side (interleaved storage), which the processor overlaps.

use crate::geometry::V3;

/// Half-bandwidth of the Hessian: second differences couple waypoints two apart.
pub(crate) const BAND: usize = 2;

/// Columns solved side by side in [`BandCholesky::unit_columns`].
pub(crate) const LANES: usize = 4;

/// Symmetric positive definite band matrix, factored as H = L̃ Δ² L̃ᵀ with
/// L̃ unit lower triangular (L = L̃ Δ is the Cholesky factor):
/// `unit[i]` = [1 / L(i, i)², L̃(i, i − 1), L̃(i, i − 2)]. A substitution
/// step through L̃ waits on one multiply and one subtraction of the step
/// before, not also on a scaling by the diagonal (that is applied once,
/// off the chain).
pub(crate) struct BandCholesky {
    unit: Vec<[f64; BAND + 1]>,
}

impl BandCholesky {
    /// Factors the band matrix given by `h[i][k]` = H(i, i − k). None if
    /// not positive definite.
    pub(crate) fn new(mut h: Vec<[f64; BAND + 1]>) -> Option<Self> {
        let n = h.len();
        for i in 0..n {
            for k in (1..=BAND.min(i)).rev() {
                // L(i, i-k) = (H(i, i-k) - Σ_{m>k} L(i, i-m) L(i-k, i-m)) / L(i-k, i-k)
                let j = i - k;
                let mut s = h[i][k];
                for m in k + 1..=BAND.min(i) {
                    s -= h[i][m] * h[j][m - k];
                }
                h[i][k] = s / h[j][0];
            }
            let mut d = h[i][0];
            for m in 1..=BAND.min(i) {
                d -= h[i][m] * h[i][m];
            }
            if d <= 0.0 || !d.is_finite() {
                return None;
            }
            h[i][0] = d.sqrt();
        }
        let unit = (0..n)
            .map(|i| {
                let mut u = [1.0 / (h[i][0] * h[i][0]), 0.0, 0.0];
                for k in 1..=BAND.min(i) {
                    u[k] = h[i][k] / h[i - k][0];
                }
                u
            })
            .collect();
        Some(Self { unit })
    }

    /// Order of the matrix.
    pub(crate) fn len(&self) -> usize {
        self.unit.len()
    }

    /// Solves H x = b in place.
    #[cfg(test)]
    pub(crate) fn solve(&self, b: &mut [f64]) {
        let (n, u) = (self.unit.len(), &self.unit);
        for i in 0..n {
            let mut s = b[i];
            for k in 1..=BAND.min(i) {
                s -= u[i][k] * b[i - k];
            }
            b[i] = s;
        }
        for i in 0..n {
            b[i] *= u[i][0];
        }
        for i in (0..n).rev() {
            let mut s = b[i];
            for k in 1..=BAND.min(n - 1 - i) {
                s -= u[i + k][k] * b[i + k];
            }
            b[i] = s;
        }
    }

    /// Solves H X = B in place for the three columns of B held as the
    /// rows' vectors (one substitution for all three axes). The band is
    /// [`BAND`] = 2 wide, so each step reads the two rows before it.
    pub(crate) fn solve_v3(&self, b: &mut [V3]) {
        let n = self.unit.len();
        debug_assert_eq!(b.len(), n);
        if n == 0 {
            return;
        }
        let u = &self.unit[..n];
        let b = &mut b[..n];
        // forward: L̃ z = b, the newest value entering last
        let (mut z2, mut z1) = (V3::zeros(), V3::zeros());
        for i in 0..n {
            let r = &u[i];
            let z = (b[i] - z2 * r[2]) - z1 * r[1];
            b[i] = z * r[0];
            z2 = z1;
            z1 = z;
        }
        // backward: L̃ᵀ x = Δ⁻² z; row i of L̃ᵀ holds L̃(i+1, i) and L̃(i+2, i)
        let (mut x2, mut x1) = (V3::zeros(), V3::zeros());
        for i in (0..n).rev() {
            let c1 = if i + 1 < n { u[i + 1][1] } else { 0.0 };
            let c2 = if i + 2 < n { u[i + 2][2] } else { 0.0 };
            let x = (b[i] - x2 * c2) - x1 * c1;
            b[i] = x;
            x2 = x1;
            x1 = x;
        }
    }

    /// Columns `ps` of G = H⁻¹ (at most [`LANES`]), interleaved into `out`:
    /// `G[i, ps[c]]` lands at `out[i * LANES + c]`. Unused lanes hold zeros.
    pub(crate) fn unit_columns(&self, ps: &[usize], out: &mut Vec<f64>) {
        debug_assert!(!ps.is_empty() && ps.len() <= LANES);
        let n = self.unit.len();
        out.clear();
        out.resize(n * LANES, 0.0);
        for (c, &p) in ps.iter().enumerate() {
            out[p * LANES + c] = 1.0;
        }
        // forward: the right-hand sides are zero before their own index,
        // so the recurrence starts at the first of them from zeros
        let first = ps.iter().copied().min().unwrap_or(0);
        let u = &self.unit[..n];
        let rows = &mut out[..n * LANES];
        // forward through L̃ (the newest value entering last), then Δ⁻²
        let (mut y2, mut y1) = ([0.0; LANES], [0.0; LANES]);
        for i in first..n {
            let [d, c1, c2] = u[i];
            let row = &mut rows[i * LANES..(i + 1) * LANES];
            let mut y = [0.0; LANES];
            for c in 0..LANES {
                y[c] = (row[c] - c2 * y2[c]) - c1 * y1[c];
                row[c] = y[c] * d;
            }
            y2 = y1;
            y1 = y;
        }
        // backward: row i of L̃ᵀ holds L̃(i+1, i) and L̃(i+2, i)
        let (mut x2, mut x1) = ([0.0; LANES], [0.0; LANES]);
        for i in (0..n).rev() {
            let c1 = if i + 1 < n { u[i + 1][1] } else { 0.0 };
            let c2 = if i + 2 < n { u[i + 2][2] } else { 0.0 };
            let row = &mut rows[i * LANES..(i + 1) * LANES];
            let mut x = [0.0; LANES];
            for c in 0..LANES {
                x[c] = (row[c] - c2 * x2[c]) - c1 * x1[c];
                row[c] = x[c];
            }
            x2 = x1;
            x1 = x;
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn band_from_dense(a: &[Vec<f64>]) -> Vec<[f64; BAND + 1]> {
        (0..a.len())
            .map(|i| {
                let mut r = [0.0; BAND + 1];
                for k in 0..=BAND.min(i) {
                    r[k] = a[i][i - k];
                }
                r
            })
            .collect()
    }

    /// W + λ DᵀD with fixed zero ends, dense.
    pub(crate) fn beam(n: usize, lambda: f64) -> Vec<Vec<f64>> {
        let mut a = vec![vec![0.0; n]; n];
        for i in 0..n {
            a[i][i] += 1.0;
        }
        for j in 0..n + 2 {
            let idx = [j as isize - 2, j as isize - 1, j as isize];
            let c = [1.0, -2.0, 1.0];
            for (u, &iu) in idx.iter().enumerate() {
                for (v, &iv) in idx.iter().enumerate() {
                    if iu >= 0 && iv >= 0 && (iu as usize) < n && (iv as usize) < n {
                        a[iu as usize][iv as usize] += lambda * c[u] * c[v];
                    }
                }
            }
        }
        a
    }

    #[test]
    fn band_cholesky_solves_the_beam() {
        let n = 30;
        let a = beam(n, 50.0);
        let h = BandCholesky::new(band_from_dense(&a)).unwrap();
        let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.7).sin()).collect();
        let mut x = b.clone();
        h.solve(&mut x);
        for i in 0..n {
            let r: f64 = (0..n).map(|k| a[i][k] * x[k]).sum();
            assert!((r - b[i]).abs() < 1e-9, "row {i}: {r} vs {}", b[i]);
        }
        assert!(BandCholesky::new(vec![[-1.0, 0.0, 0.0]]).is_none());
    }

    #[test]
    fn solve_v3_solves_each_axis() {
        let n = 17;
        let h = BandCholesky::new(band_from_dense(&beam(n, 3.0))).unwrap();
        let b: Vec<V3> = (0..n)
            .map(|i| V3::new(i as f64, (i as f64).sin(), -1.0))
            .collect();
        let mut x = b.clone();
        h.solve_v3(&mut x);
        for axis in 0..3 {
            let mut col: Vec<f64> = b.iter().map(|v| v[axis]).collect();
            h.solve(&mut col);
            for i in 0..n {
                assert!((x[i][axis] - col[i]).abs() < 1e-14);
            }
        }
    }

    #[test]
    fn unit_columns_are_the_columns_of_the_inverse() {
        let n = 25;
        let a = beam(n, 7.0);
        let h = BandCholesky::new(band_from_dense(&a)).unwrap();
        for ps in [vec![0], vec![3, 24, 11], vec![5, 5, 0, 17]] {
            let mut out = Vec::new();
            h.unit_columns(&ps, &mut out);
            for (c, &p) in ps.iter().enumerate() {
                let mut e = vec![0.0; n];
                e[p] = 1.0;
                h.solve(&mut e);
                for i in 0..n {
                    assert!((out[i * LANES + c] - e[i]).abs() < 1e-14, "G[{i},{p}]");
                }
            }
            for c in ps.len()..LANES {
                assert!((0..n).all(|i| out[i * LANES + c] == 0.0));
            }
        }
    }
}
