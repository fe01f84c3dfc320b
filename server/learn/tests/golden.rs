//! Golden tests against independent references (scikit-learn's
//! GaussianMixture and the `gmr` package), from the committed fixtures made by
//! `tests/golden/make_golden.py` (versions recorded in the fixture).
#![allow(clippy::needless_range_loop)]
use lfd_learn::{Component, Gmm, GmmParams, select};
use nalgebra::{DMatrix, DVector};
use serde_json::Value;

fn fixture() -> Value {
    serde_json::from_str(include_str!("golden/fixtures.json")).unwrap()
}

fn rows(v: &Value) -> Vec<Vec<f64>> {
    serde_json::from_value(v.clone()).unwrap()
}

fn model(v: &Value) -> Gmm {
    let w: Vec<f64> = serde_json::from_value(v["weights"].clone()).unwrap();
    let mu: Vec<Vec<f64>> = serde_json::from_value(v["means"].clone()).unwrap();
    let cov: Vec<Vec<Vec<f64>>> = serde_json::from_value(v["covariances"].clone()).unwrap();
    let d = mu[0].len();
    Gmm::new(
        (0..w.len())
            .map(|k| Component {
                weight: w[k],
                mean: DVector::from_column_slice(&mu[k]),
                covariance: DMatrix::from_fn(d, d, |i, j| cov[k][i][j]),
            })
            .collect(),
    )
    .unwrap()
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

#[test]
fn fixture_records_versions() {
    let f = fixture();
    for k in ["numpy", "scikit-learn", "gmr"] {
        assert!(f["versions"][k].is_string(), "{k}");
    }
}

#[test]
fn log_likelihood_bic_aic_of_a_given_model() {
    let f = fixture();
    let x = rows(&f["data"]);
    let g = model(&f["given"]);
    let c = &f["criteria"];
    let ll = g.log_likelihood(&x);
    assert!(
        rel(ll, c["log_likelihood"].as_f64().unwrap()) < 1e-10,
        "{ll} vs {}",
        c["log_likelihood"]
    );
    assert_eq!(g.n_parameters() as u64, c["n_parameters"].as_u64().unwrap());
    let n = x.len();
    // With n_eff = n our criteria are the textbook ones sklearn computes.
    let s = select::score(g.n_components(), g.dim(), ll, n, n as f64, 0, true);
    assert!(
        rel(s.bic, c["bic"].as_f64().unwrap()) < 1e-9,
        "{} vs {}",
        s.bic,
        c["bic"]
    );
    assert!(
        rel(s.aic, c["aic"].as_f64().unwrap()) < 1e-9,
        "{} vs {}",
        s.aic,
        c["aic"]
    );
}

#[test]
fn em_path_matches_sklearn_from_the_same_start() {
    let f = fixture();
    let x = rows(&f["data"]);
    let init = model(&f["initial"]);
    let reg = f["reg_covar"].as_f64().unwrap();
    for step in f["em"].as_array().unwrap() {
        let iters = step["iterations"].as_u64().unwrap() as usize;
        let params = GmmParams::new(init.n_components())
            .max_iter(iters)
            .tolerance(0.0)
            .reg_covar(reg);
        let (g, rep) = params.fit_from(&init, &x, &mut |_, _| {}).unwrap();
        // With tolerance 0 our EM only stops early when the gain is not
        // positive, i.e. at the fixed point up to rounding.
        assert!(
            rep.iterations == iters || (rep.converged && rep.iterations < iters),
            "{rep:?}"
        );
        let want = model(&step["model"]);
        let mean_ll = step["mean_log_likelihood"].as_f64().unwrap();
        assert!(
            rel(rep.mean_log_likelihood, mean_ll) < 1e-9,
            "it {iters}: {} vs {mean_ll}",
            rep.mean_log_likelihood
        );
        for (a, b) in g.components().iter().zip(want.components()) {
            assert!(
                (a.weight - b.weight).abs() < 1e-9,
                "it {iters}: weight {} vs {}",
                a.weight,
                b.weight
            );
            assert!(
                (&a.mean - &b.mean).amax() < 1e-9,
                "it {iters}: mean {} vs {}",
                a.mean,
                b.mean
            );
            let scale = b.covariance.amax();
            assert!(
                (&a.covariance - &b.covariance).amax() < 1e-7 * scale,
                "it {iters}: cov {} vs {}",
                a.covariance,
                b.covariance
            );
        }
    }
}

#[test]
fn gmr_matches_the_gmr_package() {
    let f = fixture();
    let g = model(&f["given"]);
    for split in f["gmr"].as_array().unwrap() {
        let inputs: Vec<usize> = serde_json::from_value(split["inputs"].clone()).unwrap();
        let outputs: Vec<usize> = serde_json::from_value(split["outputs"].clone()).unwrap();
        let queries = rows(&split["queries"]);
        let means = rows(&split["means"]);
        let covs: Vec<Vec<Vec<f64>>> =
            serde_json::from_value(split["covariances"].clone()).unwrap();
        let got = g.conditional(&inputs, &outputs, &queries);
        for j in 0..queries.len() {
            let scale = covs[j].iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()));
            for r in 0..outputs.len() {
                assert!(
                    (got[j].mean[r] - means[j][r]).abs() < 1e-9,
                    "{inputs:?} q{j}: {} vs {}",
                    got[j].mean[r],
                    means[j][r]
                );
                for t in 0..outputs.len() {
                    assert!(
                        (got[j].covariance[(r, t)] - covs[j][r][t]).abs() < 1e-6 * scale,
                        "{inputs:?} q{j} ({r},{t}): {} vs {}",
                        got[j].covariance[(r, t)],
                        covs[j][r][t]
                    );
                }
            }
        }
    }
}
