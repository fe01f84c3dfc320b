//! One end-to-end test binary. Each module owns one area:
//! `grpc` (service, CLI, Python client), `sawyer` (ROS master + fake Sawyer +
//! bridge), `fleet` (PostgreSQL, replicas, auth, TLS).
mod common;
mod fleet;
mod grpc;
mod sawyer;
