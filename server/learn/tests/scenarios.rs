//! Training on the shipped scenario demonstrations (copies of
//! the development scenarios, in `tests/data/`).
use lfd_learn::{
    AlignConfig, ComponentChoice, Criterion, Demonstration, GmmParams, TrainConfig, TrainedModel,
    align, benchmark_rows, train,
};

fn demos(json: &str) -> Vec<Demonstration> {
    let v: serde_json::Value = serde_json::from_str(json).unwrap();
    v["demonstrations"]
        .as_array()
        .unwrap()
        .iter()
        .enumerate()
        .map(|(i, d)| {
            let rows: Vec<Vec<f64>> = serde_json::from_value(d["samples"].clone()).unwrap();
            Demonstration::from_rows(format!("demo-{i}"), &rows).unwrap()
        })
        .collect()
}

#[test]
fn sweep_bic_selects_a_sensible_k() {
    let d = demos(include_str!("data/sweep-bic.json"));
    let (m, naive_k, _) = select_bic(&d, 100);
    println!(
        "n_eff = {:.1} of {} rows",
        m.report.effective_samples, m.report.samples
    );
    for s in &m.report.table {
        println!(
            "K={:2} LL={:10.1} BIC={:10.1} AIC={:10.1} it={}",
            s.components, s.log_likelihood, s.bic, s.aic, s.iterations
        );
    }
    println!("chosen K = {}", m.report.components);
    println!(
        "textbook BIC (n = {}) would choose K = {naive_k}",
        m.report.samples
    );
    // At the default 100 points per demonstration the samples are about as
    // far apart as the demonstrations' spread, so thinning removes little and
    // the choice may equal textbook BIC's (it must never exceed it). The
    // previous expectation (strictly fewer than textbook BIC here) encoded
    // the over-conservative n_eff of the old estimator; the trap itself is
    // the growth with density, checked in
    // `selection_is_stable_under_denser_resampling`.
    assert!(naive_k >= m.report.components);
    assert!(
        m.report.components > 1 && m.report.components < 10,
        "K = {}",
        m.report.components
    );
    assert_eq!(m.report.table.len(), 10);
}

#[test]
fn paper_sweep_trains_and_regresses() {
    let d = demos(include_str!("data/paper-sweep.json"));
    let cfg = TrainConfig {
        components: ComponentChoice::Fixed(6),
        ..TrainConfig::default()
    };
    let m = train(&d, &cfg, &mut |_| {}).unwrap();
    assert_eq!(m.gmm.n_components(), 6);
    let phases: Vec<f64> = (0..200).map(|i| i as f64 / 199.0).collect();
    let c = m.gmm.regress_phase(&phases);
    // Starts near the mean start, ends near the mean goal (a few mm).
    let e0 = ((c[0].mean[0] - m.start[0]).powi(2) + (c[0].mean[1] - m.start[1]).powi(2)).sqrt();
    let e1 = ((c[199].mean[0] - m.goal[0]).powi(2) + (c[199].mean[1] - m.goal[1]).powi(2)).sqrt();
    println!(
        "paper-sweep K=6: LL={:.1} it={} start err {:.4} m goal err {:.4} m",
        m.report.log_likelihood, m.report.iterations, e0, e1
    );
    assert!(e0 < 0.01 && e1 < 0.01, "{e0} {e1}");
}

#[test]
fn benchmark_workload_runs() {
    let d = demos(include_str!("data/paper-sweep.json"));
    let rows = benchmark_rows(&d);
    let (g, rep) = GmmParams::new(6).fit(&rows, &mut |_, _| {}).unwrap();
    println!(
        "fit workload: samples={} it={} mean LL={:.4} converged={}",
        rep.samples, rep.iterations, rep.mean_log_likelihood, rep.converged
    );
    assert_eq!(g.n_components(), 6);
    assert_eq!(rep.samples, rows.len());
}

#[test]
fn three_d_trains() {
    let d = demos(include_str!("data/sweep-3d-0.json"));
    let m = train(
        &d,
        &TrainConfig {
            components: ComponentChoice::Fixed(6),
            ..TrainConfig::default()
        },
        &mut |_| {},
    )
    .unwrap();
    assert_eq!(m.dim, 3);
    assert_eq!(m.gmm.dim(), 4);
}

/// BIC over 1..=10 at `points` per demonstration: the model, the K textbook
/// BIC (n_eff = n) would choose on the same fits, and the RMS distance (m)
/// between the model's GMR mean and the per-phase mean of the aligned
/// demonstrations.
fn select_bic(d: &[Demonstration], points: usize) -> (TrainedModel, usize, f64) {
    select_bic_max(d, points, 10)
}

fn select_bic_max(d: &[Demonstration], points: usize, max: usize) -> (TrainedModel, usize, f64) {
    let cfg = TrainConfig {
        components: ComponentChoice::Select {
            criterion: Criterion::Bic,
            min: 1,
            max,
        },
        align: AlignConfig {
            resample_points: points,
            window: 0.1,
        },
        ..TrainConfig::default()
    };
    let m = train(d, &cfg, &mut |_| {}).unwrap();
    let naive: Vec<_> = m
        .report
        .table
        .iter()
        .map(|s| {
            lfd_learn::select::score(
                s.components,
                m.dim + 1,
                s.log_likelihood,
                m.report.samples,
                m.report.samples as f64,
                0,
                true,
            )
        })
        .collect();
    let naive_k = lfd_learn::select::choose(&naive, Criterion::Bic).unwrap();
    let aligned = align(d, &cfg.align).unwrap();
    let n = aligned.points_per_demo;
    let n_demos = aligned.rows.len() / n;
    let phases: Vec<f64> = (0..n).map(|j| aligned.rows[j][0]).collect();
    let gmr = m.gmm.regress_phase(&phases);
    let mut sq = 0.0;
    for (j, g) in gmr.iter().enumerate() {
        for c in 0..m.dim {
            let mean = (0..n_demos)
                .map(|e| aligned.rows[e * n + j][1 + c])
                .sum::<f64>()
                / n_demos as f64;
            sq += (g.mean[c] - mean).powi(2);
        }
    }
    (m, naive_k, (sq / n as f64).sqrt())
}

/// The remedy's two properties on one scenario: BIC over 1..=10 keeps the
/// shape (K >= 3, GMR mean within 3 mm RMS of the demonstrations' per-phase
/// mean; measured at most 1.2 mm over the shipped scenarios), and the choice
/// barely moves when the same demonstrations are resampled at 100, 400 and
/// 1000 points, while textbook BIC keeps adding components.
fn shape_kept_and_density_ignored(json: &str, name: &str) {
    let d = demos(json);
    let mut ks = Vec::new();
    let mut naive_ks = Vec::new();
    for points in [100, 400, 1000] {
        let (m, naive_k, rms) = select_bic(&d, points);
        let k = m.report.components;
        println!(
            "{name} N={points}: n_eff {:.1} of {} rows, K = {k} (textbook {naive_k}), GMR RMS {:.2} mm",
            m.report.effective_samples,
            m.report.samples,
            rms * 1e3
        );
        if points != 400 {
            // The README's criterion tables come from this output.
            println!("| K | log-likelihood | BIC (n_eff) | AIC (n_eff) | textbook BIC (n) |");
            for s in &m.report.table {
                let textbook = lfd_learn::select::score(
                    s.components,
                    m.dim + 1,
                    s.log_likelihood,
                    m.report.samples,
                    m.report.samples as f64,
                    0,
                    true,
                );
                println!(
                    "| {} | {:.1} | {:.1} | {:.1} | {:.1} |",
                    s.components, s.log_likelihood, s.bic, s.aic, textbook.bic
                );
            }
        }
        assert!(k >= 3, "{name} N={points}: K = {k}");
        assert!(rms < 3e-3, "{name} N={points}: GMR RMS {rms} m");
        assert!(
            k <= naive_k,
            "{name} N={points}: K = {k} > textbook {naive_k}"
        );
        ks.push(k);
        naive_ks.push(naive_k);
    }
    let spread = ks.iter().max().unwrap() - ks.iter().min().unwrap();
    assert!(spread <= 2, "{name}: K at 100/400/1000 points = {ks:?}");
    assert!(
        naive_ks[2] > ks[2] && naive_ks[2] > naive_ks[0],
        "{name}: textbook {naive_ks:?}, ours {ks:?}"
    );
}

#[test]
fn s_curve_0_keeps_its_shape() {
    shape_kept_and_density_ignored(include_str!("data/s-curve-0.json"), "s-curve-0");
}

#[test]
fn s_curve_1_keeps_its_shape() {
    shape_kept_and_density_ignored(include_str!("data/s-curve-1.json"), "s-curve-1");
}

#[test]
fn s_curve_3_keeps_its_shape() {
    shape_kept_and_density_ignored(include_str!("data/s-curve-3.json"), "s-curve-3");
}

/// The original trap scenario (textbook BIC: 4 at 100 points, 7 at 1000).
#[test]
fn selection_is_stable_under_denser_resampling() {
    shape_kept_and_density_ignored(include_str!("data/sweep-bic.json"), "sweep-bic");
}

#[test]
fn paper_sweep_keeps_its_shape() {
    shape_kept_and_density_ignored(include_str!("data/paper-sweep.json"), "paper-sweep");
}

#[test]
fn sweep_3d_keeps_its_shape() {
    shape_kept_and_density_ignored(include_str!("data/sweep-3d-0.json"), "sweep-3d-0");
}

/// Synthetic S-shaped demonstrations, not tuned to any shipped file: an S of
/// `size` metres, each demonstration offset by a smooth random curve of
/// amplitude `offset`, time-warped, with white noise `noise` per raw sample.
fn synthetic_s(
    seed: u64,
    n_demos: usize,
    raw: usize,
    size: f64,
    offset: f64,
    noise: f64,
) -> Vec<Demonstration> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let pi = std::f64::consts::PI;
    (0..n_demos)
        .map(|d| {
            let n = raw + rng.random_range(0..raw / 5);
            let (a1, a2, p1, p2, w) = (
                rng.random_range(-1.0..1.0) * offset,
                rng.random_range(-1.0..1.0) * offset,
                rng.random_range(0.0..2.0 * pi),
                rng.random_range(0.0..2.0 * pi),
                rng.random_range(-0.15..0.15),
            );
            let times: Vec<f64> = (0..n).map(|i| 0.01 * i as f64).collect();
            let pos = (0..n)
                .map(|i| {
                    let u = i as f64 / (n - 1) as f64;
                    let s = u + w * u * (1.0 - u); // time warp
                    let env = (pi * s).sin();
                    vec![
                        size * (0.5 * s + 0.25 * (2.0 * pi * s).sin())
                            + a1 * env * (pi * s + p1).cos()
                            + noise * rng.random_range(-1.7..1.7),
                        size * s
                            + a2 * env * (pi * s + p2).cos()
                            + noise * rng.random_range(-1.7..1.7),
                    ]
                })
                .collect();
            Demonstration::new(format!("syn-{d}"), times, pos).unwrap()
        })
        .collect()
}

/// The same properties on demonstrations generated here (not tuned to the
/// shipped files): seven noise-free LASA-like demonstrations, four with a
/// wide spread, three of a 1 m S with 1 mm noise. The K chosen at 100, 400
/// and 1000 points differs by at most 2, n_eff at 400 and 1000 points by
/// less than 5 %, never more components than textbook BIC, K >= 3 and a GMR
/// mean within 1.5 % of the size of the per-phase mean.
#[test]
fn synthetic_s_curves_keep_their_shape_at_any_density() {
    for (name, size, d) in [
        ("lasa-like", 0.2, synthetic_s(1, 7, 1000, 0.2, 0.004, 0.0)),
        ("wide", 0.1, synthetic_s(3, 4, 300, 0.1, 0.006, 0.0002)),
        ("big", 1.0, synthetic_s(4, 3, 500, 1.0, 0.02, 0.001)),
    ] {
        let mut ks = Vec::new();
        let mut n_effs = Vec::new();
        for points in [100, 400, 1000] {
            let (m, naive_k, rms) = select_bic(&d, points);
            let k = m.report.components;
            println!(
                "{name} N={points}: n_eff {:.1} of {} rows, K = {k} (textbook {naive_k}), GMR RMS {:.2} mm",
                m.report.effective_samples,
                m.report.samples,
                rms * 1e3
            );
            assert!(
                k >= 3 && k <= naive_k,
                "{name} N={points}: K = {k}, textbook {naive_k}"
            );
            assert!(rms < 0.015 * size, "{name} N={points}: GMR RMS {rms} m");
            ks.push(k);
            n_effs.push(m.report.effective_samples);
        }
        let spread = ks.iter().max().unwrap() - ks.iter().min().unwrap();
        assert!(spread <= 2, "{name}: K at 100/400/1000 points = {ks:?}");
        assert!(
            (n_effs[2] / n_effs[1] - 1.0).abs() < 0.05,
            "{name}: n_eff at 100/400/1000 points = {n_effs:?}"
        );
    }
}
