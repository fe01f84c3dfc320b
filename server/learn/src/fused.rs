//! The EM hot loop for data of dimension D = 1..=4 (the skill layout
//! `[phase, x, y(, z)]` has D = 3 or 4): one fused pass per iteration.
//!
//! One pass over the data computes, for every sample and component, the log
//! joint density (Eq. 1, 4) through the Cholesky factor, the responsibilities
//! (Eq. 9) by log-sum-exp, the sample's log-likelihood, and accumulates the
//! M-step's sufficient statistics (Eq. 10-13) at once:
//! `Z_m = sum_i r_im`, `S1_m = sum_i r_im (x_i - c_m)` and
//! `S2_m = sum_i r_im (x_i - c_m)(x_i - c_m)^T`, shifted by the component's
//! current mean `c_m` (which the Mahalanobis distance needs anyway). The new
//! mean is `c_m + S1/Z`, the new covariance `S2/Z - (S1/Z)(S1/Z)^T + reg I`;
//! the shift keeps that difference free of cancellation, since the mean moves
//! little between iterations.
//!
//! Layout: the data are stored as columns (structure of arrays) and processed
//! in blocks of [`BLOCK`] samples, component by component, so that every inner
//! loop runs over contiguous samples with fixed-size (const-generic) arrays
//! and vectorises; the sums run in [`LANES`] interleaved partial sums. Nothing
//! is allocated per iteration. Summation orders are fixed, so a fit is
//! bit-for-bit reproducible.
use crate::LearnError;
use crate::linalg::{LN_2PI, chol_logdet, cholesky_in_place, exp_nonpos};

/// Samples per block (the block's K x BLOCK log-densities stay in L1).
pub(crate) const BLOCK: usize = 128;
/// Interleaved partial sums of the statistics.
const LANES: usize = 2;

/// [`Fused::pass`] as an operation that pulp compiles per instruction set.
struct Pass<'a, const D: usize>(&'a mut Fused<D>);

impl<const D: usize> pulp::WithSimd for Pass<'_, D> {
    type Output = f64;
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> f64 {
        self.0.pass_body()
    }
}

/// Per-component constants of one pass.
#[derive(Debug, Clone, Copy)]
struct Comp<const D: usize> {
    mu: [f64; D],
    /// Lower Cholesky factor (row a, column c < a used).
    l: [[f64; D]; D],
    inv_diag: [f64; D],
    /// `log pi_m - 0.5 (D ln 2pi + log|Sigma_m|)`.
    log_norm: f64,
}

/// Shifted sufficient statistics of one component.
#[derive(Debug, Clone, Copy)]
struct Stats<const D: usize> {
    s0: f64,
    s1: [f64; D],
    /// Lower triangle used.
    s2: [[f64; D]; D],
}

impl<const D: usize> Stats<D> {
    const ZERO: Self = Stats {
        s0: 0.0,
        s1: [0.0; D],
        s2: [[0.0; D]; D],
    };
}

/// Mixture parameters in flat form during EM.
#[derive(Debug, Clone)]
pub(crate) struct EmState {
    pub(crate) weights: Vec<f64>,
    /// `k * d`.
    pub(crate) means: Vec<f64>,
    /// `k * d * d`, row-major.
    pub(crate) covs: Vec<f64>,
}

/// Data, constants, statistics and scratch of a fused EM fit.
#[derive(Debug, Clone)]
pub(crate) struct Fused<const D: usize> {
    n: usize,
    /// `n` rounded up to a multiple of [`LANES`]; padding rows repeat the
    /// last sample and get zero responsibility.
    n_pad: usize,
    /// Column-major data, `D * n_pad`.
    cols: Vec<f64>,
    comps: Vec<Comp<D>>,
    stats: Vec<Stats<D>>,
    /// Log-densities then unnormalised responsibilities, `k * BLOCK`.
    lj: Vec<f64>,
    /// Per-sample log-likelihood of the last pass.
    pub(crate) point_ll: Vec<f64>,
}

impl<const D: usize> Fused<D> {
    /// `x` row-major, `n * D`.
    pub(crate) fn new(x: &[f64], n: usize, k: usize) -> Self {
        debug_assert_eq!(x.len(), n * D);
        let n_pad = n.div_ceil(LANES) * LANES;
        let mut cols = vec![0.0; D * n_pad];
        for i in 0..n_pad {
            let src = i.min(n - 1);
            for a in 0..D {
                cols[a * n_pad + i] = x[src * D + a];
            }
        }
        let zero = Comp {
            mu: [0.0; D],
            l: [[0.0; D]; D],
            inv_diag: [0.0; D],
            log_norm: 0.0,
        };
        Fused {
            n,
            n_pad,
            cols,
            comps: vec![zero; k],
            stats: vec![Stats::ZERO; k],
            lj: vec![0.0; k * BLOCK],
            point_ll: vec![0.0; n],
        }
    }

    /// Cholesky constants of `st`; a covariance that is numerically singular
    /// despite the ridge gets its ridge raised (x10, at most 8 times over all
    /// components) in `st`.
    pub(crate) fn prepare(&mut self, st: &mut EmState, reg: f64) -> Result<(), LearnError> {
        let mut attempts = 0;
        let mut m = 0;
        while m < self.comps.len() {
            let c = &mut st.covs[m * D * D..(m + 1) * D * D];
            let mut flat = [0.0; 16];
            flat[..D * D].copy_from_slice(c);
            if cholesky_in_place(&mut flat[..D * D], D) {
                let comp = &mut self.comps[m];
                for a in 0..D {
                    comp.mu[a] = st.means[m * D + a];
                    for b in 0..D {
                        comp.l[a][b] = flat[a * D + b];
                    }
                    comp.inv_diag[a] = 1.0 / flat[a * D + a];
                }
                comp.log_norm =
                    st.weights[m].ln() - 0.5 * (D as f64 * LN_2PI + chol_logdet(&flat[..D * D], D));
                m += 1;
                continue;
            }
            attempts += 1;
            if attempts >= 8 {
                return Err(LearnError::Numerical(
                    "a covariance stayed singular after raising its ridge; raise reg_covar or check for duplicated data".into(),
                ));
            }
            let tr = (0..D).map(|i| c[i * D + i].abs()).sum::<f64>() / D as f64;
            let bump = (reg * 10.0).max(1e-10 * tr).max(1e-12);
            for i in 0..D {
                c[i * D + i] += bump;
            }
        }
        Ok(())
    }

    /// One fused E + M-statistics pass with the constants of the last
    /// [`Fused::prepare`]; returns the total log-likelihood.
    ///
    /// The body is compiled once more with the CPU's wider vector
    /// instructions (AVX2 on x86-64, chosen at run time), so the loops below
    /// vectorise four samples wide where the CPU allows it. The operations
    /// and their order stay the same in both versions: Rust contracts no
    /// `a * b + c` into an FMA, and the vectoriser does not reorder sums.
    pub(crate) fn pass(&mut self) -> f64 {
        pulp::Arch::new().dispatch(Pass(self))
    }

    #[inline(always)]
    fn pass_body(&mut self) -> f64 {
        let (n, n_pad, k) = (self.n, self.n_pad, self.comps.len());
        self.stats.iter_mut().for_each(|s| *s = Stats::ZERO);
        let mut mx = [0.0; BLOCK];
        let mut sum = [0.0; BLOCK];
        let mut inv = [0.0; BLOCK];
        let mut total = 0.0;
        let mut i0 = 0;
        while i0 < n_pad {
            let len = BLOCK.min(n_pad - i0);
            let real = len.min(n - i0);
            let col: [&[f64]; D] =
                std::array::from_fn(|a| &self.cols[a * n_pad + i0..a * n_pad + i0 + len]);
            // Log joint densities, component by component.
            for (m, c) in self.comps.iter().enumerate() {
                let out = &mut self.lj[m * BLOCK..m * BLOCK + len];
                for (b, o) in out.iter_mut().enumerate() {
                    let mut z = [0.0; D];
                    let mut q = 0.0;
                    for a in 0..D {
                        let mut s = col[a][b] - c.mu[a];
                        for j in 0..a {
                            s -= c.l[a][j] * z[j];
                        }
                        z[a] = s * c.inv_diag[a];
                        q += z[a] * z[a];
                    }
                    *o = c.log_norm - 0.5 * q;
                }
            }
            // Log-sum-exp per sample, one exp per entry.
            let (mx, sum, inv) = (&mut mx[..len], &mut sum[..len], &mut inv[..len]);
            mx.copy_from_slice(&self.lj[..len]);
            for m in 1..k {
                for (v, &l) in mx.iter_mut().zip(&self.lj[m * BLOCK..m * BLOCK + len]) {
                    *v = if l > *v { l } else { *v };
                }
            }
            sum.iter_mut().for_each(|v| *v = 0.0);
            for m in 0..k {
                let row = &mut self.lj[m * BLOCK..m * BLOCK + len];
                for ((e, s), &mxb) in row.iter_mut().zip(sum.iter_mut()).zip(mx.iter()) {
                    *e = exp_nonpos(*e - mxb);
                    *s += *e;
                }
            }
            for b in 0..real {
                let lse = mx[b] + sum[b].ln();
                self.point_ll[i0 + b] = lse;
                total += lse;
                inv[b] = 1.0 / sum[b];
            }
            inv[real..].iter_mut().for_each(|v| *v = 0.0);
            // Shifted sufficient statistics.
            for m in 0..k {
                let c = &self.comps[m];
                let e = &self.lj[m * BLOCK..m * BLOCK + len];
                let mut a0 = [0.0; LANES];
                let mut a1 = [[0.0; LANES]; D];
                let mut a2 = [[[0.0; LANES]; D]; D];
                for q in (0..len).step_by(LANES) {
                    for lane in 0..LANES {
                        let b = q + lane;
                        let r = e[b] * inv[b];
                        let d: [f64; D] = std::array::from_fn(|a| col[a][b] - c.mu[a]);
                        a0[lane] += r;
                        for a in 0..D {
                            let ra = r * d[a];
                            a1[a][lane] += ra;
                            for j in 0..=a {
                                a2[a][j][lane] += ra * d[j];
                            }
                        }
                    }
                }
                let s = &mut self.stats[m];
                s.s0 += a0.iter().sum::<f64>();
                for a in 0..D {
                    s.s1[a] += a1[a].iter().sum::<f64>();
                    for j in 0..=a {
                        s.s2[a][j] += a2[a][j].iter().sum::<f64>();
                    }
                }
            }
            i0 += len;
        }
        total
    }

    /// M-step (Eq. 10-13) from the statistics of the last pass, with the ridge
    /// on the diagonal. A component whose mass `Z_m` fell below `1e-10 * n` is
    /// re-seeded at the sample with the lowest log-likelihood, with the pooled
    /// covariance of the others. Returns the number of re-seeded components.
    pub(crate) fn m_step(&self, st: &mut EmState, reg: f64) -> usize {
        let (n, k) = (self.n, self.comps.len());
        let floor = 1e-10 * n as f64;
        let mut n_empty = 0;
        for m in 0..k {
            let s = &self.stats[m];
            let nk = s.s0;
            if nk <= floor {
                n_empty += 1;
                continue;
            }
            let c = &self.comps[m];
            let dm: [f64; D] = std::array::from_fn(|a| s.s1[a] / nk);
            let cov = &mut st.covs[m * D * D..(m + 1) * D * D];
            for a in 0..D {
                st.means[m * D + a] = c.mu[a] + dm[a];
                for j in 0..=a {
                    let v = s.s2[a][j] / nk - dm[a] * dm[j];
                    cov[a * D + j] = v;
                    cov[j * D + a] = v;
                }
                cov[a * D + a] += reg;
            }
            st.weights[m] = nk / n as f64;
        }
        if n_empty > 0 {
            self.reseed(st, reg);
        }
        n_empty
    }

    /// Re-seeds the components without mass (see [`Fused::m_step`]).
    fn reseed(&self, st: &mut EmState, reg: f64) {
        let (n, k) = (self.n, self.comps.len());
        let floor = 1e-10 * n as f64;
        let empty: Vec<usize> = (0..k).filter(|&m| self.stats[m].s0 <= floor).collect();
        let mut pooled = [0.0; 16];
        let mut wsum = 0.0;
        for m in 0..k {
            let nk = self.stats[m].s0;
            if nk > floor {
                for idx in 0..D * D {
                    pooled[idx] += nk * st.covs[m * D * D + idx];
                }
                wsum += nk;
            }
        }
        if wsum > 0.0 {
            pooled.iter_mut().for_each(|v| *v /= wsum);
        } else {
            for a in 0..D {
                pooled[a * D + a] = reg.max(1e-12);
            }
        }
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| {
            self.point_ll[a]
                .total_cmp(&self.point_ll[b])
                .then(a.cmp(&b))
        });
        for (slot, &m) in empty.iter().enumerate() {
            let i = order[slot.min(n - 1)];
            for a in 0..D {
                st.means[m * D + a] = self.cols[a * self.n_pad + i];
            }
            st.covs[m * D * D..(m + 1) * D * D].copy_from_slice(&pooled[..D * D]);
            st.weights[m] = 1.0 / n as f64;
        }
        let s: f64 = st.weights.iter().sum();
        st.weights.iter_mut().for_each(|w| *w /= s);
    }
}
