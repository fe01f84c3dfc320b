//! The tracker's closed loop in process, timed per update: a moving
//! scenario's obstacles move per their motion, a simulated robot follows the
//! latest plan at the control period, and every `Tracker::update` is timed.
//! Prints the latency percentiles and the slowest updates with their status.
//!
//! `cargo run --release -p lfd-scenario --example track_loop -- SCENARIO [REPEATS]`
use lfd_plan::Method;
use lfd_plan::track::{ObstacleVelocity, SceneUpdate, TrackSetup, Tracker};
use std::sync::Arc;
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let path = args.get(1).expect("usage: track_loop SCENARIO [REPEATS]");
    let repeats: usize = args.get(2).map_or(1, |s| s.parse().expect("REPEATS"));
    let text = std::fs::read_to_string(path).expect("read the scenario");
    let sc = lfd_scenario::Scenario::parse(path, &text).expect("parse the scenario");
    let model = Arc::new(sc.train().expect("train"));
    let velocities = |t: f64| -> Vec<ObstacleVelocity> {
        sc.obstacles_at(t)
            .iter()
            .zip(sc.velocities_at(t))
            .map(|(o, v)| ObstacleVelocity {
                id: o.id.clone(),
                velocity: v,
                estimated: false,
            })
            .collect()
    };
    let mut all = vec![];
    for _ in 0..repeats {
        let setup = TrackSetup {
            params: sc.reproduce_params(Method::Adaptive),
            velocities: velocities(0.0),
            max_speed: Some(1.5 * sc.demonstrated_peak_speed()),
            max_acceleration: None,
            control_period: Some(0.01),
            horizon: None,
        };
        let (mut tracker, first) = Tracker::start(model.clone(), &setup).expect("start");
        let mut plan = first.trajectory;
        for k in 1..2000 {
            let t = k as f64 * 0.01;
            let j = plan
                .iter()
                .position(|p| p.t >= t - 1e-9)
                .unwrap_or(plan.len() - 1);
            let u = SceneUpdate {
                t,
                obstacles: sc.obstacles_at(t),
                velocities: velocities(t),
                position: Some(plan[j].position.clone()),
            };
            let t0 = Instant::now();
            let a = tracker.update(&u).expect("update");
            let dt = t0.elapsed().as_secs_f64() * 1e3;
            all.push((dt, k, format!("{:?}", a.status), a.replanned_path, a.rate));
            plan = a.trajectory;
            if matches!(a.status, lfd_plan::track::TrackStatus::Arrived) {
                break;
            }
        }
    }
    let mut ms: Vec<f64> = all.iter().map(|r| r.0).collect();
    ms.sort_by(f64::total_cmp);
    let q = |p: f64| ms[((p * ms.len() as f64).ceil() as usize).clamp(1, ms.len()) - 1];
    println!(
        "{} updates: p50 {:.3} ms, p90 {:.3}, p99 {:.3}, max {:.3}",
        ms.len(),
        q(0.5),
        q(0.9),
        q(0.99),
        q(1.0)
    );
    all.sort_by(|a, b| b.0.total_cmp(&a.0));
    for r in all.iter().take(15) {
        println!(
            "  {:.3} ms  update {}  {}  replanned {}  rate {}",
            r.0, r.1, r.2, r.3, r.4
        );
    }
}
