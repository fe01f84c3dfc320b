//! Prometheus metrics of one server: RPCs (the names of the gRPC ecosystem's
//! `go-grpc-prometheus`, so existing dashboards work), trainings,
//! reproductions, store operations and health, in one registry rendered in
//! the Prometheus text format (served by [`crate::metrics_http`] at
//! `--metrics-listen`).
//!
//! Recording is a few atomic operations: RPC handles are resolved once per
//! method at start-up ([`RpcMetrics`]); labels come from closed sets (method
//! names from the service descriptors, status code names, operation names,
//! reproduction outcomes), never from request data, so cardinality is fixed.
#![allow(
    clippy::expect_used,
    reason = "metrics are built once at startup from constant names, help texts and buckets (the unit tests build every one); encoding into a String cannot fail"
)]
use std::collections::HashMap;
use std::sync::Arc;
use std::time::Duration;

use prometheus::{
    Histogram, HistogramOpts, HistogramVec, IntCounter, IntCounterVec, IntGauge, Opts, Registry,
};

use crate::rpc_kinds::{RpcKind, known_methods};

/// Latency buckets of RPCs, seconds (0.5 ms … 2 min).
const RPC_BUCKETS: &[f64] = &[
    0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0,
    60.0, 120.0,
];
/// Planning-time buckets, seconds (0.1 ms … 10 s).
const PLAN_BUCKETS: &[f64] = &[
    0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5,
    10.0,
];
/// Training-time buckets, seconds (10 ms … 30 min).
const TRAIN_BUCKETS: &[f64] = &[
    0.01, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 300.0, 900.0, 1800.0,
];
/// EM-iteration buckets of one training (all candidates together).
const EM_BUCKETS: &[f64] = &[
    5.0, 10.0, 25.0, 50.0, 100.0, 250.0, 500.0, 1000.0, 2500.0, 5000.0,
];
/// Store-operation buckets, seconds (50 µs … 10 s).
const STORE_BUCKETS: &[f64] = &[
    0.00005, 0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0,
    2.5, 10.0,
];

/// The metric handles of one RPC method, resolved once.
#[derive(Debug, Clone)]
pub struct RpcMetrics {
    started: IntCounter,
    handling: Histogram,
    handled: IntCounterVec,
    labels: [String; 3],
    /// The `handled` series of each status code, resolved on first use so a
    /// call ends with one atomic add and no label hashing.
    by_code: [std::sync::OnceLock<IntCounter>; 17],
}

impl RpcMetrics {
    /// Counts a started call.
    pub fn start(&self) {
        self.started.inc();
    }
    /// Counts a finished call with its gRPC status code and wall time.
    pub fn finish(&self, code: tonic::Code, elapsed: Duration) {
        self.handling.observe(elapsed.as_secs_f64());
        let resolve = || {
            let [service, method, kind] = &self.labels;
            self.handled.with_label_values(&[
                service.as_str(),
                method.as_str(),
                kind.as_str(),
                code_name(code),
            ])
        };
        match self.by_code.get(code as usize) {
            Some(cell) => cell.get_or_init(resolve).inc(),
            None => resolve().inc(),
        }
    }
}

/// Every metric of one server.
#[derive(Debug, Clone)]
pub struct Metrics {
    registry: Registry,
    rpcs: HashMap<String, Arc<RpcMetrics>>,
    unknown_rpc: Arc<RpcMetrics>,
    /// Trainings running now (holding a training slot).
    pub trainings_running: IntGauge,
    /// Trainings waiting for a training slot.
    pub trainings_queued: IntGauge,
    /// Trainings finished, by outcome (`ok`, `error`, `cancelled`).
    pub trainings: IntCounterVec,
    /// Wall time of the fit of each successful training.
    pub training_duration: Histogram,
    /// EM iterations of each successful training, all candidate K together.
    pub training_em_iterations: Histogram,
    /// Reproductions planned, by outcome (`success`, `failed`) and failure reason.
    pub reproductions: IntCounterVec,
    /// Planning time of each reproduction.
    pub planning_duration: Histogram,
    /// Store operation latency, by operation.
    pub store_duration: HistogramVec,
    /// Store operation errors, by operation and error kind.
    pub store_errors: IntCounterVec,
    /// 1 while health is SERVING, 0 otherwise.
    pub health_serving: IntGauge,
}

fn register<T: prometheus::core::Collector + Clone + 'static>(r: &Registry, c: T) -> T {
    r.register(Box::new(c.clone()))
        .expect("metric names are unique and valid");
    c
}

fn histogram(r: &Registry, name: &str, help: &str, buckets: &[f64]) -> Histogram {
    let h = Histogram::with_opts(HistogramOpts::new(name, help).buckets(buckets.to_vec()))
        .expect("valid histogram");
    register(r, h)
}

fn counter_vec(r: &Registry, name: &str, help: &str, labels: &[&str]) -> IntCounterVec {
    register(
        r,
        IntCounterVec::new(Opts::new(name, help), labels).expect("valid counter"),
    )
}

fn gauge(r: &Registry, name: &str, help: &str) -> IntGauge {
    register(r, IntGauge::new(name, help).expect("valid gauge"))
}

impl Metrics {
    /// A fresh registry with every metric of the server and the RPC series
    /// of every known method at zero.
    pub fn new() -> Self {
        let r = Registry::new();
        let started = counter_vec(
            &r,
            "grpc_server_started_total",
            "RPCs started on the server.",
            &["grpc_service", "grpc_method", "grpc_type"],
        );
        let handled = counter_vec(
            &r,
            "grpc_server_handled_total",
            "RPCs completed on the server, by gRPC status code.",
            &["grpc_service", "grpc_method", "grpc_type", "grpc_code"],
        );
        let handling = register(
            &r,
            HistogramVec::new(
                HistogramOpts::new(
                    "grpc_server_handling_seconds",
                    "Wall time of RPCs from the request's headers to the response's end (streams included).",
                )
                .buckets(RPC_BUCKETS.to_vec()),
                &["grpc_service", "grpc_method", "grpc_type"],
            )
            .expect("valid histogram"),
        );
        let handles = |service: &str, method: &str, kind: &str| {
            let l = [service, method, kind];
            Arc::new(RpcMetrics {
                started: started.with_label_values(&l),
                handling: handling.with_label_values(&l),
                handled: handled.clone(),
                labels: l.map(str::to_string),
                by_code: Default::default(),
            })
        };
        let mut rpcs = HashMap::new();
        for (service, method, kind) in known_methods() {
            let m = handles(&service, &method, kind.label());
            // Series exist from the start, so rate() works from the first scrape.
            m.handled
                .with_label_values(&[service.as_str(), method.as_str(), kind.label(), "OK"]);
            rpcs.insert(format!("/{service}/{method}"), m);
        }
        let unknown_rpc = handles("unknown", "unknown", RpcKind::Unknown.label());
        let m = Self {
            rpcs,
            unknown_rpc,
            trainings_running: gauge(
                &r,
                "lfd_trainings_running",
                "Trainings running now (holding a training slot).",
            ),
            trainings_queued: gauge(
                &r,
                "lfd_trainings_queued",
                "Trainings waiting for a training slot (--max-concurrent-training).",
            ),
            trainings: counter_vec(
                &r,
                "lfd_trainings_total",
                "Trainings finished, by outcome (ok, error, cancelled).",
                &["outcome"],
            ),
            training_duration: histogram(
                &r,
                "lfd_training_duration_seconds",
                "Wall time of the fit (alignment, EM over every candidate K, selection) of successful trainings.",
                TRAIN_BUCKETS,
            ),
            training_em_iterations: histogram(
                &r,
                "lfd_training_em_iterations",
                "EM iterations of successful trainings, all candidate K together.",
                EM_BUCKETS,
            ),
            reproductions: counter_vec(
                &r,
                "lfd_reproductions_total",
                "Reproductions planned, by outcome (success, failed) and failure reason (none on success).",
                &["outcome", "reason"],
            ),
            planning_duration: histogram(
                &r,
                "lfd_planning_duration_seconds",
                "Planning time of reproductions (adjustment, APF, verification).",
                PLAN_BUCKETS,
            ),
            store_duration: register(
                &r,
                HistogramVec::new(
                    HistogramOpts::new(
                        "lfd_store_operation_duration_seconds",
                        "Latency of skill-store operations, by operation.",
                    )
                    .buckets(STORE_BUCKETS.to_vec()),
                    &["operation"],
                )
                .expect("valid histogram"),
            ),
            store_errors: counter_vec(
                &r,
                "lfd_store_operation_errors_total",
                "Failed skill-store operations, by operation and error kind.",
                &["operation", "kind"],
            ),
            health_serving: gauge(
                &r,
                "lfd_health_serving",
                "1 while the health service reports SERVING (the store answers pings), 0 otherwise.",
            ),
            registry: r,
        };
        let info = IntGauge::with_opts(
            Opts::new("lfd_build_info", "Build of this server; always 1.")
                .const_label("version", env!("CARGO_PKG_VERSION")),
        )
        .expect("valid gauge");
        info.set(1);
        register(&m.registry, info);
        m
    }

    /// The handles of the RPC at `path` (`/package.Service/Method`); one
    /// shared `unknown` series for paths no service serves.
    pub fn rpc(&self, path: &str) -> Arc<RpcMetrics> {
        self.rpcs.get(path).unwrap_or(&self.unknown_rpc).clone()
    }

    /// Every metric in the Prometheus text format (version 0.0.4).
    pub fn render(&self) -> String {
        let mut out = String::new();
        prometheus::TextEncoder::new()
            .encode_utf8(&self.registry.gather(), &mut out)
            .expect("encoding to a String cannot fail");
        out
    }
}

/// Keeps a gauge one higher while alive (a training queued or running).
#[derive(Debug)]
pub struct GaugeGuard(Option<IntGauge>);

impl GaugeGuard {
    /// Raises `gauge` (if any) until the guard is dropped.
    pub fn raise(gauge: Option<&IntGauge>) -> Self {
        if let Some(g) = gauge {
            g.inc();
        }
        Self(gauge.cloned())
    }
}

impl Drop for GaugeGuard {
    fn drop(&mut self) {
        if let Some(g) = &self.0 {
            g.dec();
        }
    }
}

impl Metrics {
    /// Records a planned reproduction: its planning time, and its outcome
    /// with the first failure reason of [`failure_reason`].
    pub fn reproduction(&self, verification: &lfd_plan::Verification, planning_seconds: f64) {
        self.planning_duration.observe(planning_seconds);
        let (outcome, reason) = if verification.success {
            ("success", "none")
        } else {
            (
                "failed",
                failure_reason(verification.reason.as_deref(), verification.min_clearance),
            )
        };
        self.reproductions
            .with_label_values(&[outcome, reason])
            .inc();
    }

    /// Records a finished training: `Ok((fit seconds, EM iterations))` or
    /// the error it failed with.
    pub fn training(&self, outcome: Result<(f64, usize), &crate::EngineError>) {
        let label = match outcome {
            Ok((seconds, iterations)) => {
                self.training_duration.observe(seconds);
                self.training_em_iterations.observe(iterations as f64);
                "ok"
            }
            Err(crate::EngineError::Cancelled(_) | crate::EngineError::DeadlineExceeded(_)) => {
                "cancelled"
            }
            Err(_) => "error",
        };
        self.trainings.with_label_values(&[label]).inc();
    }
}

/// Why a reproduction failed, as a label from a closed set: the first of
/// `goal_in_obstacle`, `start_in_obstacle`, `collision`, `margin`,
/// `goal_not_reached`, `non_finite` that the verification reports, else
/// `other`.
pub fn failure_reason(reason: Option<&str>, min_clearance: f64) -> &'static str {
    let text = reason.unwrap_or("");
    const KINDS: &[(&str, &str)] = &[
        ("goal is inside", "goal_in_obstacle"),
        ("start is inside", "start_in_obstacle"),
        ("collision with", "collision"),
        ("margin not kept", "margin"),
        ("goal not reached", "goal_not_reached"),
        ("non-finite", "non_finite"),
    ];
    KINDS
        .iter()
        .find(|(needle, _)| text.contains(needle))
        .map(|(_, label)| *label)
        .unwrap_or(if min_clearance < 0.0 {
            "collision"
        } else {
            "other"
        })
}

impl Default for Metrics {
    fn default() -> Self {
        Self::new()
    }
}

/// The canonical name of a gRPC status code (`OK`, `INVALID_ARGUMENT`, …): the
/// upper snake case of tonic's variant name, made once for all seventeen codes.
pub fn code_name(code: tonic::Code) -> &'static str {
    static NAMES: std::sync::LazyLock<Vec<String>> = std::sync::LazyLock::new(|| {
        (0..=16)
            .map(|i| upper_snake(&format!("{:?}", tonic::Code::from_i32(i))))
            .collect()
    });
    NAMES
        .get(code as usize)
        .map(String::as_str)
        .unwrap_or("UNKNOWN")
}

/// `InvalidArgument` -> `INVALID_ARGUMENT`.
fn upper_snake(camel: &str) -> String {
    let mut out = String::with_capacity(camel.len() + 4);
    for (i, c) in camel.chars().enumerate() {
        if c.is_ascii_uppercase() && i > 0 {
            out.push('_');
        }
        out.push(c.to_ascii_uppercase());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn code_names_are_the_canonical_grpc_names() {
        assert_eq!(code_name(tonic::Code::Ok), "OK");
        assert_eq!(code_name(tonic::Code::InvalidArgument), "INVALID_ARGUMENT");
        assert_eq!(
            code_name(tonic::Code::DeadlineExceeded),
            "DEADLINE_EXCEEDED"
        );
        assert_eq!(code_name(tonic::Code::Unauthenticated), "UNAUTHENTICATED");
        assert_eq!(code_name(tonic::Code::DataLoss), "DATA_LOSS");
        let perm = code_name(tonic::Code::PermissionDenied);
        assert_eq!(perm.split('_').count(), 2);
        assert!(perm.starts_with("PERM") && perm.ends_with("_DENIED"));
    }

    #[test]
    fn failure_reasons_are_a_closed_set_first_match_wins() {
        let r = |t: &str, c: f64| failure_reason(Some(t), c);
        assert_eq!(
            r(
                "collision with obstacle o1: ...; goal is inside obstacle o2 ...",
                -0.1
            ),
            "goal_in_obstacle"
        );
        assert_eq!(r("margin not kept to obstacle o1", 0.0), "margin");
        assert_eq!(
            r("goal not reached: the path ended", 0.1),
            "goal_not_reached"
        );
        assert_eq!(r("something new", -0.01), "collision");
        assert_eq!(r("something new", 0.01), "other");
    }

    #[test]
    fn renders_what_was_recorded() {
        let m = Metrics::new();
        m.rpc("/lfd.v1.SkillService/Reproduce")
            .finish(tonic::Code::NotFound, Duration::from_millis(3));
        m.rpc("/no.Such/Method").start();
        m.reproductions
            .with_label_values(&["failed", failure_reason(Some("goal not reached"), 0.1)])
            .inc();
        m.planning_duration.observe(0.002);
        let text = m.render();
        assert!(text.contains(
            "grpc_server_handled_total{grpc_code=\"NOT_FOUND\",grpc_method=\"Reproduce\",grpc_service=\"lfd.v1.SkillService\",grpc_type=\"unary\"} 1"
        ));
        assert!(text.contains(
            "grpc_server_started_total{grpc_method=\"unknown\",grpc_service=\"unknown\",grpc_type=\"unknown\"} 1"
        ));
        assert!(
            text.contains(
                "lfd_reproductions_total{outcome=\"failed\",reason=\"goal_not_reached\"} 1"
            )
        );
        assert!(text.contains("lfd_planning_duration_seconds_count 1"));
    }
}
