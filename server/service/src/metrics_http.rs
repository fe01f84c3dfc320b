//! The `--metrics-listen` endpoint: plain HTTP/1.1, `GET /metrics` in the
//! Prometheus text format, `GET /` a one-line pointer, anything else 404.
//! Separate from the gRPC port so that it can stay on a private interface.
use std::future::Future;
use std::sync::Arc;

use http_body_util::Full;
use hyper::body::Bytes;
use tokio::net::TcpListener;

use crate::metrics::Metrics;

/// The content type of the Prometheus text format.
pub const CONTENT_TYPE: &str = "text/plain; version=0.0.4; charset=utf-8";

#[allow(
    clippy::expect_used,
    reason = "a response built from constant, valid header names and values cannot fail"
)]
fn respond(
    metrics: &Metrics,
    req: &http::Request<hyper::body::Incoming>,
) -> http::Response<Full<Bytes>> {
    let reply = |status: http::StatusCode, ctype: &str, body: String| {
        http::Response::builder()
            .status(status)
            .header(http::header::CONTENT_TYPE, ctype)
            .body(Full::new(Bytes::from(body)))
            .expect("valid response")
    };
    let text = "text/plain; charset=utf-8";
    match (req.method(), req.uri().path()) {
        (&http::Method::GET | &http::Method::HEAD, "/metrics") => {
            reply(http::StatusCode::OK, CONTENT_TYPE, metrics.render())
        }
        (&http::Method::GET, "/") => reply(
            http::StatusCode::OK,
            text,
            "lfd-server metrics: GET /metrics\n".into(),
        ),
        (_, "/metrics") => reply(
            http::StatusCode::METHOD_NOT_ALLOWED,
            text,
            "only GET /metrics\n".into(),
        ),
        _ => reply(
            http::StatusCode::NOT_FOUND,
            text,
            "not found; metrics are at /metrics\n".into(),
        ),
    }
}

/// Serves `metrics` on `listener` until `shutdown` completes (the accept
/// loop is the inspector's, `http::serve_http1`).
pub async fn serve(
    listener: TcpListener,
    metrics: Arc<Metrics>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) {
    crate::http::serve_http1(listener, "metrics", shutdown, move |req| {
        let resp = respond(&metrics, &req);
        async move { resp }
    })
    .await;
}
