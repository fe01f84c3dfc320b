//! Bench (ignored): Reproduce throughput with and without metrics, in one
//! run. Two in-process servers (one with `--metrics-listen`, one without)
//! serve the same skill; rounds alternate A B B A so that drifting machine
//! load hits both alike; the figure is the median of the per-pair ratios.
//! `cargo test -p lfd-e2e --release observability::overhead -- --ignored --nocapture`
use std::time::{Duration, Instant};

use lfd_service::{ServerConfig, ServerHandle};

use crate::common::*;

async fn server(metrics: bool) -> (ServerHandle, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let store = lfd_service::open_store(dir.path().join("s.redb").to_str().unwrap())
        .await
        .unwrap();
    let config = ServerConfig {
        metrics_listen: metrics.then(|| "127.0.0.1:0".parse().unwrap()),
        ..ServerConfig::ephemeral()
    };
    (lfd_service::spawn(config, store).await.unwrap(), dir)
}

/// Reproduce calls per second from `clients` concurrent clients for `dur`.
async fn throughput(url: &str, sc: &Scenario, clients: usize, dur: Duration) -> f64 {
    let mut tasks = vec![];
    let t0 = Instant::now();
    for _ in 0..clients {
        let mut c = connect(url).await;
        let req = reproduce_request("skills/bench", sc);
        tasks.push(tokio::spawn(async move {
            let mut n = 0usize;
            while t0.elapsed() < dur {
                c.reproduce(req.clone()).await.unwrap();
                n += 1;
            }
            n
        }));
    }
    let mut n = 0;
    for t in tasks {
        n += t.await.unwrap();
    }
    n as f64 / t0.elapsed().as_secs_f64()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[tokio::test(flavor = "multi_thread")]
#[ignore = "benchmark; run with --ignored --nocapture"]
async fn bench_reproduce_with_and_without_metrics() {
    let sc = scenario("sweep-0.json");
    let (with, _a) = server(true).await;
    let (without, _b) = server(false).await;
    for h in [&with, &without] {
        trained_skill(&mut connect(&h.url()).await, "bench", &sc).await;
        throughput(&h.url(), &sc, 2, Duration::from_millis(500)).await; // warm-up
    }
    let rounds = 8;
    let dur = Duration::from_secs(2);
    let (mut on, mut off, mut ratios) = (vec![], vec![], vec![]);
    for r in 0..rounds {
        let (a, b) = if r % 2 == 0 {
            let a = throughput(&with.url(), &sc, 2, dur).await;
            (a, throughput(&without.url(), &sc, 2, dur).await)
        } else {
            let b = throughput(&without.url(), &sc, 2, dur).await;
            (throughput(&with.url(), &sc, 2, dur).await, b)
        };
        println!("round {r}: with metrics {a:.0}/s, without {b:.0}/s");
        on.push(a);
        off.push(b);
        ratios.push(a / b);
    }
    // The metrics really were recorded by the one and not the other.
    let text = http_get(with.metrics_addr().unwrap(), "/metrics")
        .unwrap()
        .1;
    assert!(text.contains("lfd_reproductions_total{outcome=\"success\",reason=\"none\"}"));
    assert!(without.metrics_addr().is_none());
    let cost = 1.0 - median(ratios);
    println!(
        "bench metrics: with {:.0}/s, without {:.0}/s (medians of {rounds} rounds of {:?}, 2 clients); cost {:.2} % (median of paired ratios)",
        median(on),
        median(off),
        dur,
        cost * 100.0
    );
}
