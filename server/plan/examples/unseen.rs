//! Seeded generator of hard, unseen scenes and every figure of the smooth
//! reproduction requirements, for each method side by side:
//! `cargo run --release -p lfd-plan --example unseen -- [SHAPES_DIR] [N] [SEED]`.
//!
//! Skills: the scenario files in `server/scenario/tests/data/` (2-D and 3-D) and, when
//! given, every `*.json` in SHAPES_DIR holding `name` and `demonstrations`
//! (e.g. the LASA handwriting shapes in metres; scaled ×3 to table size,
//! first 3 demonstrations, K = 7). Scene kinds, in turn: random clutter
//! (1–4 mixed discs, boxes, capsules on the path), a wall across the path,
//! a far goal, obstacles near the start or goal, rotated 3-D boxes.
//! Scenes whose start or goal lies inside a grown obstacle are infeasible
//! and left out. Every success is re-checked independently by dense
//! sampling (0.1 mm) of every segment against analytic distances.
//!
//! Environment: `LFD_TUNE='{"end_blend": 0.2}'` overrides planner constants;
//! `UNSEEN_DUMP=DIR` writes every scene as a scenario file
//! (`DIR/case-N.json`, for `lfd scenario run FILE --plot`); `UNSEEN_DEBUG`
//! prints where a large turn lies; `UNSEEN_ACCEL` prints each scene's kind
//! and the peak accelerations of the answer and of the reference.
use lfd_plan::{Method, Obstacle, Reproduction, Shape, path_smoothness};
use lfd_scenario::Scenario;
use nalgebra::{UnitQuaternion, Vector3};
use std::f64::consts::PI;

/// One method on one scene: success, false claim, reversal, turn excess (°),
/// peak-acceleration ratio, RMS deviation (m), wall time of the first run (s),
/// duration ratio, fastest of [`REPEATS`] runs (s).
type Row = (bool, bool, bool, f64, f64, f64, f64, f64, f64);

/// Each reproduce is timed this many times; the fastest run estimates the
/// in-process time on a machine shared with other work (the first run's
/// wall time also counts the time other processes ran).
const REPEATS: usize = 5;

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

const METHODS: [(Method, &str); 3] = [
    (Method::Adaptive, "adaptive (ours)"),
    (Method::Modulation, "DS modulation (Huber 2019)"),
    (Method::ClassicApf, "classic APF"),
];

/// Independent distance from point p to an obstacle's surface.
fn distance(o: &Obstacle, p: &[f64], dim: usize) -> f64 {
    let v = |a: &[f64]| Vector3::from_fn(|i, _| a.get(i).copied().unwrap_or(0.0));
    let q = v(p);
    match &o.shape {
        Shape::Sphere { center, radius } => (q - v(center)).norm() - radius,
        Shape::Capsule { a, b, radius } => {
            let (a, b) = (v(a), v(b));
            let ab = b - a;
            let t = if ab.norm_squared() > 0.0 {
                ((q - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0)
            } else {
                0.0
            };
            (a + ab * t - q).norm() - radius
        }
        Shape::Box {
            center,
            half_extents,
            yaw,
            orientation,
        } => {
            let rot = if dim == 2 {
                UnitQuaternion::from_euler_angles(0.0, 0.0, *yaw)
            } else {
                let [x, y, z, w] = orientation.unwrap_or([0.0, 0.0, 0.0, 1.0]);
                UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z))
            };
            let l = rot.inverse() * (q - v(center));
            let h = v(half_extents);
            let d = Vector3::from_fn(|i, _| {
                if i < dim {
                    l[i].abs() - h[i]
                } else {
                    f64::NEG_INFINITY
                }
            });
            let outside = Vector3::from_fn(|i, _| d[i].max(0.0)).norm();
            let inside = d.max().min(0.0);
            outside + inside
        }
        Shape::ConvexHull { .. } => f64::INFINITY,
    }
}

fn brute_clearance(path: &[Vec<f64>], obstacles: &[Obstacle], dim: usize, tool: f64) -> f64 {
    let mut best = f64::INFINITY;
    for w in path.windows(2) {
        let len: f64 = w[0]
            .iter()
            .zip(&w[1])
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            .sqrt();
        let k = ((len / 1e-4).ceil() as usize).max(1);
        for s in 0..=k {
            let t = s as f64 / k as f64;
            let p: Vec<f64> = w[0]
                .iter()
                .zip(&w[1])
                .map(|(a, b)| a + t * (b - a))
                .collect();
            for o in obstacles {
                best = best.min(distance(o, &p, dim) - tool);
            }
        }
    }
    best
}

fn lasa_scenario(path: &std::path::Path) -> Option<Scenario> {
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()?;
    let demos: Vec<serde_json::Value> = v["demonstrations"]
        .as_array()?
        .iter()
        .take(3)
        .map(|d| {
            let samples: Vec<serde_json::Value> = d["samples"]
                .as_array()
                .unwrap()
                .iter()
                .map(|s| {
                    let s = s.as_array().unwrap();
                    serde_json::json!([
                        s[0],
                        s[1].as_f64().unwrap() * 3.0,
                        s[2].as_f64().unwrap() * 3.0
                    ])
                })
                .collect();
            serde_json::json!({"samples": samples})
        })
        .collect();
    let name = v["name"].as_str().unwrap_or("shape").to_string();
    let sc = serde_json::json!({"name": name, "dimension": 2, "demonstrations": demos,
        "train": {"components": 7}, "tool_radius": 0.004, "margin": 0.001, "steps": 200, "obstacles": []});
    Scenario::parse(&format!("{name}.json"), &sc.to_string()).ok()
}

fn shape(rng: &mut Lcg, dim: usize, c: Vec<f64>, kind: usize) -> Shape {
    match kind {
        0 => Shape::Sphere {
            center: c,
            radius: rng.range(0.003, 0.013),
        },
        1 => Shape::Box {
            half_extents: (0..dim).map(|_| rng.range(0.002, 0.012)).collect(),
            yaw: rng.range(-PI, PI),
            orientation: (dim == 3).then(|| {
                let q = UnitQuaternion::from_euler_angles(
                    rng.range(-3.0, 3.0),
                    rng.range(-3.0, 3.0),
                    rng.range(-3.0, 3.0),
                );
                [q.i, q.j, q.k, q.w]
            }),
            center: c,
        },
        _ => {
            let l = rng.range(0.005, 0.03);
            let a = rng.range(-PI, PI);
            let mut d = vec![l * a.cos(), l * a.sin()];
            if dim == 3 {
                d.push(rng.range(-0.01, 0.01));
            }
            Shape::Capsule {
                a: c.iter().zip(&d).map(|(x, y)| x - y / 2.0).collect(),
                b: c.iter().zip(&d).map(|(x, y)| x + y / 2.0).collect(),
                radius: rng.range(0.0015, 0.008),
            }
        }
    }
}

fn pct(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(100);
    let seed: u64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(1);
    let mut skills: Vec<Scenario> = vec![];
    let data = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenario/tests/data");
    let mut files: Vec<_> = std::fs::read_dir(data)
        .expect("tests/data")
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .collect();
    if let Some(dir) = args.get(1) {
        files.extend(
            std::fs::read_dir(dir)
                .expect("shapes dir")
                .filter_map(|e| e.ok())
                .map(|e| e.path()),
        );
    }
    files.sort();
    for f in files
        .iter()
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
    {
        let text = std::fs::read_to_string(f).unwrap_or_default();
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        if let Ok(s) = Scenario::parse(&name, &text) {
            skills.push(s);
        } else if let Some(s) = lasa_scenario(f) {
            skills.push(s);
        }
    }
    let models: Vec<_> = skills
        .iter()
        .map(|s| {
            lfd_learn::train(
                &s.demonstrations().expect("demos"),
                &s.train_config(),
                &mut |_| {},
            )
            .expect("train")
        })
        .collect();
    let three_d: Vec<usize> = (0..skills.len())
        .filter(|&i| skills[i].dimension == 3)
        .collect();
    // optional overrides for experiments: LFD_TUNE='{"smoothing_length": 0.03}'
    let mut tv = serde_json::to_value(lfd_plan::Tuning::default()).expect("json");
    if let Ok(t) = std::env::var("LFD_TUNE") {
        let over: serde_json::Value =
            serde_json::from_str(&t).expect("LFD_TUNE must be a JSON object");
        for (k, v) in over.as_object().expect("object") {
            tv[k] = v.clone();
        }
    }
    let tuning: lfd_plan::Tuning = serde_json::from_value(tv).expect("tuning");
    let mut rng = Lcg(seed);
    let mut rows: Vec<Vec<Row>> = vec![vec![]; METHODS.len()];
    let mut infeasible = 0;
    let kinds = ["clutter", "wall", "far goal", "near ends", "3-D boxes"];
    let mut fails: Vec<String> = vec![];
    for case in 0..n {
        let kind = case % 5;
        let si = if kind == 4 && !three_d.is_empty() {
            three_d[case / 5 % three_d.len()]
        } else {
            (case * 7 + case / 5) % skills.len()
        };
        let (s, model) = (&skills[si], &models[si]);
        let dim = s.dimension;
        let mut p = s.reproduce_params(Method::None);
        p.obstacles.clear();
        if kind == 2 {
            let g = p.goal.clone().unwrap_or(model.goal.clone());
            p.goal = Some(g.iter().map(|x| x + rng.range(-0.04, 0.04)).collect());
        }
        let base = lfd_plan::reproduce_with(model, &p, &tuning).expect("reference");
        let refp: Vec<Vec<f64>> = base.reference.iter().map(|w| w.position.clone()).collect();
        let steps = refp.len();
        let count = match kind {
            1 => 1,
            3 => 1 + (rng.next() * 2.0) as usize,
            _ => 1 + (rng.next() * 4.0) as usize,
        };
        for i in 0..count {
            let j = match kind {
                3 => {
                    let e = 8 + (rng.next() * 22.0) as usize;
                    if rng.next() < 0.5 { e } else { steps - 1 - e }
                }
                _ => 30 + (rng.next() * (steps - 60) as f64) as usize,
            };
            let c: Vec<f64> = refp[j]
                .iter()
                .map(|x| x + rng.range(-0.006, 0.006))
                .collect();
            let sh = if kind == 1 {
                // a wall across the path, passable around one end
                let t: Vec<f64> = (0..dim).map(|a| refp[j + 1][a] - refp[j - 1][a]).collect();
                let tl = t.iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-12);
                let nrm = [-t[1] / tl, t[0] / tl];
                let half = rng.range(0.015, 0.035);
                let shift =
                    (half - rng.range(0.004, 0.012)) * if rng.next() < 0.5 { 1.0 } else { -1.0 };
                let mid: Vec<f64> = (0..dim)
                    .map(|a| refp[j][a] + if a < 2 { nrm[a] * shift } else { 0.0 })
                    .collect();
                let mut a: Vec<f64> = mid.clone();
                let mut b: Vec<f64> = mid.clone();
                a[0] -= nrm[0] * half;
                a[1] -= nrm[1] * half;
                b[0] += nrm[0] * half;
                b[1] += nrm[1] * half;
                Shape::Capsule {
                    a,
                    b,
                    radius: rng.range(0.0015, 0.004),
                }
            } else if kind == 4 {
                shape(&mut rng, dim, c, 1)
            } else {
                let k = (rng.next() * 3.0) as usize;
                shape(&mut rng, dim, c, k)
            };
            p.obstacles.push(Obstacle {
                id: format!("o{i}"),
                shape: sh,
            });
        }
        let (st, gl) = (&refp[0], &refp[steps - 1]);
        if p.obstacles.iter().any(|o| {
            distance(o, st, dim) - p.tool_radius < p.margin + 1e-4
                || distance(o, gl, dim) - p.tool_radius < p.margin + 1e-4
        }) {
            infeasible += 1;
            continue;
        }
        if let Some(dir) = std::env::var_os("UNSEEN_DUMP") {
            // the scene as a scenario file, for `lfd scenario run FILE --plot`
            let obstacles: Vec<serde_json::Value> = p
                .obstacles
                .iter()
                .map(|o| {
                    let shape = match &o.shape {
                        Shape::Sphere { center, radius } => {
                            serde_json::json!({"sphere": {"center": center, "radius": radius}})
                        }
                        Shape::Box { center, half_extents, yaw, orientation } => {
                            if dim == 2 {
                                serde_json::json!({"box": {"center": center, "half_extents": half_extents, "yaw": yaw}})
                            } else {
                                let q = orientation.unwrap_or([0.0, 0.0, 0.0, 1.0]);
                                serde_json::json!({"box": {"center": center, "half_extents": half_extents, "orientation": q}})
                            }
                        }
                        Shape::Capsule { a, b, radius } => {
                            serde_json::json!({"capsule": {"a": a, "b": b, "radius": radius}})
                        }
                        Shape::ConvexHull { .. } => serde_json::json!(null),
                    };
                    let mut v = shape;
                    v["id"] = serde_json::json!(o.id);
                    v
                })
                .collect();
            let demos: Vec<serde_json::Value> = s
                .demonstrations
                .iter()
                .map(|(id, rows)| serde_json::json!({"id": id, "samples": rows}))
                .collect();
            let file = serde_json::json!({
                "name": format!("case-{case}"),
                "dimension": dim,
                "demonstrations": demos,
                "train": match &s.train {
                    lfd_scenario::TrainSpec::Components(k) => {
                        serde_json::json!({"components": k, "seed": s.seed})
                    }
                    lfd_scenario::TrainSpec::Select { criterion, min_components, max_components } => {
                        serde_json::json!({
                            "criterion": if matches!(criterion, lfd_learn::Criterion::Aic) { "aic" } else { "bic" },
                            "min_components": min_components,
                            "max_components": max_components,
                            "seed": s.seed,
                        })
                    }
                },
                "start": p.start,
                "goal": p.goal,
                "tool_radius": p.tool_radius,
                "margin": p.margin,
                "steps": p.steps,
                "confidence": p.confidence,
                "obstacles": obstacles,
            });
            let mut file = file;
            file.as_object_mut()
                .expect("object")
                .retain(|_, v| !v.is_null());
            let path = std::path::Path::new(&dir).join(format!("case-{case}.json"));
            std::fs::write(&path, file.to_string()).expect("write the scene");
        }
        let rt: Vec<f64> = base.reference.iter().map(|w| w.t).collect();
        let rs = path_smoothness(&rt, &refp);
        for (mi, (m, name)) in METHODS.iter().enumerate() {
            let mut q = p.clone();
            q.method = *m;
            let t0 = std::time::Instant::now();
            let r: Reproduction = lfd_plan::reproduce_with(model, &q, &tuning).expect("reproduce");
            let dt = t0.elapsed().as_secs_f64();
            let mut fastest = dt;
            for _ in 1..REPEATS {
                let t0 = std::time::Instant::now();
                let again = lfd_plan::reproduce_with(model, &q, &tuning).expect("reproduce");
                fastest = fastest.min(t0.elapsed().as_secs_f64());
                assert_eq!(again.trajectory, r.trajectory, "reproduce is deterministic");
            }
            let path: Vec<Vec<f64>> = r.trajectory.iter().map(|w| w.position.clone()).collect();
            let t: Vec<f64> = r.trajectory.iter().map(|w| w.t).collect();
            let sm = path_smoothness(&t, &path);
            let v = &r.verification;
            let brute = brute_clearance(&path, &q.obstacles, dim, q.tool_radius);
            let false_claim = v.success && brute < q.margin - 1e-9;
            let reversal = sm.max_turn > std::f64::consts::FRAC_PI_2
                && rs.max_turn <= std::f64::consts::FRAC_PI_2;
            let excess = (sm.max_turn - rs.max_turn).to_degrees();
            let ratio = sm.peak_acceleration / rs.peak_acceleration.max(1e-12);
            if mi == 0 && excess > 20.0 && std::env::var_os("UNSEEN_DEBUG").is_some() {
                // where the largest vertex turn is, and how far the path is from the reference there
                let mut worst = (0.0, 0);
                for j in 1..path.len() - 1 {
                    let a: Vec<f64> = (0..dim).map(|k| path[j][k] - path[j - 1][k]).collect();
                    let b: Vec<f64> = (0..dim).map(|k| path[j + 1][k] - path[j][k]).collect();
                    let na = a.iter().map(|x| x * x).sum::<f64>().sqrt();
                    let nb = b.iter().map(|x| x * x).sum::<f64>().sqrt();
                    let c = (a.iter().zip(&b).map(|(x, y)| x * y).sum::<f64>()
                        / (na * nb).max(1e-300))
                    .clamp(-1.0, 1.0);
                    if c.acos() > worst.0 {
                        worst = (c.acos(), j);
                    }
                }
                let j = worst.1;
                eprintln!(
                    "case {case}: vertex turn {:.1}° at {j}/{steps}, chords {:.2e} {:.2e}, dev {:.2e}, ref turn {:.1}°, obstacles {:?}",
                    worst.0.to_degrees(),
                    (0..dim)
                        .map(|k| (path[j][k] - path[j - 1][k]).powi(2))
                        .sum::<f64>()
                        .sqrt(),
                    (0..dim)
                        .map(|k| (path[j + 1][k] - path[j][k]).powi(2))
                        .sum::<f64>()
                        .sqrt(),
                    (0..dim)
                        .map(|k| (path[j][k] - refp[j][k]).powi(2))
                        .sum::<f64>()
                        .sqrt(),
                    rs.max_turn.to_degrees(),
                    q.obstacles
                );
            }
            if mi == 0 && std::env::var_os("UNSEEN_ACCEL").is_some() {
                eprintln!(
                    "ACCEL {case} {} {:.4} {:.4} {ratio:.3}",
                    kind, sm.peak_acceleration, rs.peak_acceleration
                );
            }
            if mi == 0 && (!v.success || reversal) {
                fails.push(format!(
                    "case {case} ({}, {}): success {} reversal {reversal} {}",
                    kinds[kind],
                    s.name,
                    v.success,
                    v.reason.clone().unwrap_or_default()
                ));
            }
            let _ = name;
            rows[mi].push((
                v.success,
                false_claim,
                reversal,
                excess,
                ratio,
                v.rms_deviation,
                dt,
                v.duration_ratio,
                fastest,
            ));
        }
    }
    println!(
        "{n} scenes (seed {seed}), {infeasible} infeasible (start or goal inside a grown obstacle) left out, {} skills\n",
        skills.len()
    );
    println!(
        "| method | success | false claims | reversals | turn excess p95 (°) | peak-accel ratio median | RMS dev median (mm) | duration ratio median / max | time median (ms) | fastest of 5 median / p95 (ms) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for (mi, (_, name)) in METHODS.iter().enumerate() {
        let r = &rows[mi];
        let succ = r.iter().filter(|x| x.0).count();
        let fc = r.iter().filter(|x| x.1).count();
        let rev = r.iter().filter(|x| x.2).count();
        let mut ex: Vec<f64> = r.iter().map(|x| x.3).collect();
        let mut ra: Vec<f64> = r.iter().map(|x| x.4).collect();
        let mut rms: Vec<f64> = r.iter().map(|x| x.5).collect();
        let mut tm: Vec<f64> = r.iter().map(|x| x.6).collect();
        let mut du: Vec<f64> = r.iter().map(|x| x.7).collect();
        let mut cp: Vec<f64> = r.iter().map(|x| x.8).collect();
        let dmax = du.iter().copied().fold(0.0, f64::max);
        println!(
            "| {name} | {succ}/{} | {fc} | {rev} | {:.1} | {:.2} | {:.2} | {:.2} / {:.2} | {:.3} | {:.3} / {:.3} |",
            r.len(),
            pct(&mut ex, 0.95),
            pct(&mut ra, 0.5),
            pct(&mut rms, 0.5) * 1000.0,
            pct(&mut du, 0.5),
            dmax,
            pct(&mut tm, 0.5) * 1000.0,
            pct(&mut cp, 0.5) * 1000.0,
            pct(&mut cp, 0.95) * 1000.0
        );
    }
    for f in fails.iter().take(20) {
        println!("{f}");
    }
}
