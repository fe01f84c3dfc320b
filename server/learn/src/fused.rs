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
//! bit-for-bit reproducible on a given CPU (see [`Fused::pass`] for the
//! AVX2 + FMA and the portable versions).
use crate::LearnError;
use crate::linalg::{LN_2PI, chol_logdet, cholesky_in_place, exp_nonpos_with, madd};

/// Samples per block (the block's K x BLOCK log-densities stay in L1 for
/// the usual K <= 10).
pub(crate) const BLOCK: usize = 256;
/// Factors per lane in one product of the log-likelihood's sums.
const PRODUCT: usize = 32;
/// Interleaved partial sums of the statistics and of the log-likelihood
/// (four: one AVX2 vector of f64); [`BLOCK`] is a multiple of it.
const LANES: usize = 4;

/// [`Fused::pass`] as an operation that pulp compiles per instruction set;
/// `FMA`: products and sums fused (one rounding), for AVX2 + FMA.
struct Pass<'a, const D: usize, const FMA: bool>(&'a mut Fused<D>);

impl<const D: usize, const FMA: bool> pulp::WithSimd for Pass<'_, D, FMA> {
    type Output = f64;
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) -> f64 {
        self.0.pass_body::<S, FMA>(simd)
    }
}

/// `a * b + c` on pulp vectors, fused when `FMA`.
#[inline(always)]
fn vmadd<S: pulp::Simd, const FMA: bool>(simd: S, a: S::f64s, b: S::f64s, c: S::f64s) -> S::f64s {
    if FMA {
        simd.mul_add_f64s(a, b, c)
    } else {
        simd.add_f64s(simd.mul_f64s(a, b), c)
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
    /// Per component, the largest log-density in the current block, and
    /// whether the block skips the component (see [`Fused::pass_body`]).
    skip: Vec<f64>,
    skipped: Vec<bool>,
    /// Whether the last pass fused its products and sums (the AVX2 + FMA
    /// version), for [`Fused::sample_log_likelihoods`].
    fma: bool,
}

/// Log joint densities `log_norm - |L^-1 (x - mu)|^2 / 2` of component `c`
/// for one block into `out`, and their running maximum per sample in `mx`
/// (set from the first component, `FIRST`); returns the largest of the
/// block's values. pulp vectors of four f64, as in
/// [`accumulate`]; the differences are subtracted as `s + (-l) z` and the
/// halving as `log_norm + (-1/2) q`, so that with `FMA` each is one fused
/// operation (without, the same values as `s - l z` and `log_norm - q / 2`).
#[inline(always)]
fn log_density<S: pulp::Simd, const D: usize, const FMA: bool, const FIRST: bool>(
    simd: S,
    c: &Comp<D>,
    col: &[&[S::f64s]; D],
    out: &mut [S::f64s],
    mx: &mut [S::f64s],
) -> f64 {
    let nq = out.len();
    let mx = &mut mx[..nq];
    let col: [&[S::f64s]; D] = std::array::from_fn(|a| &col[a][..nq]);
    let mu: [S::f64s; D] = std::array::from_fn(|a| simd.splat_f64s(c.mu[a]));
    let neg_l: [[S::f64s; D]; D] =
        std::array::from_fn(|a| std::array::from_fn(|j| simd.splat_f64s(-c.l[a][j])));
    let inv_diag: [S::f64s; D] = std::array::from_fn(|a| simd.splat_f64s(c.inv_diag[a]));
    let log_norm = simd.splat_f64s(c.log_norm);
    let neg_half = simd.splat_f64s(-0.5);
    let mut hi = simd.splat_f64s(f64::NEG_INFINITY);
    for q in 0..nq {
        let mut z = [log_norm; D];
        let mut sq = log_norm;
        for a in 0..D {
            let mut s = simd.sub_f64s(col[a][q], mu[a]);
            for j in 0..a {
                s = vmadd::<S, FMA>(simd, neg_l[a][j], z[j], s);
            }
            z[a] = simd.mul_f64s(s, inv_diag[a]);
            // `0 + z0^2 = z0^2` exactly: the first term starts the sum.
            sq = if a == 0 {
                simd.mul_f64s(z[a], z[a])
            } else {
                vmadd::<S, FMA>(simd, z[a], z[a], sq)
            };
        }
        let o = vmadd::<S, FMA>(simd, neg_half, sq, log_norm);
        out[q] = o;
        hi = simd.select_f64s(simd.greater_than_f64s(o, hi), o, hi);
        mx[q] = if FIRST {
            o
        } else {
            simd.select_f64s(simd.greater_than_f64s(o, mx[q]), o, mx[q])
        };
    }
    let hi: [f64; LANES] = pulp::cast(hi);
    hi.iter()
        .fold(f64::NEG_INFINITY, |a, &b| if b > a { b } else { a })
}

/// Adds one block's shifted statistics of component `c` to `st`: `e` holds
/// the block's unnormalised responsibilities, `inv` the reciprocals of the
/// samples' sums (0 for padding). Written with pulp's vectors of four f64,
/// which are AVX2 registers under [`pulp::x86::V3`] and four scalars under
/// [`pulp::Scalar256b`]: the same lane-wise operations in the same order, so
/// both give identical sums.
#[inline(always)]
fn accumulate<S: pulp::Simd, const D: usize, const FMA: bool>(
    simd: S,
    c: &Comp<D>,
    col: &[&[f64]; D],
    e: &[f64],
    inv: &[f64],
    st: &mut Stats<D>,
) {
    debug_assert_eq!(S::F64_LANES, LANES);
    let (e, _) = S::as_simd_f64s(e);
    let (inv, _) = S::as_simd_f64s(inv);
    let cv: [&[S::f64s]; D] = std::array::from_fn(|a| S::as_simd_f64s(col[a]).0);
    let mu: [S::f64s; D] = std::array::from_fn(|a| simd.splat_f64s(c.mu[a]));
    let nq = e.len();
    let inv = &inv[..nq];
    let cv: [&[S::f64s]; D] = std::array::from_fn(|a| &cv[a][..nq]);
    let zero = simd.splat_f64s(0.0);
    let mut a0 = zero;
    let mut a1 = [zero; D];
    let mut a2 = [[zero; D]; D];
    for q in 0..nq {
        let r = simd.mul_f64s(e[q], inv[q]);
        let d: [S::f64s; D] = std::array::from_fn(|a| simd.sub_f64s(cv[a][q], mu[a]));
        a0 = simd.add_f64s(a0, r);
        for a in 0..D {
            let ra = simd.mul_f64s(r, d[a]);
            a1[a] = simd.add_f64s(a1[a], ra);
            for j in 0..=a {
                a2[a][j] = vmadd::<S, FMA>(simd, ra, d[j], a2[a][j]);
            }
        }
    }
    let lanes = |v: S::f64s| -> f64 {
        let v: [f64; LANES] = pulp::cast(v);
        v[0] + v[1] + v[2] + v[3]
    };
    st.s0 += lanes(a0);
    for a in 0..D {
        st.s1[a] += lanes(a1[a]);
        for j in 0..=a {
            st.s2[a][j] += lanes(a2[a][j]);
        }
    }
}

impl<const D: usize> Fused<D> {
    /// `x` row-major, `n * D`.
    pub(crate) fn new(x: &[f64], n: usize, k: usize) -> Self {
        debug_assert_eq!(x.len(), n * D);
        let n_pad = n.div_ceil(LANES) * LANES;
        // Filled column by column (no zeroing first).
        let mut cols = Vec::with_capacity(D * n_pad);
        for a in 0..D {
            cols.extend(x.chunks_exact(D).map(|r| r[a]));
            cols.extend(std::iter::repeat_n(x[(n - 1) * D + a], n_pad - n));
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
            skip: vec![0.0; k],
            skipped: vec![false; k],
            fma: false,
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
    /// The body is compiled twice and chosen at run time: with AVX2 + FMA
    /// ([`pulp::x86::V3`]), every `a * b + c` of the kernels fused (one
    /// rounding), and portably ([`pulp::Scalar256b`], four scalars), unfused
    /// so that it stays fast without FMA hardware. Both run the same
    /// operations in the same order on vectors of four f64 (same summation
    /// orders); they differ only by that rounding.
    pub(crate) fn pass(&mut self) -> f64 {
        #[cfg(target_arch = "x86_64")]
        if let Some(v3) = pulp::x86::V3::try_new() {
            self.fma = true;
            return pulp::Simd::vectorize(v3, Pass::<D, true>(self));
        }
        self.fma = false;
        pulp::Simd::vectorize(pulp::Scalar256b, Pass::<D, false>(self))
    }

    #[inline(always)]
    fn pass_body<S: pulp::Simd, const FMA: bool>(&mut self, simd: S) -> f64 {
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
            // Log joint densities component by component, and their
            // running maximum per sample.
            {
                let cv: [&[S::f64s]; D] = std::array::from_fn(|a| S::as_simd_f64s(col[a]).0);
                let (mxv, _) = S::as_mut_simd_f64s(&mut mx[..len]);
                for (m, c) in self.comps.iter().enumerate() {
                    let (out, _) = S::as_mut_simd_f64s(&mut self.lj[m * BLOCK..m * BLOCK + len]);
                    self.skip[m] = if m == 0 {
                        log_density::<S, D, FMA, true>(simd, c, &cv, out, mxv)
                    } else {
                        log_density::<S, D, FMA, false>(simd, c, &cv, out, mxv)
                    };
                }
            }
            // A component whose every log-density in the block lies more
            // than 708 below the sample's maximum has exp = 0 exactly there
            // (see `exp_nonpos`), so zero responsibilities and statistics:
            // skipping its exps and statistics changes no bit. Tested
            // conservatively, block maximum against the smallest sample
            // maximum (`l_b - mx_b <= hi - lo`, also after rounding). The
            // log-densities are finite or -inf, never NaN (finite data,
            // finite means, Cholesky factors with positive finite diagonal).
            let lo = mx[..len]
                .iter()
                .fold(f64::INFINITY, |a, &b| if b < a { b } else { a });
            let skip: &mut [bool] = &mut self.skipped;
            for (f, &hi) in skip.iter_mut().zip(&self.skip) {
                *f = hi - lo < -708.0;
            }
            // One exp per entry.
            let sum = &mut sum[..len];
            sum.iter_mut().for_each(|v| *v = 0.0);
            for m in 0..k {
                if self.skipped[m] {
                    continue;
                }
                let row = &mut self.lj[m * BLOCK..m * BLOCK + len];
                for ((e, s), &mxb) in row.iter_mut().zip(sum.iter_mut()).zip(&mx[..len]) {
                    *e = exp_nonpos_with::<FMA>(*e - mxb);
                    *s += *e;
                }
            }
            // The block's log-likelihood `sum_b (mx_b + ln sum_b)` as
            // `sum mx + ln prod sum`, in LANES interleaved partial sums and
            // products: one libm `ln` per lane and block instead of one per
            // sample. Every `sum_b` lies in [1, K] (its largest term is
            // exp(0) = 1), so a lane's product of at most [`PRODUCT`] factors
            // neither underflows nor overflows for K < 2^31. Padding samples
            // contribute 0, 1 and a zero reciprocal.
            mx[real..len].iter_mut().for_each(|v| *v = 0.0);
            sum[real..].iter_mut().for_each(|v| *v = 1.0);
            {
                let one = simd.splat_f64s(1.0);
                let mut lane_mx = simd.splat_f64s(0.0);
                let (mxv, _) = S::as_simd_f64s(&mx[..len]);
                let (sv, _) = S::as_simd_f64s(sum);
                let (iv, _) = S::as_mut_simd_f64s(&mut inv[..len]);
                for ((iv, mxv), sv) in iv
                    .chunks_mut(PRODUCT)
                    .zip(mxv.chunks(PRODUCT))
                    .zip(sv.chunks(PRODUCT))
                {
                    let mut lane_prod = one;
                    for ((iv, &m), &s) in iv.iter_mut().zip(mxv).zip(sv) {
                        *iv = simd.div_f64s(one, s);
                        lane_mx = simd.add_f64s(lane_mx, m);
                        lane_prod = simd.mul_f64s(lane_prod, s);
                    }
                    let lane_prod: [f64; LANES] = pulp::cast(lane_prod);
                    for p in lane_prod {
                        total += p.ln();
                    }
                }
                let lane_mx: [f64; LANES] = pulp::cast(lane_mx);
                for m in lane_mx {
                    total += m;
                }
            }
            inv[real..len].iter_mut().for_each(|v| *v = 0.0);
            let inv = &inv[..len];
            // Shifted sufficient statistics, LANES samples at a time (one
            // vector of partial sums per statistic).
            for m in 0..k {
                if self.skipped[m] {
                    continue;
                }
                let e = &self.lj[m * BLOCK..m * BLOCK + len];
                accumulate::<S, D, FMA>(simd, &self.comps[m], &col, e, inv, &mut self.stats[m]);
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
        let point_ll = self.sample_log_likelihoods();
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| point_ll[a].total_cmp(&point_ll[b]).then(a.cmp(&b)));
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

    /// Per-sample log-likelihoods `mx + ln sum_m exp(l_m - mx)` under the
    /// constants of the last pass, with the pass's arithmetic (fused or not,
    /// as it was; `f64::mul_add` rounds as the FMA instructions do). Only the
    /// rare re-seeding needs them, so the pass itself keeps just the total.
    fn sample_log_likelihoods(&self) -> Vec<f64> {
        if self.fma {
            self.sample_log_likelihoods_with::<true>()
        } else {
            self.sample_log_likelihoods_with::<false>()
        }
    }

    fn sample_log_likelihoods_with<const FMA: bool>(&self) -> Vec<f64> {
        let mut lj = vec![0.0; self.comps.len()];
        (0..self.n)
            .map(|i| {
                for (o, c) in lj.iter_mut().zip(&self.comps) {
                    let mut z = [0.0; D];
                    let mut q = 0.0;
                    for a in 0..D {
                        let mut s = self.cols[a * self.n_pad + i] - c.mu[a];
                        for j in 0..a {
                            s = madd::<FMA>(-c.l[a][j], z[j], s);
                        }
                        z[a] = s * c.inv_diag[a];
                        q = if a == 0 {
                            z[a] * z[a]
                        } else {
                            madd::<FMA>(z[a], z[a], q)
                        };
                    }
                    *o = madd::<FMA>(-0.5, q, c.log_norm);
                }
                let mx = lj[1..]
                    .iter()
                    .fold(lj[0], |v, &l| if l > v { l } else { v });
                let sum: f64 = lj.iter().map(|&l| exp_nonpos_with::<FMA>(l - mx)).sum();
                mx + sum.ln()
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn workload() -> (Fused<3>, EmState) {
        workload_with(0.01, 3)
    }

    /// `var_t`: the components' variance along the phase; `demos` copies
    /// of the curve one after the other.
    fn workload_with(var_t: f64, demos: usize) -> (Fused<3>, EmState) {
        // An S-curve with a little per-sample wobble, 3 x 333 rows (n not a
        // multiple of the lanes, so padding is exercised), K = 5.
        let n = 999;
        let x: Vec<f64> = (0..n)
            .flat_map(|i| {
                let per = n / demos;
                let s = (i % per) as f64 / (per - 1) as f64;
                let j = (i / per) as f64;
                [
                    s,
                    0.05 * (std::f64::consts::TAU * s).sin() + 0.002 * j,
                    0.2 * s + 0.001 * ((i * 7919) % 13) as f64,
                ]
            })
            .collect();
        let k = 5;
        let mut st = EmState {
            weights: vec![0.2; k],
            means: (0..k)
                .flat_map(|m| {
                    let s = (m as f64 + 0.5) / k as f64;
                    [s, 0.05 * (std::f64::consts::TAU * s).sin(), 0.2 * s]
                })
                .collect(),
            covs: (0..k)
                .flat_map(|_| {
                    [
                        var_t,
                        0.0,
                        0.1 * var_t,
                        0.0,
                        0.001,
                        0.0,
                        0.1 * var_t,
                        0.0,
                        0.002,
                    ]
                })
                .collect(),
        };
        let mut f = Fused::<3>::new(&x, n, k);
        f.prepare(&mut st, 1e-6).unwrap();
        (f, st)
    }

    fn stats_bits(f: &Fused<3>) -> Vec<u64> {
        f.stats
            .iter()
            .flat_map(|s| {
                let mut v = vec![s.s0.to_bits()];
                v.extend(s.s1.iter().map(|x| x.to_bits()));
                v.extend(s.s2.iter().flatten().map(|x| x.to_bits()));
                v
            })
            .collect()
    }

    #[test]
    fn portable_and_avx2_passes_agree() {
        let (mut f, _) = workload();
        // Fused arithmetic on four scalars (`f64::mul_add` rounds once, as
        // the FMA instructions do): bit-identical to the AVX2 + FMA pass.
        let fused = pulp::Simd::vectorize(pulp::Scalar256b, Pass::<3, true>(&mut f));
        let fused_stats = stats_bits(&f);
        #[cfg(target_arch = "x86_64")]
        if let Some(v3) = pulp::x86::V3::try_new() {
            let avx2 = pulp::Simd::vectorize(v3, Pass::<3, true>(&mut f));
            assert_eq!(avx2.to_bits(), fused.to_bits());
            assert_eq!(stats_bits(&f), fused_stats);
        }
        // The unfused fallback differs from it only by rounding.
        let plain = pulp::Simd::vectorize(pulp::Scalar256b, Pass::<3, false>(&mut f));
        assert!(
            (plain - fused).abs() <= 1e-12 * fused.abs(),
            "{plain} {fused}"
        );
        assert!(fused.is_finite());
    }

    #[test]
    fn recomputed_sample_log_likelihoods_sum_to_the_pass_total() {
        let (mut f, _) = workload();
        let total = f.pass();
        let per_sample = f.sample_log_likelihoods();
        assert_eq!(per_sample.len(), f.n);
        let sum: f64 = per_sample.iter().sum();
        assert!((sum - total).abs() <= 1e-11 * total.abs(), "{sum} {total}");
    }

    #[test]
    fn skipped_components_change_nothing() {
        // Narrow components: most blocks lie far from most of them, so the
        // pass skips those (exp = 0 exactly); compare with a direct sum
        // over samples and components that skips nothing.
        let (mut f, _) = workload_with(1e-4, 1);
        let total = f.pass();
        // The last block (phases 0.77..1) skips the components at 0.1, 0.3.
        assert_eq!(f.skipped, [true, true, false, false, false]);
        let k = f.comps.len();
        let mut s0 = vec![0.0; k];
        let mut ll = 0.0;
        for i in 0..f.n {
            let lj: Vec<f64> = f
                .comps
                .iter()
                .map(|c| {
                    let mut z = [0.0; 3];
                    let mut q = 0.0;
                    for a in 0..3 {
                        let mut s = f.cols[a * f.n_pad + i] - c.mu[a];
                        for j in 0..a {
                            s -= c.l[a][j] * z[j];
                        }
                        z[a] = s * c.inv_diag[a];
                        q += z[a] * z[a];
                    }
                    c.log_norm - 0.5 * q
                })
                .collect();
            let mx = lj.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let sum: f64 = lj.iter().map(|l| (l - mx).exp()).sum();
            ll += mx + sum.ln();
            for m in 0..k {
                s0[m] += (lj[m] - mx).exp() / sum;
            }
        }
        assert!((ll - total).abs() <= 1e-10 * total.abs(), "{ll} {total}");
        for m in 0..k {
            let got = f.stats[m].s0;
            assert!(
                (got - s0[m]).abs() <= 1e-9 * f.n as f64,
                "{m}: {got} {}",
                s0[m]
            );
        }
    }
}
