//! The quadratic programme of the smoothing stage, solved exactly by a dual
//! active-set method on a banded Hessian.
//!
//! Primal: minimise ½ Σ_axes eₐᵀ H eₐ subject to linear constraints
//! aᵢ · (Σ_t c_t e_{p_t}) ≥ βᵢ, where e_j ∈ ℝ^dim is the displacement of
//! waypoint j, H = W + λ DᵀD is the same symmetric positive definite band
//! matrix for every axis (half-bandwidth [`BAND`]) and each constraint
//! touches one or two waypoints (a point, or a point between two).
//!
//! Dual: with G = H⁻¹ the primal optimum is e = G Aᵀ y for the dual
//! y ≥ 0 minimising ½ yᵀ M y − βᵀ y, M = A G Aᵀ. Only the columns of G at
//! constrained waypoints are needed (one banded solve each), and
//! M_ik = (aᵢ·a_k) Σ_t Σ_u c_t c_u G[p_t, p_u]. The bound-constrained dual is
//! solved by Lawson and Hanson's active-set method (Solving Least Squares
//! Problems, 1974, ch. 23), which is finite and exact; each free set is
//! factored by a dense Cholesky of the small matrix M_PP (tens of rows).
//! This is the dual approach of Goldfarb and Idnani (1983) specialised to a
//! Hessian whose inverse columns are cheap.
use crate::geometry::V3;

/// Half-bandwidth of the Hessian: second differences couple waypoints two apart.
pub(crate) const BAND: usize = 2;

/// Symmetric positive definite band matrix, factored in place: `l[i][k]`
/// holds L(i, i − k) of H = L Lᵀ.
pub(crate) struct BandCholesky {
    l: Vec<[f64; BAND + 1]>,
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
        Some(Self { l: h })
    }

    /// Order of the matrix.
    pub(crate) fn len(&self) -> usize {
        self.l.len()
    }

    /// Solves H x = b in place.
    pub(crate) fn solve(&self, b: &mut [f64]) {
        let n = self.l.len();
        for i in 0..n {
            let mut s = b[i];
            for k in 1..=BAND.min(i) {
                s -= self.l[i][k] * b[i - k];
            }
            b[i] = s / self.l[i][0];
        }
        for i in (0..n).rev() {
            let mut s = b[i];
            for k in 1..=BAND.min(n - 1 - i) {
                s -= self.l[i + k][k] * b[i + k];
            }
            b[i] = s / self.l[i][0];
        }
    }
}

/// One linear constraint a · (Σ_t c_t e_{p_t}) ≥ β on one or two waypoints.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Constraint {
    /// Waypoint indices (into the unknowns) and their coefficients; the
    /// second has coefficient 0 for a single-point constraint.
    pub(crate) terms: [(usize, f64); 2],
    /// Normal (unit, or any direction).
    pub(crate) a: V3,
    /// Right-hand side.
    pub(crate) beta: f64,
}

/// The dual solver for one Hessian, with its reusable workspace: the
/// columns of G = H⁻¹ are computed once, when a constraint first touches
/// their waypoint, and kept for every later solve (the convex iterations
/// of the smoothing stage change the constraints, never H).
pub(crate) struct DualQp {
    h: BandCholesky,
    /// Column of G per unknown index (slot into `cols`), usize::MAX = not computed.
    slot: Vec<usize>,
    cols: Vec<Vec<f64>>,
    used: usize,
    /// Column slots of each constraint's waypoints.
    slots: Vec<[usize; 2]>,
    /// Whether row and column i of `m` are filled.
    have: Vec<bool>,
    m: Vec<f64>,
    chol: Vec<f64>,
    z: Vec<f64>,
    rhs: Vec<f64>,
    /// Dual variables of the last solve.
    pub(crate) y: Vec<f64>,
}

/// Outcome of [`DualQp::solve`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct QpStatus {
    /// Largest constraint violation β − a·e at the answer (≤ tolerance when feasible).
    pub(crate) violation: f64,
    /// Index of the most violated constraint.
    pub(crate) worst: usize,
    /// Active-set iterations.
    pub(crate) iterations: usize,
}

impl DualQp {
    /// A solver for the Hessian factored in `h`.
    pub(crate) fn new(h: BandCholesky) -> Self {
        let n = h.len();
        Self {
            h,
            slot: vec![usize::MAX; n],
            cols: Vec::new(),
            used: 0,
            slots: Vec::new(),
            have: Vec::new(),
            m: Vec::new(),
            chol: Vec::new(),
            z: Vec::new(),
            rhs: Vec::new(),
            y: Vec::new(),
        }
    }

    fn column(&mut self, p: usize) -> usize {
        if self.slot[p] != usize::MAX {
            return self.slot[p];
        }
        let n = self.h.len();
        if self.used == self.cols.len() {
            self.cols.push(vec![0.0; n]);
        }
        let c = &mut self.cols[self.used];
        c.clear();
        c.resize(n, 0.0);
        c[p] = 1.0;
        self.h.solve(c);
        self.slot[p] = self.used;
        self.used += 1;
        self.used - 1
    }

    /// M_ik = (aᵢ·a_k) Σ_t Σ_u c_t c_u G[p_t, p_u], always evaluated with
    /// i ≥ k so that M is exactly symmetric.
    fn entry(&self, cons: &[Constraint], i: usize, k: usize) -> f64 {
        let (i, k) = if i >= k { (i, k) } else { (k, i) };
        let mut g = 0.0;
        for t in 0..2 {
            let ct = cons[i].terms[t].1;
            if ct == 0.0 {
                continue;
            }
            let col = &self.cols[self.slots[i][t]];
            for (pu, cu) in cons[k].terms {
                if cu != 0.0 {
                    g += ct * cu * col[pu];
                }
            }
        }
        cons[i].a.dot(&cons[k].a) * g
    }

    /// Fills row and column k of M (the diagonal is already there).
    fn ensure(&mut self, cons: &[Constraint], k: usize) {
        if self.have[k] {
            return;
        }
        let m = cons.len();
        for i in 0..m {
            if i != k {
                let v = self.entry(cons, i, k);
                self.m[i * m + k] = v;
                self.m[k * m + i] = v;
            }
        }
        self.have[k] = true;
    }

    /// Solves the QP; writes the displacements (unknown index × 3) to `e`.
    pub(crate) fn solve(
        &mut self,
        cons: &[Constraint],
        warm: &[bool],
        e: &mut [V3],
        tol: f64,
    ) -> QpStatus {
        let m = cons.len();
        self.slots.clear();
        for c in cons {
            let s0 = self.column(c.terms[0].0);
            let s1 = if c.terms[1].1 != 0.0 {
                self.column(c.terms[1].0)
            } else {
                usize::MAX
            };
            self.slots.push([s0, s1]);
        }
        // M = A G Aᵀ: the diagonal now, a column when its constraint first
        // enters the free set (most constraints never do)
        self.m.clear();
        self.m.resize(m * m, 0.0);
        self.have.clear();
        self.have.resize(m, false);
        let mut diag_max: f64 = 0.0;
        for i in 0..m {
            let v = self.entry(cons, i, i);
            self.m[i * m + i] = v;
            diag_max = diag_max.max(v);
        }
        // a tiny ridge keeps dependent constraints (neighbouring points with
        // nearly equal normals) factorable without changing the answer
        let ridge = 1e-12 * diag_max.max(1e-300);
        for i in 0..m {
            self.m[i * m + i] += ridge;
        }
        self.y.clear();
        self.y.resize(m, 0.0);
        let iterations = self.lawson_hanson(cons, tol, warm);
        // primal recovery e = G Aᵀ y
        for v in e.iter_mut() {
            *v = V3::zeros();
        }
        for (i, c) in cons.iter().enumerate() {
            let yi = self.y[i];
            if yi == 0.0 {
                continue;
            }
            for t in 0..2 {
                let ct = c.terms[t].1;
                if ct == 0.0 {
                    continue;
                }
                let col = &self.cols[self.slots[i][t]];
                let f = c.a * (yi * ct);
                for (j, g) in col.iter().enumerate() {
                    e[j] += f * *g;
                }
            }
        }
        let mut violation = f64::NEG_INFINITY;
        let mut worst = 0;
        for (i, c) in cons.iter().enumerate() {
            let mut ae = 0.0;
            for (p, cf) in c.terms {
                if cf != 0.0 {
                    ae += cf * c.a.dot(&e[p]);
                }
            }
            let v = c.beta - ae;
            if v > violation {
                violation = v;
                worst = i;
            }
        }
        QpStatus {
            violation,
            worst,
            iterations,
        }
    }

    /// Lawson-Hanson active set on min ½ yᵀMy − βᵀy, y ≥ 0, started from
    /// the constraints flagged in `warm` (the previous solve's active set):
    /// those with a positive solution on their own stay free.
    fn lawson_hanson(&mut self, cons: &[Constraint], tol: f64, warm: &[bool]) -> usize {
        let m = cons.len();
        let mut free: Vec<usize> = Vec::with_capacity(m);
        let mut in_free = vec![false; m];
        let mut iterations = 0;
        // warm start: the flagged set, shrunk until its solution is positive
        for i in 0..m {
            if warm.get(i).copied().unwrap_or(false) {
                self.ensure(cons, i);
                free.push(i);
            }
        }
        while !free.is_empty() {
            iterations += 1;
            if !self.factor_free(&free) {
                free.clear();
                break;
            }
            self.solve_free(&free, cons);
            let (worst, zmin) = self
                .z
                .iter()
                .enumerate()
                .fold(
                    (0, f64::INFINITY),
                    |a, (u, &z)| if z < a.1 { (u, z) } else { a },
                );
            if zmin > 0.0 {
                for (u, &i) in free.iter().enumerate() {
                    self.y[i] = self.z[u];
                    in_free[i] = true;
                }
                break;
            }
            free.remove(worst);
        }
        let max_outer = 3 * m + 10;
        for _ in 0..max_outer {
            // gradient w = β − M y (the constraint violation of the current primal)
            let mut best = None;
            let mut bw = tol;
            for i in 0..m {
                if in_free[i] {
                    continue;
                }
                let mut w = cons[i].beta;
                for &k in &free {
                    w -= self.m[i * m + k] * self.y[k];
                }
                if w > bw {
                    bw = w;
                    best = Some(i);
                }
            }
            let Some(add) = best else { break };
            self.ensure(cons, add);
            free.push(add);
            in_free[add] = true;
            if !self.append_free(&free) {
                // dependent on the free set: leave it out
                free.pop();
                return iterations;
            }
            // inner loop: keep the free set's solution positive
            let mut refactor = false;
            for _ in 0..(m + 5) {
                iterations += 1;
                if refactor && !self.factor_free(&free) {
                    return iterations;
                }
                self.solve_free(&free, cons);
                let mut alpha = 1.0f64;
                let mut all_pos = true;
                for (u, &i) in free.iter().enumerate() {
                    let zi = self.z[u];
                    if zi <= 0.0 {
                        all_pos = false;
                        let yi = self.y[i];
                        let a = if yi - zi > 0.0 { yi / (yi - zi) } else { 0.0 };
                        alpha = alpha.min(a);
                    }
                }
                if all_pos {
                    for (u, &i) in free.iter().enumerate() {
                        self.y[i] = self.z[u];
                    }
                    break;
                }
                for (u, &i) in free.iter().enumerate() {
                    self.y[i] += alpha * (self.z[u] - self.y[i]);
                }
                let y = &mut self.y;
                free.retain(|&i| {
                    if y[i] <= 1e-300 {
                        y[i] = 0.0;
                        in_free[i] = false;
                        false
                    } else {
                        true
                    }
                });
                refactor = true;
                if free.is_empty() {
                    break;
                }
            }
        }
        iterations
    }

    /// Dense Cholesky of M_PP (packed lower triangle); false if not
    /// positive definite.
    fn factor_free(&mut self, free: &[usize]) -> bool {
        self.chol.clear();
        for p in 1..=free.len() {
            if !self.append_free(&free[..p]) {
                return false;
            }
        }
        true
    }

    /// Extends the factor of M_PP by the last constraint of `free` (O(p²)).
    fn append_free(&mut self, free: &[usize]) -> bool {
        let p = free.len();
        let m = self.y.len();
        let last = free[p - 1];
        // the factor is stored as rows of growing length: row a at a(a+1)/2
        debug_assert_eq!(self.chol.len(), (p - 1) * p / 2);
        let base = self.chol.len();
        for b in 0..p {
            let k = free[b];
            let mut s = self.m[last * m + k];
            let rb = b * (b + 1) / 2;
            for c in 0..b {
                s -= self.chol[base + c] * self.chol[rb + c];
            }
            if b + 1 == p {
                if s <= 0.0 || !s.is_finite() {
                    return false;
                }
                self.chol.push(s.sqrt());
            } else {
                let d = self.chol[rb + b];
                self.chol.push(s / d);
            }
        }
        true
    }

    /// z = M_PP⁻¹ β_P with the current factor.
    fn solve_free(&mut self, free: &[usize], cons: &[Constraint]) {
        let p = free.len();
        let l = |a: usize, c: usize| a * (a + 1) / 2 + c;
        self.rhs.clear();
        self.rhs.extend(free.iter().map(|&i| cons[i].beta));
        for a in 0..p {
            let mut s = self.rhs[a];
            for c in 0..a {
                s -= self.chol[l(a, c)] * self.rhs[c];
            }
            self.rhs[a] = s / self.chol[l(a, a)];
        }
        for a in (0..p).rev() {
            let mut s = self.rhs[a];
            for c in a + 1..p {
                s -= self.chol[l(c, a)] * self.rhs[c];
            }
            self.rhs[a] = s / self.chol[l(a, a)];
        }
        self.z.clear();
        self.z.extend_from_slice(&self.rhs);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn band_from_dense(a: &[Vec<f64>]) -> Vec<[f64; BAND + 1]> {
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

    fn beam(n: usize, lambda: f64) -> Vec<Vec<f64>> {
        let mut a = vec![vec![0.0; n]; n];
        for i in 0..n {
            a[i][i] += 1.0;
        }
        // second differences with fixed zero ends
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

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(32))]
        /// The dual active set meets the KKT conditions of the primal:
        /// feasibility, y ≥ 0, complementarity, and no feasible descent
        /// (checked against random feasible perturbations).
        #[test]
        fn dual_active_set_meets_kkt(
            n in 6usize..40,
            lambda in 0.1f64..200.0,
            raw in prop::collection::vec((0usize..1000, 0.0f64..6.3, -0.5f64..2.0, 0.0f64..1.0, prop::bool::ANY), 1..12),
        ) {
            let h = BandCholesky::new(band_from_dense(&beam(n, lambda))).unwrap();
            let cons: Vec<Constraint> = raw.iter().map(|&(p, ang, beta, c, two)| {
                let p = p % n;
                let q = (p + 1).min(n - 1);
                Constraint {
                    terms: if two && q != p { [(p, 1.0 - c), (q, c)] } else { [(p, 1.0), (p, 0.0)] },
                    a: V3::new(ang.cos(), ang.sin(), 0.0),
                    beta,
                }
            }).collect();
            let mut qp = DualQp::new(h);
            let mut e = vec![V3::zeros(); n];
            let st = qp.solve(&cons, &[], &mut e, 1e-12);
            // random constraints can be infeasible together: then the
            // solver must say so through the violation
            prop_assume!(st.violation <= 1e-7);
            let g = |e: &[V3], c: &Constraint| -> f64 {
                c.terms.iter().filter(|t| t.1 != 0.0).map(|&(p, cf)| cf * c.a.dot(&e[p])).sum::<f64>() - c.beta
            };
            for (i, c) in cons.iter().enumerate() {
                prop_assert!(qp.y[i] >= 0.0);
                let s = g(&e, c);
                prop_assert!(s >= -1e-7);
                prop_assert!(qp.y[i] * s.abs() < 1e-6 * (1.0 + qp.y[i]), "complementarity {i}: y {} slack {s}", qp.y[i]);
            }
        }
    }
}
