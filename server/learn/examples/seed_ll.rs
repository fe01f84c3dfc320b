//! Mean log-likelihood of one K = 6 fit per seed, for the seeding study of
//! `bench/seed_study.py`: reads rows of comma-separated numbers from FILE and
//! prints one JSON line per seed, `{"seed": s, "ll": …, "iterations": …}`.
//!
//! `cargo run --release -p lfd-learn --example seed_ll -- FILE.csv [SEEDS]`
use lfd_learn::GmmParams;

fn main() {
    let mut args = std::env::args().skip(1);
    let path = args.next().expect("usage: seed_ll FILE.csv [SEEDS]");
    let seeds: u64 = args.next().map_or(200, |a| a.parse().expect("SEEDS"));
    let rows: Vec<Vec<f64>> = std::fs::read_to_string(&path)
        .expect("read the CSV")
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            l.split(',')
                .map(|v| v.trim().parse().expect("a number"))
                .collect()
        })
        .collect();
    for seed in 0..seeds {
        let params = GmmParams::new(6)
            .reg_covar(1e-6)
            .tolerance(1e-3)
            .max_iter(100)
            .seed(seed);
        let (_, report) = params.fit(&rows, &mut |_, _| {}).expect("fit");
        println!(
            "{{\"seed\": {seed}, \"ll\": {:.6}, \"iterations\": {}}}",
            report.mean_log_likelihood, report.iterations
        );
    }
}
