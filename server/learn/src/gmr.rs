//! Gaussian mixture regression (Eq. 5-7).
//!
//! Each component is split into input (I) and output (O) blocks (Eq. 5). Per
//! component, conditioning gives (Eq. 6-7)
//!
//! ```text
//! mu_k(x)  = mu_O,k + Sigma_OI,k Sigma_II,k^-1 (x - mu_I,k)
//! Sigma_k  = Sigma_OO,k - Sigma_OI,k Sigma_II,k^-1 Sigma_IO,k
//! ```
//!
//! and the components are blended by the responsibilities of the input
//! `h_k(x) = pi_k N(x | mu_I,k, Sigma_II,k) / sum_j pi_j N(x | mu_I,j, Sigma_II,j)`
//! (Eq. 9 restricted to the inputs, computed with log-sum-exp):
//!
//! ```text
//! mu(x)    = sum_k h_k mu_k(x)
//! Sigma(x) = sum_k h_k (Sigma_k + mu_k mu_k^T) - mu mu^T
//! ```
//!
//! The per-component factors (`Sigma_II^-1` through its Cholesky factor, the
//! regression matrix `A_k = Sigma_OI Sigma_II^-1` and `Sigma_k`) are computed
//! once per [`GmrPlan`]; evaluating a query then does no heap allocation.
use crate::linalg::{
    LN_2PI, backward_solve, chol_logdet, cholesky_in_place, exp_nonpos, forward_solve,
    mahalanobis_sq,
};
use crate::{Gmm, LearnError};
use nalgebra::{DMatrix, DVector};

/// Conditional distribution of the output dimensions given the inputs.
#[derive(Debug, Clone, PartialEq)]
pub struct Conditional {
    /// Conditional mean (Eq. 6 blended by the responsibilities of the input).
    pub mean: DVector<f64>,
    /// Conditional covariance (Eq. 7 plus the spread of the component means).
    pub covariance: DMatrix<f64>,
}

/// Precomputed GMR for one input/output split of one model (Eq. 5-7).
#[derive(Debug, Clone)]
pub struct GmrPlan {
    k: usize,
    p: usize,
    q: usize,
    inputs: Vec<usize>,
    /// `log pi_k - (p ln 2pi + ln|Sigma_II,k|)/2`.
    log_norm: Vec<f64>,
    /// Input means, k * p.
    mu_i: Vec<f64>,
    /// Output means, k * q.
    mu_o: Vec<f64>,
    /// Cholesky factors of Sigma_II, k * p * p.
    chol_ii: Vec<f64>,
    /// Regression matrices A_k = Sigma_OI Sigma_II^-1, k * q * p (row-major q x p).
    a: Vec<f64>,
    /// Conditional covariances Sigma_k (Eq. 7), k * q * q.
    cov: Vec<f64>,
    /// With one input: `1 / sigma_II,k` per component.
    inv_sd: Vec<f64>,
}

/// Scratch buffers for [`GmrPlan::predict_into`], allocated once and reused.
#[derive(Debug, Clone, Default)]
pub struct GmrScratch {
    h: Vec<f64>,
    diff: Vec<f64>,
    z: Vec<f64>,
    means: Vec<f64>,
}

impl GmrPlan {
    /// Precomputes the GMR of `gmm` for outputs `outputs` given inputs `inputs`
    /// (dimension indices, disjoint, each < `gmm.dim()`).
    pub fn new(gmm: &Gmm, inputs: &[usize], outputs: &[usize]) -> Result<Self, LearnError> {
        let d = gmm.dim();
        let (p, q) = (inputs.len(), outputs.len());
        if p == 0 || q == 0 {
            return Err(LearnError::InvalidParameter {
                name: "gmr",
                problem: "GMR needs at least one input and one output dimension".into(),
            });
        }
        for &i in inputs.iter().chain(outputs) {
            if i >= d {
                return Err(LearnError::InvalidParameter {
                    name: "gmr",
                    problem: format!(
                        "dimension index {i} is out of range for a {d}-dimensional model"
                    ),
                });
            }
        }
        if inputs.iter().any(|i| outputs.contains(i)) {
            return Err(LearnError::InvalidParameter {
                name: "gmr",
                problem: "input and output dimensions must be disjoint".into(),
            });
        }
        let k = gmm.n_components();
        let mut plan = GmrPlan {
            k,
            p,
            q,
            inputs: inputs.to_vec(),
            log_norm: Vec::with_capacity(k),
            mu_i: Vec::with_capacity(k * p),
            mu_o: Vec::with_capacity(k * q),
            chol_ii: Vec::with_capacity(k * p * p),
            a: Vec::with_capacity(k * q * p),
            cov: Vec::with_capacity(k * q * q),
            inv_sd: Vec::new(),
        };
        let mut col = vec![0.0; p];
        for (m, c) in gmm.components().iter().enumerate() {
            let s = &c.covariance;
            let mut l: Vec<f64> = (0..p * p)
                .map(|idx| s[(inputs[idx / p], inputs[idx % p])])
                .collect();
            if !cholesky_in_place(&mut l, p) {
                return Err(LearnError::InvalidModel(format!(
                    "component {m}: input block of the covariance is not positive definite"
                )));
            }
            plan.log_norm
                .push(c.weight.ln() - 0.5 * (p as f64 * LN_2PI + chol_logdet(&l, p)));
            plan.mu_i.extend(inputs.iter().map(|&i| c.mean[i]));
            plan.mu_o.extend(outputs.iter().map(|&o| c.mean[o]));
            // A = Sigma_OI Sigma_II^-1: row r of A solves Sigma_II a_r = Sigma_IO[:, r].
            let a0 = plan.a.len();
            for &o in outputs {
                for (j, &i) in inputs.iter().enumerate() {
                    col[j] = s[(i, o)];
                }
                forward_solve(&l, p, &mut col);
                backward_solve(&l, p, &mut col);
                plan.a.extend_from_slice(&col);
            }
            // Sigma_k = Sigma_OO - A Sigma_IO (Eq. 7), symmetrised.
            let a = &plan.a[a0..a0 + q * p];
            let mut cc = vec![0.0; q * q];
            for r in 0..q {
                for t in 0..q {
                    let mut v = s[(outputs[r], outputs[t])];
                    for j in 0..p {
                        v -= a[r * p + j] * s[(inputs[j], outputs[t])];
                    }
                    cc[r * q + t] = v;
                }
            }
            for r in 0..q {
                for t in 0..r {
                    let v = 0.5 * (cc[r * q + t] + cc[t * q + r]);
                    cc[r * q + t] = v;
                    cc[t * q + r] = v;
                }
            }
            plan.cov.extend_from_slice(&cc);
            plan.chol_ii.extend_from_slice(&l);
        }
        if p == 1 {
            plan.inv_sd = plan.chol_ii.iter().map(|l| 1.0 / l).collect();
        }
        Ok(plan)
    }

    /// Number of input dimensions.
    pub fn n_inputs(&self) -> usize {
        self.p
    }
    /// Number of output dimensions.
    pub fn n_outputs(&self) -> usize {
        self.q
    }
    /// Input dimension indices.
    pub fn inputs(&self) -> &[usize] {
        &self.inputs
    }

    /// Responsibilities `h_k(x)` of the input `x` (Eq. 9 on the input marginal).
    pub fn weights_into(&self, x: &[f64], h: &mut [f64], scratch: &mut [f64]) {
        let p = self.p;
        let h = &mut h[..self.k];
        if p == 1 {
            for m in 0..self.k {
                let z = (x[0] - self.mu_i[m]) / self.chol_ii[m];
                h[m] = self.log_norm[m] - 0.5 * z * z;
            }
        } else {
            for m in 0..self.k {
                h[m] = self.log_norm[m]
                    - 0.5
                        * mahalanobis_sq(
                            &self.chol_ii[m * p * p..(m + 1) * p * p],
                            p,
                            x,
                            &self.mu_i[m * p..(m + 1) * p],
                            scratch,
                        );
            }
        }
        normalise_log_weights(h);
    }

    /// GMR at one query `x` (length = inputs): writes the conditional mean
    /// (length q) and covariance (q x q, row-major) without allocating (once
    /// `scratch` has grown).
    pub fn predict_into(
        &self,
        x: &[f64],
        mean: &mut [f64],
        cov: &mut [f64],
        scratch: &mut GmrScratch,
    ) {
        let (k, p, q) = (self.k, self.p, self.q);
        assert_eq!(x.len(), p, "GMR query has {} values, expected {p}", x.len());
        scratch.h.resize(k, 0.0);
        scratch.diff.resize(p, 0.0);
        scratch.z.resize(p, 0.0);
        scratch.means.resize(k * q, 0.0);
        self.weights_into(x, &mut scratch.h, &mut scratch.z);
        mean[..q].iter_mut().for_each(|v| *v = 0.0);
        cov[..q * q].iter_mut().for_each(|v| *v = 0.0);
        for m in 0..k {
            for j in 0..p {
                scratch.diff[j] = x[j] - self.mu_i[m * p + j];
            }
            let a = &self.a[m * q * p..(m + 1) * q * p];
            let h = scratch.h[m];
            let mk = &mut scratch.means[m * q..(m + 1) * q];
            for r in 0..q {
                let mut v = self.mu_o[m * q + r];
                for j in 0..p {
                    v += a[r * p + j] * scratch.diff[j];
                }
                mk[r] = v;
                mean[r] += h * v;
            }
        }
        // sum_k h_k (Sigma_k + mu_k mu_k^T) - mu mu^T loses digits when the
        // means are large compared with the spread; the centred form
        // sum_k h_k (Sigma_k + (mu_k - mu)(mu_k - mu)^T) is algebraically equal
        // (since sum_k h_k = 1) and stays positive semi-definite.
        for m in 0..k {
            let h = scratch.h[m];
            if h == 0.0 {
                continue;
            }
            let c = &self.cov[m * q * q..(m + 1) * q * q];
            let mk = &scratch.means[m * q..(m + 1) * q];
            for r in 0..q {
                let dr = mk[r] - mean[r];
                for t in 0..q {
                    cov[r * q + t] += h * (c[r * q + t] + dr * (mk[t] - mean[t]));
                }
            }
        }
    }

    /// GMR at many queries (each of length = inputs), flat outputs:
    /// `means` gets `n * q` values, `covs` gets `n * q * q` values.
    pub fn predict_many_into(&self, queries: &[f64], means: &mut Vec<f64>, covs: &mut Vec<f64>) {
        let (p, q) = (self.p, self.q);
        assert_eq!(
            queries.len() % p,
            0,
            "queries length must be a multiple of the input count"
        );
        let n = queries.len() / p;
        means.clear();
        means.resize(n * q, 0.0);
        covs.clear();
        covs.resize(n * q * q, 0.0);
        match (p, q) {
            (1, 1) => return self.predict_1d::<1>(queries, means, covs),
            (1, 2) => return self.predict_1d::<2>(queries, means, covs),
            (1, 3) => return self.predict_1d::<3>(queries, means, covs),
            _ => {}
        }
        let mut s = GmrScratch::default();
        for j in 0..n {
            self.predict_into(
                &queries[j * p..(j + 1) * p],
                &mut means[j * q..(j + 1) * q],
                &mut covs[j * q * q..(j + 1) * q * q],
                &mut s,
            );
        }
    }

    /// GMR with one input and `Q` outputs over many queries, in blocks of
    /// queries (structure of arrays, so the loops over queries vectorise).
    /// With one input the conditional covariance `Sigma_k` of every
    /// component is a constant and its conditional mean is linear in the
    /// input, `mu_k(t) = mu_O,k + a_k (t - mu_I,k)`; per query this leaves K
    /// log-weights, K exponentials and the blend.
    ///
    /// Compiled once more for AVX2 and chosen at run time (as the EM pass):
    /// the same operations in the same order, four queries wide.
    fn predict_1d<const Q: usize>(&self, t: &[f64], means: &mut [f64], covs: &mut [f64]) {
        pulp::Arch::new().dispatch(Predict1d::<Q> {
            plan: self,
            t,
            means,
            covs,
        });
    }

    #[inline(always)]
    fn predict_1d_body<const Q: usize>(&self, t: &[f64], means: &mut [f64], covs: &mut [f64]) {
        const B: usize = 64;
        let k = self.k;
        let mut h = vec![0.0; k * B];
        let mut mx = [0.0; B];
        let mut sum = [0.0; B];
        let mut mb = [[0.0; B]; Q];
        let mut cb = [[[0.0; B]; Q]; Q];
        let mut d = [[0.0; B]; Q];
        let mut j0 = 0;
        while j0 < t.len() {
            let len = B.min(t.len() - j0);
            let tb = &t[j0..j0 + len];
            for m in 0..k {
                let (mu, is, ln) = (self.mu_i[m], self.inv_sd[m], self.log_norm[m]);
                for (o, &x) in h[m * B..m * B + len].iter_mut().zip(tb) {
                    let z = (x - mu) * is;
                    *o = ln - 0.5 * z * z;
                }
            }
            let (mx, sum) = (&mut mx[..len], &mut sum[..len]);
            mx.copy_from_slice(&h[..len]);
            for m in 1..k {
                for (v, &l) in mx.iter_mut().zip(&h[m * B..m * B + len]) {
                    *v = if l > *v { l } else { *v };
                }
            }
            sum.iter_mut().for_each(|v| *v = 0.0);
            for m in 0..k {
                for ((e, s), &x) in h[m * B..m * B + len]
                    .iter_mut()
                    .zip(sum.iter_mut())
                    .zip(mx.iter())
                {
                    *e = exp_nonpos(*e - x);
                    *s += *e;
                }
            }
            sum.iter_mut().for_each(|v| *v = 1.0 / *v);
            for m in 0..k {
                for (e, &s) in h[m * B..m * B + len].iter_mut().zip(sum.iter()) {
                    *e *= s;
                }
            }
            // Blended mean.
            for r in 0..Q {
                mb[r][..len].iter_mut().for_each(|v| *v = 0.0);
            }
            for m in 0..k {
                let hm = &h[m * B..m * B + len];
                let mu = self.mu_i[m];
                for r in 0..Q {
                    let (c0, a) = (self.mu_o[m * Q + r], self.a[m * Q + r]);
                    for ((v, &w), &x) in mb[r][..len].iter_mut().zip(hm).zip(tb) {
                        *v += w * (c0 + a * (x - mu));
                    }
                }
            }
            // Centred covariance sum_k h_k (Sigma_k + (mu_k - mu)(mu_k - mu)^T).
            for r in 0..Q {
                for c in 0..Q {
                    cb[r][c][..len].iter_mut().for_each(|v| *v = 0.0);
                }
            }
            for m in 0..k {
                let hm = &h[m * B..m * B + len];
                let mu = self.mu_i[m];
                let sig = &self.cov[m * Q * Q..(m + 1) * Q * Q];
                // the component's offsets from the blended mean, one
                // contiguous row per output (so the sums below vectorise)
                for r in 0..Q {
                    let (c0, a) = (self.mu_o[m * Q + r], self.a[m * Q + r]);
                    for ((d, &x), &mv) in d[r][..len].iter_mut().zip(tb).zip(&mb[r][..len]) {
                        *d = c0 + a * (x - mu) - mv;
                    }
                }
                for r in 0..Q {
                    for c in 0..=r {
                        let s = sig[r * Q + c];
                        let (dr, dc) = (&d[r][..len], &d[c][..len]);
                        for (((v, &w), &p), &q) in
                            cb[r][c][..len].iter_mut().zip(hm).zip(dr).zip(dc)
                        {
                            *v += w * (s + p * q);
                        }
                    }
                }
            }
            for b in 0..len {
                let j = j0 + b;
                for r in 0..Q {
                    means[j * Q + r] = mb[r][b];
                    for c in 0..=r {
                        covs[j * Q * Q + r * Q + c] = cb[r][c][b];
                        covs[j * Q * Q + c * Q + r] = cb[r][c][b];
                    }
                }
            }
            j0 += len;
        }
    }

    /// GMR at one query, as nalgebra types.
    pub fn predict(&self, x: &[f64], scratch: &mut GmrScratch) -> Conditional {
        let q = self.q;
        let mut mean = DVector::zeros(q);
        let mut cov = DMatrix::zeros(q, q);
        // nalgebra storage is column-major; the covariance is symmetric, so the
        // row-major buffer can be written directly.
        self.predict_into(x, mean.as_mut_slice(), cov.as_mut_slice(), scratch);
        Conditional {
            mean,
            covariance: cov,
        }
    }
}

/// Turns log-weights into weights summing to 1 (log-sum-exp shift, one `exp`
/// per entry).
#[inline]
fn normalise_log_weights(h: &mut [f64]) {
    let mx = h.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let mut sum = 0.0;
    for v in h.iter_mut() {
        *v = (*v - mx).exp();
        sum += *v;
    }
    for v in h.iter_mut() {
        *v /= sum;
    }
}

impl Gmm {
    /// GMR (Eq. 5-7): the conditional mean and covariance of dimensions
    /// `outputs` given dimensions `inputs` at each row of `queries`
    /// (`queries[j].len() == inputs.len()`). Per-component factors are computed
    /// once per call (see [`GmrPlan`] to reuse them across calls).
    ///
    /// # Panics
    /// If the split is invalid (index out of range, overlapping, empty) or a
    /// query has the wrong length.
    pub fn conditional(
        &self,
        inputs: &[usize],
        outputs: &[usize],
        queries: &[Vec<f64>],
    ) -> Vec<Conditional> {
        let plan =
            GmrPlan::new(self, inputs, outputs).unwrap_or_else(|e| panic!("Gmm::conditional: {e}"));
        let mut s = GmrScratch::default();
        queries.iter().map(|x| plan.predict(x, &mut s)).collect()
    }
    /// Shorthand for the skill layout: output = dims 1.., input = dim 0 (phase).
    pub fn regress_phase(&self, phases: &[f64]) -> Vec<Conditional> {
        let outputs: Vec<usize> = (1..self.dim()).collect();
        let plan = GmrPlan::new(self, &[0], &outputs)
            .unwrap_or_else(|e| panic!("Gmm::regress_phase: {e}"));
        let (mut means, mut covs) = (Vec::new(), Vec::new());
        plan.predict_many_into(phases, &mut means, &mut covs);
        let q = outputs.len();
        (0..phases.len())
            .map(|j| Conditional {
                mean: DVector::from_column_slice(&means[j * q..(j + 1) * q]),
                // Symmetric: the row-major block is also its column-major form.
                covariance: DMatrix::from_column_slice(q, q, &covs[j * q * q..(j + 1) * q * q]),
            })
            .collect()
    }
    /// Responsibilities `h_k(s)` of each component for each phase `s` (Eq. 9 on
    /// the phase marginal, dimension 0): row j holds the K weights at
    /// `phases[j]`, summing to 1. These are the GMR blending weights.
    pub fn phase_responsibilities(&self, phases: &[f64]) -> Vec<Vec<f64>> {
        let outputs: Vec<usize> = (1..self.dim()).collect();
        let plan = GmrPlan::new(self, &[0], &outputs)
            .unwrap_or_else(|e| panic!("Gmm::phase_responsibilities: {e}"));
        let mut scratch = [0.0];
        phases
            .iter()
            .map(|&s| {
                let mut h = vec![0.0; self.n_components()];
                plan.weights_into(&[s], &mut h, &mut scratch);
                h
            })
            .collect()
    }
    /// Allocation-light variant of [`Gmm::regress_phase`]: flat row-major
    /// outputs, `means` gets `phases.len() * D` values and `covs`
    /// `phases.len() * D * D`, where D = `self.dim() - 1`.
    pub fn regress_phase_into(&self, phases: &[f64], means: &mut Vec<f64>, covs: &mut Vec<f64>) {
        let outputs: Vec<usize> = (1..self.dim()).collect();
        let plan = GmrPlan::new(self, &[0], &outputs)
            .unwrap_or_else(|e| panic!("Gmm::regress_phase_into: {e}"));
        plan.predict_many_into(phases, means, covs);
    }
}

/// [`GmrPlan::predict_1d`] as an operation that pulp compiles per
/// instruction set.
struct Predict1d<'a, const Q: usize> {
    plan: &'a GmrPlan,
    t: &'a [f64],
    means: &'a mut [f64],
    covs: &'a mut [f64],
}

impl<const Q: usize> pulp::WithSimd for Predict1d<'_, Q> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        self.plan
            .predict_1d_body::<Q>(self.t, self.means, self.covs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Component;
    use crate::linalg::log_sum_exp;

    fn model() -> Gmm {
        let c = |w: f64, m: [f64; 3], s: [f64; 9]| Component {
            weight: w,
            mean: DVector::from_column_slice(&m),
            covariance: DMatrix::from_row_slice(3, 3, &s),
        };
        Gmm::new(vec![
            c(
                0.3,
                [0.1, 0.0, 0.0],
                [
                    0.01, 0.002, 0.001, 0.002, 0.004, 0.0005, 0.001, 0.0005, 0.003,
                ],
            ),
            c(
                0.5,
                [0.5, 0.05, 0.02],
                [
                    0.02, -0.003, 0.002, -0.003, 0.005, -0.001, 0.002, -0.001, 0.004,
                ],
            ),
            c(
                0.2,
                [0.9, 0.1, 0.0],
                [0.01, 0.001, 0.0, 0.001, 0.002, 0.0, 0.0, 0.0, 0.001],
            ),
        ])
        .unwrap()
    }

    /// Straight from Eq. 5-7 with nalgebra inverses, for comparison.
    fn naive(
        g: &Gmm,
        inputs: &[usize],
        outputs: &[usize],
        x: &[f64],
    ) -> (DVector<f64>, DMatrix<f64>) {
        let sub = |m: &DMatrix<f64>, r: &[usize], c: &[usize]| {
            DMatrix::from_fn(r.len(), c.len(), |i, j| m[(r[i], c[j])])
        };
        let xv = DVector::from_column_slice(x);
        let mut logw = vec![];
        let mut mus = vec![];
        let mut covs = vec![];
        for c in g.components() {
            let sii = sub(&c.covariance, inputs, inputs);
            let soi = sub(&c.covariance, outputs, inputs);
            let soo = sub(&c.covariance, outputs, outputs);
            let inv = sii.clone().try_inverse().unwrap();
            let mi = DVector::from_iterator(inputs.len(), inputs.iter().map(|&i| c.mean[i]));
            let mo = DVector::from_iterator(outputs.len(), outputs.iter().map(|&i| c.mean[i]));
            let dx = &xv - &mi;
            let maha = (dx.transpose() * &inv * &dx)[(0, 0)];
            logw.push(
                c.weight.ln()
                    - 0.5 * (inputs.len() as f64 * LN_2PI + sii.determinant().ln())
                    - 0.5 * maha,
            );
            mus.push(&mo + &soi * &inv * &dx);
            covs.push(&soo - &soi * &inv * soi.transpose());
        }
        let lse = log_sum_exp(&logw);
        let h: Vec<f64> = logw.iter().map(|v| (v - lse).exp()).collect();
        let q = outputs.len();
        let mut mu = DVector::zeros(q);
        let mut s = DMatrix::zeros(q, q);
        for k in 0..h.len() {
            mu += h[k] * &mus[k];
            s += h[k] * (&covs[k] + &mus[k] * mus[k].transpose());
        }
        s -= &mu * mu.transpose();
        (mu, s)
    }

    #[test]
    fn matches_the_textbook_formula() {
        let g = model();
        for (inp, out) in [
            (vec![0], vec![1, 2]),
            (vec![0, 2], vec![1]),
            (vec![1], vec![0, 2]),
        ] {
            let qs: Vec<Vec<f64>> = (0..7)
                .map(|j| {
                    inp.iter()
                        .map(|&i| -0.1 + 0.2 * j as f64 + 0.01 * i as f64)
                        .collect()
                })
                .collect();
            let got = g.conditional(&inp, &out, &qs);
            for (c, x) in got.iter().zip(&qs) {
                let (m, s) = naive(&g, &inp, &out, x);
                assert!((&c.mean - &m).amax() < 1e-12, "{} vs {}", c.mean, m);
                assert!(
                    (&c.covariance - &s).amax() < 1e-10,
                    "{} vs {}",
                    c.covariance,
                    s
                );
            }
        }
    }

    #[test]
    fn flat_and_struct_variants_agree() {
        let g = model();
        let phases: Vec<f64> = (0..50).map(|i| i as f64 / 49.0).collect();
        let a = g.regress_phase(&phases);
        let (mut m, mut c) = (Vec::new(), Vec::new());
        g.regress_phase_into(&phases, &mut m, &mut c);
        assert_eq!(m.len(), 100);
        assert_eq!(c.len(), 200);
        for (j, cond) in a.iter().enumerate() {
            assert_eq!(cond.mean.as_slice(), &m[2 * j..2 * j + 2]);
            for r in 0..2 {
                for t in 0..2 {
                    assert_eq!(cond.covariance[(r, t)], c[4 * j + 2 * r + t]);
                }
            }
            assert_eq!(cond.covariance[(0, 1)], cond.covariance[(1, 0)]);
        }
    }

    #[test]
    fn phase_responsibilities_match_the_marginal() {
        let g = model();
        let h = g.phase_responsibilities(&[0.0, 0.3, 2.0]);
        for (row, s) in h.iter().zip([0.0, 0.3, 2.0]) {
            assert!((row.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            // Against the 1-D marginal densities directly.
            let dens: Vec<f64> = g
                .components()
                .iter()
                .map(|c| {
                    let v = c.covariance[(0, 0)];
                    c.weight * (-(s - c.mean[0]).powi(2) / (2.0 * v)).exp()
                        / (std::f64::consts::TAU * v).sqrt()
                })
                .collect();
            let z: f64 = dens.iter().sum();
            for (a, b) in row.iter().zip(&dens) {
                assert!((a - b / z).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn far_queries_stay_finite() {
        let g = model();
        for c in g.regress_phase(&[-100.0, 100.0]) {
            assert!(c.mean.iter().all(|v| v.is_finite()));
            assert!(c.covariance.iter().all(|v| v.is_finite()));
        }
    }

    #[test]
    fn invalid_splits_are_rejected() {
        let g = model();
        assert!(GmrPlan::new(&g, &[0], &[0]).is_err());
        assert!(GmrPlan::new(&g, &[0], &[3]).is_err());
        assert!(GmrPlan::new(&g, &[], &[1]).is_err());
        let p = GmrPlan::new(&g, &[0, 1], &[2]).unwrap();
        assert_eq!(
            (p.n_inputs(), p.n_outputs(), p.inputs()),
            (2, 1, &[0usize, 1][..])
        );
    }
}
