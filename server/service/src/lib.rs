//! The `lfd.v1` gRPC skill service.
//!
//! - [`engine`]: every operation on domain types over a [`lfd_store::SkillStore`]
//!   (used by the gRPC handlers and by the CLI in-process).
//! - [`convert`]: the one place where protobuf meets domain types.
//! - [`grpc`]: thin tonic handlers and the one error -> status mapping.
//! - [`server`]: configuration, binding, health, reflection, graceful shutdown.
//! - [`http`]: the web inspector (`--http`): one embedded page and a JSON API.
#![warn(missing_docs)]
// No unwrap or expect on the request path; the few left are on constants
// and startup construction, each allowed where it is with the reason.
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]

pub mod auth;
pub mod catch_panic;
pub mod convert;
pub mod engine;
pub mod error;
pub mod grpc;
pub mod health_check;
pub mod http;
pub mod metrics;
pub mod metrics_http;
pub mod names;
pub mod observed_store;
pub mod robot;
pub mod rpc_kinds;
pub mod rpc_layer;
pub mod server;
pub mod telemetry;
pub mod tls;

pub use engine::{Engine, Limits};
pub use error::EngineError;
pub use server::{ServerConfig, ServerHandle, open_store, serve, spawn};
