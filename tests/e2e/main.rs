//! One end-to-end test binary. Each module owns one area:
//! `grpc` (service, CLI, Python client), `sawyer` (ROS master + fake Sawyer +
//! bridge), `fleet` (PostgreSQL, replicas, auth, TLS), `observability`
//! (Prometheus, OpenTelemetry traces).
mod common;
mod fleet;
mod grpc;
mod observability;
mod sawyer;
