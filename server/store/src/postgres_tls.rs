//! TLS to PostgreSQL with rustls, with libpq's `sslmode` meanings.
//!
//! tokio-postgres parses only `sslmode=disable|prefer|require` and no
//! certificate options, so [`split`] takes libpq's TLS parameters out of the
//! connection string (URL query or key=value form) and [`connector`] builds
//! the rustls connector they ask for:
//!
//! | `sslmode` | TLS | server certificate checked |
//! |---|---|---|
//! | `disable` | never | — |
//! | `prefer` (default) | if the server offers it | no (as libpq, unless `sslrootcert` is given: then as `verify-ca`) |
//! | `require` | always | no (likewise) |
//! | `verify-ca` | always | chain to `sslrootcert` |
//! | `verify-full` | always | chain to `sslrootcert` and the host name |
//!
//! `sslrootcert=FILE` (PEM; `system` = the system's trusted roots; default
//! `~/.postgresql/root.crt` for the verify modes), `sslcert` and `sslkey`
//! (PEM; a client certificate for `clientcert=verify-full` in `pg_hba.conf`).
use std::path::{Path, PathBuf};
use std::sync::Arc;

use rustls::client::WebPkiServerVerifier;
use rustls::client::danger::{HandshakeSignatureValid, ServerCertVerified, ServerCertVerifier};
use rustls::pki_types::pem::PemObject;
use rustls::pki_types::{CertificateDer, PrivateKeyDer, ServerName, UnixTime};
use rustls::{CertificateError, DigitallySignedStruct, RootCertStore, SignatureScheme};
use tokio_postgres::config::SslMode;

use crate::StoreError;

/// libpq's `sslmode`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Mode {
    /// No TLS.
    Disable,
    /// TLS when the server offers it.
    #[default]
    Prefer,
    /// TLS always, certificate not checked.
    Require,
    /// TLS always, certificate chain checked.
    VerifyCa,
    /// TLS always, chain and host name checked.
    VerifyFull,
}

/// The TLS parameters of a connection string.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct TlsParams {
    /// `sslmode`.
    pub mode: Mode,
    /// `sslrootcert` (`system` or a PEM file).
    pub root_cert: Option<String>,
    /// `sslcert`.
    pub client_cert: Option<PathBuf>,
    /// `sslkey`.
    pub client_key: Option<PathBuf>,
}

impl TlsParams {
    /// tokio-postgres's mode for these parameters.
    pub fn ssl_mode(&self) -> SslMode {
        match self.mode {
            Mode::Disable => SslMode::Disable,
            Mode::Prefer => SslMode::Prefer,
            Mode::Require | Mode::VerifyCa | Mode::VerifyFull => SslMode::Require,
        }
    }

    fn set(&mut self, key: &str, value: &str) -> Result<bool, StoreError> {
        match key {
            "sslmode" => {
                self.mode = match value {
                    "disable" => Mode::Disable,
                    "allow" | "prefer" => Mode::Prefer,
                    "require" => Mode::Require,
                    "verify-ca" => Mode::VerifyCa,
                    "verify-full" => Mode::VerifyFull,
                    v => {
                        return Err(bad(format!(
                            "sslmode={v} is not one of disable, allow, prefer, require, verify-ca, verify-full"
                        )));
                    }
                }
            }
            "sslrootcert" => self.root_cert = Some(value.to_string()),
            "sslcert" => self.client_cert = Some(value.into()),
            "sslkey" => self.client_key = Some(value.into()),
            _ => return Ok(false),
        }
        Ok(true)
    }
}

fn bad(msg: String) -> StoreError {
    StoreError::InvalidArgument(format!("PostgreSQL connection string: {msg}"))
}

/// Splits a connection string into the part tokio-postgres parses and the
/// TLS parameters.
pub fn split(conn: &str) -> Result<(String, TlsParams), StoreError> {
    let mut p = TlsParams::default();
    if conn.starts_with("postgres://") || conn.starts_with("postgresql://") {
        let Some((base, query)) = conn.split_once('?') else {
            return Ok((conn.to_string(), p));
        };
        let mut kept = vec![];
        for pair in query.split('&').filter(|s| !s.is_empty()) {
            let (k, v) = pair.split_once('=').unwrap_or((pair, ""));
            if !p.set(&percent_decode(k)?, &percent_decode(v)?)? {
                kept.push(pair);
            }
        }
        let rest = if kept.is_empty() {
            base.to_string()
        } else {
            format!("{base}?{}", kept.join("&"))
        };
        return Ok((rest, p));
    }
    let mut kept = vec![];
    for (k, v, raw) in key_values(conn)? {
        if !p.set(&k, &v)? {
            kept.push(raw);
        }
    }
    Ok((kept.join(" "), p))
}

fn percent_decode(s: &str) -> Result<String, StoreError> {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' {
            let hex = s
                .get(i + 1..i + 3)
                .and_then(|h| u8::from_str_radix(h, 16).ok())
                .ok_or_else(|| bad(format!("bad percent escape in {s:?}")))?;
            out.push(hex);
            i += 3;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    String::from_utf8(out).map_err(|_| bad(format!("{s:?} is not UTF-8")))
}

/// `key = value` pairs of libpq's key=value form (values optionally in
/// single quotes with `\'` and `\\` escapes), each with its source text.
fn key_values(s: &str) -> Result<Vec<(String, String, String)>, StoreError> {
    let mut out = vec![];
    let mut it = s.char_indices().peekable();
    loop {
        while it.next_if(|(_, c)| c.is_whitespace()).is_some() {}
        let Some(&(start, _)) = it.peek() else { break };
        let mut key = String::new();
        while let Some((_, c)) = it.next_if(|(_, c)| *c != '=' && !c.is_whitespace()) {
            key.push(c);
        }
        while it.next_if(|(_, c)| c.is_whitespace()).is_some() {}
        if it.next().map(|(_, c)| c) != Some('=') {
            return Err(bad(format!("expected key=value, found {key:?}")));
        }
        while it.next_if(|(_, c)| c.is_whitespace()).is_some() {}
        let mut value = String::new();
        if it.next_if(|(_, c)| *c == '\'').is_some() {
            loop {
                match it.next() {
                    Some((_, '\\')) => match it.next() {
                        Some((_, c)) => value.push(c),
                        None => return Err(bad("unterminated quoted value".into())),
                    },
                    Some((_, '\'')) => break,
                    Some((_, c)) => value.push(c),
                    None => return Err(bad("unterminated quoted value".into())),
                }
            }
        } else {
            while let Some((_, c)) = it.next_if(|(_, c)| !c.is_whitespace()) {
                value.push(c);
            }
        }
        let end = it.peek().map(|&(i, _)| i).unwrap_or(s.len());
        out.push((key, value, s[start..end].trim_end().to_string()));
    }
    Ok(out)
}

/// The rustls connector for `p` (also used, never dialled, for `disable`).
pub fn connector(p: &TlsParams) -> Result<tokio_postgres_rustls::MakeRustlsConnect, StoreError> {
    // ring, as tonic's `tls-ring` uses (aws-lc-rs would need a C toolchain
    // with cmake in the image).
    #[allow(deprecated)]
    let provider = Arc::new(rustls::crypto::ring::default_provider());
    let builder = rustls::ClientConfig::builder_with_provider(provider.clone())
        .with_safe_default_protocol_versions()
        .map_err(|e| StoreError::Internal(format!("TLS setup: {e}")))?;
    let checked = matches!(p.mode, Mode::VerifyCa | Mode::VerifyFull) || p.root_cert.is_some();
    let verifier: Arc<dyn ServerCertVerifier> = if checked && p.mode != Mode::Disable {
        let roots = Arc::new(roots(p)?);
        let webpki = WebPkiServerVerifier::builder_with_provider(roots, provider.clone())
            .build()
            .map_err(|e| bad(format!("sslrootcert: {e}")))?;
        if p.mode == Mode::VerifyFull {
            webpki
        } else {
            Arc::new(ChainOnly(webpki))
        }
    } else {
        Arc::new(Unchecked(provider))
    };
    let builder = builder
        .dangerous()
        .with_custom_certificate_verifier(verifier);
    let config = match (&p.client_cert, &p.client_key) {
        (Some(c), Some(k)) => builder
            .with_client_auth_cert(certs(c)?, key(k)?)
            .map_err(|e| bad(format!("sslcert/sslkey: {e}")))?,
        (None, None) => builder.with_no_client_auth(),
        _ => return Err(bad("give both sslcert and sslkey, or neither".into())),
    };
    Ok(tokio_postgres_rustls::MakeRustlsConnect::new(config))
}

fn certs(path: &Path) -> Result<Vec<CertificateDer<'static>>, StoreError> {
    let certs = CertificateDer::pem_file_iter(path)
        .and_then(|i| i.collect::<Result<Vec<_>, _>>())
        .map_err(|e| {
            bad(format!(
                "cannot read certificates from {}: {e}",
                path.display()
            ))
        })?;
    if certs.is_empty() {
        return Err(bad(format!("no PEM certificate in {}", path.display())));
    }
    Ok(certs)
}

fn key(path: &Path) -> Result<PrivateKeyDer<'static>, StoreError> {
    PrivateKeyDer::from_pem_file(path).map_err(|e| {
        bad(format!(
            "cannot read a PEM private key from {}: {e}",
            path.display()
        ))
    })
}

fn roots(p: &TlsParams) -> Result<RootCertStore, StoreError> {
    let mut store = RootCertStore::empty();
    let file = match p.root_cert.as_deref() {
        Some("system") => {
            let found = rustls_native_certs::load_native_certs();
            let (added, _) = store.add_parsable_certificates(found.certs);
            if added == 0 {
                return Err(bad(
                    "sslrootcert=system: no trusted roots found on this system".into(),
                ));
            }
            return Ok(store);
        }
        Some(f) => PathBuf::from(f),
        None => {
            let home = std::env::var_os("HOME")
                .map(PathBuf::from)
                .unwrap_or_default();
            let f = home.join(".postgresql/root.crt");
            if !f.exists() {
                return Err(bad(format!(
                    "sslmode=verify-ca/verify-full needs the CA of the server's certificate: give sslrootcert=FILE (PEM), sslrootcert=system, or put it at {}",
                    f.display()
                )));
            }
            f
        }
    };
    for c in certs(&file)? {
        store
            .add(c)
            .map_err(|e| bad(format!("sslrootcert {}: {e}", file.display())))?;
    }
    Ok(store)
}

/// `verify-ca`: the chain must lead to a trusted root; any host name.
#[derive(Debug)]
struct ChainOnly(Arc<WebPkiServerVerifier>);

impl ServerCertVerifier for ChainOnly {
    fn verify_server_cert(
        &self,
        end_entity: &CertificateDer<'_>,
        intermediates: &[CertificateDer<'_>],
        server_name: &ServerName<'_>,
        ocsp: &[u8],
        now: UnixTime,
    ) -> Result<ServerCertVerified, rustls::Error> {
        match self
            .0
            .verify_server_cert(end_entity, intermediates, server_name, ocsp, now)
        {
            Err(rustls::Error::InvalidCertificate(
                CertificateError::NotValidForName | CertificateError::NotValidForNameContext { .. },
            )) => Ok(ServerCertVerified::assertion()),
            other => other,
        }
    }
    fn verify_tls12_signature(
        &self,
        m: &[u8],
        c: &CertificateDer<'_>,
        d: &DigitallySignedStruct,
    ) -> Result<HandshakeSignatureValid, rustls::Error> {
        self.0.verify_tls12_signature(m, c, d)
    }
    fn verify_tls13_signature(
        &self,
        m: &[u8],
        c: &CertificateDer<'_>,
        d: &DigitallySignedStruct,
    ) -> Result<HandshakeSignatureValid, rustls::Error> {
        self.0.verify_tls13_signature(m, c, d)
    }
    fn supported_verify_schemes(&self) -> Vec<SignatureScheme> {
        self.0.supported_verify_schemes()
    }
}

/// `prefer` / `require` without a root certificate: encryption only, as
/// libpq (the handshake signatures are still checked).
#[derive(Debug)]
struct Unchecked(Arc<rustls::crypto::CryptoProvider>);

impl ServerCertVerifier for Unchecked {
    fn verify_server_cert(
        &self,
        _: &CertificateDer<'_>,
        _: &[CertificateDer<'_>],
        _: &ServerName<'_>,
        _: &[u8],
        _: UnixTime,
    ) -> Result<ServerCertVerified, rustls::Error> {
        Ok(ServerCertVerified::assertion())
    }
    fn verify_tls12_signature(
        &self,
        m: &[u8],
        c: &CertificateDer<'_>,
        d: &DigitallySignedStruct,
    ) -> Result<HandshakeSignatureValid, rustls::Error> {
        rustls::crypto::verify_tls12_signature(m, c, d, &self.0.signature_verification_algorithms)
    }
    fn verify_tls13_signature(
        &self,
        m: &[u8],
        c: &CertificateDer<'_>,
        d: &DigitallySignedStruct,
    ) -> Result<HandshakeSignatureValid, rustls::Error> {
        rustls::crypto::verify_tls13_signature(m, c, d, &self.0.signature_verification_algorithms)
    }
    fn supported_verify_schemes(&self) -> Vec<SignatureScheme> {
        self.0.signature_verification_algorithms.supported_schemes()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_url_query_parameters() {
        let (rest, p) = split(
            "postgres://u@h:5/db?application_name=x&sslmode=verify-full&sslrootcert=%2Ftmp%2Fca.pem",
        )
        .unwrap();
        assert_eq!(rest, "postgres://u@h:5/db?application_name=x");
        assert_eq!(p.mode, Mode::VerifyFull);
        assert_eq!(p.root_cert.as_deref(), Some("/tmp/ca.pem"));
        let (rest, p) = split("postgres://u@h/db?sslmode=require").unwrap();
        assert_eq!(
            (rest.as_str(), p.mode),
            ("postgres://u@h/db", Mode::Require)
        );
        assert_eq!(split("postgres://u@h/db").unwrap().1, TlsParams::default());
    }

    #[test]
    fn splits_key_value_form() {
        let (rest, p) =
            split("host=db user=lfd sslmode = verify-ca sslrootcert='/a b/c\\'a.pem' dbname=lfd")
                .unwrap();
        assert_eq!(rest, "host=db user=lfd dbname=lfd");
        assert_eq!(p.mode, Mode::VerifyCa);
        assert_eq!(p.root_cert.as_deref(), Some("/a b/c'a.pem"));
        assert!(split("host=db sslrootcert='x").is_err());
        assert!(split("host").is_err());
    }

    #[test]
    fn rejects_unknown_modes_and_half_client_identities() {
        let e = split("postgres://h/db?sslmode=strict").unwrap_err();
        assert!(e.to_string().contains("verify-full"), "{e}");
        let (_, p) = split("postgres://h/db?sslmode=require&sslcert=/c.pem").unwrap();
        assert!(connector(&p).is_err());
    }

    #[test]
    fn verify_modes_need_a_root_certificate_file_that_exists() {
        let (_, p) =
            split("postgres://h/db?sslmode=verify-full&sslrootcert=/nonexistent/ca.pem").unwrap();
        let e = connector(&p).err().unwrap();
        assert!(e.to_string().contains("/nonexistent/ca.pem"), "{e}");
    }

    #[test]
    fn modes_map_to_tokio_postgres() {
        for (m, want) in [
            ("disable", SslMode::Disable),
            ("prefer", SslMode::Prefer),
            ("require", SslMode::Require),
            ("verify-ca", SslMode::Require),
            ("verify-full", SslMode::Require),
        ] {
            let (_, p) = split(&format!("postgres://h/db?sslmode={m}")).unwrap();
            assert_eq!(p.ssl_mode(), want, "{m}");
        }
    }
}
