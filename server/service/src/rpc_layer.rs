//! The tower layer that observes every RPC: one tracing span per call (the
//! OpenTelemetry server span when traces are on, with the caller's W3C trace
//! context as its parent and the trace id in every log line of the call) and
//! the RPC metrics of [`crate::metrics`] (started, handled by status code,
//! wall time).
//!
//! A call ends when its response body is dropped: after the trailers of a
//! stream, right away for a trailers-only error, or early when the client
//! goes away (counted as `CANCELLED`). So the latency of a streaming RPC is
//! that of the whole stream.
use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::Instant;

use http_body::{Body, Frame, SizeHint};
use tracing::Instrument;

use crate::metrics::{Metrics, RpcMetrics, code_name};

/// Observes every request; with `None` metrics only the span is made.
#[derive(Debug, Clone, Default)]
pub struct RpcLayer {
    metrics: Option<Arc<Metrics>>,
}

impl RpcLayer {
    /// A layer recording into `metrics` (None = no metrics).
    pub fn new(metrics: Option<Arc<Metrics>>) -> Self {
        Self { metrics }
    }
}

impl<S> tower::Layer<S> for RpcLayer {
    type Service = RpcService<S>;
    fn layer(&self, inner: S) -> Self::Service {
        RpcService {
            inner,
            metrics: self.metrics.clone(),
        }
    }
}

/// The service of [`RpcLayer`].
#[derive(Debug, Clone)]
pub struct RpcService<S> {
    inner: S,
    metrics: Option<Arc<Metrics>>,
}

/// What is recorded when a call ends.
struct Call {
    rpc: Option<Arc<RpcMetrics>>,
    started: Instant,
    span: tracing::Span,
}

impl Call {
    fn finish(self, code: tonic::Code) {
        if let Some(rpc) = &self.rpc {
            rpc.finish(code, self.started.elapsed());
        }
        self.span.record("rpc.grpc.status_code", code as i32);
        if is_server_error(code) {
            self.span.record("otel.status_code", "ERROR");
        }
        if code != tonic::Code::Ok {
            tracing::debug!(parent: &self.span, code = code_name(code), "rpc ended");
        }
    }
}

/// The codes OpenTelemetry's gRPC conventions count as server errors.
fn is_server_error(code: tonic::Code) -> bool {
    use tonic::Code::*;
    matches!(
        code,
        Unknown | DeadlineExceeded | Unimplemented | Internal | Unavailable | DataLoss
    )
}

fn grpc_status(headers: &http::HeaderMap) -> Option<tonic::Code> {
    let v = headers
        .get("grpc-status")?
        .to_str()
        .ok()?
        .parse::<i32>()
        .ok()?;
    Some(tonic::Code::from_i32(v))
}

impl<S, B, R> tower::Service<http::Request<B>> for RpcService<S>
where
    S: tower::Service<http::Request<B>, Response = http::Response<R>>,
{
    type Response = http::Response<ObservedBody<R>>;
    type Error = S::Error;
    type Future = RpcFuture<S::Future>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, req: http::Request<B>) -> Self::Future {
        let path = req.uri().path();
        let (service, method) = path
            .trim_start_matches('/')
            .split_once('/')
            .unwrap_or(("", path));
        let span = tracing::info_span!(
            "rpc",
            otel.name = %path.trim_start_matches('/'),
            otel.kind = "server",
            rpc.system = "grpc",
            rpc.service = %service,
            rpc.method = %method,
            rpc.grpc.status_code = tracing::field::Empty,
            otel.status_code = tracing::field::Empty,
            trace_id = tracing::field::Empty,
        );
        crate::telemetry::adopt_remote_parent(&span, req.headers());
        let rpc = self.metrics.as_ref().map(|m| m.rpc(path));
        if let Some(r) = &rpc {
            r.start();
        }
        let call = Call {
            rpc,
            started: Instant::now(),
            span: span.clone(),
        };
        RpcFuture {
            inner: self.inner.call(req).instrument(span),
            call: Some(call),
        }
    }
}

pin_project_lite::pin_project! {
    /// The response future of [`RpcService`].
    pub struct RpcFuture<F> {
        #[pin]
        inner: tracing::instrument::Instrumented<F>,
        call: Option<Call>,
    }
}

impl<F, R, E> Future for RpcFuture<F>
where
    F: Future<Output = Result<http::Response<R>, E>>,
{
    type Output = Result<http::Response<ObservedBody<R>>, E>;

    fn poll(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Self::Output> {
        let this = self.project();
        let out = std::task::ready!(this.inner.poll(cx));
        let call = this.call.take();
        Poll::Ready(match out {
            Ok(resp) => {
                // Trailers-only responses (errors) carry the status in the headers.
                let code = grpc_status(resp.headers());
                Ok(resp.map(|inner| ObservedBody { inner, call, code }))
            }
            Err(e) => {
                if let Some(c) = call {
                    c.finish(tonic::Code::Unknown);
                }
                Err(e)
            }
        })
    }
}

pin_project_lite::pin_project! {
    /// A response body that ends its call when dropped.
    pub struct ObservedBody<R> {
        #[pin]
        inner: R,
        call: Option<Call>,
        code: Option<tonic::Code>,
    }

    impl<R> PinnedDrop for ObservedBody<R> {
        fn drop(this: Pin<&mut Self>) {
            let this = this.project();
            if let Some(call) = this.call.take() {
                call.finish(this.code.unwrap_or(tonic::Code::Cancelled));
            }
        }
    }
}

impl<R: Body> Body for ObservedBody<R> {
    type Data = R::Data;
    type Error = R::Error;

    fn poll_frame(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Self::Data>, Self::Error>>> {
        let this = self.project();
        let frame = std::task::ready!(this.inner.poll_frame(cx));
        match &frame {
            Some(Ok(f)) => {
                if let Some(code) = f.trailers_ref().and_then(grpc_status) {
                    *this.code = Some(code);
                }
            }
            Some(Err(_)) => *this.code = Some(tonic::Code::Unknown),
            // A stream that ends without a status is not a gRPC answer.
            None => {
                this.code.get_or_insert(tonic::Code::Unknown);
            }
        }
        Poll::Ready(frame)
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        self.inner.size_hint()
    }
}
