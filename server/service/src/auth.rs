//! Optional bearer-token authentication with scopes.
//!
//! Tokens come from a file (`--auth-tokens FILE`) and/or the environment
//! (`LFD_AUTH_TOKENS`). Each entry is one line (in the environment, lines or
//! `;`-separated entries), either compact
//!
//! ```text
//! NAME:SCOPES:sha256:HEX      # SHA-256 of the token, lowercase hex (preferred)
//! NAME:SCOPES:TOKEN           # the token itself (hashed on load, never kept)
//! ```
//!
//! or a JSON object `{"name": "robot-7", "scopes": ["read"], "sha256": "…"}`
//! (or `"token": "…"` instead of `"sha256"`). `SCOPES` is a comma-separated
//! list of `read`, `write`, `admin`. Blank lines and `#` comments are skipped.
//!
//! Scopes are ordered: `admin` includes `write`, which includes `read`.
//!
//! | scope | RPCs |
//! |-------|------|
//! | read  | GetSkill, ListSkills, Reproduce, Track, ListSkillRevisions, ListDemonstrations |
//! | write | CreateSkill, UploadDemonstrations, TrainSkill, RollbackSkill, DeleteDemonstrations |
//! | admin | DeleteSkill (destroys every revision), SetSkillAlias (moves what robots following `@production` run) and any method not listed |
//!
//! `grpc.health.v1.Health` and server reflection stay open. A request without
//! a valid `authorization: Bearer TOKEN` header fails with UNAUTHENTICATED; a
//! valid token without the scope fails with permission denied (code 7). Only SHA-256
//! hashes are kept in memory and they are compared in constant time.
use std::path::Path;
use std::sync::Arc;
use std::task::{Context, Poll};

use sha2::{Digest, Sha256};

/// A permission level. `Admin > Write > Read`; a higher scope includes the lower.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Scope {
    /// Read skills and reproduce.
    Read,
    /// Create, upload, remove demonstrations, train, roll back.
    Write,
    /// Delete skills, move aliases; everything.
    Admin,
}

impl Scope {
    /// Parses `read`, `write` or `admin`.
    pub fn parse(s: &str) -> Option<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "read" => Some(Self::Read),
            "write" => Some(Self::Write),
            "admin" => Some(Self::Admin),
            _ => None,
        }
    }

    /// Lower-case name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Read => "read",
            Self::Write => "write",
            Self::Admin => "admin",
        }
    }
}

/// The scope a gRPC method path needs; `None` = open (health, reflection).
pub fn required_scope(path: &str) -> Option<Scope> {
    if path.starts_with("/grpc.health.v1.Health/")
        || path.starts_with("/grpc.reflection.v1.ServerReflection/")
        || path.starts_with("/grpc.reflection.v1alpha.ServerReflection/")
    {
        return None;
    }
    let method = path.strip_prefix("/lfd.v1.SkillService/").unwrap_or("");
    Some(match method {
        "GetSkill" | "ListSkills" | "Reproduce" | "Track" | "ListSkillRevisions"
        | "ListDemonstrations" => Scope::Read,
        // Removing demonstrations makes a new revision; the old ones keep them.
        "CreateSkill"
        | "UploadDemonstrations"
        | "TrainSkill"
        | "RollbackSkill"
        | "DeleteDemonstrations" => Scope::Write,
        // DeleteSkill, SetSkillAlias, and anything unknown: fail closed.
        _ => Scope::Admin,
    })
}

/// Errors of loading the token configuration.
#[derive(Debug, thiserror::Error)]
#[error("{source_name}: {message}")]
pub struct AuthConfigError {
    source_name: String,
    message: String,
}

#[derive(Clone)]
struct TokenEntry {
    name: String,
    scope: Scope,
    sha256: [u8; 32],
}

/// The configured tokens (only their SHA-256 hashes).
#[derive(Clone, Default)]
pub struct AuthConfig {
    tokens: Vec<TokenEntry>,
}

impl std::fmt::Debug for AuthConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let names: Vec<String> = self
            .tokens
            .iter()
            .map(|t| format!("{}({})", t.name, t.scope.as_str()))
            .collect();
        f.debug_struct("AuthConfig")
            .field("tokens", &names)
            .finish()
    }
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct JsonEntry {
    name: String,
    scopes: Vec<String>,
    #[serde(default)]
    sha256: Option<String>,
    #[serde(default)]
    token: Option<String>,
}

/// SHA-256 of a token, lowercase hex (what to put in a token file).
pub fn token_sha256_hex(token: &str) -> String {
    Sha256::digest(token.as_bytes())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

fn parse_hex32(s: &str) -> Option<[u8; 32]> {
    let s = s.trim();
    if s.len() != 64 {
        return None;
    }
    let mut out = [0u8; 32];
    for (i, o) in out.iter_mut().enumerate() {
        *o = u8::from_str_radix(s.get(2 * i..2 * i + 2)?, 16).ok()?;
    }
    Some(out)
}

fn digest(token: &str) -> [u8; 32] {
    Sha256::digest(token.as_bytes()).into()
}

/// Constant-time equality of two digests.
fn ct_eq(a: &[u8; 32], b: &[u8; 32]) -> bool {
    let mut diff = 0u8;
    for i in 0..32 {
        diff |= a[i] ^ b[i];
    }
    std::hint::black_box(diff) == 0
}

impl AuthConfig {
    /// Parses entries (see the module docs). `source_name` names the file or
    /// variable in error messages.
    pub fn parse(
        text: &str,
        source_name: &str,
        allow_semicolons: bool,
    ) -> Result<Self, AuthConfigError> {
        let err = |line: usize, m: String| AuthConfigError {
            source_name: source_name.to_string(),
            message: format!("entry {line}: {m}"),
        };
        let mut tokens = Vec::new();
        let entries: Vec<&str> = if allow_semicolons {
            text.split(['\n', ';']).collect()
        } else {
            text.lines().collect()
        };
        for (i, raw) in entries.iter().enumerate() {
            let n = i + 1;
            let line = raw.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let (name, scopes, secret): (String, Vec<String>, Result<[u8; 32], String>) = if line
                .starts_with('{')
            {
                let j: JsonEntry = serde_json::from_str(line)
                    .map_err(|e| err(n, format!("not a valid JSON token entry ({e}); expected {{\"name\", \"scopes\", \"sha256\" or \"token\"}}")))?;
                let secret = match (j.sha256, j.token) {
                    (Some(h), None) => {
                        parse_hex32(&h).ok_or_else(|| "sha256 must be 64 hex digits".to_string())
                    }
                    (None, Some(t)) if !t.is_empty() => Ok(digest(&t)),
                    _ => Err("give exactly one of \"sha256\" and \"token\"".to_string()),
                };
                (j.name, j.scopes, secret)
            } else {
                let mut parts = line.splitn(3, ':');
                let (Some(name), Some(scopes), Some(secret)) =
                    (parts.next(), parts.next(), parts.next())
                else {
                    return Err(err(
                        n,
                        "expected NAME:SCOPES:sha256:HEX or NAME:SCOPES:TOKEN".into(),
                    ));
                };
                let secret = match secret.strip_prefix("sha256:") {
                    Some(h) => parse_hex32(h)
                        .ok_or_else(|| "sha256: must be followed by 64 hex digits".to_string()),
                    None if !secret.is_empty() => Ok(digest(secret)),
                    None => Err("empty token".to_string()),
                };
                (
                    name.trim().to_string(),
                    scopes.split(',').map(str::to_string).collect(),
                    secret,
                )
            };
            let sha256 = secret.map_err(|m| err(n, format!("token of {name:?}: {m}")))?;
            if name.is_empty() {
                return Err(err(n, "empty name".into()));
            }
            let mut scope = None;
            for s in &scopes {
                let p = Scope::parse(s).ok_or_else(|| {
                    err(
                        n,
                        format!("unknown scope {s:?} of {name:?}; use read, write or admin"),
                    )
                })?;
                scope = scope.max(Some(p));
            }
            let scope = scope.ok_or_else(|| err(n, format!("{name:?} has no scopes")))?;
            tokens.push(TokenEntry {
                name,
                scope,
                sha256,
            });
        }
        Ok(Self { tokens })
    }

    /// Reads a token file.
    pub fn from_file(path: &Path) -> Result<Self, AuthConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| AuthConfigError {
            source_name: path.display().to_string(),
            message: format!("cannot read the token file: {e}"),
        })?;
        Self::parse(&text, &path.display().to_string(), false)
    }

    /// The tokens of `--auth-tokens FILE` and of the `LFD_AUTH_TOKENS` value,
    /// together; `None` when neither is given (authentication off).
    pub fn load(
        file: Option<&Path>,
        env_value: Option<&str>,
    ) -> Result<Option<Self>, AuthConfigError> {
        if file.is_none() && env_value.is_none_or(|v| v.trim().is_empty()) {
            return Ok(None);
        }
        let mut all = Self::default();
        if let Some(f) = file {
            all.tokens.extend(Self::from_file(f)?.tokens);
        }
        if let Some(v) = env_value {
            all.tokens
                .extend(Self::parse(v, "LFD_AUTH_TOKENS", true)?.tokens);
        }
        if all.tokens.is_empty() {
            return Err(AuthConfigError {
                source_name: file
                    .map(|f| f.display().to_string())
                    .unwrap_or_else(|| "LFD_AUTH_TOKENS".into()),
                message: "no tokens configured; every request would be refused".into(),
            });
        }
        Ok(Some(all))
    }

    /// Number of configured tokens.
    pub fn len(&self) -> usize {
        self.tokens.len()
    }

    /// Whether no token is configured.
    pub fn is_empty(&self) -> bool {
        self.tokens.is_empty()
    }

    /// Checks one request: its method path and `authorization` header value.
    /// Returns the caller's name when allowed.
    #[allow(clippy::result_large_err)]
    pub fn authorize(
        &self,
        path: &str,
        authorization: Option<&str>,
    ) -> Result<Option<String>, tonic::Status> {
        let Some(need) = required_scope(path) else {
            return Ok(None);
        };
        let Some(header) = authorization else {
            return Err(tonic::Status::unauthenticated(
                "this server requires a bearer token: send the metadata `authorization: Bearer TOKEN`",
            ));
        };
        let token = header
            .strip_prefix("Bearer ")
            .or_else(|| header.strip_prefix("bearer "))
            .map(str::trim)
            .filter(|t| !t.is_empty())
            .ok_or_else(|| {
                tonic::Status::unauthenticated(
                    "malformed authorization metadata; expected `Bearer TOKEN`",
                )
            })?;
        let presented = digest(token);
        // Look at every entry (no early exit) so timing does not reveal which matched.
        let mut found: Option<&TokenEntry> = None;
        for t in &self.tokens {
            if ct_eq(&t.sha256, &presented) && found.is_none() {
                found = Some(t);
            }
        }
        let Some(entry) = found else {
            return Err(tonic::Status::unauthenticated("invalid bearer token"));
        };
        if entry.scope < need {
            return Err(tonic::Status::permission_denied(format!(
                "token {:?} has scope {}; {} needs scope {}",
                entry.name,
                entry.scope.as_str(),
                path.rsplit('/').next().unwrap_or(path),
                need.as_str()
            )));
        }
        Ok(Some(entry.name.clone()))
    }
}

/// The name of the authenticated caller, put into the request extensions.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Principal(pub String);

/// Tower layer applying [`AuthConfig::authorize`] to every request; a no-op
/// when built with `None`.
#[derive(Debug, Clone, Default)]
pub struct AuthLayer {
    config: Option<Arc<AuthConfig>>,
}

impl AuthLayer {
    /// A layer checking `config` (None = authentication off).
    pub fn new(config: Option<Arc<AuthConfig>>) -> Self {
        Self { config }
    }
}

impl<S> tower::Layer<S> for AuthLayer {
    type Service = AuthService<S>;
    fn layer(&self, inner: S) -> Self::Service {
        AuthService {
            inner,
            config: self.config.clone(),
        }
    }
}

/// The service of [`AuthLayer`].
#[derive(Debug, Clone)]
pub struct AuthService<S> {
    inner: S,
    config: Option<Arc<AuthConfig>>,
}

impl<S, B, R> tower::Service<http::Request<B>> for AuthService<S>
where
    S: tower::Service<http::Request<B>, Response = http::Response<R>>,
    R: Default,
{
    type Response = S::Response;
    type Error = S::Error;
    type Future =
        futures::future::Either<S::Future, futures::future::Ready<Result<S::Response, S::Error>>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, mut req: http::Request<B>) -> Self::Future {
        if let Some(config) = &self.config {
            let header = req
                .headers()
                .get(http::header::AUTHORIZATION)
                .and_then(|v| v.to_str().ok());
            match config.authorize(req.uri().path(), header) {
                Ok(Some(name)) => {
                    req.extensions_mut().insert(Principal(name));
                }
                Ok(None) => {}
                Err(status) => {
                    tracing::info!(path = req.uri().path(), code = ?status.code(), "request refused");
                    return futures::future::Either::Right(futures::future::ready(Ok(
                        status.into_http()
                    )));
                }
            }
        }
        futures::future::Either::Left(self.inner.call(req))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ALL: &[(&str, Scope)] = &[
        ("GetSkill", Scope::Read),
        ("ListSkills", Scope::Read),
        ("Reproduce", Scope::Read),
        ("Track", Scope::Read),
        ("ListSkillRevisions", Scope::Read),
        ("ListDemonstrations", Scope::Read),
        ("CreateSkill", Scope::Write),
        ("DeleteDemonstrations", Scope::Write),
        ("UploadDemonstrations", Scope::Write),
        ("TrainSkill", Scope::Write),
        ("RollbackSkill", Scope::Write),
        ("DeleteSkill", Scope::Admin),
        ("SetSkillAlias", Scope::Admin),
    ];

    fn config() -> AuthConfig {
        let text = format!(
            "# comment\nreader:read:sha256:{}\nwriter:write:wtok\n{{\"name\":\"root\",\"scopes\":[\"admin\"],\"token\":\"atok\"}}\n",
            token_sha256_hex("rtok")
        );
        AuthConfig::parse(&text, "test", false).unwrap()
    }

    #[test]
    fn every_rpc_needs_its_scope_and_health_is_open() {
        let c = config();
        for (m, need) in ALL {
            let path = format!("/lfd.v1.SkillService/{m}");
            assert_eq!(required_scope(&path), Some(*need), "{m}");
            for (tok, have) in [
                ("rtok", Scope::Read),
                ("wtok", Scope::Write),
                ("atok", Scope::Admin),
            ] {
                let r = c.authorize(&path, Some(&format!("Bearer {tok}")));
                if have >= *need {
                    assert!(r.is_ok(), "{m} with {tok}");
                } else {
                    assert_eq!(
                        r.unwrap_err().code(),
                        tonic::Code::PermissionDenied,
                        "{m} with {tok}"
                    );
                }
            }
            assert_eq!(
                c.authorize(&path, None).unwrap_err().code(),
                tonic::Code::Unauthenticated
            );
            assert_eq!(
                c.authorize(&path, Some("Bearer nope")).unwrap_err().code(),
                tonic::Code::Unauthenticated
            );
            assert_eq!(
                c.authorize(&path, Some("Basic abc")).unwrap_err().code(),
                tonic::Code::Unauthenticated
            );
        }
        assert!(c.authorize("/grpc.health.v1.Health/Check", None).is_ok());
        assert!(
            c.authorize(
                "/grpc.reflection.v1.ServerReflection/ServerReflectionInfo",
                None
            )
            .is_ok()
        );
        assert_eq!(
            required_scope("/lfd.v1.SkillService/Future"),
            Some(Scope::Admin)
        );
    }

    #[test]
    fn malformed_entries_are_named() {
        for bad in [
            "x:read",
            "x:root:t",
            "x:read:sha256:12",
            ":read:t",
            "{\"name\":\"x\",\"scopes\":[]}",
        ] {
            let e = AuthConfig::parse(bad, "tokens.txt", false)
                .unwrap_err()
                .to_string();
            assert!(e.starts_with("tokens.txt: entry 1"), "{bad}: {e}");
        }
        let env = AuthConfig::parse("a:read:t1;b:write:t2", "LFD_AUTH_TOKENS", true).unwrap();
        assert_eq!(env.len(), 2);
        assert!(AuthConfig::load(None, None).unwrap().is_none());
        assert!(AuthConfig::load(None, Some("# nothing")).is_err());
    }

    #[test]
    fn debug_output_shows_no_secrets() {
        let s = format!("{:?}", config());
        assert!(
            !s.contains(&token_sha256_hex("rtok")) && !s.contains("wtok"),
            "{s}"
        );
    }
}
