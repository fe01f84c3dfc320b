//! Operations: a real Prometheus scraping the server's metrics
//! ([`prometheus`]), OpenTelemetry traces into an in-process OTLP receiver
//! ([`traces`]), and an ignored bench of what metrics cost ([`overhead`]).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod overhead;
mod prometheus;
mod traces;
