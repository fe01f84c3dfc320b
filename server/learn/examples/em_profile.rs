//! The EM profiling workload: three smooth synthetic S-shaped demonstrations
//! of 1000 samples each, rows `[t/T, x, y]`, K = 6, full covariances,
//! tolerance 1e-3, k-means++ start (the `lfd bench` fit workload on data of
//! that size). Prints the fit time, the EM iteration time and the cost per
//! sample-component-iteration.
//!
//! Run: `cargo run --release -p lfd-learn --example em_profile [repeats]`;
//! under callgrind with `repeats = 1` for instruction counts.
use lfd_learn::GmmParams;
use std::time::Instant;

/// Demonstration `j` of `n` samples: an S traced in 2 s with a per-demo
/// offset, amplitude and time warp (same formulas as
/// `bench/sklearn_compare.py`).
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

fn main() {
    let repeats: usize = std::env::args()
        .nth(1)
        .map(|a| a.parse().expect("repeats: a number"))
        .unwrap_or(21);
    let rows: Vec<Vec<f64>> = (0..3).flat_map(|j| demo(j, 1000)).collect();
    let k = 6;
    let params = GmmParams::new(k);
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
        last = Some(r.1);
    }
    let rep = last.expect("one repeat");
    let med = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let fit = med(&mut fit_times);
    let it = med(&mut iter_times);
    println!(
        "samples {} K {k} iterations {} mean LL {:.4}",
        rep.samples, rep.iterations, rep.mean_log_likelihood
    );
    println!(
        "fit median {:.3} ms; EM iteration {:.1} us = {:.2} ns per sample-component",
        fit * 1e3,
        it * 1e6,
        it * 1e9 / (rep.samples * k) as f64
    );
}
