//! TLS for the gRPC server, on rustls via tonic's `tls-ring`
//! feature: `--tls-cert` and `--tls-key` (PEM) turn TLS on; `--tls-client-ca`
//! (PEM) also requires every client to present a certificate signed by that
//! CA (mutual TLS, e.g. one certificate per robot).
use std::path::PathBuf;

use tonic::transport::{Certificate, Identity, ServerTlsConfig};

/// Paths of the PEM files of the server's TLS configuration.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TlsFiles {
    /// Server certificate chain (PEM).
    pub cert: PathBuf,
    /// Server private key (PEM).
    pub key: PathBuf,
    /// CA whose certificates clients must present (PEM); `None` = no client certificates.
    pub client_ca: Option<PathBuf>,
}

/// Errors of loading the TLS files.
#[derive(Debug, thiserror::Error)]
#[error("TLS: cannot read {what} {path}: {source}")]
pub struct TlsError {
    what: &'static str,
    path: String,
    source: std::io::Error,
}

fn read(what: &'static str, path: &std::path::Path) -> Result<Vec<u8>, TlsError> {
    std::fs::read(path).map_err(|source| TlsError {
        what,
        path: path.display().to_string(),
        source,
    })
}

impl TlsFiles {
    /// From the command-line options: both `cert` and `key`, or neither
    /// (`client_ca` only with them).
    pub fn from_options(
        cert: Option<PathBuf>,
        key: Option<PathBuf>,
        client_ca: Option<PathBuf>,
    ) -> Result<Option<Self>, String> {
        match (cert, key) {
            (Some(cert), Some(key)) => Ok(Some(Self {
                cert,
                key,
                client_ca,
            })),
            (None, None) if client_ca.is_none() => Ok(None),
            (None, None) => Err("--tls-client-ca needs --tls-cert and --tls-key".into()),
            _ => Err("give both --tls-cert and --tls-key (PEM files) to serve TLS".into()),
        }
    }

    /// Reads the files into tonic's server TLS configuration.
    pub fn load(&self) -> Result<ServerTlsConfig, TlsError> {
        let identity =
            Identity::from_pem(read("certificate", &self.cert)?, read("key", &self.key)?);
        let mut config = ServerTlsConfig::new().identity(identity);
        if let Some(ca) = &self.client_ca {
            config = config
                .client_ca_root(Certificate::from_pem(read("client CA", ca)?))
                .client_auth_optional(false);
        }
        Ok(config)
    }
}
