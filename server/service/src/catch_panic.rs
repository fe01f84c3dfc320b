//! The last line of defence: a tower layer that turns a panic in a handler
//! into `INTERNAL` with a request id, and logs it with the same id.
//!
//! Requests are validated before any work, so no panic should be reachable
//! from a request; this layer makes sure that if one is, the client gets a
//! gRPC status it can act on (instead of a reset stream, which clients report
//! as `CANCELLED` or `UNKNOWN`), the connection and the server stay up, and the
//! log has the panic message and the method to find it by.
use std::future::Future;
use std::panic::AssertUnwindSafe;
use std::pin::Pin;
use std::sync::atomic::{AtomicU64, Ordering};
use std::task::{Context, Poll};
use std::time::{SystemTime, UNIX_EPOCH};

use futures::FutureExt;
use tonic::codegen::{Bytes, StdError};

/// Catches panics of the inner service; see the module documentation.
#[derive(Debug, Clone, Copy, Default)]
pub struct CatchPanicLayer;

impl<S> tower::Layer<S> for CatchPanicLayer {
    type Service = CatchPanic<S>;
    fn layer(&self, inner: S) -> Self::Service {
        CatchPanic { inner }
    }
}

/// The service of [`CatchPanicLayer`].
#[derive(Debug, Clone)]
pub struct CatchPanic<S> {
    inner: S,
}

/// A request id unique within this process run: the start time of the
/// process (ms, hex) and a counter.
fn request_id() -> String {
    static NEXT: AtomicU64 = AtomicU64::new(1);
    static START: std::sync::OnceLock<u64> = std::sync::OnceLock::new();
    let start = *START.get_or_init(|| {
        SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_millis() as u64)
            .unwrap_or(0)
    });
    format!("{start:x}-{}", NEXT.fetch_add(1, Ordering::Relaxed))
}

/// The message of a caught panic payload.
fn payload_message(p: &(dyn std::any::Any + Send)) -> &str {
    if let Some(s) = p.downcast_ref::<&str>() {
        s
    } else if let Some(s) = p.downcast_ref::<String>() {
        s
    } else {
        "(no message)"
    }
}

/// The answer to a request whose handler panicked: logged, and `INTERNAL`
/// with the request id to quote when reporting it.
fn panic_response(
    method: &str,
    payload: &(dyn std::any::Any + Send),
) -> http::Response<tonic::body::Body> {
    let id = request_id();
    tracing::error!(
        request_id = %id,
        method,
        panic = crate::names::quote(payload_message(payload)).as_str(),
        "request handler panicked"
    );
    tonic::Status::internal(format!(
        "internal error while handling the request (request id {id}); the server is still up, nothing was stored by this request; please report the request id"
    ))
    .into_http()
}

type BoxFuture<T> = Pin<Box<dyn Future<Output = T> + Send>>;

impl<S, B, R> tower::Service<http::Request<B>> for CatchPanic<S>
where
    S: tower::Service<http::Request<B>, Response = http::Response<R>>,
    S::Future: Send + 'static,
    S::Error: Send + 'static,
    R: http_body::Body<Data = Bytes> + Send + 'static,
    R::Error: Into<StdError>,
{
    type Response = http::Response<tonic::body::Body>;
    type Error = S::Error;
    type Future = BoxFuture<Result<Self::Response, S::Error>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, req: http::Request<B>) -> Self::Future {
        let method = req.uri().path().to_string();
        let inner = &mut self.inner;
        let fut = match std::panic::catch_unwind(AssertUnwindSafe(|| inner.call(req))) {
            Ok(f) => f,
            Err(p) => {
                let resp = panic_response(&method, p.as_ref());
                return Box::pin(std::future::ready(Ok(resp)));
            }
        };
        Box::pin(async move {
            match AssertUnwindSafe(fut).catch_unwind().await {
                Ok(Ok(resp)) => Ok(resp.map(tonic::body::Body::new)),
                Ok(Err(e)) => Err(e),
                Err(p) => Ok(panic_response(&method, p.as_ref())),
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tower::{Layer, Service};

    #[derive(Clone)]
    struct Panicky;
    impl tower::Service<http::Request<()>> for Panicky {
        type Response = http::Response<tonic::body::Body>;
        type Error = std::convert::Infallible;
        type Future = BoxFuture<Result<Self::Response, Self::Error>>;
        fn poll_ready(&mut self, _: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
            Poll::Ready(Ok(()))
        }
        fn call(&mut self, req: http::Request<()>) -> Self::Future {
            if req.uri().path() == "/now" {
                panic!("panicked in call");
            }
            Box::pin(async move {
                if req.uri().path() == "/later" {
                    panic!("panicked in the future");
                }
                Ok(http::Response::new(tonic::body::Body::empty()))
            })
        }
    }

    #[tokio::test]
    async fn a_panic_becomes_internal_with_a_request_id() {
        let mut svc = CatchPanicLayer.layer(Panicky);
        for path in ["/now", "/later"] {
            let req = http::Request::builder().uri(path).body(()).unwrap();
            let resp = svc.call(req).await.unwrap();
            let status = tonic::Status::from_header_map(resp.headers()).unwrap();
            assert_eq!(status.code(), tonic::Code::Internal, "{path}");
            assert!(
                status.message().contains("request id"),
                "{}",
                status.message()
            );
        }
        let req = http::Request::builder().uri("/ok").body(()).unwrap();
        let resp = svc.call(req).await.unwrap();
        assert!(tonic::Status::from_header_map(resp.headers()).is_none());
        assert_ne!(request_id(), request_id());
    }
}
