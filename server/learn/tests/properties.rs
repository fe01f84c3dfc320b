//! Property tests of the learning core's invariants (modest case counts).
use lfd_learn::{Component, Gmm, GmmParams};
use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;

/// 48 cases per property and a fixed RNG seed, so that CI runs are
/// reproducible; `PROPTEST_CASES` / `PROPTEST_RNG_SEED` override them for a
/// longer local search.
fn config() -> ProptestConfig {
    let mut c = ProptestConfig::default();
    if std::env::var_os("PROPTEST_CASES").is_none() {
        c.cases = 48;
    }
    if std::env::var_os("PROPTEST_RNG_SEED").is_none() {
        c.rng_seed = proptest::test_runner::RngSeed::Fixed(0x1fd_1ea2);
    }
    c
}

/// A random valid GMM: K in 1..=4, dimension d in 1..=3, SPD covariances A A^T + 0.01 I.
fn arb_gmm() -> impl Strategy<Value = Gmm> {
    (1usize..=4, 1usize..=3).prop_flat_map(|(k, d)| {
        (
            prop::collection::vec(0.05f64..1.0, k),
            prop::collection::vec(-5.0f64..5.0, k * d),
            prop::collection::vec(-1.0f64..1.0, k * d * d),
        )
            .prop_map(move |(w, mu, a)| {
                let s: f64 = w.iter().sum();
                Gmm::new(
                    (0..k)
                        .map(|m| {
                            let am = DMatrix::from_row_slice(d, d, &a[m * d * d..(m + 1) * d * d]);
                            Component {
                                weight: w[m] / s,
                                mean: DVector::from_column_slice(&mu[m * d..(m + 1) * d]),
                                covariance: &am * am.transpose() + DMatrix::identity(d, d) * 0.01,
                            }
                        })
                        .collect(),
                )
                .unwrap()
            })
    })
}

/// Random data: n rows of dimension d around a few centres.
fn arb_data() -> impl Strategy<Value = Vec<Vec<f64>>> {
    (2usize..=3, 30usize..=80).prop_flat_map(|(d, n)| {
        prop::collection::vec(prop::collection::vec(-1.0f64..1.0, d), n).prop_map(|rows| {
            rows.into_iter()
                .enumerate()
                .map(|(i, mut r)| {
                    r[0] += 3.0 * (i % 3) as f64;
                    r
                })
                .collect()
        })
    })
}

fn min_eigenvalue(m: &DMatrix<f64>) -> f64 {
    m.clone()
        .symmetric_eigen()
        .eigenvalues
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min)
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn responsibilities_sum_to_one(g in arb_gmm(), x in prop::collection::vec(-50.0f64..50.0, 3)) {
        let q = DVector::from_column_slice(&x[..g.dim()]);
        let r = g.responsibilities(&q);
        prop_assert_eq!(r.len(), g.n_components());
        prop_assert!(r.iter().all(|v| (0.0..=1.0).contains(v)));
        prop_assert!((r.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        prop_assert!(g.log_pdf(&q).is_finite());
    }

    #[test]
    fn covariances_stay_spd_after_fit(data in arb_data(), k in 1usize..=4, seed in 0u64..1000) {
        let (g, rep) = GmmParams::new(k).seed(seed).fit(&data, &mut |_, _| {}).unwrap();
        prop_assert!(rep.log_likelihood.is_finite());
        for c in g.components() {
            prop_assert!(min_eigenvalue(&c.covariance) > 0.0);
            prop_assert_eq!(&c.covariance, &c.covariance.transpose());
        }
        let s: f64 = g.components().iter().map(|c| c.weight).sum();
        prop_assert!((s - 1.0).abs() < 1e-12);
    }

    #[test]
    fn em_never_lowers_the_likelihood(data in arb_data(), k in 1usize..=4, seed in 0u64..1000) {
        let mut trace = Vec::new();
        let params = GmmParams::new(k).seed(seed).tolerance(1e-9).reg_covar(1e-10).max_iter(60);
        let (_, rep) = params.fit(&data, &mut |_, ll| trace.push(ll)).unwrap();
        prop_assume!(rep.reseeded == 0);
        // Exact EM is monotone; the (tiny) ridge and rounding allow a
        // relative dip of at most 1e-7 near the fixed point.
        for w in trace.windows(2) {
            prop_assert!(w[1] >= w[0] - 1e-7 * w[0].abs().max(1.0), "{:?}", trace);
        }
    }

    #[test]
    fn identical_input_and_seed_give_identical_output(data in arb_data(), k in 1usize..=4, seed in 0u64..1000) {
        let p = GmmParams::new(k).seed(seed).n_init(2);
        let a = p.fit(&data, &mut |_, _| {}).unwrap();
        let b = p.fit(&data, &mut |_, _| {}).unwrap();
        prop_assert_eq!(a, b);
    }

    /// A one-component GMR is ordinary least squares: the mean is the OLS
    /// line, the covariance the (maximum-likelihood) residual variance.
    #[test]
    fn one_component_gmr_is_linear_regression(
        xs in prop::collection::vec(-2.0f64..2.0, 10..40),
        a in -3.0f64..3.0, b in -1.0f64..1.0,
        noise in prop::collection::vec(-0.3f64..0.3, 40),
        q in -3.0f64..3.0,
    ) {
        let xm = xs.iter().sum::<f64>() / xs.len() as f64;
        prop_assume!(xs.iter().map(|x| (x - xm).powi(2)).sum::<f64>() > 1e-3);
        let data: Vec<Vec<f64>> = xs.iter().zip(&noise).map(|(&x, e)| vec![x, a * x + b + e]).collect();
        let (g, _) = GmmParams::new(1).reg_covar(0.0).fit(&data, &mut |_, _| {}).unwrap();
        // OLS by the normal equations.
        let n = data.len() as f64;
        let (sx, sy) = (data.iter().map(|r| r[0]).sum::<f64>(), data.iter().map(|r| r[1]).sum::<f64>());
        let sxx = data.iter().map(|r| r[0] * r[0]).sum::<f64>();
        let sxy = data.iter().map(|r| r[0] * r[1]).sum::<f64>();
        let slope = (n * sxy - sx * sy) / (n * sxx - sx * sx);
        let icpt = (sy - slope * sx) / n;
        let ssr = data.iter().map(|r| (r[1] - icpt - slope * r[0]).powi(2)).sum::<f64>() / n;
        let c = &g.conditional(&[0], &[1], &[vec![q]])[0];
        prop_assert!((c.mean[0] - (icpt + slope * q)).abs() < 1e-8, "{} vs {}", c.mean[0], icpt + slope * q);
        prop_assert!((c.covariance[(0, 0)] - ssr).abs() < 1e-8 * ssr.max(1.0), "{} vs {}", c.covariance[(0, 0)], ssr);
    }

    #[test]
    fn gmr_covariance_is_psd(g in arb_gmm(), t in -10.0f64..10.0) {
        prop_assume!(g.dim() >= 2);
        let outs: Vec<usize> = (1..g.dim()).collect();
        let c = &g.conditional(&[0], &outs, &[vec![t]])[0];
        prop_assert!(min_eigenvalue(&c.covariance) > -1e-12);
    }
}
