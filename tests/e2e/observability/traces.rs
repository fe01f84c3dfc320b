//! Traces: the real `lfd-server --otlp-endpoint` exports to an in-process
//! OTLP/gRPC receiver (the collector's trace service from
//! `opentelemetry-proto`). One TrainSkill and one Reproduce, each sent with a
//! W3C `traceparent`, come back as server spans in the caller's traces with
//! their children (alignment, EM per K, planning, store), and the server's log
//! lines of the training carry the trace id.
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use lfd_proto::v1 as pb;
use opentelemetry_proto::tonic::collector::trace::v1::trace_service_server::{
    TraceService, TraceServiceServer,
};
use opentelemetry_proto::tonic::collector::trace::v1::{
    ExportTraceServiceRequest, ExportTraceServiceResponse,
};
use opentelemetry_proto::tonic::trace::v1::Span;
use serde_json::Value;

use crate::common::*;

/// Collects every exported span.
#[derive(Default, Clone)]
struct Receiver(Arc<Mutex<Vec<Span>>>);

#[tonic::async_trait]
impl TraceService for Receiver {
    async fn export(
        &self,
        request: tonic::Request<ExportTraceServiceRequest>,
    ) -> Result<tonic::Response<ExportTraceServiceResponse>, tonic::Status> {
        let mut all = self.0.lock().unwrap();
        for rs in request.into_inner().resource_spans {
            for ss in rs.scope_spans {
                all.extend(ss.spans);
            }
        }
        Ok(tonic::Response::new(ExportTraceServiceResponse {
            partial_success: None,
        }))
    }
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

/// A request carrying `traceparent` for trace `trace` and parent span `parent`.
fn traced<T>(msg: T, trace: &str, parent: &str) -> tonic::Request<T> {
    let mut r = tonic::Request::new(msg);
    r.metadata_mut().insert(
        "traceparent",
        format!("00-{trace}-{parent}-01").parse().unwrap(),
    );
    r
}

/// The spans of `trace`, waiting (at most 20 s) until `want` names are all there.
fn spans_of(rx: &Receiver, trace: &str, want: &[&str]) -> Vec<Span> {
    let t0 = Instant::now();
    loop {
        let spans: Vec<Span> =
            rx.0.lock()
                .unwrap()
                .iter()
                .filter(|s| hex(&s.trace_id) == trace)
                .cloned()
                .collect();
        if want.iter().all(|w| spans.iter().any(|s| s.name == *w)) {
            return spans;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "trace {trace}: wanted {want:?}, got {:?}",
            spans.iter().map(|s| &s.name).collect::<Vec<_>>()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The span named `name`, which must be one.
fn one<'a>(spans: &'a [Span], name: &str) -> &'a Span {
    let found: Vec<&Span> = spans.iter().filter(|s| s.name == name).collect();
    assert_eq!(found.len(), 1, "spans named {name}");
    found[0]
}

/// Whether `s` descends from `root` within `spans`.
fn descends(spans: &[Span], s: &Span, root: &Span) -> bool {
    let mut cur = s;
    for _ in 0..16 {
        if cur.parent_span_id == root.span_id {
            return true;
        }
        match spans.iter().find(|p| p.span_id == cur.parent_span_id) {
            Some(p) => cur = p,
            None => return false,
        }
    }
    false
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn train_and_reproduce_traces_show_their_child_spans() {
    let rx = Receiver::default();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let otlp = listener.local_addr().unwrap();
    let collector = tokio::spawn(
        tonic::transport::Server::builder()
            .add_service(TraceServiceServer::new(rx.clone()))
            .serve_with_incoming(tokio_stream::wrappers::TcpListenerStream::new(listener)),
    );
    let dir = tempfile::tempdir().unwrap();
    let endpoint = format!("http://{otlp}");
    let mut server = Spawned::start_with_env(
        &dir.path().join("skills.redb"),
        &["--otlp-endpoint", &endpoint],
        &[("OTEL_BSP_SCHEDULE_DELAY", "100")],
    );
    let mut c = connect(&server.url()).await;
    let sc = scenario("sweep-0.json");
    let s = create(&mut c, "traced", 2).await;
    upload(&mut c, &s.name, &s.etag, &sc.demos).await.unwrap();

    // TrainSkill with a caller's trace context.
    let (train_trace, caller) = ("4bf92f3577b34da6a3ce929d0e0e4736", "00f067aa0ba902b7");
    let req = pb::TrainSkillRequest {
        name: s.name.clone(),
        etag: String::new(),
        config: Some(pb::TrainingConfig {
            components: Some(pb::training_config::Components::FixedComponents(
                sc.components,
            )),
            ..Default::default()
        }),
    };
    let mut stream = c
        .train_skill(traced(req, train_trace, caller))
        .await
        .unwrap()
        .into_inner();
    while stream.message().await.unwrap().is_some() {}

    let repro_trace = "0af7651916cd43dd8448eb211c80319c";
    c.reproduce(traced(
        reproduce_request(&s.name, &sc),
        repro_trace,
        "b7ad6b7169203331",
    ))
    .await
    .unwrap();

    // The training's server span is the caller's child; alignment, EM and
    // the store operations are its descendants.
    let train = spans_of(
        &rx,
        train_trace,
        &[
            "lfd.v1.SkillService/TrainSkill",
            "alignment",
            "em",
            "store.get",
            "store.put",
        ],
    );
    let root = one(&train, "lfd.v1.SkillService/TrainSkill");
    assert_eq!(hex(&root.parent_span_id), caller);
    assert_eq!(
        root.kind,
        opentelemetry_proto::tonic::trace::v1::span::SpanKind::Server as i32
    );
    for name in ["alignment", "em", "store.get", "store.put"] {
        for s in train.iter().filter(|s| s.name == name) {
            assert!(descends(&train, s, root), "{name} is not under TrainSkill");
            assert!(s.end_time_unix_nano >= s.start_time_unix_nano);
        }
    }
    let em = train.iter().filter(|s| s.name == "em").count();
    assert_eq!(em, 1, "one EM span per candidate K (K fixed here)");

    let repro = spans_of(
        &rx,
        repro_trace,
        &["lfd.v1.SkillService/Reproduce", "planning", "store.head"],
    );
    let root = one(&repro, "lfd.v1.SkillService/Reproduce");
    for name in ["planning", "store.head"] {
        assert!(descends(&repro, one(&repro, name), root), "{name}");
    }

    // Log lines written during the training carry its trace id.
    let trained_log = server
        .logs()
        .iter()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .find(|v| v["fields"]["message"] == "skill trained")
        .expect("the server logs the finished training");
    assert_eq!(
        trained_log["span"]["trace_id"], train_trace,
        "log line without the trace id: {trained_log}"
    );
    assert_eq!(server.signal_and_wait("-TERM"), Some(0));
    collector.abort();
}
