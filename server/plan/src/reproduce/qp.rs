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
//! No row of M is ever formed: the entries the factor needs are evaluated
//! from the columns of G, and the dual gradient β − M y is the primal's
//! violation β − A e with e = G Aᵀ y (one band solve). A warm start from
//! the previous solve's active set drops every constraint without a
//! positive solution at once and is checked for optimality through the
//! primal, so a converged iteration of the smoothing stage costs the free
//! set's factor and one primal recovery, not all of M.
//! This is the dual approach of Goldfarb and Idnani (1983) specialised to a
//! Hessian whose inverse columns are cheap.
use super::band::{BandCholesky, LANES};
use crate::geometry::V3;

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
    /// The computed columns of G, `len()` values each.
    cols: Vec<f64>,
    /// Column slots of each constraint's waypoints.
    slots: Vec<[usize; 2]>,
    /// M_ii (with the ridge).
    diag: Vec<f64>,
    chol: Vec<f64>,
    /// 1 / diagonal of each row of `chol` (multiplies instead of divides).
    cinv: Vec<f64>,
    z: Vec<f64>,
    w: Vec<f64>,
    scratch: Vec<f64>,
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

/// Σ a_i b_i with four partial sums (the additions overlap instead of
/// waiting on each other).
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut s = [0.0; 4];
    let mut ca = a.chunks_exact(4);
    let mut cb = b.chunks_exact(4);
    for (x, y) in (&mut ca).zip(&mut cb) {
        for c in 0..4 {
            s[c] += x[c] * y[c];
        }
    }
    let mut t = (s[0] + s[1]) + (s[2] + s[3]);
    for (x, y) in ca.remainder().iter().zip(cb.remainder()) {
        t += x * y;
    }
    t
}

impl DualQp {
    /// A solver for the Hessian factored in `h`.
    pub(crate) fn new(h: BandCholesky) -> Self {
        let n = h.len();
        Self {
            h,
            slot: vec![usize::MAX; n],
            cols: Vec::new(),
            slots: Vec::new(),
            diag: Vec::new(),
            chol: Vec::new(),
            cinv: Vec::new(),
            z: Vec::new(),
            w: Vec::new(),
            scratch: Vec::new(),
            y: Vec::new(),
        }
    }

    /// Column slot of G at unknown `p` (computed earlier).
    fn col(&self, s: usize) -> &[f64] {
        let n = self.h.len();
        &self.cols[s * n..(s + 1) * n]
    }

    /// Computes the missing columns of G for the unknowns in `ps`, four at
    /// a time.
    fn compute_columns(&mut self, ps: &[usize]) {
        let n = self.h.len();
        let mut todo: Vec<usize> = ps
            .iter()
            .copied()
            .filter(|&p| self.slot[p] == usize::MAX)
            .collect();
        todo.sort_unstable();
        todo.dedup();
        for chunk in todo.chunks(LANES) {
            self.h.unit_columns(chunk, &mut self.scratch);
            for (c, &p) in chunk.iter().enumerate() {
                let s = self.cols.len() / n;
                self.cols
                    .extend((0..n).map(|i| self.scratch[i * LANES + c]));
                self.slot[p] = s;
            }
        }
    }

    /// M_ik = (aᵢ·a_k) Σ_t Σ_u c_t c_u G[p_t, p_u], always evaluated with
    /// i ≥ k so that M is exactly symmetric.
    fn entry(&self, cons: &[Constraint], i: usize, k: usize) -> f64 {
        let (i, k) = if i >= k { (i, k) } else { (k, i) };
        let (ci, ck) = (&cons[i], &cons[k]);
        // a single-point constraint's second term has coefficient 0 (and a
        // valid index), so it adds exactly nothing without a branch
        let [(p0, c0), (p1, c1)] = ck.terms;
        let col = self.col(self.slots[i][0]);
        let mut g = ci.terms[0].1 * (c0 * col[p0] + c1 * col[p1]);
        if ci.terms[1].1 != 0.0 {
            let col = self.col(self.slots[i][1]);
            g += ci.terms[1].1 * (c0 * col[p0] + c1 * col[p1]);
        }
        ci.a.dot(&ck.a) * g
    }

    /// M_ik (the diagonal with its ridge).
    fn get(&self, cons: &[Constraint], i: usize, k: usize) -> f64 {
        if i == k {
            self.diag[i]
        } else {
            self.entry(cons, i, k)
        }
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
        let ps: Vec<usize> = cons
            .iter()
            .flat_map(|c| {
                let second = (c.terms[1].1 != 0.0).then_some(c.terms[1].0);
                std::iter::once(c.terms[0].0).chain(second)
            })
            .collect();
        self.compute_columns(&ps);
        self.slots.clear();
        for c in cons {
            let s0 = self.slot[c.terms[0].0];
            let s1 = if c.terms[1].1 != 0.0 {
                self.slot[c.terms[1].0]
            } else {
                usize::MAX
            };
            self.slots.push([s0, s1]);
        }
        self.diag.clear();
        let mut diag_max: f64 = 0.0;
        for i in 0..m {
            let v = self.entry(cons, i, i);
            self.diag.push(v);
            diag_max = diag_max.max(v);
        }
        // a tiny ridge keeps dependent constraints (neighbouring points with
        // nearly equal normals) factorable without changing the answer
        let ridge = 1e-12 * diag_max.max(1e-300);
        for d in self.diag.iter_mut() {
            *d += ridge;
        }
        self.y.clear();
        self.y.resize(m, 0.0);
        let (iterations, recovered) = self.lawson_hanson(cons, tol, warm, e);
        if !recovered {
            self.primal(cons, e);
        }
        let (violation, worst) = self.violations(cons, e);
        QpStatus {
            violation,
            worst,
            iterations,
        }
    }

    /// Primal recovery e = G Aᵀ y.
    fn primal(&self, cons: &[Constraint], e: &mut [V3]) {
        // e = H⁻¹ (Aᵀ y): the load at each waypoint, then one band solve
        for v in e.iter_mut() {
            *v = V3::zeros();
        }
        for (c, &yi) in cons.iter().zip(&self.y) {
            if yi != 0.0 {
                for (p, ct) in c.terms {
                    e[p] += c.a * (yi * ct);
                }
            }
        }
        self.h.solve_v3(e);
    }

    /// The largest β − a·e over the constraints and where it is.
    fn violations(&self, cons: &[Constraint], e: &[V3]) -> (f64, usize) {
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
        (violation, worst)
    }

    /// Lawson-Hanson active set on min ½ yᵀMy − βᵀy, y ≥ 0, started from
    /// the constraints flagged in `warm` (the previous solve's active set):
    /// those with a positive solution on their own stay free. When that
    /// start already violates nothing (checked through the primal, written
    /// to `e`), it is optimal and no row of M is formed. Returns the
    /// iterations and whether `e` already holds the primal of the answer.
    fn lawson_hanson(
        &mut self,
        cons: &[Constraint],
        tol: f64,
        warm: &[bool],
        e: &mut [V3],
    ) -> (usize, bool) {
        let m = cons.len();
        let mut free: Vec<usize> = Vec::with_capacity(m);
        let mut in_free = vec![false; m];
        let mut iterations = 0;
        // warm start: the flagged set, shrunk until its solution is positive
        for i in 0..m {
            if warm.get(i).copied().unwrap_or(false) {
                free.push(i);
            }
        }
        // rows of the factor that are valid: those of free[..valid] (the
        // factor of a leading block depends on that block only)
        let mut valid = 0;
        while !free.is_empty() {
            iterations += 1;
            if !self.factor_free(&free, valid, cons) {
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
            // drop every constraint without a positive solution at once (one
            // refactor instead of one per constraint); the factor's rows
            // before the first dropped one stay valid
            let first = self.z.iter().position(|&z| z <= 0.0).unwrap_or(worst);
            let z = &self.z;
            let mut u = 0;
            free.retain(|_| {
                let keep = z[u] > 0.0;
                u += 1;
                keep
            });
            valid = first;
            self.truncate_factor(valid);
        }
        // the factor always matches `free` below (empty: no factor)
        if free.is_empty() {
            self.chol.clear();
            self.cinv.clear();
        } else {
            self.primal(cons, e);
            let optimal = cons.iter().enumerate().all(|(i, c)| {
                in_free[i] || {
                    let ae: f64 = c
                        .terms
                        .iter()
                        .filter(|t| t.1 != 0.0)
                        .map(|&(p, cf)| cf * c.a.dot(&e[p]))
                        .sum();
                    c.beta - ae <= tol
                }
            });
            if optimal {
                return (iterations, true);
            }
        }
        let mut valid = free.len();
        let max_outer = 3 * m + 10;
        for _ in 0..max_outer {
            // gradient w = β − M y = β − A e: the constraint violation of the
            // current primal e = G Aᵀ y (one band solve instead of rows of M)
            self.primal(cons, e);
            self.w.clear();
            self.w.extend(cons.iter().map(|c| {
                let mut ae = 0.0;
                for (p, cf) in c.terms {
                    if cf != 0.0 {
                        ae += cf * c.a.dot(&e[p]);
                    }
                }
                c.beta - ae
            }));
            let mut best = None;
            let mut bw = tol;
            for i in 0..m {
                if !in_free[i] && self.w[i] > bw {
                    bw = self.w[i];
                    best = Some(i);
                }
            }
            let Some(add) = best else { break };
            if valid < free.len() && !self.factor_free(&free, valid, cons) {
                return (iterations, false);
            }
            debug_assert_eq!(self.cinv.len(), free.len());
            free.push(add);
            in_free[add] = true;
            if !self.append_free(&free, cons) {
                // dependent on the free set: leave it out
                free.pop();
                return (iterations, false);
            }
            valid = free.len();
            // inner loop: keep the free set's solution positive
            for _ in 0..(m + 5) {
                iterations += 1;
                if valid < free.len() {
                    if !self.factor_free(&free, valid, cons) {
                        return (iterations, false);
                    }
                    valid = free.len();
                }
                self.solve_free(&free, cons);
                // step from y towards z until the first free variable hits
                // zero; that one (the blocking index) leaves the free set
                // exactly, whatever the rounding of the step left in it
                let mut alpha = 1.0f64;
                let mut blocking = None;
                for (u, &i) in free.iter().enumerate() {
                    let zi = self.z[u];
                    if zi <= 0.0 {
                        let yi = self.y[i];
                        let a = if yi - zi > 0.0 { yi / (yi - zi) } else { 0.0 };
                        if blocking.is_none() || a < alpha {
                            alpha = a;
                            blocking = Some(u);
                        }
                    }
                }
                let Some(blocking) = blocking else {
                    for (u, &i) in free.iter().enumerate() {
                        self.y[i] = self.z[u];
                    }
                    break;
                };
                for (u, &i) in free.iter().enumerate() {
                    self.y[i] += alpha * (self.z[u] - self.y[i]);
                }
                self.y[free[blocking]] = 0.0;
                let y = &mut self.y;
                if let Some(u) = free.iter().position(|&i| y[i] <= 0.0) {
                    valid = valid.min(u);
                    self.truncate_factor(valid);
                }
                let y = &mut self.y;
                free.retain(|&i| {
                    if y[i] <= 0.0 {
                        y[i] = 0.0;
                        in_free[i] = false;
                        false
                    } else {
                        true
                    }
                });
                if free.is_empty() {
                    break;
                }
            }
        }
        (iterations, false)
    }

    /// Dense Cholesky of M_PP (packed lower triangle); false if not
    /// positive definite.
    fn factor_free(&mut self, free: &[usize], from: usize, cons: &[Constraint]) -> bool {
        self.truncate_factor(from);
        for p in from + 1..=free.len() {
            if !self.append_free(&free[..p], cons) {
                return false;
            }
        }
        true
    }

    /// Keeps the factor's first `rows` rows (those of an unchanged leading
    /// block of the free set).
    fn truncate_factor(&mut self, rows: usize) {
        self.chol.truncate(rows * (rows + 1) / 2);
        self.cinv.truncate(rows);
    }

    /// Extends the factor of M_PP by the last constraint of `free` (O(p²)).
    fn append_free(&mut self, free: &[usize], cons: &[Constraint]) -> bool {
        let p = free.len();
        let last = free[p - 1];
        // the factor is stored as rows of growing length: row a at a(a+1)/2
        debug_assert_eq!(self.chol.len(), (p - 1) * p / 2);
        let base = self.chol.len();
        for b in 0..p {
            let rb = b * (b + 1) / 2;
            let s = self.get(cons, last, free[b])
                - dot(&self.chol[base..base + b], &self.chol[rb..rb + b]);
            if b + 1 == p {
                if s <= 0.0 || !s.is_finite() {
                    return false;
                }
                let d = s.sqrt();
                self.chol.push(d);
                self.cinv.push(1.0 / d);
            } else {
                self.chol.push(s * self.cinv[b]);
            }
        }
        true
    }

    /// z = M_PP⁻¹ β_P with the current factor.
    fn solve_free(&mut self, free: &[usize], cons: &[Constraint]) {
        let p = free.len();
        let l = |a: usize, c: usize| a * (a + 1) / 2 + c;
        self.z.clear();
        self.z.extend(free.iter().map(|&i| cons[i].beta));
        for a in 0..p {
            let s = self.z[a] - dot(&self.chol[l(a, 0)..l(a, a)], &self.z[..a]);
            self.z[a] = s * self.cinv[a];
        }
        // Lᵀ z = r, by rows of L: once z_a is final, remove it from the rows above
        for a in (0..p).rev() {
            let za = self.z[a] * self.cinv[a];
            self.z[a] = za;
            let row = &self.chol[l(a, 0)..l(a, a)];
            for (zc, lac) in self.z[..a].iter_mut().zip(row) {
                *zc -= lac * za;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::band::tests::{band_from_dense, beam};
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig { cases: 64, rng_seed: proptest::test_runner::RngSeed::Fixed(0x9d5), ..ProptestConfig::default() })]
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

        /// A solve warm-started from another problem's active set (the
        /// smoothing stage's next iteration) reaches the same answer as a
        /// cold solve, whether or not the warm set is still optimal.
        #[test]
        fn warm_start_reaches_the_cold_answer(
            n in 6usize..40,
            lambda in 0.1f64..200.0,
            raw in prop::collection::vec((0usize..1000, 0.0f64..6.3, -0.5f64..2.0, -0.3f64..0.3), 1..16),
        ) {
            let make = |shift: bool| -> Vec<Constraint> {
                raw.iter().map(|&(p, ang, beta, d)| {
                    let ang = if shift { ang + 0.2 * d } else { ang };
                    Constraint {
                        terms: [(p % n, 1.0), (p % n, 0.0)],
                        a: V3::new(ang.cos(), ang.sin(), 0.0),
                        beta: if shift { beta + d } else { beta },
                    }
                }).collect()
            };
            let factor = || BandCholesky::new(band_from_dense(&beam(n, lambda))).unwrap();
            let (first, second) = (make(false), make(true));
            let mut qp = DualQp::new(factor());
            let mut e = vec![V3::zeros(); n];
            let st = qp.solve(&first, &[], &mut e, 1e-12);
            prop_assume!(st.violation <= 1e-7);
            let warm: Vec<bool> = qp.y.iter().map(|y| *y > 0.0).collect();
            let mut warm_e = vec![V3::zeros(); n];
            let ws = qp.solve(&second, &warm, &mut warm_e, 1e-12);
            let mut cold = DualQp::new(factor());
            let mut cold_e = vec![V3::zeros(); n];
            let cs = cold.solve(&second, &[], &mut cold_e, 1e-12);
            prop_assume!(cs.violation <= 1e-7);
            prop_assert!(ws.violation <= 1e-7);
            for j in 0..n {
                prop_assert!((warm_e[j] - cold_e[j]).norm() < 1e-7 * (1.0 + cold_e[j].norm()), "waypoint {j}: {:?} vs {:?}", warm_e[j], cold_e[j]);
            }
        }
    }
}
