//! A real Prometheus (the system's `prometheus` package, on a loopback port)
//! scrapes a real `lfd-server --metrics-listen`; after real RPCs its query API
//! shows the request counters and latency histograms moved by exactly the
//! calls made, and `promtool check metrics` finds nothing to report.
//!
//! Prints `skipped: prometheus not installed` and passes only when the
//! `prometheus` binary is missing.
use std::net::SocketAddr;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use lfd_proto::v1 as pb;
use serde_json::Value;

use crate::common::*;

/// A Prometheus server scraping `target` every 250 ms; killed on drop.
struct Prometheus {
    child: Child,
    addr: SocketAddr,
    _dir: tempfile::TempDir,
}

impl Prometheus {
    fn start(target: SocketAddr) -> Option<Self> {
        if Command::new("prometheus")
            .arg("--version")
            .output()
            .is_err()
        {
            println!("skipped: prometheus not installed");
            return None;
        }
        let dir = tempfile::tempdir().unwrap();
        let config = dir.path().join("prometheus.yml");
        std::fs::write(
            &config,
            format!(
                "global:\n  scrape_interval: 250ms\n  scrape_timeout: 200ms\nscrape_configs:\n  - job_name: lfd\n    static_configs:\n      - targets: ['{target}']\n"
            ),
        )
        .unwrap();
        let addr: SocketAddr = format!("127.0.0.1:{}", free_port()).parse().unwrap();
        let child = Command::new("prometheus")
            .arg(format!("--config.file={}", config.display()))
            .arg(format!(
                "--storage.tsdb.path={}",
                dir.path().join("data").display()
            ))
            .arg(format!("--web.listen-address={addr}"))
            .arg("--storage.tsdb.retention.time=1h")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start prometheus");
        let p = Self {
            child,
            addr,
            _dir: dir,
        };
        let t0 = Instant::now();
        while !matches!(http_get(addr, "/-/ready"), Ok((200, _))) {
            assert!(
                t0.elapsed() < Duration::from_secs(30),
                "prometheus not ready"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
        Some(p)
    }

    /// The value of an instant query that returns one sample, or None.
    fn value(&self, query: &str) -> Option<f64> {
        let (code, body) = http_get(
            self.addr,
            &format!("/api/v1/query?query={}", url_encode(query)),
        )
        .ok()?;
        assert_eq!(code, 200, "query {query}: {body}");
        let v: Value = serde_json::from_str(&body).unwrap();
        let r = v["data"]["result"].as_array()?;
        assert!(r.len() <= 1, "query {query} returned {} series", r.len());
        r.first()?["value"][1].as_str()?.parse().ok()
    }

    /// Waits until `query` equals `want` (the next scrapes), at most 20 s.
    fn wait_for(&self, query: &str, want: f64) {
        let t0 = Instant::now();
        loop {
            let got = self.value(query);
            if got == Some(want) {
                return;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(20),
                "{query}: {got:?}, expected {want}"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for Prometheus {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The `/metrics` address a spawned server logged.
pub fn metrics_addr(server: &Spawned) -> SocketAddr {
    server
        .logs()
        .iter()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .find_map(|v| v["fields"]["metrics_addr"].as_str()?.parse().ok())
        .expect("the server logs its metrics address")
}

/// `promtool check metrics` on `text`: (success, what it printed).
fn promtool_check(text: &str) -> Option<(bool, String)> {
    use std::io::Write;
    let mut child = Command::new("promtool")
        .args(["check", "metrics"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .ok()?;
    child.stdin.take()?.write_all(text.as_bytes()).ok()?;
    let out = child.wait_with_output().ok()?;
    let printed = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    Some((out.status.success(), printed))
}

fn rpc(method: &str, code: &str) -> String {
    format!(
        "grpc_server_handled_total{{grpc_service=\"lfd.v1.SkillService\",grpc_method=\"{method}\",grpc_code=\"{code}\"}}"
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn prometheus_scrapes_request_counters_and_histograms_that_move() {
    let dir = tempfile::tempdir().unwrap();
    let server = Spawned::start(
        &dir.path().join("skills.redb"),
        &["--metrics-listen", "127.0.0.1:0"],
    );
    let target = metrics_addr(&server);
    let Some(prom) = Prometheus::start(target) else {
        return;
    };
    prom.wait_for("up{job=\"lfd\"}", 1.0);
    prom.wait_for("lfd_health_serving", 1.0);
    // Series of every method exist before the first call.
    prom.wait_for(&rpc("Reproduce", "OK"), 0.0);

    let mut c = connect(&server.url()).await;
    let sc = scenario("sweep-0.json");
    trained_skill(&mut c, "prom", &sc).await;
    for _ in 0..3 {
        c.reproduce(reproduce_request("skills/prom", &sc))
            .await
            .unwrap();
    }
    // A goal inside an obstacle: planned, verified, reported as failed.
    let end = sc.demos[0].last().unwrap();
    let failing = pb::ReproduceRequest {
        obstacles: vec![pb::Obstacle {
            id: "on-goal".into(),
            height: None,
            shape: Some(pb::obstacle::Shape::Sphere(pb::Sphere {
                center: end[1..].to_vec(),
                radius: 0.03,
            })),
        }],
        ..reproduce_request("skills/prom", &sc)
    };
    let v = c
        .reproduce(failing)
        .await
        .unwrap()
        .into_inner()
        .verification
        .unwrap();
    assert!(
        !v.success,
        "a goal inside an obstacle must fail verification"
    );
    let e = c
        .get_skill(pb::GetSkillRequest {
            name: "skills/missing".into(),
            revision: 0,
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::NotFound);

    prom.wait_for(&rpc("Reproduce", "OK"), 4.0);
    prom.wait_for(&rpc("GetSkill", "NOT_FOUND"), 1.0);
    prom.wait_for(&rpc("TrainSkill", "OK"), 1.0);
    prom.wait_for(&rpc("UploadDemonstrations", "OK"), 1.0);
    prom.wait_for(
        "grpc_server_handling_seconds_count{grpc_method=\"Reproduce\"}",
        4.0,
    );
    let sum = prom
        .value("grpc_server_handling_seconds_sum{grpc_method=\"Reproduce\"}")
        .unwrap();
    assert!(sum > 0.0, "Reproduce latency sum {sum}");
    // Every call falls in the +Inf bucket; a finite bucket holds no more.
    let inf = prom
        .value("grpc_server_handling_seconds_bucket{grpc_method=\"Reproduce\",le=\"+Inf\"}")
        .unwrap();
    let fast = prom
        .value("grpc_server_handling_seconds_bucket{grpc_method=\"Reproduce\",le=\"0.001\"}")
        .unwrap();
    assert_eq!(inf, 4.0);
    assert!(fast <= inf);
    prom.wait_for(
        "grpc_server_started_total{grpc_method=\"Reproduce\",grpc_type=\"unary\"}",
        4.0,
    );
    // The engine's own figures.
    prom.wait_for(
        "lfd_reproductions_total{outcome=\"success\",reason=\"none\"}",
        3.0,
    );
    prom.wait_for(
        "lfd_reproductions_total{outcome=\"failed\",reason=\"goal_in_obstacle\"}",
        1.0,
    );
    prom.wait_for("lfd_planning_duration_seconds_count", 4.0);
    prom.wait_for("lfd_trainings_total{outcome=\"ok\"}", 1.0);
    prom.wait_for("lfd_training_duration_seconds_count", 1.0);
    prom.wait_for("lfd_trainings_running", 0.0);
    prom.wait_for("lfd_trainings_queued", 0.0);
    let iterations = prom.value("lfd_training_em_iterations_sum").unwrap();
    assert!(iterations >= 1.0, "EM iterations {iterations}");
    prom.wait_for(
        "lfd_store_operation_duration_seconds_count{operation=\"create\"}",
        1.0,
    );
    prom.wait_for(
        "lfd_store_operation_errors_total{operation=\"get\",kind=\"not_found\"}",
        1.0,
    );

    // The exposition itself passes promtool's lint.
    let (code, text) = http_get(target, "/metrics").unwrap();
    assert_eq!(code, 200);
    match promtool_check(&text) {
        Some((ok, printed)) => assert!(
            ok && printed.trim().is_empty(),
            "promtool check metrics: {printed}"
        ),
        None => println!("skipped promtool: not installed"),
    }
    drop(prom);
}
