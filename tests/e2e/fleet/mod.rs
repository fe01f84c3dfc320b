//! Fleet end-to-end tests, one area per file: a real PostgreSQL started from
//! the system's packages ([`pg`]), the PostgreSQL store's semantics
//! ([`store`]), two server replicas on one database ([`replicas`]), a
//! database crash and restart mid-load ([`crash`]), the store over TLS with
//! libpq's `sslmode`s ([`pg_tls`]), bearer-token scopes on every RPC
//! ([`auth`]), TLS and mutual TLS of the gRPC server ([`tls`]) and an ignored
//! throughput bench ([`bench`]).
//!
//! Every PostgreSQL test prints `skipped: postgres not installed` and passes
//! only when the PostgreSQL server binaries (initdb, pg_ctl) are missing.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod auth;
mod bench;
mod crash;
mod pg;
mod pg_tls;
mod replicas;
mod store;
mod tls;

use std::time::{Duration, Instant};

use lfd_proto::v1 as pb;

use crate::common::{Scenario, reproduce_request};

/// A server replica on the store at `url`, polling its health every 100 ms.
async fn replica(url: &str) -> lfd_service::ServerHandle {
    let store = lfd_service::open_store(url).await.unwrap();
    let config = lfd_service::ServerConfig {
        health_interval: Duration::from_millis(100),
        ..lfd_service::ServerConfig::ephemeral()
    };
    lfd_service::spawn(config, store).await.unwrap()
}

/// The serving status `grpc.health.v1` reports for the whole server, or
/// `None` when the server cannot be asked.
async fn health(h: &lfd_service::ServerHandle) -> Option<i32> {
    use tonic_health::pb::{HealthCheckRequest, health_client::HealthClient};
    let ch = tonic::transport::Endpoint::from_shared(h.url())
        .ok()?
        .connect()
        .await
        .ok()?;
    HealthClient::new(ch)
        .check(HealthCheckRequest {
            service: String::new(),
        })
        .await
        .ok()
        .map(|r| r.into_inner().status)
}

const SERVING: i32 = tonic_health::pb::health_check_response::ServingStatus::Serving as i32;
const NOT_SERVING: i32 = tonic_health::pb::health_check_response::ServingStatus::NotServing as i32;

/// Polls [`health`] until it is `want`; fails after `within`.
async fn wait_health(h: &lfd_service::ServerHandle, want: i32, within: Duration) {
    let t0 = Instant::now();
    loop {
        if health(h).await == Some(want) {
            return;
        }
        assert!(
            t0.elapsed() < within,
            "health did not become {want} within {within:?}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// The fleet tests' skill: four 2-D demonstrations of 60 samples over 2 s (a
/// 0.3 m reach with a 5 cm bump, 2 mm apart), K = 3, reproduced in 60 steps
/// past one sphere.
fn scene() -> Scenario {
    let demos = (0..4)
        .map(|k| {
            (0..60)
                .map(|i| {
                    let s = i as f64 / 59.0;
                    vec![
                        s * 2.0,
                        0.3 * s,
                        0.05 * (std::f64::consts::PI * s).sin() + 0.002 * k as f64,
                    ]
                })
                .collect()
        })
        .collect();
    Scenario {
        dimension: 2,
        demos,
        components: 3,
        obstacles: vec![pb::Obstacle {
            id: "o1".into(),
            height: None,
            shape: Some(pb::obstacle::Shape::Sphere(pb::Sphere {
                center: vec![0.15, 0.05],
                radius: 0.01,
            })),
        }],
        steps: 60,
        tool_radius: 0.0,
        margin: 0.0,
    }
}

/// A Reproduce request of [`scene`] on `name` at `revision` (0 = latest).
fn reproduce_req(name: &str, revision: u64) -> pb::ReproduceRequest {
    pb::ReproduceRequest {
        revision,
        ..reproduce_request(name, &scene())
    }
}

/// The positions of an answer's trajectory.
fn positions(r: &pb::ReproduceResponse) -> Vec<Vec<f64>> {
    r.trajectory.iter().map(|w| w.position.clone()).collect()
}
