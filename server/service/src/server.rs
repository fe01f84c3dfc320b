//! Serving: configuration, the store behind `--store`, binding, health and
//! reflection, graceful shutdown.
use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use lfd_proto::v1::skill_service_server::SkillServiceServer;
use lfd_store::SkillStore;
use tokio::net::TcpListener;
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

use crate::grpc::SkillServiceImpl;
use crate::metrics::Metrics;
use crate::observed_store::ObservedStore;
use crate::rpc_layer::RpcLayer;
use crate::{Engine, Limits};

/// Default `--listen` address.
pub const DEFAULT_LISTEN: &str = "127.0.0.1:50051";
/// The port of [`DEFAULT_LISTEN`].
pub const DEFAULT_PORT: u16 = 50051;
/// Default `--store`: an embedded redb file in the working directory.
pub const DEFAULT_STORE: &str = "skills.redb";

/// Server configuration.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    /// Address to bind (port 0 picks a free port; see [`ServerHandle::addr`]).
    pub listen: SocketAddr,
    /// Limits of the engine and the transport.
    pub limits: Limits,
    /// How often the health service pings the store.
    pub health_interval: Duration,
    /// Bearer tokens with scopes; `None` = authentication off (see [`crate::auth`]).
    pub auth: Option<Arc<crate::auth::AuthConfig>>,
    /// TLS (and mutual TLS) files; `None` = plaintext.
    pub tls: Option<crate::tls::TlsFiles>,
    /// Address of the Prometheus `/metrics` endpoint; `None` = no metrics.
    pub metrics_listen: Option<SocketAddr>,
    /// Address of the web inspector (page and JSON API, see [`crate::http`]);
    /// `None` = off.
    pub http_listen: Option<SocketAddr>,
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            listen: std::net::SocketAddr::from(([127, 0, 0, 1], DEFAULT_PORT)),
            limits: Limits::default(),
            health_interval: Duration::from_secs(5),
            auth: None,
            tls: None,
            metrics_listen: None,
            http_listen: None,
        }
    }
}

impl ServerConfig {
    /// The defaults, on `127.0.0.1:0` (a free port; for tests and in-process use).
    pub fn ephemeral() -> Self {
        Self {
            listen: std::net::SocketAddr::from(([127, 0, 0, 1], 0)),
            ..Self::default()
        }
    }
}

/// Errors of serving.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// The address could not be bound.
    #[error(
        "cannot listen on {addr}: {source}; pick another --listen address or stop the process using it"
    )]
    Bind {
        /// Address.
        addr: SocketAddr,
        /// Cause.
        source: std::io::Error,
    },
    /// The store could not be opened.
    #[error("{0}")]
    Store(String),
    /// The transport failed.
    #[error("gRPC transport error: {0}")]
    Transport(#[from] tonic::transport::Error),
    /// The TLS files could not be used.
    #[error("{0}")]
    Tls(String),
    /// Reflection setup failed.
    #[error("reflection setup failed: {0}")]
    Reflection(String),
}

/// Opens the store named by `--store`: a `postgres://` / `postgresql://` URL
/// selects PostgreSQL, anything else is the path of an embedded redb file
/// (with the default page cache, [`lfd_store::embedded::DEFAULT_CACHE_BYTES`]).
pub async fn open_store(spec: &str) -> Result<Arc<dyn SkillStore>, ServeError> {
    open_store_with_cache(spec, lfd_store::embedded::DEFAULT_CACHE_BYTES).await
}

/// [`open_store`] with an embedded store's page cache of `cache_bytes`
/// (`--store-cache-bytes`; PostgreSQL ignores it).
pub async fn open_store_with_cache(
    spec: &str,
    cache_bytes: usize,
) -> Result<Arc<dyn SkillStore>, ServeError> {
    if spec.starts_with("postgres://") || spec.starts_with("postgresql://") {
        return open_postgres(spec).await;
    }
    let path = spec.strip_prefix("redb://").unwrap_or(spec).to_string();
    let store = tokio::task::spawn_blocking(move || {
        lfd_store::embedded::EmbeddedStore::open_with_cache(path, cache_bytes)
    })
    .await
    .map_err(|e| ServeError::Store(e.to_string()))?
    .map_err(|e| ServeError::Store(e.to_string()))?;
    Ok(Arc::new(store))
}

async fn open_postgres(url: &str) -> Result<Arc<dyn SkillStore>, ServeError> {
    let store = lfd_store::postgres::PostgresStore::connect(url)
        .await
        .map_err(|e| ServeError::Store(e.to_string()))?;
    Ok(Arc::new(store))
}

/// A server running in the background.
#[derive(Debug)]
pub struct ServerHandle {
    addr: SocketAddr,
    metrics_addr: Option<SocketAddr>,
    http_addr: Option<SocketAddr>,
    shutdown: Option<oneshot::Sender<()>>,
    task: JoinHandle<Result<(), ServeError>>,
}

impl ServerHandle {
    /// The bound address.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }
    /// `http://ADDR`, for clients.
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }
    /// The bound address of the `/metrics` endpoint, if metrics are on.
    pub fn metrics_addr(&self) -> Option<SocketAddr> {
        self.metrics_addr
    }
    /// The bound address of the web inspector, if it is on.
    pub fn http_addr(&self) -> Option<SocketAddr> {
        self.http_addr
    }
    /// Stops accepting, lets in-flight requests finish, and waits.
    pub async fn shutdown(mut self) -> Result<(), ServeError> {
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
        (&mut self.task)
            .await
            .map_err(|e| ServeError::Store(format!("server task failed: {e}")))?
    }
}

impl Drop for ServerHandle {
    fn drop(&mut self) {
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
    }
}

/// Binds `config.listen` and serves in a background task until
/// [`ServerHandle::shutdown`] (or the handle is dropped).
pub async fn spawn(
    config: ServerConfig,
    store: Arc<dyn SkillStore>,
) -> Result<ServerHandle, ServeError> {
    let listener = TcpListener::bind(config.listen)
        .await
        .map_err(|source| ServeError::Bind {
            addr: config.listen,
            source,
        })?;
    let addr = listener.local_addr().map_err(|source| ServeError::Bind {
        addr: config.listen,
        source,
    })?;
    let metrics_listener = bind_metrics(&config).await?;
    let metrics_addr = metrics_listener.as_ref().and_then(|l| l.local_addr().ok());
    let http_listener = bind_http(&config).await?;
    let http_addr = http_listener.as_ref().and_then(|l| l.local_addr().ok());
    let (tx, rx) = oneshot::channel::<()>();
    let task = tokio::spawn(serve_bound(
        listener,
        metrics_listener,
        http_listener,
        config,
        store,
        async move {
            let _ = rx.await;
        },
    ));
    Ok(ServerHandle {
        addr,
        metrics_addr,
        http_addr,
        shutdown: Some(tx),
        task,
    })
}

/// Binds `config.listen` and serves until `shutdown` completes, then lets
/// in-flight requests finish.
pub async fn serve(
    config: ServerConfig,
    store: Arc<dyn SkillStore>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), ServeError> {
    let listener = TcpListener::bind(config.listen)
        .await
        .map_err(|source| ServeError::Bind {
            addr: config.listen,
            source,
        })?;
    serve_listener(listener, config, store, shutdown).await
}

/// Binds `config.metrics_listen`, if set.
async fn bind_metrics(config: &ServerConfig) -> Result<Option<TcpListener>, ServeError> {
    let Some(addr) = config.metrics_listen else {
        return Ok(None);
    };
    TcpListener::bind(addr)
        .await
        .map(Some)
        .map_err(|source| ServeError::Bind { addr, source })
}

/// Binds `config.http_listen`, if set.
async fn bind_http(config: &ServerConfig) -> Result<Option<TcpListener>, ServeError> {
    let Some(addr) = config.http_listen else {
        return Ok(None);
    };
    TcpListener::bind(addr)
        .await
        .map(Some)
        .map_err(|source| ServeError::Bind { addr, source })
}

/// Serves on an already bound listener (see [`serve`]).
pub async fn serve_listener(
    listener: TcpListener,
    config: ServerConfig,
    store: Arc<dyn SkillStore>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), ServeError> {
    let metrics_listener = bind_metrics(&config).await?;
    let http_listener = bind_http(&config).await?;
    serve_bound(
        listener,
        metrics_listener,
        http_listener,
        config,
        store,
        shutdown,
    )
    .await
}

async fn serve_bound(
    listener: TcpListener,
    metrics_listener: Option<TcpListener>,
    http_listener: Option<TcpListener>,
    config: ServerConfig,
    store: Arc<dyn SkillStore>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), ServeError> {
    let addr = listener.local_addr().ok();
    let metrics = metrics_listener.as_ref().map(|_| Arc::new(Metrics::new()));
    let store = ObservedStore::wrap(store, metrics.clone());
    let engine = Engine::with_metrics(store.clone(), config.limits.clone(), metrics.clone());
    let max = config.limits.max_message_bytes;
    let http_engine = engine.clone();
    let skills = SkillServiceServer::new(SkillServiceImpl::new(engine))
        .max_decoding_message_size(max)
        .max_encoding_message_size(usize::MAX);

    let (reporter, health) = tonic_health::server::health_reporter();
    let reflection = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(lfd_proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1()
        .map_err(|e| ServeError::Reflection(e.to_string()))?;

    // Health: SERVING while the store answers pings, NOT_SERVING otherwise.
    // The first status is set before the first request can arrive.
    async fn set_status(
        reporter: &tonic_health::server::HealthReporter,
        metrics: Option<&Metrics>,
        ok: bool,
    ) {
        if let Some(m) = metrics {
            m.health_serving.set(i64::from(ok));
        }
        let status = if ok {
            tonic_health::ServingStatus::Serving
        } else {
            tonic_health::ServingStatus::NotServing
        };
        reporter.set_service_status("", status).await;
        reporter
            .set_service_status("lfd.v1.SkillService", status)
            .await;
        if ok {
            tracing::info!("store reachable: health SERVING");
        } else {
            tracing::warn!("store ping failed: health NOT_SERVING");
        }
    }
    let mut last = store.ping().await.is_ok();
    set_status(&reporter, metrics.as_deref(), last).await;
    let (stop_health, mut health_stopped) = oneshot::channel::<()>();
    let interval = config.health_interval;
    let drain_reporter = reporter.clone();
    let drain_metrics = metrics.clone();
    let shutdown = async move {
        shutdown.await;
        if let Some(m) = &drain_metrics {
            m.health_serving.set(0);
        }
        // Tell load balancers to stop sending while in-flight requests finish.
        drain_reporter
            .set_service_status("", tonic_health::ServingStatus::NotServing)
            .await;
        drain_reporter
            .set_service_status(
                "lfd.v1.SkillService",
                tonic_health::ServingStatus::NotServing,
            )
            .await;
        tracing::info!("draining in-flight requests");
    };
    let health_metrics = metrics.clone();
    let health_task = tokio::spawn(async move {
        loop {
            tokio::select! {
                _ = tokio::time::sleep(interval) => {}
                _ = &mut health_stopped => break,
            }
            let ok = store.ping().await.is_ok();
            if ok != last {
                set_status(&reporter, health_metrics.as_deref(), ok).await;
                last = ok;
            }
        }
    });

    // TCP_NODELAY: without it, multi-segment responses (a Reproduce answer is
    // ~10 KB) wait ~40 ms for Nagle + delayed ACK on loopback.
    let incoming = tonic::transport::server::TcpIncoming::from(listener).with_nodelay(Some(true));
    let mut builder = tonic::transport::Server::builder();
    if let Some(tls) = &config.tls {
        let tls = tls.load().map_err(|e| ServeError::Tls(e.to_string()))?;
        builder = builder
            .tls_config(tls)
            .map_err(|e| ServeError::Tls(format!("TLS configuration rejected: {e}")))?;
    }
    // Outermost: every call is observed, refused ones included. Then
    // bearer-token authentication (a no-op layer when no tokens are configured).
    // Innermost: a panic in a handler becomes INTERNAL with a request id.
    let mut builder = builder
        .layer(RpcLayer::new(metrics.clone()))
        .layer(crate::auth::AuthLayer::new(config.auth.clone()))
        .layer(crate::catch_panic::CatchPanicLayer);
    let router = builder
        .add_service(health)
        .add_service(reflection)
        .add_service(skills);
    let (stop_metrics, metrics_stopped) = oneshot::channel::<()>();
    let metrics_task = match (metrics_listener, &metrics) {
        (Some(l), Some(m)) => {
            if let Ok(a) = l.local_addr() {
                tracing::info!(metrics_addr = %a, "metrics at http://{a}/metrics");
            }
            Some(tokio::spawn(crate::metrics_http::serve(
                l,
                m.clone(),
                async move {
                    let _ = metrics_stopped.await;
                },
            )))
        }
        _ => None,
    };
    let (stop_http, http_stopped) = oneshot::channel::<()>();
    let http_task = http_listener.map(|l| {
        if let Ok(a) = l.local_addr() {
            if config.auth.is_some() && !a.ip().is_loopback() {
                tracing::warn!(http_addr = %a, "the inspector is plain HTTP: bearer tokens sent to it cross the network unencrypted");
            }
            tracing::info!(http_addr = %a, "inspector at http://{a}/");
        }
        tokio::spawn(crate::http::serve(
            l,
            http_engine,
            config.auth.clone(),
            async move {
                let _ = http_stopped.await;
            },
        ))
    });
    if let Some(a) = addr {
        tracing::info!(addr = %a, "lfd-server listening");
    }
    let result = router
        .serve_with_incoming_shutdown(incoming, shutdown)
        .await;
    let _ = stop_http.send(());
    if let Some(t) = http_task {
        let _ = t.await;
    }
    let _ = stop_metrics.send(());
    if let Some(t) = metrics_task {
        let _ = t.await;
    }
    let _ = stop_health.send(());
    let _ = health_task.await;
    tracing::info!("lfd-server stopped");
    result.map_err(ServeError::from)
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_default_address_is_the_documented_one() {
        assert_eq!(
            super::ServerConfig::default().listen.to_string(),
            super::DEFAULT_LISTEN
        );
    }
}
