//! Robustness check on random scenes: trains one scenario's skill, then drops
//! random discs, boxes and capsules onto the reference path and counts the
//! verified successes: `cargo run --release -p lfd-plan --example stress -- FILE.json [N]`.
use lfd_plan::{Method, Obstacle, Shape};
use lfd_scenario::Scenario;

struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.next()
    }
}

fn main() {
    let path = std::env::args()
        .nth(1)
        .expect("usage: stress FILE.json [N]");
    let n: usize = std::env::args()
        .nth(2)
        .and_then(|s| s.parse().ok())
        .unwrap_or(200);
    let s = Scenario::parse(&path, &std::fs::read_to_string(&path).expect("read"))
        .unwrap_or_else(|e| panic!("{e}"));
    let model = s.train().unwrap_or_else(|e| panic!("{e}"));
    let dim = s.dimension;
    let base = lfd_plan::reproduce(&model, &s.reproduce_params(Method::None)).expect("reference");
    let mut rng = Lcg(7);
    let mut stats = vec![(0usize, vec![]); 2];
    let mut fails = vec![];
    let mut blocked = 0usize;
    for case in 0..n {
        let k = 1 + (rng.next() * 3.0) as usize;
        let mut obstacles = vec![];
        for i in 0..k {
            let ends = std::env::var_os("STRESS_ENDS").is_some();
            let j = if ends {
                let e = 8 + (rng.next() * 22.0) as usize;
                if rng.next() < 0.5 { e } else { 199 - e }
            } else {
                30 + (rng.next() * 140.0) as usize
            };
            let c0 = &base.reference[j].position;
            let c: Vec<f64> = c0.iter().map(|x| x + rng.range(-0.006, 0.006)).collect();
            let kind = (rng.next() * 3.0) as usize;
            let shape = match kind {
                0 => Shape::Sphere {
                    center: c,
                    radius: rng.range(0.003, 0.013),
                },
                1 => Shape::Box {
                    center: c,
                    half_extents: (0..dim).map(|_| rng.range(0.002, 0.012)).collect(),
                    yaw: rng.range(-std::f64::consts::PI, std::f64::consts::PI),
                    orientation: if dim == 3 {
                        let q = [
                            rng.range(-1.0, 1.0),
                            rng.range(-1.0, 1.0),
                            rng.range(-1.0, 1.0),
                            rng.range(-1.0, 1.0),
                        ];
                        Some(q)
                    } else {
                        None
                    },
                },
                _ => {
                    let l = rng.range(0.005, 0.03);
                    let a = rng.range(-std::f64::consts::PI, std::f64::consts::PI);
                    let mut d = vec![l * a.cos(), l * a.sin()];
                    if dim == 3 {
                        d.push(rng.range(-0.01, 0.01));
                    }
                    let aa: Vec<f64> = c.iter().zip(&d).map(|(x, y)| x - y / 2.0).collect();
                    let bb: Vec<f64> = c.iter().zip(&d).map(|(x, y)| x + y / 2.0).collect();
                    Shape::Capsule {
                        a: aa,
                        b: bb,
                        radius: rng.range(0.0015, 0.008),
                    }
                }
            };
            obstacles.push(Obstacle {
                id: format!("o{i}"),
                shape,
            });
        }
        if std::env::var("STRESS_CASE")
            .ok()
            .and_then(|v| v.parse::<usize>().ok())
            == Some(case)
        {
            let obs: Vec<serde_json::Value> = obstacles
                .iter()
                .map(|o| match &o.shape {
                    Shape::Sphere { center, radius } => serde_json::json!({"id": o.id, "sphere": {"center": center, "radius": radius}}),
                    Shape::Box { center, half_extents, yaw, orientation } => {
                        if dim == 2 {
                            serde_json::json!({"id": o.id, "box": {"center": center, "half_extents": half_extents, "yaw": yaw}})
                        } else {
                            serde_json::json!({"id": o.id, "box": {"center": center, "half_extents": half_extents, "orientation": orientation}})
                        }
                    }
                    Shape::Capsule { a, b, radius } => serde_json::json!({"id": o.id, "capsule": {"a": a, "b": b, "radius": radius}}),
                    Shape::ConvexHull { points } => serde_json::json!({"id": o.id, "convex_hull": {"points": points}}),
                })
                .collect();
            eprintln!("{}", serde_json::Value::Array(obs));
        }
        for (mi, m) in [Method::Adaptive, Method::ClassicApf].iter().enumerate() {
            let mut p = s.reproduce_params(*m);
            p.obstacles = obstacles.clone();
            if std::env::var_os("STRESS_OFFSETS").is_some() {
                let mut r2 = Lcg(case as u64 * 7919 + 13);
                p.start = Some(
                    base.reference[0]
                        .position
                        .iter()
                        .map(|x| x + r2.range(-0.012, 0.012))
                        .collect(),
                );
                p.goal = Some(
                    base.reference[199]
                        .position
                        .iter()
                        .map(|x| x + r2.range(-0.015, 0.015))
                        .collect(),
                );
            }
            let r = lfd_plan::reproduce(&model, &p).expect("reproduce");
            if r.verification.success {
                stats[mi].0 += 1;
                stats[mi].1.push(r.verification.rms_deviation);
            } else if mi == 0 {
                // only count fails that are solvable: goal/start not blocked
                let reason = r.verification.reason.clone().unwrap_or_default();
                if reason.contains("start is inside") || reason.contains("goal is inside") {
                    blocked += 1;
                } else {
                    fails.push(format!("case {case}: {reason}"));
                }
            }
        }
    }
    for (mi, name) in ["adaptive", "classic APF"].iter().enumerate() {
        let v = &mut stats[mi].1;
        v.sort_by(f64::total_cmp);
        let med = if v.is_empty() {
            f64::NAN
        } else {
            v[v.len() / 2]
        };
        println!(
            "{name}: {}/{n} succeed, median RMS of successes {:.2} mm",
            stats[mi].0,
            med * 1000.0
        );
    }
    println!(
        "adaptive failures: {} with start or goal inside a grown obstacle (infeasible), {} others",
        blocked,
        fails.len()
    );
    for f in fails.iter().take(15) {
        println!("{f}");
    }
}
