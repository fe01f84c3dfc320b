//! Benchmarks: the `lfd bench` "fit" workload (docs/results.md) and GMR at 200 phases.
//! Run: `cargo bench -p lfd-learn`.
use criterion::{Criterion, criterion_group, criterion_main};
use lfd_learn::{Demonstration, GmmParams, benchmark_rows};
use std::hint::black_box;

fn demos() -> Vec<Demonstration> {
    let v: serde_json::Value =
        serde_json::from_str(include_str!("../tests/data/paper-sweep.json")).unwrap();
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

fn bench(c: &mut Criterion) {
    let rows = benchmark_rows(&demos());
    let params = GmmParams::new(6);
    let (gmm, rep) = params.fit(&rows, &mut |_, _| {}).unwrap();
    eprintln!(
        "fit workload: {} samples, K=6, {} iterations, mean LL {:.4}",
        rep.samples, rep.iterations, rep.mean_log_likelihood
    );
    c.bench_function("fit paper-sweep K=6", |b| {
        b.iter(|| params.fit(black_box(&rows), &mut |_, _| {}).unwrap())
    });
    let phases: Vec<f64> = (0..200).map(|i| i as f64 / 199.0).collect();
    c.bench_function("gmr regress_phase 200", |b| {
        b.iter(|| gmm.regress_phase(black_box(&phases)))
    });
    let (mut m, mut s) = (Vec::new(), Vec::new());
    c.bench_function("gmr regress_phase_into 200", |b| {
        b.iter(|| gmm.regress_phase_into(black_box(&phases), &mut m, &mut s))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
