//! `lfd-server`: serves `lfd.v1.SkillService`, `grpc.health.v1.Health` and
//! server reflection. `lfd-server health --addr HOST:PORT` checks a running
//! server (exit 0 iff SERVING), for container health checks.
use std::net::SocketAddr;
use std::process::ExitCode;
use std::time::Duration;

use clap::{Parser, Subcommand, ValueEnum};
use lfd_service::server::{DEFAULT_LISTEN, DEFAULT_STORE};
use lfd_service::{Limits, ServerConfig};

#[derive(Debug, Clone, Copy, ValueEnum)]
enum LogFormat {
    Text,
    Json,
}

/// The lfd skill server.
#[derive(Debug, Parser)]
#[command(name = "lfd-server", version, about)]
struct Cli {
    /// Address to serve gRPC on.
    #[arg(long, env = "LFD_LISTEN", default_value = DEFAULT_LISTEN)]
    listen: SocketAddr,
    /// Skill store: a redb file path (embedded) or a postgres:// URL.
    #[arg(long, env = "LFD_STORE", default_value = DEFAULT_STORE)]
    store: String,
    /// Log format.
    #[arg(long, env = "LFD_LOG_FORMAT", value_enum, default_value = "text")]
    log_format: LogFormat,
    /// Largest decoded gRPC message, bytes.
    #[arg(long, env = "LFD_MAX_MESSAGE_BYTES", default_value_t = 4 * 1024 * 1024)]
    max_message_bytes: usize,
    /// Most samples in one upload.
    #[arg(long, env = "LFD_MAX_UPLOAD_SAMPLES", default_value_t = 1_000_000)]
    max_upload_samples: usize,
    /// Most samples stored per skill.
    #[arg(long, env = "LFD_MAX_SKILL_SAMPLES", default_value_t = 2_000_000)]
    max_skill_samples: usize,
    /// Most trainings running at once (0 = number of CPUs).
    #[arg(long, env = "LFD_MAX_CONCURRENT_TRAINING", default_value_t = 0)]
    max_concurrent_training: usize,
    /// Most Track streams open at once (each has its own planning thread).
    #[arg(long, env = "LFD_MAX_TRACK_STREAMS", default_value_t = 256)]
    max_track_streams: usize,
    /// Seconds between store pings of the health service.
    #[arg(long, env = "LFD_HEALTH_INTERVAL", default_value_t = 5.0)]
    health_interval: f64,
    /// File of bearer tokens with scopes (`NAME:SCOPES:sha256:HEX` lines;
    /// see the README). Tokens may also be given in `LFD_AUTH_TOKENS`.
    /// Without either, authentication is off.
    #[arg(long, env = "LFD_AUTH_TOKENS_FILE")]
    auth_tokens: Option<std::path::PathBuf>,
    /// Server certificate (PEM); with --tls-key, serves TLS.
    #[arg(long, env = "LFD_TLS_CERT")]
    tls_cert: Option<std::path::PathBuf>,
    /// Server private key (PEM).
    #[arg(long, env = "LFD_TLS_KEY")]
    tls_key: Option<std::path::PathBuf>,
    /// CA of client certificates (PEM); requires clients to present one (mTLS).
    #[arg(long, env = "LFD_TLS_CLIENT_CA")]
    tls_client_ca: Option<std::path::PathBuf>,
    /// Serve Prometheus metrics at http://ADDR/metrics (off unless given).
    #[arg(long, env = "LFD_METRICS_LISTEN")]
    metrics_listen: Option<SocketAddr>,
    /// Page cache of the embedded store, bytes (default 64 MiB; ignored for
    /// PostgreSQL). The server's memory levels off at about this plus its own.
    #[arg(long, env = "LFD_STORE_CACHE_BYTES", default_value_t = lfd_store::embedded::DEFAULT_CACHE_BYTES)]
    store_cache_bytes: usize,
    /// Compact the embedded store file before serving: give the free pages
    /// that many writes leave in it back to the file system (the file is
    /// opened alone; takes about a second per 200 MB). Refused for PostgreSQL
    /// (its own VACUUM does this).
    #[arg(long, env = "LFD_COMPACT_STORE")]
    compact_store: bool,
    /// Export OpenTelemetry traces over OTLP/gRPC to this collector
    /// (`http://HOST:4317`; off unless given).
    #[arg(long, env = "LFD_OTLP_ENDPOINT")]
    otlp_endpoint: Option<String>,
    /// Serve the web inspector (page and JSON API) at http://ADDR/ (off
    /// unless given). Plain HTTP: keep it on loopback or behind a TLS proxy.
    #[arg(long, env = "LFD_HTTP_LISTEN")]
    http: Option<SocketAddr>,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Asks a running server's health service; exits 0 iff it is SERVING.
    Health {
        /// Server address (`HOST:PORT`, `http://…` or `https://…`).
        #[arg(long, default_value = DEFAULT_LISTEN)]
        addr: String,
        /// Service to ask about (empty = the whole server).
        #[arg(long, default_value = "")]
        service: String,
        /// Give up after this many seconds.
        #[arg(long, default_value_t = 3.0)]
        timeout: f64,
        /// CA of the server's certificate (PEM); connects over TLS.
        #[arg(long, env = "LFD_HEALTH_TLS_CA")]
        tls_ca: Option<std::path::PathBuf>,
        /// Name the server's certificate must carry (default: the host of
        /// --addr, `localhost` for 0.0.0.0).
        #[arg(long, env = "LFD_HEALTH_TLS_DOMAIN")]
        tls_domain: Option<String>,
        /// Client certificate (PEM), for a server that requires mTLS.
        #[arg(long, env = "LFD_HEALTH_TLS_CLIENT_CERT", requires = "tls_client_key")]
        tls_client_cert: Option<std::path::PathBuf>,
        /// Client private key (PEM).
        #[arg(long, env = "LFD_HEALTH_TLS_CLIENT_KEY", requires = "tls_client_cert")]
        tls_client_key: Option<std::path::PathBuf>,
    },
}

async fn health(check: lfd_service::health_check::HealthCheck) -> ExitCode {
    use tonic_health::pb::health_check_response::ServingStatus;
    match check.run().await {
        Ok(ServingStatus::Serving) => {
            println!("SERVING");
            ExitCode::SUCCESS
        }
        Ok(s) => {
            println!("{}", s.as_str_name());
            ExitCode::FAILURE
        }
        Err(e) => {
            eprintln!("lfd-server health: {e}");
            ExitCode::FAILURE
        }
    }
}

async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => tracing::info!("SIGINT: shutting down"),
        _ = term => tracing::info!("SIGTERM: shutting down"),
    }
}

#[tokio::main]
async fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Some(Command::Health {
        addr,
        service,
        timeout,
        tls_ca,
        tls_domain,
        tls_client_cert,
        tls_client_key,
    }) = cli.command
    {
        return health(lfd_service::health_check::HealthCheck {
            addr,
            service,
            timeout: Duration::from_secs_f64(timeout.max(0.1)),
            tls_ca,
            tls_domain,
            tls_client: tls_client_cert.zip(tls_client_key),
        })
        .await;
    }
    let telemetry = match lfd_service::telemetry::init(
        matches!(cli.log_format, LogFormat::Json),
        cli.otlp_endpoint.as_deref(),
    ) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("lfd-server: {e}");
            return ExitCode::from(2);
        }
    };
    let code = run(cli).await;
    telemetry.shutdown();
    code
}

async fn run(cli: Cli) -> ExitCode {
    let mut limits = Limits {
        max_message_bytes: cli.max_message_bytes,
        max_upload_samples: cli.max_upload_samples,
        max_skill_samples: cli.max_skill_samples,
        max_track_streams: cli.max_track_streams,
        ..Limits::default()
    };
    if cli.max_concurrent_training > 0 {
        limits.max_concurrent_training = cli.max_concurrent_training;
    }
    let config = ServerConfig {
        listen: cli.listen,
        limits,
        health_interval: Duration::from_secs_f64(cli.health_interval.max(0.05)),
        metrics_listen: cli.metrics_listen,
        http_listen: cli.http,
        auth: None,
        tls: match lfd_service::tls::TlsFiles::from_options(
            cli.tls_cert.clone(),
            cli.tls_key.clone(),
            cli.tls_client_ca.clone(),
        ) {
            Ok(t) => t,
            Err(e) => {
                eprintln!("lfd-server: {e}");
                return ExitCode::from(2);
            }
        },
    };
    let env_tokens = std::env::var("LFD_AUTH_TOKENS").ok();
    let config = match lfd_service::auth::AuthConfig::load(
        cli.auth_tokens.as_deref(),
        env_tokens.as_deref(),
    ) {
        Ok(auth) => {
            if let Some(a) = &auth {
                tracing::info!(tokens = a.len(), "bearer-token authentication on");
            }
            ServerConfig {
                auth: auth.map(std::sync::Arc::new),
                ..config
            }
        }
        Err(e) => {
            tracing::error!("{e}");
            eprintln!("lfd-server: {e}");
            return ExitCode::from(2);
        }
    };
    if cli.compact_store {
        if cli.store.starts_with("postgres://") || cli.store.starts_with("postgresql://") {
            eprintln!(
                "lfd-server: --compact-store applies to the embedded store only; PostgreSQL reclaims space with VACUUM"
            );
            return ExitCode::from(2);
        }
        let path = cli
            .store
            .strip_prefix("redb://")
            .unwrap_or(&cli.store)
            .to_string();
        match tokio::task::spawn_blocking(move || lfd_store::embedded::EmbeddedStore::compact(path))
            .await
        {
            Ok(Ok((before, after))) => {
                tracing::info!(
                    before_bytes = before,
                    after_bytes = after,
                    "compacted the store file"
                )
            }
            Ok(Err(e)) => {
                tracing::error!("{e}");
                eprintln!("lfd-server: {e}");
                return ExitCode::from(2);
            }
            Err(e) => {
                eprintln!("lfd-server: store compaction failed: {e}");
                return ExitCode::from(2);
            }
        }
    }
    let store =
        match lfd_service::server::open_store_with_cache(&cli.store, cli.store_cache_bytes).await {
            Ok(s) => s,
            Err(e) => {
                tracing::error!("{e}");
                eprintln!("lfd-server: {e}");
                return ExitCode::from(2);
            }
        };
    tracing::info!(store = %cli.store, listen = %cli.listen, "starting lfd-server");
    match lfd_service::serve(config, store, shutdown_signal()).await {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e}");
            eprintln!("lfd-server: {e}");
            ExitCode::from(1)
        }
    }
}
