//! Training on the shipped scenario demonstrations (copies of
//! `shared/scenarios/*.json` in `tests/data/`).
use lfd_learn::{
    ComponentChoice, Criterion, Demonstration, GmmParams, TrainConfig, benchmark_rows, train,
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
    let cfg = TrainConfig {
        components: ComponentChoice::Select {
            criterion: Criterion::Bic,
            min: 1,
            max: 10,
        },
        ..TrainConfig::default()
    };
    let m = train(&d, &cfg, &mut |_| {}).unwrap();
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
    // The trap this remedies: textbook BIC (n_eff = n) on the same fits.
    let naive: Vec<_> = m
        .report
        .table
        .iter()
        .map(|s| {
            lfd_learn::select::score(
                s.components,
                3,
                s.log_likelihood,
                m.report.samples,
                m.report.samples as f64,
                s.iterations,
                s.converged,
            )
        })
        .collect();
    let naive_k = lfd_learn::select::choose(&naive, Criterion::Bic).unwrap();
    println!(
        "textbook BIC (n = {}) would choose K = {naive_k}",
        m.report.samples
    );
    assert!(naive_k > m.report.components);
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

/// The remedy's point: the choice barely moves when the same demonstrations
/// are resampled 10x denser, while textbook BIC keeps adding components.
#[test]
fn selection_is_stable_under_denser_resampling() {
    let d = demos(include_str!("data/sweep-bic.json"));
    let pick = |points: usize| {
        let cfg = TrainConfig {
            components: ComponentChoice::Select {
                criterion: Criterion::Bic,
                min: 1,
                max: 10,
            },
            align: lfd_learn::AlignConfig {
                resample_points: points,
                window: 0.1,
            },
            ..TrainConfig::default()
        };
        let m = train(&d, &cfg, &mut |_| {}).unwrap();
        let naive: Vec<_> = m
            .report
            .table
            .iter()
            .map(|s| {
                lfd_learn::select::score(
                    s.components,
                    3,
                    s.log_likelihood,
                    m.report.samples,
                    m.report.samples as f64,
                    0,
                    true,
                )
            })
            .collect();
        (
            m.report.components,
            lfd_learn::select::choose(&naive, Criterion::Bic).unwrap(),
            m.report.effective_samples,
        )
    };
    let (k100, naive100, n100) = pick(100);
    let (k1000, naive1000, n1000) = pick(1000);
    println!(
        "resample 100: K={k100} (n_eff {n100:.1}), textbook K={naive100}; resample 1000: K={k1000} (n_eff {n1000:.1}), textbook K={naive1000}"
    );
    assert!(k100.abs_diff(k1000) <= 1);
    assert!(naive1000 > k1000 && naive1000 > naive100);
}
