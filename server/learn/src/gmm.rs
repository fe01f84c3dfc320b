//! Gaussian mixture model (Eq. 1-4) fitted by EM (Eq. 9-13).
//!
//! The density is `p(x | theta) = sum_m pi_m N(x | mu_m, Sigma_m)` (Eq. 1) with
//! weights satisfying Eq. 2-3 and Gaussian components of Eq. 4. EM alternates
//! the E-step (responsibilities, Eq. 9-10) and the M-step (Eq. 11-13) until the
//! mean log-likelihood per sample gains less than a tolerance.
//!
//! Numerics: every density is evaluated in the log domain through a Cholesky
//! factor of the covariance, responsibilities are normalised with
//! log-sum-exp, a ridge `reg_covar` is added to every covariance diagonal in
//! the M-step, and components that lose all their mass are re-seeded at the
//! worst-explained sample. All random choices come from a `ChaCha8Rng` seeded
//! from [`GmmParams::seed`] (restart `r` uses stream `r`), so a fit is
//! bit-for-bit reproducible.
use crate::LearnError;
use crate::fused::{EmState, Fused};
use crate::linalg::{LN_2PI, chol_logdet, cholesky_in_place, log_sum_exp, mahalanobis_sq};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Tolerance on the sum of the weights accepted by [`Gmm::new`] (then renormalised).
pub const WEIGHT_SUM_TOLERANCE: f64 = 1e-6;

/// One Gaussian component: weight pi_m, mean mu_m, covariance Sigma_m (Eq. 1, 4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Component {
    /// Mixing weight in (0, 1) (Eq. 2-3).
    pub weight: f64,
    /// Mean.
    pub mean: DVector<f64>,
    /// Covariance, symmetric positive definite.
    pub covariance: DMatrix<f64>,
}

/// A Gaussian mixture model over vectors of a fixed dimension (Eq. 1).
///
/// Always valid: construction ([`Gmm::new`]) and deserialisation check the
/// dimensions, the weights and that every covariance is SPD.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "GmmRepr", into = "GmmRepr")]
pub struct Gmm {
    components: Vec<Component>,
}

#[derive(Serialize, Deserialize)]
struct GmmRepr {
    components: Vec<Component>,
}

impl TryFrom<GmmRepr> for Gmm {
    type Error = LearnError;
    fn try_from(r: GmmRepr) -> Result<Self, LearnError> {
        Gmm::new(r.components)
    }
}

impl From<Gmm> for GmmRepr {
    fn from(g: Gmm) -> Self {
        GmmRepr {
            components: g.components,
        }
    }
}

/// Per-component constants precomputed once for many density evaluations:
/// `log pi_m - (D ln 2pi + ln|Sigma_m|) / 2` and the Cholesky factor.
#[derive(Debug, Clone)]
pub(crate) struct Prepared {
    pub(crate) k: usize,
    pub(crate) d: usize,
    /// `log pi_m - 0.5 (d ln 2pi + log|Sigma_m|)`.
    pub(crate) log_norm: Vec<f64>,
    /// Means, `k * d`.
    pub(crate) means: Vec<f64>,
    /// Lower Cholesky factors, `k * d * d`.
    pub(crate) chol: Vec<f64>,
}

impl Prepared {
    /// `log pi_m + log N(x | mu_m, Sigma_m)` for every m into `out` (Eq. 1, 4).
    #[inline]
    pub(crate) fn log_joint(&self, x: &[f64], out: &mut [f64], scratch: &mut [f64]) {
        let d = self.d;
        for m in 0..self.k {
            let l = &self.chol[m * d * d..(m + 1) * d * d];
            let mu = &self.means[m * d..(m + 1) * d];
            out[m] = self.log_norm[m] - 0.5 * mahalanobis_sq(l, d, x, mu, scratch);
        }
    }
}

/// Builds the Cholesky-based constants of a component list; `None` if a
/// covariance is not positive definite (index returned in the error).
fn prepare_flat(weights: &[f64], means: &[f64], covs: &[f64], d: usize) -> Result<Prepared, usize> {
    let k = weights.len();
    let mut chol = covs.to_vec();
    let mut log_norm = Vec::with_capacity(k);
    for m in 0..k {
        let l = &mut chol[m * d * d..(m + 1) * d * d];
        if !cholesky_in_place(l, d) {
            return Err(m);
        }
        log_norm.push(weights[m].ln() - 0.5 * (d as f64 * LN_2PI + chol_logdet(l, d)));
    }
    Ok(Prepared {
        k,
        d,
        log_norm,
        means: means.to_vec(),
        chol,
    })
}

impl Gmm {
    /// Builds a model, checking dimensions, weights (finite, positive, summing
    /// to 1 within [`WEIGHT_SUM_TOLERANCE`]; they are renormalised, Eq. 2-3) and
    /// that covariances are finite, symmetric and positive definite (Eq. 4).
    pub fn new(mut components: Vec<Component>) -> Result<Self, LearnError> {
        if components.is_empty() {
            return Err(LearnError::InvalidModel(
                "a mixture needs at least one component".into(),
            ));
        }
        let d = components[0].mean.len();
        if d == 0 {
            return Err(LearnError::InvalidModel(
                "component means have dimension 0".into(),
            ));
        }
        let mut sum = 0.0;
        for (m, c) in components.iter().enumerate() {
            if c.mean.len() != d {
                return Err(LearnError::InvalidModel(format!(
                    "component {m} has mean dimension {} but component 0 has {d}",
                    c.mean.len()
                )));
            }
            if c.covariance.nrows() != d || c.covariance.ncols() != d {
                return Err(LearnError::InvalidModel(format!(
                    "component {m} covariance is {}x{}, expected {d}x{d}",
                    c.covariance.nrows(),
                    c.covariance.ncols()
                )));
            }
            if !(c.weight.is_finite() && c.weight > 0.0) {
                return Err(LearnError::InvalidModel(format!(
                    "component {m} weight {} must be finite and > 0",
                    c.weight
                )));
            }
            if c.mean.iter().any(|v| !v.is_finite()) {
                return Err(LearnError::InvalidModel(format!(
                    "component {m} mean has a non-finite entry"
                )));
            }
            if c.covariance.iter().any(|v| !v.is_finite()) {
                return Err(LearnError::InvalidModel(format!(
                    "component {m} covariance has a non-finite entry"
                )));
            }
            let scale = c.covariance.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            for i in 0..d {
                for j in 0..i {
                    let (a, b) = (c.covariance[(i, j)], c.covariance[(j, i)]);
                    if (a - b).abs() > 1e-9 * scale.max(f64::MIN_POSITIVE) {
                        return Err(LearnError::InvalidModel(format!(
                            "component {m} covariance is not symmetric at ({i},{j}): {a} vs {b}"
                        )));
                    }
                }
            }
            let mut flat: Vec<f64> = (0..d * d)
                .map(|idx| c.covariance[(idx / d, idx % d)])
                .collect();
            if !cholesky_in_place(&mut flat, d) {
                return Err(LearnError::InvalidModel(format!(
                    "component {m} covariance is not positive definite"
                )));
            }
            sum += c.weight;
        }
        if (sum - 1.0).abs() > WEIGHT_SUM_TOLERANCE {
            return Err(LearnError::InvalidModel(format!(
                "weights sum to {sum}, expected 1"
            )));
        }
        // Renormalise only beyond rounding noise, so that a serialised model
        // reads back bit-identical.
        if (sum - 1.0).abs() > 1e-14 {
            for c in &mut components {
                c.weight /= sum;
            }
        }
        Ok(Self { components })
    }
    /// The components.
    pub fn components(&self) -> &[Component] {
        &self.components
    }
    /// Number of components K.
    pub fn n_components(&self) -> usize {
        self.components.len()
    }
    /// Dimension of the modelled vectors.
    pub fn dim(&self) -> usize {
        self.components[0].mean.len()
    }
    /// Number of free parameters with full covariances:
    /// `(K - 1) + K d + K d (d + 1) / 2` (used by BIC/AIC).
    pub fn n_parameters(&self) -> usize {
        n_parameters(self.n_components(), self.dim())
    }

    /// Flattened weights, means and covariances.
    fn flat(&self) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let d = self.dim();
        let w = self.components.iter().map(|c| c.weight).collect();
        let mut mu = Vec::with_capacity(self.n_components() * d);
        let mut cov = Vec::with_capacity(self.n_components() * d * d);
        for c in &self.components {
            mu.extend(c.mean.iter());
            for i in 0..d {
                for j in 0..d {
                    cov.push(c.covariance[(i, j)]);
                }
            }
        }
        (w, mu, cov)
    }

    pub(crate) fn prepared(&self) -> Prepared {
        let (w, mu, cov) = self.flat();
        // A Gmm is only built from SPD covariances (checked by their Cholesky factor).
        #[allow(clippy::expect_used)]
        let prepared =
            prepare_flat(&w, &mu, &cov, self.dim()).expect("Gmm invariant: covariances are SPD");
        prepared
    }

    /// Log-density log p(x | theta) (Eq. 1 with Eq. 4), computed with log-sum-exp.
    ///
    /// # Panics
    /// If `x.len() != self.dim()`.
    pub fn log_pdf(&self, x: &DVector<f64>) -> f64 {
        assert_eq!(x.len(), self.dim(), "log_pdf: query dimension");
        let p = self.prepared();
        let mut lj = vec![0.0; p.k];
        let mut s = vec![0.0; p.d];
        p.log_joint(x.as_slice(), &mut lj, &mut s);
        log_sum_exp(&lj)
    }

    /// Total log-likelihood `sum_i log p(x_i | theta)` of many rows (Eq. 1).
    ///
    /// # Panics
    /// If a row does not have `self.dim()` entries.
    pub fn log_likelihood(&self, rows: &[Vec<f64>]) -> f64 {
        let p = self.prepared();
        let mut lj = vec![0.0; p.k];
        let mut s = vec![0.0; p.d];
        rows.iter()
            .map(|r| {
                assert_eq!(r.len(), p.d, "log_likelihood: row dimension");
                p.log_joint(r, &mut lj, &mut s);
                log_sum_exp(&lj)
            })
            .sum()
    }

    /// Responsibilities of each component for `x` (Eq. 9); they sum to 1.
    ///
    /// # Panics
    /// If `x.len() != self.dim()`.
    pub fn responsibilities(&self, x: &DVector<f64>) -> Vec<f64> {
        assert_eq!(x.len(), self.dim(), "responsibilities: query dimension");
        let p = self.prepared();
        let mut lj = vec![0.0; p.k];
        let mut s = vec![0.0; p.d];
        p.log_joint(x.as_slice(), &mut lj, &mut s);
        let lse = log_sum_exp(&lj);
        lj.iter().map(|v| (v - lse).exp()).collect()
    }
    /// Returns a copy with component `i`'s mean replaced (used by the planner's
    /// component adjustment; every other component stays bit-identical).
    pub fn with_mean(&self, i: usize, mean: DVector<f64>) -> Self {
        let mut g = self.clone();
        g.components[i].mean = mean;
        g
    }
}

/// Number of free parameters of a full-covariance GMM: `(K-1) + K d + K d (d+1)/2`.
pub fn n_parameters(k: usize, d: usize) -> usize {
    (k - 1) + k * d + k * d * (d + 1) / 2
}

/// Validated EM parameters (builder, in the style of linfa's `GmmParams`).
///
/// `GmmParams::new(6)` with its defaults is exactly the `lfd bench` "fit"
/// benchmark workload: full covariances, ridge 1e-6, greedy k-means++ seeding
/// (each sample starts with its nearest seed), stop when the mean log-likelihood per sample gains less
/// than 1e-3, at most 100 iterations, one restart.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GmmParams {
    /// Number of components K.
    pub n_components: usize,
    /// Iteration limit.
    pub max_iter: usize,
    /// Stop when the mean log-likelihood per sample gains less than this.
    pub tolerance: f64,
    /// Ridge added to each covariance diagonal.
    pub reg_covar: f64,
    /// Number of restarts (best log-likelihood kept).
    pub n_init: usize,
    /// Seed of every random choice.
    pub seed: u64,
}

impl GmmParams {
    /// Defaults: 100 iterations, tolerance 1e-3, ridge 1e-6, 1 restart, seed 0.
    pub fn new(n_components: usize) -> Self {
        Self {
            n_components,
            max_iter: 100,
            tolerance: 1e-3,
            reg_covar: 1e-6,
            n_init: 1,
            seed: 0,
        }
    }
    /// Sets the iteration limit.
    pub fn max_iter(mut self, v: usize) -> Self {
        self.max_iter = v;
        self
    }
    /// Sets the tolerance on the mean log-likelihood gain.
    pub fn tolerance(mut self, v: f64) -> Self {
        self.tolerance = v;
        self
    }
    /// Sets the covariance ridge.
    pub fn reg_covar(mut self, v: f64) -> Self {
        self.reg_covar = v;
        self
    }
    /// Sets the number of restarts.
    pub fn n_init(mut self, v: usize) -> Self {
        self.n_init = v;
        self
    }
    /// Sets the seed.
    pub fn seed(mut self, v: u64) -> Self {
        self.seed = v;
        self
    }

    /// Checks the parameters themselves (not the data).
    pub fn validate(&self) -> Result<(), LearnError> {
        let bad = |name, problem: String| Err(LearnError::InvalidParameter { name, problem });
        if self.n_components == 0 {
            return bad(
                "components",
                "K=0: a mixture needs at least 1 component; use K >= 1".into(),
            );
        }
        if self.max_iter == 0 {
            return bad("max_iter", "must be at least 1".into());
        }
        if !(self.tolerance.is_finite() && self.tolerance >= 0.0) {
            return bad(
                "tolerance",
                format!("{} must be finite and >= 0 (e.g. 1e-3)", self.tolerance),
            );
        }
        if !(self.reg_covar.is_finite() && self.reg_covar >= 0.0) {
            return bad(
                "reg_covar",
                format!("{} must be finite and >= 0 (e.g. 1e-6)", self.reg_covar),
            );
        }
        if self.n_init == 0 {
            return bad("restarts", "must be at least 1".into());
        }
        Ok(())
    }

    /// Checks the data against the parameters and flattens it (row-major).
    fn flatten(&self, data: &[Vec<f64>]) -> Result<(Vec<f64>, usize, usize), LearnError> {
        self.validate()?;
        if data.is_empty() {
            return Err(LearnError::InvalidParameter {
                name: "data",
                problem: "no samples to fit".into(),
            });
        }
        let d = data[0].len();
        if d == 0 {
            return Err(LearnError::InvalidParameter {
                name: "data",
                problem: "rows have dimension 0".into(),
            });
        }
        let mut flat = Vec::with_capacity(data.len() * d);
        for (i, r) in data.iter().enumerate() {
            if r.len() != d {
                return Err(LearnError::InvalidParameter {
                    name: "data",
                    problem: format!("row {i} has {} values, row 0 has {d}", r.len()),
                });
            }
            if let Some(j) = r.iter().position(|v| !v.is_finite()) {
                return Err(LearnError::InvalidParameter {
                    name: "data",
                    problem: format!("row {i} column {j} is not finite ({})", r[j]),
                });
            }
            for &v in r {
                flat.push(v);
            }
        }
        if !has_distinct_rows(data, self.n_components) {
            let distinct = count_distinct(data);
            return Err(LearnError::InvalidParameter {
                name: "components",
                problem: format!(
                    "K={} exceeds the {distinct} distinct samples; lower K",
                    self.n_components
                ),
            });
        }
        Ok((flat, data.len(), d))
    }

    /// Fits a GMM to `data` (one row per sample) with EM (Eq. 9-13), k-means++
    /// seeding (each sample starts with its nearest seed), `n_init` restarts (the highest final
    /// log-likelihood wins; ties keep the earliest restart).
    /// `on_iter(iteration, mean_log_likelihood)` is called after every EM step
    /// (iterations restart from 1 for each restart).
    /// Errors say what to change (e.g. "K=12 exceeds the 9 distinct samples; lower K").
    pub fn fit(
        &self,
        data: &[Vec<f64>],
        on_iter: &mut dyn FnMut(usize, f64),
    ) -> Result<(Gmm, FitReport), LearnError> {
        let (x, n, d) = self.flatten(data)?;
        let k = self.n_components;
        let mut best: Option<(Gmm, FitReport)> = None;
        for r in 0..self.n_init {
            let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
            rng.set_stream(r as u64);
            // Compiled once more for AVX2 and chosen at run time, as the EM
            // pass (same operations; Rust contracts nothing into an FMA).
            let state = pulp::Arch::new().dispatch(Start {
                x: &x,
                n,
                d,
                k,
                reg: self.reg_covar,
                rng: &mut rng,
            });
            let fitted = self.em(&x, n, d, state, on_iter)?;
            let better = match &best {
                None => true,
                Some((_, rep)) => fitted.1.log_likelihood > rep.log_likelihood,
            };
            if better {
                best = Some(fitted);
            }
        }
        // `n_init >= 1` is validated, so the loop ran at least once.
        #[allow(clippy::expect_used)]
        let best = best.expect("n_init >= 1");
        Ok(best)
    }

    /// Warm-started EM (incremental training hook, beyond the paper): starts
    /// from the components of `init` instead of k-means, e.g. to refine a
    /// trained skill after a new demonstration arrived without refitting from
    /// scratch. `n_init` is ignored (the start is deterministic); K is taken from
    /// `init`.
    pub fn fit_from(
        &self,
        init: &Gmm,
        data: &[Vec<f64>],
        on_iter: &mut dyn FnMut(usize, f64),
    ) -> Result<(Gmm, FitReport), LearnError> {
        let params = GmmParams {
            n_components: init.n_components(),
            ..self.clone()
        };
        let (x, n, d) = params.flatten(data)?;
        if d != init.dim() {
            return Err(LearnError::InvalidParameter {
                name: "data",
                problem: format!(
                    "rows have {d} values but the initial model has dimension {}",
                    init.dim()
                ),
            });
        }
        let (w, mu, cov) = init.flat();
        params.em(
            &x,
            n,
            d,
            EmState {
                weights: w,
                means: mu,
                covs: cov,
            },
            on_iter,
        )
    }

    /// The EM loop proper, from an initial parameter set: the fused
    /// const-generic pass for D <= 4, the general one above.
    fn em(
        &self,
        x: &[f64],
        n: usize,
        d: usize,
        st: EmState,
        on_iter: &mut dyn FnMut(usize, f64),
    ) -> Result<(Gmm, FitReport), LearnError> {
        let k = st.weights.len();
        match d {
            1 => self.em_loop(Fused::<1>::new(x, n, k), n, d, st, on_iter),
            2 => self.em_loop(Fused::<2>::new(x, n, k), n, d, st, on_iter),
            3 => self.em_loop(Fused::<3>::new(x, n, k), n, d, st, on_iter),
            4 => self.em_loop(Fused::<4>::new(x, n, k), n, d, st, on_iter),
            _ => self.em_loop(General::new(x, n, d, k), n, d, st, on_iter),
        }
    }

    fn em_loop<E: Engine>(
        &self,
        mut eng: E,
        n: usize,
        d: usize,
        mut st: EmState,
        on_iter: &mut dyn FnMut(usize, f64),
    ) -> Result<(Gmm, FitReport), LearnError> {
        eng.prepare(&mut st, self.reg_covar)?;
        let mut ll = eng.pass();
        let mut prev = ll / n as f64;
        let mut iterations = 0;
        let mut converged = false;
        let mut reseeded = 0;
        for it in 1..=self.max_iter {
            reseeded += eng.m_step(&mut st, self.reg_covar);
            eng.prepare(&mut st, self.reg_covar)?;
            ll = eng.pass();
            if !ll.is_finite() {
                return Err(LearnError::Numerical(format!(
                    "log-likelihood became {ll} at EM iteration {it}; scale the data or raise reg_covar"
                )));
            }
            let mean = ll / n as f64;
            iterations = it;
            on_iter(it, mean);
            if mean - prev < self.tolerance {
                converged = true;
                break;
            }
            prev = mean;
        }
        let gmm = st.into_gmm(d)?;
        Ok((
            gmm,
            FitReport {
                log_likelihood: ll,
                mean_log_likelihood: ll / n as f64,
                iterations,
                converged,
                samples: n,
                reseeded,
            },
        ))
    }
}

/// One EM implementation: constants from the parameters, a pass over the
/// data (E-step, returns the total log-likelihood), an M-step into the
/// parameters (returns the number of re-seeded components).
trait Engine {
    fn prepare(&mut self, st: &mut EmState, reg: f64) -> Result<(), LearnError>;
    fn pass(&mut self) -> f64;
    fn m_step(&mut self, st: &mut EmState, reg: f64) -> usize;
}

impl<const D: usize> Engine for Fused<D> {
    fn prepare(&mut self, st: &mut EmState, reg: f64) -> Result<(), LearnError> {
        Fused::prepare(self, st, reg)
    }
    fn pass(&mut self) -> f64 {
        Fused::pass(self)
    }
    fn m_step(&mut self, st: &mut EmState, reg: f64) -> usize {
        Fused::m_step(self, st, reg)
    }
}

/// The general-dimension EM: separate E-step (responsibilities stored, n x k)
/// and M-step passes.
struct General {
    x: Vec<f64>,
    n: usize,
    d: usize,
    k: usize,
    resp: Vec<f64>,
    point_ll: Vec<f64>,
    prep: Option<Prepared>,
}

impl General {
    fn new(x: &[f64], n: usize, d: usize, k: usize) -> Self {
        General {
            x: x.to_vec(),
            n,
            d,
            k,
            resp: vec![0.0; n * k],
            point_ll: vec![0.0; n],
            prep: None,
        }
    }
}

impl Engine for General {
    fn prepare(&mut self, st: &mut EmState, reg: f64) -> Result<(), LearnError> {
        self.prep = Some(st.prepare(self.d, reg)?);
        Ok(())
    }
    fn pass(&mut self) -> f64 {
        // em_loop calls prepare before every pass.
        #[allow(clippy::expect_used)]
        let p = self.prep.as_ref().expect("prepared before the pass");
        e_step(p, &self.x, self.n, &mut self.resp, &mut self.point_ll)
    }
    fn m_step(&mut self, st: &mut EmState, reg: f64) -> usize {
        m_step(
            &self.x,
            self.n,
            self.d,
            self.k,
            &self.resp,
            &self.point_ll,
            reg,
            st,
        )
    }
}

/// Whether `data` has at least `k` distinct rows (the values compared with
/// `==`, so -0.0 == 0.0, as in [`count_distinct`] for finite rows): a scan
/// that keeps the distinct rows met so far and stops at the `k`-th, so it
/// costs O(k^2) row comparisons when the first rows differ and at most
/// O(n k) otherwise, instead of sorting all rows.
fn has_distinct_rows(data: &[Vec<f64>], k: usize) -> bool {
    let mut seen: Vec<&[f64]> = Vec::with_capacity(k.min(data.len()));
    if k == 0 {
        return true;
    }
    for r in data {
        if !seen.iter().any(|s| *s == &r[..]) {
            seen.push(r);
            if seen.len() >= k {
                return true;
            }
        }
    }
    false
}

/// Number of distinct rows (bitwise, with -0.0 == 0.0).
fn count_distinct(data: &[Vec<f64>]) -> usize {
    let d = data.first().map_or(0, Vec::len);
    let keys: Vec<u64> = data
        .iter()
        .flatten()
        .map(|v| if *v == 0.0 { 0 } else { v.to_bits() })
        .collect();
    let row = |i: usize| &keys[i * d..(i + 1) * d];
    let mut order: Vec<usize> = (0..data.len()).collect();
    order.sort_unstable_by(|&a, &b| row(a).cmp(row(b)));
    1 + order.windows(2).filter(|w| row(w[0]) != row(w[1])).count()
}

impl EmState {
    /// Cholesky constants; if a covariance is numerically singular despite the
    /// ridge, the ridge of that component is raised (x10 up to 8 times).
    fn prepare(&mut self, d: usize, reg: f64) -> Result<Prepared, LearnError> {
        for _attempt in 0..8 {
            match prepare_flat(&self.weights, &self.means, &self.covs, d) {
                Ok(p) => return Ok(p),
                Err(m) => {
                    let c = &mut self.covs[m * d * d..(m + 1) * d * d];
                    let tr = (0..d).map(|i| c[i * d + i].abs()).sum::<f64>() / d as f64;
                    let bump = (reg * 10.0).max(1e-10 * tr).max(1e-12);
                    for i in 0..d {
                        c[i * d + i] += bump;
                    }
                }
            }
        }
        Err(LearnError::Numerical(
            "a covariance stayed singular after raising its ridge; raise reg_covar or check for duplicated data".into(),
        ))
    }

    fn into_gmm(self, d: usize) -> Result<Gmm, LearnError> {
        let k = self.weights.len();
        let comps = (0..k)
            .map(|m| Component {
                weight: self.weights[m],
                mean: DVector::from_column_slice(&self.means[m * d..(m + 1) * d]),
                covariance: DMatrix::from_row_slice(d, d, &self.covs[m * d * d..(m + 1) * d * d]),
            })
            .collect();
        Gmm::new(comps)
    }
}

/// E-step (Eq. 9): fills `resp` (n x k) and per-sample log-likelihoods,
/// returns the total log-likelihood (Eq. 1 summed).
fn e_step(p: &Prepared, x: &[f64], n: usize, resp: &mut [f64], point_ll: &mut [f64]) -> f64 {
    let (k, d) = (p.k, p.d);
    let mut scratch = vec![0.0; d];
    let mut total = 0.0;
    for i in 0..n {
        let r = &mut resp[i * k..(i + 1) * k];
        p.log_joint(&x[i * d..(i + 1) * d], r, &mut scratch);
        // log-sum-exp with one exp per entry: r_m = exp(l_m - max) / sum.
        let mx = r.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let mut sum = 0.0;
        for v in r.iter_mut() {
            *v = (*v - mx).exp();
            sum += *v;
        }
        for v in r.iter_mut() {
            *v /= sum;
        }
        let lse = mx + sum.ln();
        point_ll[i] = lse;
        total += lse;
    }
    total
}

/// M-step (Eq. 10-13) with the ridge on the diagonal. A component whose mass
/// `Z_m` (Eq. 10) fell below `1e-10 * n` is re-seeded at the sample with the
/// lowest log-likelihood, with the pooled covariance of the others. Returns the
/// number of re-seeded components.
#[allow(clippy::too_many_arguments)]
fn m_step(
    x: &[f64],
    n: usize,
    d: usize,
    k: usize,
    resp: &[f64],
    point_ll: &[f64],
    reg: f64,
    st: &mut EmState,
) -> usize {
    let mut nk = vec![0.0; k];
    for i in 0..n {
        for m in 0..k {
            nk[m] += resp[i * k + m];
        }
    }
    let floor = 1e-10 * n as f64;
    let mut empty = Vec::new();
    let mut diff = vec![0.0; d];
    for m in 0..k {
        if nk[m] <= floor {
            empty.push(m);
            continue;
        }
        let mu = &mut st.means[m * d..(m + 1) * d];
        mu.iter_mut().for_each(|v| *v = 0.0);
        for i in 0..n {
            let r = resp[i * k + m];
            for j in 0..d {
                mu[j] += r * x[i * d + j];
            }
        }
        mu.iter_mut().for_each(|v| *v /= nk[m]);
        let c = &mut st.covs[m * d * d..(m + 1) * d * d];
        c.iter_mut().for_each(|v| *v = 0.0);
        for i in 0..n {
            let r = resp[i * k + m];
            if r == 0.0 {
                continue;
            }
            for j in 0..d {
                diff[j] = x[i * d + j] - mu[j];
            }
            for a in 0..d {
                let ra = r * diff[a];
                for b in 0..=a {
                    c[a * d + b] += ra * diff[b];
                }
            }
        }
        finish_covariance(c, d, nk[m], reg);
        st.weights[m] = nk[m] / n as f64;
    }
    if !empty.is_empty() {
        // Pooled covariance of the live components (or the ridge alone).
        let mut pooled = vec![0.0; d * d];
        let mut wsum = 0.0;
        for m in 0..k {
            if !empty.contains(&m) {
                for idx in 0..d * d {
                    pooled[idx] += nk[m] * st.covs[m * d * d + idx];
                }
                wsum += nk[m];
            }
        }
        if wsum > 0.0 {
            pooled.iter_mut().for_each(|v| *v /= wsum);
        } else {
            for a in 0..d {
                pooled[a * d + a] = reg.max(1e-12);
            }
        }
        // Worst-explained samples, distinct per re-seeded component.
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| point_ll[a].total_cmp(&point_ll[b]).then(a.cmp(&b)));
        for (slot, &m) in empty.iter().enumerate() {
            let i = order[slot.min(n - 1)];
            st.means[m * d..(m + 1) * d].copy_from_slice(&x[i * d..(i + 1) * d]);
            st.covs[m * d * d..(m + 1) * d * d].copy_from_slice(&pooled);
            st.weights[m] = 1.0 / n as f64;
        }
        let s: f64 = st.weights.iter().sum();
        st.weights.iter_mut().for_each(|w| *w /= s);
    }
    empty.len()
}

/// The start ([`kmeans_init`], then [`m_step_hard`]) as an operation that
/// pulp compiles per instruction set.
struct Start<'a> {
    x: &'a [f64],
    n: usize,
    d: usize,
    k: usize,
    reg: f64,
    rng: &'a mut ChaCha8Rng,
}

impl pulp::WithSimd for Start<'_> {
    type Output = EmState;
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> EmState {
        let labels = kmeans_init(self.x, self.n, self.d, self.k, self.rng);
        m_step_hard(self.x, self.n, self.d, self.k, &labels, self.reg)
    }
}

/// Greedy k-means++ seeding (Arthur & Vassilvitskii 2007, with the greedy
/// candidate choice of scikit-learn's `kmeans_plusplus`): the first centre is
/// a uniformly drawn sample; each further one is the best, by the resulting
/// sum of squared distances, of `2 + ⌊ln K⌋` candidates drawn with
/// probability proportional to the squared distance to the nearest centre
/// so far. Returns each sample's nearest centre (ties to the lowest index).
///
/// This is scikit-learn's `init_params="k-means++"` start: there the first
/// E-step with the seeds' ridge-only covariances assigns every sample to
/// its nearest seed, which is what these labels do, and EM refines the rest.
/// No Lloyd iterations: EM itself is the refinement, and on the profiling
/// workload it reaches a higher likelihood from these labels than from
/// converged k-means ones (see the README's performance section).
///
/// The data are held as columns and every distance pass runs over all samples
/// for one centre (`|x_i - c|^2` summed coordinate by coordinate, in order),
/// so the loops vectorise.
#[inline(always)]
fn kmeans_init(x: &[f64], n: usize, d: usize, k: usize, rng: &mut ChaCha8Rng) -> Vec<usize> {
    let mut cols = Vec::with_capacity(d * n);
    for j in 0..d {
        cols.extend(x.chunks_exact(d).map(|r| r[j]));
    }
    // dist[i] = |x_i - c|^2.
    #[inline(always)]
    fn dist_to(cols: &[f64], n: usize, c: &[f64], dist: &mut [f64]) {
        for (o, &v) in dist.iter_mut().zip(&cols[..n]) {
            let t = v - c[0];
            *o = t * t;
        }
        for j in 1..c.len() {
            for (o, &v) in dist.iter_mut().zip(&cols[j * n..(j + 1) * n]) {
                let t = v - c[j];
                *o += t * t;
            }
        }
    }
    // The potential `sum_i min(dist_i, closest_i)` of a candidate, in four
    // interleaved partial sums (distances are finite and >= 0, so the
    // comparison is `min`).
    #[inline(always)]
    fn potential(dist: &[f64], closest: &[f64]) -> f64 {
        let n = dist.len();
        let mut acc = [0.0; 4];
        let (dc, dr) = dist.split_at(n - n % 4);
        let (cc, cr) = closest.split_at(n - n % 4);
        for (a, b) in dc.chunks_exact(4).zip(cc.chunks_exact(4)) {
            for l in 0..4 {
                acc[l] += if a[l] < b[l] { a[l] } else { b[l] };
            }
        }
        let mut p = (acc[0] + acc[1]) + (acc[2] + acc[3]);
        for (&a, &b) in dr.iter().zip(cr) {
            p += if a < b { a } else { b };
        }
        p
    }
    let trials = 2 + (k as f64).ln().floor() as usize;
    let first = rng.random_range(0..n);
    let mut closest = vec![0.0; n];
    dist_to(&cols, n, &x[first * d..(first + 1) * d], &mut closest);
    // Each sample's nearest centre so far (ties to the lowest index), kept
    // up to date as centres are added.
    let mut labels = vec![0usize; n];
    let mut dist = vec![0.0; n];
    let mut best_dist = vec![0.0; n];
    let mut cumulative = vec![0.0; n];
    for c in 1..k {
        let mut acc = 0.0;
        for (cu, &v) in cumulative.iter_mut().zip(&closest) {
            acc += v;
            *cu = acc;
        }
        let total = acc;
        let mut best: Option<f64> = None;
        for _t in 0..trials {
            let pick = if total > 0.0 {
                let target = rng.random::<f64>() * total;
                // first sample whose cumulative sum passes the target and
                // that is not already a centre
                let i = cumulative.partition_point(|&c| c <= target).min(n - 1);
                if closest[i] > 0.0 {
                    i
                } else {
                    // rounding at the tail: last sample with positive distance
                    closest.iter().rposition(|&v| v > 0.0).unwrap_or(i)
                }
            } else {
                rng.random_range(0..n)
            };
            dist_to(&cols, n, &x[pick * d..(pick + 1) * d], &mut dist);
            let pot = potential(&dist, &closest);
            if best.is_none_or(|p| pot < p) {
                best = Some(pot);
                std::mem::swap(&mut dist, &mut best_dist);
            }
        }
        // `best_dist` holds the distances to the chosen candidate.
        for ((cl, l), &v) in closest.iter_mut().zip(labels.iter_mut()).zip(&best_dist) {
            if v < *cl {
                *cl = v;
                *l = c;
            }
        }
    }
    labels
}

/// The covariance (Eq. 13) from the lower triangle of a component's
/// weighted scatter sums `c` (d x d, row-major) and its mass: divided by the
/// mass, mirrored to the upper triangle, with the ridge on the diagonal.
fn finish_covariance(c: &mut [f64], d: usize, mass: f64, reg: f64) {
    for a in 0..d {
        for b in 0..=a {
            let v = c[a * d + b] / mass;
            c[a * d + b] = v;
            c[b * d + a] = v;
        }
        c[a * d + a] += reg;
    }
}

/// The label sums of [`m_step_hard`] for dimension `D`: each cluster's mean
/// (sum in row order, divided by the count) and the lower triangle of its
/// scatter about that mean, with fixed-size rows.
#[inline(always)]
fn sums_hard<const D: usize>(x: &[f64], labels: &[usize], counts: &[usize], st: &mut EmState) {
    let means: &mut [[f64; D]] = &mut vec![[0.0; D]; counts.len()];
    for (row, &l) in x.chunks_exact(D).zip(labels) {
        for j in 0..D {
            means[l][j] += row[j];
        }
    }
    for (mu, &c) in means.iter_mut().zip(counts) {
        mu.iter_mut().for_each(|v| *v /= c as f64);
    }
    let mut scatter = vec![[[0.0; D]; D]; counts.len()];
    for (row, &l) in x.chunks_exact(D).zip(labels) {
        let diff: [f64; D] = std::array::from_fn(|j| row[j] - means[l][j]);
        let c = &mut scatter[l];
        for a in 0..D {
            for b in 0..=a {
                c[a][b] += diff[a] * diff[b];
            }
        }
    }
    for (m, (mu, c)) in means.iter().zip(&scatter).enumerate() {
        st.means[m * D..(m + 1) * D].copy_from_slice(mu);
        for a in 0..D {
            st.covs[m * D * D + a * D..m * D * D + (a + 1) * D].copy_from_slice(&c[a]);
        }
    }
}

/// Initial parameters from hard labels (the M-step with one-hot responsibilities).
/// An empty cluster gets the worst-covered sample, handled by `m_step`.
///
/// Computed from the labels directly (one pass for the sums, one for the
/// scatter about the means), with the same arithmetic as [`m_step`] on
/// one-hot responsibilities; only when a label is unused does it go through
/// [`m_step`] itself, for its empty-component rule.
#[inline(always)]
fn m_step_hard(x: &[f64], n: usize, d: usize, k: usize, labels: &[usize], reg: f64) -> EmState {
    let mut counts = vec![0usize; k];
    labels.iter().for_each(|&l| counts[l] += 1);
    if counts.iter().all(|&c| c > 0) {
        let mut st = EmState {
            weights: counts.iter().map(|&c| c as f64 / n as f64).collect(),
            means: vec![0.0; k * d],
            covs: vec![0.0; k * d * d],
        };
        match d {
            1 => sums_hard::<1>(x, labels, &counts, &mut st),
            2 => sums_hard::<2>(x, labels, &counts, &mut st),
            3 => sums_hard::<3>(x, labels, &counts, &mut st),
            4 => sums_hard::<4>(x, labels, &counts, &mut st),
            _ => {
                for (row, &l) in x.chunks_exact(d).zip(labels) {
                    for (mu, &v) in st.means[l * d..(l + 1) * d].iter_mut().zip(row) {
                        *mu += v;
                    }
                }
                for m in 0..k {
                    st.means[m * d..(m + 1) * d]
                        .iter_mut()
                        .for_each(|v| *v /= counts[m] as f64);
                }
                let mut diff = vec![0.0; d];
                for (row, &l) in x.chunks_exact(d).zip(labels) {
                    for ((o, &v), &mu) in
                        diff.iter_mut().zip(row).zip(&st.means[l * d..(l + 1) * d])
                    {
                        *o = v - mu;
                    }
                    let c = &mut st.covs[l * d * d..(l + 1) * d * d];
                    for a in 0..d {
                        for b in 0..=a {
                            c[a * d + b] += diff[a] * diff[b];
                        }
                    }
                }
            }
        }
        for m in 0..k {
            finish_covariance(
                &mut st.covs[m * d * d..(m + 1) * d * d],
                d,
                counts[m] as f64,
                reg,
            );
        }
        return st;
    }
    let mut resp = vec![0.0; n * k];
    for i in 0..n {
        resp[i * k + labels[i]] = 1.0;
    }
    let mut st = EmState {
        weights: vec![1.0 / k as f64; k],
        means: vec![0.0; k * d],
        covs: vec![0.0; k * d * d],
    };
    let point_ll = vec![0.0; n];
    m_step(x, n, d, k, &resp, &point_ll, reg, &mut st);
    st
}

/// Outcome of one EM fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitReport {
    /// Total log-likelihood of the data.
    pub log_likelihood: f64,
    /// Mean log-likelihood per sample.
    pub mean_log_likelihood: f64,
    /// Iterations run.
    pub iterations: usize,
    /// Whether the tolerance was met before `max_iter`.
    pub converged: bool,
    /// Number of samples.
    pub samples: usize,
    /// Components re-seeded because they lost all their mass (summed over iterations).
    #[serde(default)]
    pub reseeded: usize,
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    fn comp(w: f64, mean: &[f64], cov: &[f64]) -> Component {
        let d = mean.len();
        Component {
            weight: w,
            mean: DVector::from_column_slice(mean),
            covariance: DMatrix::from_row_slice(d, d, cov),
        }
    }

    fn blobs(n: usize, seed: u64) -> Vec<Vec<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|i| {
                let c = [[0.0, 0.0], [5.0, 5.0], [0.0, 6.0]][i % 3];
                vec![
                    c[0] + rng.random::<f64>() - 0.5,
                    c[1] + rng.random::<f64>() - 0.5,
                ]
            })
            .collect()
    }

    #[test]
    fn new_validates() {
        assert!(Gmm::new(vec![]).is_err());
        assert!(Gmm::new(vec![comp(1.0, &[0.0], &[-1.0])]).is_err());
        assert!(Gmm::new(vec![comp(0.5, &[0.0], &[1.0])]).is_err());
        assert!(Gmm::new(vec![comp(1.0, &[0.0, 0.0], &[1.0, 0.5, 0.4, 1.0])]).is_err());
        assert!(Gmm::new(vec![comp(1.0, &[0.0, 0.0], &[1.0, 2.0, 2.0, 1.0])]).is_err());
        assert!(
            Gmm::new(vec![
                comp(0.5, &[0.0], &[1.0]),
                comp(0.5, &[0.0, 1.0], &[1.0, 0.0, 0.0, 1.0])
            ])
            .is_err()
        );
        assert!(Gmm::new(vec![comp(1.0, &[f64::NAN], &[1.0])]).is_err());
        let g = Gmm::new(vec![
            comp(0.3 + 1e-8, &[0.0], &[1.0]),
            comp(0.7, &[1.0], &[2.0]),
        ])
        .unwrap();
        let s: f64 = g.components().iter().map(|c| c.weight).sum();
        assert!((s - 1.0).abs() < 1e-15);
    }

    #[test]
    fn log_pdf_matches_closed_form() {
        // 2-D Gaussian: log N = -ln(2 pi) - ln|S|/2 - maha/2.
        let g = Gmm::new(vec![comp(1.0, &[1.0, 2.0], &[2.0, 0.3, 0.3, 1.0])]).unwrap();
        let x = DVector::from_column_slice(&[0.5, 2.5]);
        let det: f64 = 2.0 * 1.0 - 0.09;
        let (dx, dy) = (-0.5, 0.5);
        let maha = (1.0 * dx * dx - 2.0 * 0.3 * dx * dy + 2.0 * dy * dy) / det;
        let expect = -(2.0 * std::f64::consts::PI).ln() - 0.5 * det.ln() - 0.5 * maha;
        assert!((g.log_pdf(&x) - expect).abs() < 1e-12);
        // Mixture = log of weighted sum.
        let g2 = Gmm::new(vec![comp(0.25, &[0.0], &[1.0]), comp(0.75, &[3.0], &[0.5])]).unwrap();
        let x = DVector::from_column_slice(&[1.0]);
        let n = |m: f64, v: f64| {
            (-(1.0 - m) * (1.0 - m) / (2.0 * v)).exp() / (2.0 * std::f64::consts::PI * v).sqrt()
        };
        assert!((g2.log_pdf(&x) - (0.25 * n(0.0, 1.0) + 0.75 * n(3.0, 0.5)).ln()).abs() < 1e-12);
        let r = g2.responsibilities(&x);
        assert!(
            (r[0] - 0.25 * n(0.0, 1.0) / (0.25 * n(0.0, 1.0) + 0.75 * n(3.0, 0.5))).abs() < 1e-12
        );
        // Far away: log domain keeps it finite.
        let far = DVector::from_column_slice(&[1e4]);
        assert!(g2.log_pdf(&far).is_finite());
        let r = g2.responsibilities(&far);
        assert!((r.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn fit_recovers_blobs() {
        let data = blobs(300, 1);
        let (g, rep) = GmmParams::new(3)
            .n_init(2)
            .fit(&data, &mut |_, _| {})
            .unwrap();
        assert!(rep.converged);
        let mut means: Vec<(f64, f64)> = g
            .components()
            .iter()
            .map(|c| (c.mean[0], c.mean[1]))
            .collect();
        means.sort_by(|a, b| (a.0 + a.1).total_cmp(&(b.0 + b.1)));
        for (m, e) in means.iter().zip([(0.0, 0.0), (0.0, 6.0), (5.0, 5.0)]) {
            assert!(
                (m.0 - e.0).abs() < 0.15 && (m.1 - e.1).abs() < 0.15,
                "{means:?}"
            );
        }
        for c in g.components() {
            assert!((c.weight - 1.0 / 3.0).abs() < 0.01);
            // uniform(-0.5, 0.5) variance = 1/12
            assert!((c.covariance[(0, 0)] - 1.0 / 12.0).abs() < 0.03);
        }
        assert!(
            (g.log_likelihood(&data) - rep.log_likelihood).abs() < 1e-9 * rep.log_likelihood.abs()
        );
    }

    #[test]
    fn too_many_components_says_what_to_change() {
        let data: Vec<Vec<f64>> = (0..20).map(|i| vec![(i % 9) as f64, 0.0]).collect();
        let e = GmmParams::new(12).fit(&data, &mut |_, _| {}).unwrap_err();
        assert_eq!(
            e.to_string(),
            "invalid parameter components: K=12 exceeds the 9 distinct samples; lower K"
        );
        assert!(GmmParams::new(0).fit(&data, &mut |_, _| {}).is_err());
        assert!(
            GmmParams::new(2)
                .tolerance(-1.0)
                .fit(&data, &mut |_, _| {})
                .is_err()
        );
        assert!(
            GmmParams::new(2)
                .reg_covar(f64::NAN)
                .fit(&data, &mut |_, _| {})
                .is_err()
        );
        assert!(GmmParams::new(2).fit(&[], &mut |_, _| {}).is_err());
        assert!(
            GmmParams::new(1)
                .fit(&[vec![0.0, f64::NAN]], &mut |_, _| {})
                .is_err()
        );
        assert!(
            GmmParams::new(1)
                .fit(&[vec![0.0, 1.0], vec![0.0]], &mut |_, _| {})
                .is_err()
        );
    }

    #[test]
    fn duplicated_points_do_not_break_em() {
        // Exactly as many distinct points as components: every component
        // collapses onto a point; the ridge keeps covariances SPD.
        let mut data = vec![vec![0.0, 0.0]; 10];
        data.extend(vec![vec![1.0, 1.0]; 10]);
        let (g, rep) = GmmParams::new(2).fit(&data, &mut |_, _| {}).unwrap();
        assert!(rep.log_likelihood.is_finite());
        for c in g.components() {
            assert!((c.covariance[(0, 0)] - 1e-6).abs() < 1e-12);
        }
    }

    #[test]
    fn empty_component_is_reseeded() {
        // A start with one component far from all data: it gets no mass.
        let data = blobs(90, 3);
        let init = Gmm::new(vec![
            comp(0.5, &[2.0, 3.0], &[20.0, 0.0, 0.0, 20.0]),
            comp(0.5, &[1e4, 1e4], &[1e-4, 0.0, 0.0, 1e-4]),
        ])
        .unwrap();
        let (g, rep) = GmmParams::new(2)
            .fit_from(&init, &data, &mut |_, _| {})
            .unwrap();
        assert!(rep.reseeded >= 1, "{rep:?}");
        assert!(g.components().iter().all(|c| c.mean[0] < 100.0));
    }

    #[test]
    fn fit_from_continues_from_a_model() {
        let data = blobs(300, 5);
        let (g, rep) = GmmParams::new(3).fit(&data, &mut |_, _| {}).unwrap();
        // Warm start from the converged model: converges at once, same LL.
        let (g2, rep2) = GmmParams::new(3)
            .fit_from(&g, &data, &mut |_, _| {})
            .unwrap();
        assert!(rep2.iterations <= 2, "{rep2:?}");
        assert!(rep2.log_likelihood >= rep.log_likelihood - 1e-6 * rep.log_likelihood.abs());
        assert_eq!(g2.n_components(), 3);
        assert!(
            GmmParams::new(3)
                .fit_from(&g, &vec![vec![0.0, 0.0, 0.0]; 5], &mut |_, _| {})
                .is_err()
        );
    }

    #[test]
    fn distinct_row_check_agrees_with_the_count() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..50 {
            let n = rng.random_range(1..40);
            let data: Vec<Vec<f64>> = (0..n)
                .map(|_| {
                    let a = rng.random_range(0..4) as f64 - 1.5;
                    let b = [0.0, -0.0, 1.0][rng.random_range(0..3)];
                    vec![a, b]
                })
                .collect();
            let distinct = count_distinct(&data);
            for k in 0..=n + 1 {
                assert_eq!(has_distinct_rows(&data, k), k <= distinct, "{data:?} {k}");
            }
        }
    }

    #[test]
    fn parameter_count() {
        assert_eq!(n_parameters(1, 1), 2);
        assert_eq!(n_parameters(6, 3), 5 + 18 + 36);
        assert_eq!(n_parameters(3, 4), 2 + 12 + 30);
    }

    #[test]
    fn serde_round_trip_and_validation() {
        let g = Gmm::new(vec![
            comp(0.4, &[0.0, 1.0], &[1.0, 0.2, 0.2, 0.5]),
            comp(0.6, &[2.0, 1.0], &[0.3, 0.0, 0.0, 0.5]),
        ])
        .unwrap();
        let s = serde_json::to_string(&g).unwrap();
        assert_eq!(serde_json::from_str::<Gmm>(&s).unwrap(), g);
        let bad = s.replace("0.3", "-0.3");
        assert!(serde_json::from_str::<Gmm>(&bad).is_err());
    }
}
