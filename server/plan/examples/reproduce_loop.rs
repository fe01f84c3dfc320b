//! Runs one scenario's adaptive reproduction N times after training once,
//! for whole-process timing and profiling of the planner alone:
//! `cargo run --release -p lfd-plan --example reproduce_loop -- FILE.json [N]`
//! (for example under `perf stat -e cycles:u` or `perf record --call-graph dwarf`).
use lfd_plan::Method;
use lfd_scenario::Scenario;

fn main() {
    let mut args = std::env::args().skip(1);
    let path = args.next().expect("usage: reproduce_loop FILE.json [N]");
    let n: usize = args.next().map_or(1000, |a| a.parse().expect("N"));
    let text = std::fs::read_to_string(&path).expect("read");
    let s = Scenario::parse(&path, &text).unwrap_or_else(|e| panic!("{e}"));
    let model = s.train().unwrap_or_else(|e| panic!("{e}"));
    let p = s.reproduce_params(Method::Adaptive);
    let t0 = std::time::Instant::now();
    let mut ok = 0;
    for _ in 0..n {
        ok += usize::from(
            lfd_plan::reproduce(&model, &p)
                .expect("reproduce")
                .verification
                .success,
        );
    }
    let dt = t0.elapsed().as_secs_f64() / n as f64;
    println!("{n} reproductions, {ok} verified, {:.1} µs each", dt * 1e6);
}
