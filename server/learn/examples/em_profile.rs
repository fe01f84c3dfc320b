//! The EM profiling workload: three smooth synthetic S-shaped demonstrations
//! of 1000 samples each, rows `[t/T, x, y]`, K = 6, full covariances,
//! tolerance 1e-3, k-means++ start (the `lfd bench` fit workload on data of
//! that size). Prints the fit time, the EM iteration time, the cost per
//! sample-component-iteration, the BIC sweep K = 1..10 and GMR at 1000
//! phases (with covariance) on the K = 6 model.
//!
//! Run: `cargo run --release -p lfd-learn --example em_profile [repeats] [--json | --fit-only | --sweep-only]`;
//! under callgrind with `repeats = 1` for instruction counts (`--sweep-only`
//! runs the BIC sweep once).
use lfd_learn::{GmmParams, select};
use std::time::Instant;

/// Demonstration `j` of `n` samples: an S traced in 2 s with a per-demo
/// offset, amplitude and time warp (same formulas as
/// `bench/sklearn_compare.py`); rows `[t/T, x, y]`.
fn demo(j: usize, n: usize) -> Vec<Vec<f64>> {
    let jf = j as f64;
    (0..n)
        .map(|i| {
            let s = i as f64 / (n - 1) as f64;
            let w = s + 0.05 * jf * s * (1.0 - s);
            let tau = std::f64::consts::TAU;
            let x = 0.05 * (1.0 + 0.08 * jf) * (tau * w).sin() + 0.004 * jf * (0.5 * tau * s).sin();
            let y = 0.2 * w + 0.003 * jf;
            vec![s, x, y]
        })
        .collect()
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let json = args.iter().any(|a| a == "--json");
    let fit_only = args.iter().any(|a| a == "--fit-only");
    let sweep_only = args.iter().any(|a| a == "--sweep-only");
    let repeats: usize = args
        .iter()
        .find(|a| !a.starts_with("--"))
        .map(|a| a.parse().expect("repeats: a number"))
        .unwrap_or(21);
    let samples: usize = std::env::var("EM_PROFILE_SAMPLES")
        .ok()
        .map(|v| v.parse().expect("EM_PROFILE_SAMPLES: a number"))
        .unwrap_or(1000);
    let rows: Vec<Vec<f64>> = (0..3).flat_map(|j| demo(j, samples)).collect();
    let k = 6;
    let params = GmmParams::new(k);
    if sweep_only {
        let t0 = Instant::now();
        let table = sweep(&rows);
        let best = select::choose(&table, lfd_learn::Criterion::Bic).expect("a candidate");
        let iters: Vec<usize> = table.iter().map(|s| s.iterations).collect();
        let lls: Vec<String> = table
            .iter()
            .map(|s| format!("{:?}", s.log_likelihood / rows.len() as f64))
            .collect();
        println!(
            "sweep: BIC chooses K={best}, iterations {iters:?}, mean LL {lls:?}, {:.3} ms",
            t0.elapsed().as_secs_f64() * 1e3
        );
        return;
    }
    let mut fit_times = Vec::new();
    let mut iter_times = Vec::new();
    let mut last = None;
    for _ in 0..repeats {
        let mut stamps = Vec::new();
        let t0 = Instant::now();
        let r = params
            .fit(&rows, &mut |_, _| stamps.push(Instant::now()))
            .expect("fit");
        fit_times.push(t0.elapsed().as_secs_f64());
        if stamps.len() >= 2 {
            let span = (stamps[stamps.len() - 1] - stamps[0]).as_secs_f64();
            iter_times.push(span / (stamps.len() - 1) as f64);
        }
        last = Some(r);
    }
    let (gmm, rep) = last.expect("one repeat");
    let fit = median(&mut fit_times);
    let it = if iter_times.is_empty() {
        f64::NAN
    } else {
        median(&mut iter_times)
    };
    let ns = it * 1e9 / (rep.samples * k) as f64;
    if fit_only {
        println!(
            "fit: {} iterations, mean LL {:.4} ({:?}), median {:.3} ms",
            rep.iterations,
            rep.mean_log_likelihood,
            rep.mean_log_likelihood,
            fit * 1e3
        );
        return;
    }

    // BIC sweep K = 1..10 (textbook BIC, n_eff = n).
    let mut sweep_times = Vec::new();
    let mut best = 0;
    for _ in 0..repeats.div_ceil(2) {
        let t0 = Instant::now();
        let table = sweep(&rows);
        sweep_times.push(t0.elapsed().as_secs_f64());
        best = select::choose(&table, lfd_learn::Criterion::Bic).expect("a candidate");
    }
    let sweep = median(&mut sweep_times);

    // GMR at 1000 phases, mean and covariance.
    let phases: Vec<f64> = (0..1000).map(|i| i as f64 / 999.0).collect();
    let (mut m, mut c) = (Vec::new(), Vec::new());
    let mut flat_times = Vec::new();
    let mut struct_times = Vec::new();
    for _ in 0..repeats.max(5) * 10 {
        let t0 = Instant::now();
        gmm.regress_phase_into(std::hint::black_box(&phases), &mut m, &mut c);
        flat_times.push(t0.elapsed().as_secs_f64());
        let t0 = Instant::now();
        std::hint::black_box(gmm.regress_phase(std::hint::black_box(&phases)));
        struct_times.push(t0.elapsed().as_secs_f64());
    }
    let gmr_flat = median(&mut flat_times);
    let gmr_struct = median(&mut struct_times);

    if json {
        println!(
            "{{\"fit\": {{\"median_s\": {fit:e}, \"iterations\": {}, \"mean_log_likelihood\": {}, \"samples\": {}, \"components\": {k}, \"em_iteration_s\": {it:e}, \"em_ns_per_sample_component\": {ns}}}, \
             \"sweep\": {{\"median_s\": {sweep:e}, \"best_k\": {best}, \"samples\": {}}}, \
             \"gmr\": {{\"points\": 1000, \"components\": {k}, \"flat_median_s\": {gmr_flat:e}, \"median_s\": {gmr_struct:e}}}}}",
            rep.iterations, rep.mean_log_likelihood, rep.samples, rep.samples
        );
    } else {
        println!(
            "samples {} K {k} iterations {} mean LL {:.4}",
            rep.samples, rep.iterations, rep.mean_log_likelihood
        );
        println!(
            "fit median {:.3} ms; EM iteration {:.1} us = {ns:.2} ns per sample-component",
            fit * 1e3,
            it * 1e6
        );
        println!(
            "BIC sweep K=1..10: {:.3} ms, BIC chooses K={best}",
            sweep * 1e3
        );
        println!(
            "GMR 1000 points with covariance: {:.1} us flat buffers, {:.1} us nalgebra results",
            gmr_flat * 1e6,
            gmr_struct * 1e6
        );
    }
}

/// The BIC sweep K = 1..10 over `rows`: one fit per K, scored.
fn sweep(rows: &[Vec<f64>]) -> Vec<lfd_learn::CriterionScore> {
    (1..=10)
        .map(|kk| {
            let (_, r) = GmmParams::new(kk)
                .fit(rows, &mut |_, _| {})
                .expect("sweep fit");
            select::score(
                kk,
                3,
                r.log_likelihood,
                r.samples,
                r.samples as f64,
                r.iterations,
                r.converged,
            )
        })
        .collect()
}
