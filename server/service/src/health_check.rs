//! `lfd-server health`: asks a running server's `grpc.health.v1` service, in
//! plaintext or over TLS (verifying the server against a CA, with an optional
//! client certificate for mutual TLS), for container health checks.
use std::path::PathBuf;
use std::time::Duration;

use tonic::transport::{Certificate, ClientTlsConfig, Endpoint, Identity};
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::{HealthCheckRequest, health_client::HealthClient};

/// What to ask and how to connect.
#[derive(Debug, Clone, Default)]
pub struct HealthCheck {
    /// `HOST:PORT`, `http://HOST:PORT` or `https://HOST:PORT`. An unspecified
    /// host (`0.0.0.0`, `[::]`, as in `--listen`) dials this machine.
    pub addr: String,
    /// Service to ask about (empty = the whole server).
    pub service: String,
    /// Give up after this long.
    pub timeout: Duration,
    /// CA that signed the server's certificate (PEM): turns TLS on.
    pub tls_ca: Option<PathBuf>,
    /// Name the server's certificate must carry (default: the host dialled,
    /// or `localhost` for an unspecified host).
    pub tls_domain: Option<String>,
    /// Client certificate and key (PEM) for a server that requires mTLS.
    pub tls_client: Option<(PathBuf, PathBuf)>,
}

/// The answer: the serving status, or why there is none.
pub type HealthAnswer = Result<ServingStatus, String>;

fn read(what: &str, p: &PathBuf) -> Result<Vec<u8>, String> {
    std::fs::read(p).map_err(|e| format!("cannot read {what} {}: {e}", p.display()))
}

impl HealthCheck {
    /// `(url to dial, host for the certificate check)`.
    fn target(&self) -> Result<(String, String), String> {
        let tls = self.tls_ca.is_some() || self.addr.starts_with("https://");
        let rest = self
            .addr
            .strip_prefix("https://")
            .or_else(|| self.addr.strip_prefix("http://"))
            .unwrap_or(&self.addr);
        if self.addr.starts_with("http://") && tls {
            return Err(format!(
                "{}: --tls-ca given for an http:// address; use https:// or HOST:PORT",
                self.addr
            ));
        }
        let (host, port) = rest
            .rsplit_once(':')
            .ok_or_else(|| format!("{}: expected HOST:PORT", self.addr))?;
        let unspecified = matches!(host, "0.0.0.0" | "[::]" | "::" | "");
        let dial = if unspecified { "127.0.0.1" } else { host };
        let scheme = if tls { "https" } else { "http" };
        let name = if unspecified { "localhost" } else { host };
        let name = name.trim_start_matches('[').trim_end_matches(']');
        Ok((format!("{scheme}://{dial}:{port}"), name.to_string()))
    }

    fn endpoint(&self) -> Result<Endpoint, String> {
        let (url, host) = self.target()?;
        let mut ep = Endpoint::from_shared(url.clone())
            .map_err(|e| format!("{url}: {e}"))?
            .connect_timeout(self.timeout);
        if url.starts_with("https://") {
            let ca = self.tls_ca.as_ref().ok_or_else(|| {
                format!("{url}: give --tls-ca (the CA that signed the server's certificate)")
            })?;
            let mut tls = ClientTlsConfig::new()
                .ca_certificate(Certificate::from_pem(read("CA", ca)?))
                .domain_name(self.tls_domain.clone().unwrap_or(host));
            if let Some((cert, key)) = &self.tls_client {
                tls = tls.identity(Identity::from_pem(
                    read("client certificate", cert)?,
                    read("client key", key)?,
                ));
            }
            ep = ep
                .tls_config(tls)
                .map_err(|e| format!("TLS configuration rejected: {e}"))?;
        }
        Ok(ep)
    }

    /// Asks once, within the timeout.
    pub async fn run(&self) -> HealthAnswer {
        let ep = self.endpoint()?;
        let url = ep.uri().to_string();
        let ask = async {
            let ch = ep.connect().await.map_err(|e| describe(&e))?;
            HealthClient::new(ch)
                .check(HealthCheckRequest {
                    service: self.service.clone(),
                })
                .await
                .map_err(|s| format!("{}: {}", s.code(), s.message()))
                .map(|r| {
                    ServingStatus::try_from(r.into_inner().status).unwrap_or(ServingStatus::Unknown)
                })
        };
        match tokio::time::timeout(self.timeout, ask).await {
            Ok(r) => r.map_err(|e| format!("{url}: {e}")),
            Err(_) => Err(format!(
                "{url}: no answer within {:.1} s",
                self.timeout.as_secs_f64()
            )),
        }
    }
}

/// A transport error with its causes (the TLS reason is in the source chain).
fn describe(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        s.push_str(": ");
        s.push_str(&c.to_string());
        cause = c.source();
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(addr: &str, ca: bool) -> HealthCheck {
        HealthCheck {
            addr: addr.into(),
            tls_ca: ca.then(|| "ca.pem".into()),
            ..Default::default()
        }
    }

    #[test]
    fn targets() {
        let t = |a: &str, ca: bool| check(a, ca).target();
        assert_eq!(
            t("0.0.0.0:50051", false).unwrap(),
            ("http://127.0.0.1:50051".into(), "localhost".into())
        );
        assert_eq!(
            t("db.example:7", true).unwrap(),
            ("https://db.example:7".into(), "db.example".into())
        );
        assert_eq!(
            t("https://[::]:9", false).unwrap(),
            ("https://127.0.0.1:9".into(), "localhost".into())
        );
        assert!(t("http://h:1", true).is_err());
        assert!(t("nohost", false).is_err());
    }
}
