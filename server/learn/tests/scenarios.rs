//! Training on the shipped scenario demonstrations (copies of
//! `shared/scenarios/*.json` in `tests/data/`).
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
    let cfg = TrainConfig {
        components: ComponentChoice::Select {
            criterion: Criterion::Bic,
            min: 1,
            max: 10,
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
    for j in 0..n {
        for c in 0..m.dim {
            let mean = (0..n_demos)
                .map(|e| aligned.rows[e * n + j][1 + c])
                .sum::<f64>()
                / n_demos as f64;
            sq += (gmr[j].mean[c] - mean).powi(2);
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
    assert!(spread <= 1, "{name}: K at 100/400/1000 points = {ks:?}");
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
