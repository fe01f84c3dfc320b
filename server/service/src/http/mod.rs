//! The web inspector behind `--http ADDR`: one page (HTML, CSS and JS
//! embedded in the binary; nothing is fetched from elsewhere) and a small
//! JSON API under `/api/` on the same listener.
//!
//! The API calls the same [`Engine`] as the gRPC handlers and checks the same
//! bearer tokens and scopes: each route is authorised as the gRPC method it
//! stands for (see [`api::Route::grpc_method`]), so a `read` token can list,
//! view and reproduce but never write. The page and its assets are open (they
//! hold no data). Errors are JSON `{"error": {"code", "http_status",
//! "message"}}` with the gRPC code name and the usual HTTP status for it.
//!
//! Plain HTTP/1.1: bind it to loopback or put a TLS proxy in front when
//! tokens are in use on other interfaces.
use std::convert::Infallible;
use std::future::Future;
use std::sync::Arc;

use http_body_util::Full;
use hyper::body::Bytes;
use hyper_util::rt::TokioIo;
use tokio::net::TcpListener;
use tokio::sync::watch;

use crate::Engine;
use crate::auth::AuthConfig;

pub mod api;
mod assets;

pub use api::App;

/// Serves the inspector on `listener` until `shutdown` completes; open
/// connections are then closed gracefully (in-flight requests finish).
pub async fn serve(
    listener: TcpListener,
    engine: Engine,
    auth: Option<Arc<AuthConfig>>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) {
    let app = Arc::new(App::new(engine, auth));
    serve_http1(listener, "inspector", shutdown, move |req| {
        let app = app.clone();
        async move { app.handle(req).await }
    })
    .await;
}

/// The HTTP/1.1 accept loop of the inspector and the metrics endpoint:
/// `handle` answers each request; no Nagle delay; a 10 s header timeout;
/// when `shutdown` completes, open connections close gracefully (in-flight
/// requests finish, at most 10 s). `what` names the listener in logs.
pub(crate) async fn serve_http1<H, F>(
    listener: TcpListener,
    what: &'static str,
    shutdown: impl Future<Output = ()> + Send + 'static,
    handle: H,
) where
    H: Fn(http::Request<hyper::body::Incoming>) -> F + Clone + Send + Sync + 'static,
    F: Future<Output = http::Response<Full<Bytes>>> + Send + 'static,
{
    let (stop_tx, stop_rx) = watch::channel(false);
    let mut connections = tokio::task::JoinSet::new();
    tokio::pin!(shutdown);
    loop {
        let stream = tokio::select! {
            _ = &mut shutdown => break,
            accepted = listener.accept() => match accepted {
                Ok((s, _)) => s,
                Err(e) => {
                    tracing::warn!(error = %e, "{what} listener: accept failed");
                    tokio::time::sleep(std::time::Duration::from_millis(50)).await;
                    continue;
                }
            },
        };
        // Small answers: do not let Nagle hold the last segment.
        let _ = stream.set_nodelay(true);
        let handle = handle.clone();
        let mut stop = stop_rx.clone();
        connections.spawn(async move {
            let service = hyper::service::service_fn(move |req| {
                let answer = handle(req);
                async move { Ok::<_, Infallible>(answer.await) }
            });
            let conn = hyper::server::conn::http1::Builder::new()
                .timer(hyper_util::rt::TokioTimer::new())
                .header_read_timeout(std::time::Duration::from_secs(10))
                .serve_connection(TokioIo::new(stream), service);
            tokio::pin!(conn);
            tokio::select! {
                r = conn.as_mut() => {
                    if let Err(e) = r {
                        tracing::debug!(error = %e, "{what} connection ended");
                    }
                }
                _ = stop.changed() => {
                    conn.as_mut().graceful_shutdown();
                    let _ = conn.await;
                }
            }
        });
        // Reap finished connections so the set does not grow.
        while connections.try_join_next().is_some() {}
    }
    let _ = stop_tx.send(true);
    let drain = async { while connections.join_next().await.is_some() {} };
    if tokio::time::timeout(std::time::Duration::from_secs(10), drain)
        .await
        .is_err()
    {
        tracing::warn!("{what}: connections still open after 10 s; closing them");
    }
}
