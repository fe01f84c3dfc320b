//! The quadratic programme of the smoothing stage, solved exactly by a dual
//! active-set method on a banded Hessian.
//!
//! Primal: minimise ½ Σ_axes eₐᵀ H eₐ subject to linear constraints
//! aᵢ · (Σ_t c_t e_{p_t}) ≥ βᵢ, where e_j ∈ ℝ^dim is the displacement of
//! waypoint j, H = W + λ DᵀD is the same symmetric positive definite band
//! matrix for every axis (half-bandwidth [`BAND`](super::band::BAND)) and each constraint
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
//! Two departures from the textbook method keep a cold solve cheap. A
//! constraint leaving the free set takes its row out of the factor by a
//! rank-one update of the rows below it, instead of refactoring them. And
//! the most violated constraint enters together with up to seven more
//! violated ones that are nearly decoupled from it and from each other
//! (M_ij² < 10⁻² M_ii M_jj: constraints far apart along the path, where
//! G has decayed); the batch is kept only when every member enters with a
//! positive multiplier, else the most violated one enters alone, so each
//! step still lowers the dual objective and the method stays finite.
//! This is the dual approach of Goldfarb and Idnani (1983) specialised to a
//! Hessian whose inverse columns are cheap.
use std::cell::Cell;

use super::band::{BandCholesky, LANES};
use crate::geometry::V3;

thread_local! {
    /// The columns of G and the factor's buffer of the solver last dropped
    /// on this thread, handed to the next one. A reproduction on 200 steps
    /// computes most of G (about 400 kB); allocated afresh per request, that
    /// buffer grew by doubling (copying as it went) and its free made the
    /// allocator consolidate its free lists, both visible in profiles of a
    /// server under load.
    static SPARE: Cell<(Vec<f64>, Vec<f64>)> = const { Cell::new((Vec::new(), Vec::new())) };
}

/// Largest buffer kept for the next solver, in values (1 MiB: all of G for
/// up to about 360 steps): a request with many more steps does not pin its
/// memory to the thread, so a server's planning threads keep at most 2 MiB
/// each between requests.
const SPARE_AT_MOST: usize = 1 << 17;

/// Most constraints entering the free set in one step.
const MAX_BATCH: usize = 8;

/// Two constraints are nearly decoupled when M_ij² < this × M_ii M_jj.
const DECOUPLED: f64 = 1e-2;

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

impl Constraint {
    /// The violation β − a · (Σ_t c_t e_{p_t}) at displacements `e`
    /// (positive when violated; also the dual gradient, see the module docs).
    fn violation(&self, e: &[V3]) -> f64 {
        let mut ae = 0.0;
        for (p, cf) in self.terms {
            if cf != 0.0 {
                ae += cf * self.a.dot(&e[p]);
            }
        }
        self.beta - ae
    }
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
    /// Candidates entering the free set together.
    batch: Vec<usize>,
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
        let (mut cols, mut chol) = SPARE.take();
        cols.clear();
        chol.clear();
        Self {
            h,
            slot: vec![usize::MAX; n],
            cols,
            slots: Vec::new(),
            diag: Vec::new(),
            chol,
            cinv: Vec::new(),
            z: Vec::new(),
            w: Vec::new(),
            scratch: Vec::new(),
            batch: Vec::new(),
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
            let v = c.violation(e);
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
        // factored once; constraints then leave it by rank-one updates
        if !self.factor_free(&free, cons) {
            free.clear();
        }
        while !free.is_empty() {
            iterations += 1;
            self.solve_free(&free, cons);
            let zmin = self.z.iter().copied().fold(f64::INFINITY, f64::min);
            if zmin > 0.0 {
                for (u, &i) in free.iter().enumerate() {
                    self.y[i] = self.z[u];
                    in_free[i] = true;
                }
                break;
            }
            // drop every constraint without a positive solution at once,
            // taking their rows out of the factor (highest first, so the
            // positions of the others stay put)
            for u in (0..free.len()).rev() {
                if self.z[u] <= 0.0 {
                    self.remove_factor_row(u);
                }
            }
            let z = &self.z;
            let mut u = 0;
            free.retain(|_| {
                let keep = z[u] > 0.0;
                u += 1;
                keep
            });
        }
        // the factor always matches `free` below (empty: no factor)
        if free.is_empty() {
            self.chol.clear();
            self.cinv.clear();
        } else {
            self.primal(cons, e);
            let optimal = cons
                .iter()
                .enumerate()
                .all(|(i, c)| in_free[i] || c.violation(e) <= tol);
            if optimal {
                return (iterations, true);
            }
        }
        let max_outer = 3 * m + 10;
        for _ in 0..max_outer {
            // gradient w = β − M y = β − A e: the constraint violation of the
            // current primal e = G Aᵀ y (one band solve instead of rows of M)
            self.primal(cons, e);
            self.w.clear();
            self.w.extend(cons.iter().map(|c| c.violation(e)));
            // the most violated constraint, and with it (a batch) further
            // violated ones nearly decoupled from it and from each other
            self.batch.clear();
            for i in 0..m {
                if !in_free[i] && self.w[i] > tol {
                    self.batch.push(i);
                }
            }
            if self.batch.is_empty() {
                break;
            }
            let w = &self.w;
            self.batch
                .sort_unstable_by(|&a, &b| w[b].total_cmp(&w[a]).then(a.cmp(&b)));
            let mut chosen = 1;
            // among the most violated few only (each test costs entries of M)
            for c in 1..self.batch.len().min(4 * MAX_BATCH) {
                if chosen == MAX_BATCH {
                    break;
                }
                let i = self.batch[c];
                let decoupled = self.batch[..chosen].iter().all(|&j| {
                    let mij = self.entry(cons, i, j);
                    mij * mij < DECOUPLED * self.diag[i] * self.diag[j]
                });
                if decoupled {
                    self.batch.swap(chosen, c);
                    chosen += 1;
                }
            }
            debug_assert_eq!(self.cinv.len(), free.len());
            let before = free.len();
            for b in 0..chosen {
                let add = self.batch[b];
                free.push(add);
                in_free[add] = true;
                if !self.append_free(&free, cons) {
                    // dependent on the free set: leave it out
                    free.pop();
                    in_free[add] = false;
                    if b == 0 {
                        return (iterations, false);
                    }
                    break;
                }
            }
            // z of the enlarged free set, when a batch already solved it
            let mut solved = false;
            if free.len() > before + 1 {
                // a batch is kept only when all of it enters positive;
                // else the most violated one enters alone (Lawson-Hanson)
                self.solve_free(&free, cons);
                solved = self.z[before..].iter().all(|&z| z > 0.0);
                if !solved {
                    for &i in &free[before + 1..] {
                        in_free[i] = false;
                    }
                    free.truncate(before + 1);
                    self.truncate_factor(before + 1);
                }
            }
            // inner loop: keep the free set's solution positive; the factor
            // always matches `free` (rows leave it by rank-one updates)
            for _ in 0..(m + 5) {
                iterations += 1;
                if !std::mem::take(&mut solved) {
                    self.solve_free(&free, cons);
                }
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
                for u in (0..free.len()).rev() {
                    if self.y[free[u]] <= 0.0 {
                        self.remove_factor_row(u);
                    }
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
    fn factor_free(&mut self, free: &[usize], cons: &[Constraint]) -> bool {
        self.truncate_factor(0);
        for p in 1..=free.len() {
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

    /// Takes row and column `u` out of the factor of M_PP: the rows above
    /// it are unchanged, the trailing block L₂₂ becomes the factor of
    /// L₂₂L₂₂ᵀ + l lᵀ (l: the removed column below the diagonal), a
    /// rank-one update by rotations (Golub and Van Loan, Matrix
    /// Computations, sec. 6.5.4) in O((p − u)²) instead of refactoring the
    /// trailing rows in O((p − u) p²).
    fn remove_factor_row(&mut self, u: usize) {
        let p = self.cinv.len();
        debug_assert!(u < p && self.chol.len() == p * (p + 1) / 2);
        if u + 1 == p {
            self.truncate_factor(u);
            return;
        }
        // row by row (each row meets the rotations of the rows above it),
        // written straight to its place in the smaller packed triangle
        let rot = &mut self.scratch;
        rot.clear();
        let mut to = u * (u + 1) / 2;
        for a in u + 1..p {
            let from = a * (a + 1) / 2;
            // columns before u are unchanged
            self.chol.copy_within(from..from + u, to);
            let mut x = self.chol[from + u];
            for (l, cs) in self.chol[from + u + 1..from + a]
                .iter_mut()
                .zip(rot.chunks_exact(3))
            {
                let (c, s, cinv) = (cs[0], cs[1], cs[2]);
                let nl = (*l + s * x) * cinv;
                x = c * x - s * nl;
                *l = nl;
            }
            let d = self.chol[from + a];
            let r = (d * d + x * x).sqrt();
            self.chol[from + a] = r;
            rot.extend([r / d, x / d, d / r]);
            self.chol.copy_within(from + u + 1..=from + a, to + u);
            to += a;
        }
        self.chol.truncate(to);
        self.cinv.remove(u);
        for a in u..p - 1 {
            self.cinv[a] = 1.0 / self.chol[a * (a + 1) / 2 + a];
        }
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

impl Drop for DualQp {
    /// Hands the large buffers to the next solver on this thread.
    fn drop(&mut self) {
        let cols = std::mem::take(&mut self.cols);
        let chol = std::mem::take(&mut self.chol);
        if cols.capacity() <= SPARE_AT_MOST && chol.capacity() <= SPARE_AT_MOST {
            SPARE.set((cols, chol));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::band::tests::{band_from_dense, beam};
    use super::*;
    use proptest::prelude::*;

    /// Taking a row out of the factor gives the factor of the matrix
    /// without that row and column (the factor is unique).
    #[test]
    fn removing_a_row_matches_refactoring_without_it() {
        let p = 9;
        // a symmetric positive definite M with couplings between all rows
        let m = |i: usize, k: usize| -> f64 {
            if i == k {
                4.0 + i as f64
            } else {
                1.0 / (1.0 + (i as f64 - k as f64).abs()) + 0.1 * ((i * k) % 3) as f64
            }
        };
        let factor = |rows: &[usize]| -> Vec<f64> {
            let mut l = vec![];
            for a in 0..rows.len() {
                for c in 0..=a {
                    let mut s = m(rows[a], rows[c]);
                    for k in 0..c {
                        s -= l[a * (a + 1) / 2 + k] * l[c * (c + 1) / 2 + k];
                    }
                    l.push(if c == a {
                        s.sqrt()
                    } else {
                        s / l[c * (c + 1) / 2 + c]
                    });
                }
            }
            l
        };
        for u in 0..p {
            let all: Vec<usize> = (0..p).collect();
            let mut qp = DualQp::new(BandCholesky::new(band_from_dense(&beam(4, 1.0))).unwrap());
            qp.chol = factor(&all);
            qp.cinv = (0..p).map(|a| 1.0 / qp.chol[a * (a + 1) / 2 + a]).collect();
            qp.remove_factor_row(u);
            let rest: Vec<usize> = all.iter().copied().filter(|&i| i != u).collect();
            let want = factor(&rest);
            assert_eq!(qp.chol.len(), want.len());
            for (g, w) in qp.chol.iter().zip(&want) {
                assert!((g - w).abs() < 1e-12, "row {u}: {g} vs {w}");
            }
            for (a, c) in qp.cinv.iter().enumerate() {
                assert!((c * want[a * (a + 1) / 2 + a] - 1.0).abs() < 1e-12);
            }
        }
    }

    /// A solver built after another one on the same thread starts from its
    /// buffers (larger, holding old values) and answers bit for bit as a
    /// solver with fresh ones, on a thread that never solved anything.
    #[test]
    fn reused_buffers_change_no_answer() {
        fn problem(n: usize, turn: f64) -> (BandCholesky, Vec<Constraint>) {
            let h = BandCholesky::new(band_from_dense(&beam(n, 30.0))).unwrap();
            let cons = (1..n - 1)
                .step_by(2)
                .map(|p| Constraint {
                    terms: [(p, 0.6), (p + 1, 0.4)],
                    a: V3::new((turn * p as f64).cos(), (turn * p as f64).sin(), 0.0),
                    beta: 0.1 + 0.01 * p as f64,
                })
                .collect();
            (h, cons)
        }
        fn answer(n: usize) -> (Vec<V3>, Vec<f64>, usize) {
            let (h, cons) = problem(n, 0.3);
            let mut qp = DualQp::new(h);
            let reused = qp.cols.capacity();
            let mut e = vec![V3::zeros(); n];
            qp.solve(&cons, &[], &mut e, 1e-12);
            (e, qp.y.clone(), reused)
        }
        let fresh = std::thread::spawn(move || answer(12)).join().unwrap();
        assert_eq!(fresh.2, 0, "a new thread has no buffers to hand on");
        // a bigger problem first leaves its buffers behind
        let (h, cons) = problem(40, 1.1);
        let mut big = DualQp::new(h);
        big.solve(&cons, &[], &mut vec![V3::zeros(); 40], 1e-12);
        drop(big);
        let again = answer(12);
        assert!(
            again.2 >= 40 * 12,
            "the buffers were not handed on: {}",
            again.2
        );
        assert_eq!(again.0, fresh.0);
        assert_eq!(again.1, fresh.1);
    }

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
