//! The closed loop of moving scenarios through the `lfd` binary
//! (`scenario run`, `bench --moving`), checked independently of the code
//! under test: the executed motion's clock, its swept clearance to the
//! moving disc, its speed, and the safe stop when the way stays blocked.
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const TOOL: f64 = 0.004;
const MARGIN: f64 = 0.001;

fn lfd(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_lfd"))
        .args(args)
        .env_remove("LFD_SERVER")
        .output()
        .expect("lfd runs")
}

fn example(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../examples")
        .join(name)
        .join("scenario.json")
}

fn read(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn json_out(o: &Output) -> Value {
    assert!(
        o.status.success(),
        "exit {:?}: {}",
        o.status.code(),
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).expect("one JSON document on stdout")
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap()
}

fn point(v: &Value) -> [f64; 2] {
    [f(&v[0]), f(&v[1])]
}

fn samples(v: &Value) -> Vec<(f64, [f64; 2])> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|w| (f(&w["t"]), point(&w["position"])))
        .collect()
}

/// A piecewise-linear motion `[[t, dx, dy], ...]`, held outside.
fn offset(motion: &Value, t: f64) -> [f64; 2] {
    let m: Vec<[f64; 3]> = motion
        .as_array()
        .unwrap()
        .iter()
        .map(|e| [f(&e[0]), f(&e[1]), f(&e[2])])
        .collect();
    if t <= m[0][0] {
        return [m[0][1], m[0][2]];
    }
    for w in m.windows(2) {
        if t <= w[1][0] {
            let u = (t - w[0][0]) / (w[1][0] - w[0][0]);
            return [
                w[0][1] + u * (w[1][1] - w[0][1]),
                w[0][2] + u * (w[1][2] - w[0][2]),
            ];
        }
    }
    let l = m[m.len() - 1];
    [l[1], l[2]]
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Distance from the origin to the segment a-b.
fn origin_to_segment(a: [f64; 2], b: [f64; 2]) -> f64 {
    let ab = [b[0] - a[0], b[1] - a[1]];
    let l2 = ab[0] * ab[0] + ab[1] * ab[1];
    let u = if l2 > 0.0 {
        (-(a[0] * ab[0] + a[1] * ab[1]) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a[0] + u * ab[0]).hypot(a[1] + u * ab[1])
}

/// The largest speed over 0.2 s chords of any demonstration.
fn demonstrated_peak_speed(sc: &Value) -> f64 {
    let mut peak: f64 = 0.0;
    for d in sc["demonstrations"].as_array().unwrap() {
        let rows: Vec<(f64, [f64; 2])> = d["samples"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| (f(&r[0]), [f(&r[1]), f(&r[2])]))
            .collect();
        for (i, a) in rows.iter().enumerate() {
            if let Some(b) = rows[i..].iter().find(|b| b.0 - a.0 >= 0.2 - 1e-12) {
                peak = peak.max(dist(a.1, b.1) / (b.0 - a.0));
            }
        }
    }
    peak
}

#[test]
fn a_moving_scenario_runs_the_closed_loop() {
    let file = example("moving-crossing");
    let sc = read(&file);
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("crossing.svg");
    let v = json_out(&lfd(&[
        "scenario",
        "run",
        file.to_str().unwrap(),
        "--json",
        "--plot",
        svg.to_str().unwrap(),
    ]));

    // the clock: t = 0 at the start of the plan at t = 0, then every 10 ms
    let executed = samples(&v["executed"]);
    let plan = samples(&v["trajectory"]);
    assert_eq!(executed[0], (0.0, plan[0].1));
    for (k, e) in executed.iter().enumerate() {
        assert!(
            (e.0 - 0.01 * k as f64).abs() < 1e-9,
            "sample {k} at {}",
            e.0
        );
    }
    // one answered update per tick between the start and the arrival
    assert_eq!(v["replans"].as_u64().unwrap() as usize, executed.len() - 2);
    let (p50, p99) = (
        f(&v["replan_latency"]["p50_s"]),
        f(&v["replan_latency"]["p99_s"]),
    );
    assert!(p50 > 0.0 && p50 <= p99, "{p50} {p99}");
    assert_eq!(v["stopped"], false);
    let ver = &v["verification"];
    assert_eq!(ver["success"], true, "{ver}");
    assert!(f(&ver["goal_error"]) < 1e-6, "{ver}");

    // the executed motion keeps the margin from the disc where it was,
    // swept between samples (both move linearly within 10 ms here: the
    // motion's breakpoints are on the sample grid)
    let ob = &sc["obstacles"][0];
    let centre = point(&ob["sphere"]["center"]);
    let radius = f(&ob["sphere"]["radius"]);
    let disc = |t: f64| {
        let o = offset(&ob["motion"], t);
        [centre[0] + o[0], centre[1] + o[1]]
    };
    let rel = |(t, p): (f64, [f64; 2])| {
        let c = disc(t);
        [p[0] - c[0], p[1] - c[1]]
    };
    let clearance = executed
        .windows(2)
        .map(|w| origin_to_segment(rel(w[0]), rel(w[1])) - radius - TOOL)
        .fold(f64::INFINITY, f64::min);
    assert!(clearance >= MARGIN - 1e-9, "executed clearance {clearance}");
    assert!(
        (clearance - f(&ver["min_clearance"])).abs() < 1e-6,
        "{clearance} vs {}",
        ver["min_clearance"]
    );
    // the obstacle-free GMR mean at its own times would have hit the disc,
    // so the run had to react
    let nominal = samples(&v["reference"])
        .into_iter()
        .map(|(t, p)| dist(p, disc(t)) - radius - TOOL)
        .fold(f64::INFINITY, f64::min);
    assert!(nominal < MARGIN, "the scene tests nothing: {nominal}");
    // and it stayed within twice the demonstrated peak speed
    let peak = demonstrated_peak_speed(&sc);
    let fastest = executed
        .windows(2)
        .map(|w| dist(w[0].1, w[1].1) / (w[1].0 - w[0].0))
        .fold(0.0, f64::max);
    assert!(fastest <= 2.0 * peak, "{fastest} m/s vs peak {peak} m/s");

    let drawn = std::fs::read_to_string(&svg).unwrap();
    assert!(drawn.contains("executed (closed loop)") && drawn.contains("closest at"));
}

#[test]
fn a_way_that_stays_blocked_ends_by_a_safe_stop() {
    // a wall slides across the whole path and stays there
    let mut sc = read(&example("moving-crossing"));
    sc["obstacles"] = json!([{"id": "wall",
        "box": {"center": [0.08, 0.25], "half_extents": [0.004, 0.2]},
        "motion": [[0.5, 0.0, 0.0], [1.5, 0.0, -0.07]]}]);
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("blocked.json");
    std::fs::write(&file, sc.to_string()).unwrap();
    let v = json_out(&lfd(&["scenario", "run", file.to_str().unwrap(), "--json"]));
    assert_eq!(v["stopped"], true);
    let ver = &v["verification"];
    assert_eq!(ver["success"], false);
    assert!(ver["reason"].as_str().unwrap().contains("stopped"), "{ver}");
    assert!(f(&ver["min_clearance"]) >= MARGIN - 1e-9, "{ver}");
    // it ended at rest once nothing moved any more, long before 3 T
    let executed = samples(&v["executed"]);
    let n = executed.len();
    assert_eq!(executed[n - 1].1, executed[n - 2].1);
    assert!(executed[n - 1].0 < 3.0, "ran until {} s", executed[n - 1].0);
}

#[test]
fn bench_moving_reports_the_replan_latency() {
    let file = example("moving-crossing");
    let v = json_out(&lfd(&[
        "bench",
        "--moving",
        file.to_str().unwrap(),
        "--no-rpc",
        "--repeats",
        "1",
        "--json",
    ]));
    let m = &v["moving"];
    let updates = m["updates"].as_u64().unwrap();
    assert!(updates > 100, "{m}");
    assert!(
        f(&m["p50_s"]) > 0.0 && f(&m["p50_s"]) <= f(&m["p99_s"]),
        "{m}"
    );
    // the updates went out on the wall clock, one every 10 ms
    assert!(f(&m["loop_s"]) >= 0.01 * (updates - 1) as f64, "{m}");
    // and once more back to back, the same loop
    let b = &m["back_to_back"];
    assert_eq!(b["updates"].as_u64(), Some(updates), "{m}");
    assert!(
        f(&b["p50_s"]) > 0.0 && f(&b["p50_s"]) <= f(&b["p99_s"]),
        "{m}"
    );
    assert!(v["fit"]["median_s"].is_number());

    let fixed = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/sweep-0.json");
    let o = lfd(&["bench", "--moving", fixed.to_str().unwrap(), "--no-rpc"]);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("motion"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}
