//! Benchmark (ignored): Reproduce throughput, one replica vs two on one database.
//! `cargo test -p lfd-e2e --release fleet::bench -- --ignored --nocapture`
use std::time::{Duration, Instant};

use super::pg::PgHarness;
use super::*;
use crate::common::{Client, connect, trained_skill};

async fn reproduce_load(clients: Vec<Client>, dur: Duration) -> (usize, f64, f64, f64) {
    let t0 = Instant::now();
    let mut tasks = vec![];
    for mut c in clients {
        tasks.push(tokio::spawn(async move {
            let mut lat = vec![];
            while t0.elapsed() < dur {
                let s = Instant::now();
                c.reproduce(reproduce_req("skills/bench", 0)).await.unwrap();
                lat.push(s.elapsed().as_secs_f64());
            }
            lat
        }));
    }
    let mut lat = vec![];
    for t in tasks {
        lat.extend(t.await.unwrap());
    }
    let wall = t0.elapsed().as_secs_f64();
    lat.sort_by(f64::total_cmp);
    let q = |p: f64| lat[((lat.len() as f64 - 1.0) * p).round() as usize];
    (lat.len(), lat.len() as f64 / wall, q(0.5), q(0.99))
}

#[tokio::test(flavor = "multi_thread")]
#[ignore = "benchmark; run with --ignored --nocapture"]
async fn bench_reproduce_one_vs_two_replicas() {
    let Some(pg) = PgHarness::start() else { return };
    let url = pg.url();
    let (ra, rb) = tokio::join!(replica(&url), replica(&url));
    let mut a = connect(&ra.url()).await;
    trained_skill(&mut a, "bench", &scene()).await;
    let n = 8;
    let dur = Duration::from_secs(3);
    // warm both caches
    connect(&rb.url())
        .await
        .reproduce(reproduce_req("skills/bench", 0))
        .await
        .unwrap();
    let mut one = vec![];
    for _ in 0..n {
        one.push(connect(&ra.url()).await);
    }
    let r1 = reproduce_load(one, dur).await;
    let mut two = vec![];
    for i in 0..n {
        two.push(if i % 2 == 0 {
            connect(&ra.url()).await
        } else {
            connect(&rb.url()).await
        });
    }
    let r2 = reproduce_load(two, dur).await;
    println!(
        "bench one replica : {} calls, {:.0}/s, p50 {:.2} ms, p99 {:.2} ms",
        r1.0,
        r1.1,
        r1.2 * 1e3,
        r1.3 * 1e3
    );
    println!(
        "bench two replicas: {} calls, {:.0}/s, p50 {:.2} ms, p99 {:.2} ms",
        r2.0,
        r2.1,
        r2.2 * 1e3,
        r2.3 * 1e3
    );
    drop((ra, rb));
}
