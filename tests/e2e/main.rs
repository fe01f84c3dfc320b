//! One end-to-end test binary. Each module owns one area:
//! `grpc` (service, CLI, Python client), `hardening` (hostile input),
//! `client` (the Rust client helper), `demos` (listing, outlier flags,
//! removal of demonstrations, warm-started and outlier-free training),
//! `sawyer` (ROS master + fake Sawyer + bridge), `fleet` (PostgreSQL,
//! replicas, auth, TLS), `observability` (Prometheus, OpenTelemetry traces),
//! `web` (the web inspector in headless Chromium),
//! `track` (the Track stream: re-planning while obstacles move).
mod client;
mod common;
mod demos;
mod fleet;
mod grpc;
mod hardening;
mod observability;
mod sawyer;
mod track;
mod web;
