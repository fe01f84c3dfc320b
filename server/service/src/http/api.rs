//! Routing, authorisation and the JSON documents of the inspector's API.
//!
//! | route | stands for (scope) |
//! |---|---|
//! | `GET /api/skills?filter=&page_size=&page_token=` | ListSkills (read) |
//! | `POST /api/skills` | CreateSkill (write) |
//! | `GET /api/skills/{name}?revision=` | GetSkill (read) |
//! | `DELETE /api/skills/{name}?etag=` | DeleteSkill (admin) |
//! | `GET /api/skills/{name}/revisions?page_size=&page_token=` | ListSkillRevisions (read) |
//! | `POST /api/skills/{name}/reproduce` | Reproduce (read) |
//! | `PUT /api/skills/{name}/aliases/{alias}` | SetSkillAlias (admin) |
//! | `GET /api/session` | the caller's token name and scope (any valid token) |
//!
//! `{name}` is a skill id, optionally `id@alias`.
use std::sync::Arc;

use http::{Method, StatusCode, header};
use http_body_util::{BodyExt, Full, Limited};
use hyper::body::Bytes;
use lfd_plan::{Method as PlanMethod, ReproduceParams, Waypoint};
use lfd_store::SkillSummary;
use serde::Deserialize;
use serde_json::{Value, json};

use super::assets;
use crate::auth::AuthConfig;
use crate::engine::{self, Engine, NewSkill, ReproduceRequest, SkillState};
use crate::{EngineError, grpc, names};

type Resp = http::Response<Full<Bytes>>;

/// An API failure: the gRPC code it corresponds to, and a message a person
/// can act on.
#[derive(Debug, Clone, PartialEq)]
pub struct ApiError {
    /// The gRPC status code.
    pub code: tonic::Code,
    /// What is wrong and what to change.
    pub message: String,
}

impl ApiError {
    fn new(code: tonic::Code, message: impl Into<String>) -> Self {
        Self {
            code,
            message: message.into(),
        }
    }
    fn invalid(message: impl Into<String>) -> Self {
        Self::new(tonic::Code::InvalidArgument, message)
    }
}

impl From<EngineError> for ApiError {
    fn from(e: EngineError) -> Self {
        ApiError::from(grpc::status_of(e))
    }
}

impl From<tonic::Status> for ApiError {
    fn from(s: tonic::Status) -> Self {
        Self::new(s.code(), s.message())
    }
}

/// The HTTP status of a gRPC code (the mapping of Google's API design guide).
pub fn http_status(code: tonic::Code) -> StatusCode {
    use tonic::Code as C;
    match code {
        C::Ok => StatusCode::OK,
        C::Cancelled => StatusCode::from_u16(499).unwrap_or(StatusCode::BAD_REQUEST),
        C::Unknown | C::Internal | C::DataLoss => StatusCode::INTERNAL_SERVER_ERROR,
        C::InvalidArgument | C::FailedPrecondition | C::OutOfRange => StatusCode::BAD_REQUEST,
        C::DeadlineExceeded => StatusCode::GATEWAY_TIMEOUT,
        C::NotFound => StatusCode::NOT_FOUND,
        C::AlreadyExists | C::Aborted => StatusCode::CONFLICT,
        C::PermissionDenied => StatusCode::FORBIDDEN,
        C::ResourceExhausted => StatusCode::TOO_MANY_REQUESTS,
        C::Unimplemented => StatusCode::NOT_IMPLEMENTED,
        C::Unavailable => StatusCode::SERVICE_UNAVAILABLE,
        C::Unauthenticated => StatusCode::UNAUTHORIZED,
    }
}

/// The upper-case name of a gRPC code, as the metrics label it.
pub use crate::metrics::code_name;

/// A parsed request target.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Route {
    /// The page or one of its assets.
    Asset(&'static str),
    /// `GET /api/session`.
    Session,
    /// `GET /api/skills`.
    List,
    /// `POST /api/skills`.
    Create,
    /// `GET /api/skills/{name}`.
    Get(String),
    /// `DELETE /api/skills/{name}`.
    Delete(String),
    /// `GET /api/skills/{name}/revisions`.
    Revisions(String),
    /// `POST /api/skills/{name}/reproduce`.
    Reproduce(String),
    /// `PUT /api/skills/{name}/aliases/{alias}`.
    SetAlias(String, String),
}

impl Route {
    /// The gRPC method whose scope this route needs (`None`: open).
    pub fn grpc_method(&self) -> Option<&'static str> {
        Some(match self {
            Self::Asset(_) => return None,
            // Any valid token may ask who it is: checked as the least scope.
            Self::Session | Self::Get(_) => "GetSkill",
            Self::List => "ListSkills",
            Self::Create => "CreateSkill",
            Self::Delete(_) => "DeleteSkill",
            Self::Revisions(_) => "ListSkillRevisions",
            Self::Reproduce(_) => "Reproduce",
            Self::SetAlias(..) => "SetSkillAlias",
        })
    }
}

/// Decodes `%XX` escapes (and `+` as a space when `plus` is set).
fn percent_decode(s: &str, plus: bool) -> Result<String, ApiError> {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        match b[i] {
            b'%' => {
                let hex = s
                    .get(i + 1..i + 3)
                    .and_then(|h| u8::from_str_radix(h, 16).ok())
                    .ok_or_else(|| ApiError::invalid(format!("bad percent escape in {s:?}")))?;
                out.push(hex);
                i += 3;
            }
            b'+' if plus => {
                out.push(b' ');
                i += 1;
            }
            c => {
                out.push(c);
                i += 1;
            }
        }
    }
    String::from_utf8(out).map_err(|_| ApiError::invalid(format!("{s:?} is not UTF-8")))
}

/// The query string as (key, value) pairs, decoded.
fn query_pairs(q: Option<&str>) -> Result<Vec<(String, String)>, ApiError> {
    let mut out = vec![];
    for part in q.unwrap_or("").split('&').filter(|p| !p.is_empty()) {
        let (k, v) = part.split_once('=').unwrap_or((part, ""));
        out.push((percent_decode(k, true)?, percent_decode(v, true)?));
    }
    Ok(out)
}

/// Query parameters, each allowed key at most once; unknown keys are an error.
struct Query(Vec<(String, String)>);

impl Query {
    fn parse(q: Option<&str>, allowed: &[&str]) -> Result<Self, ApiError> {
        let pairs = query_pairs(q)?;
        for (i, (k, _)) in pairs.iter().enumerate() {
            if !allowed.contains(&k.as_str()) {
                return Err(ApiError::invalid(if allowed.is_empty() {
                    format!("unknown query parameter {k:?}; this route takes none")
                } else {
                    format!("unknown query parameter {k:?}; use {}", allowed.join(", "))
                }));
            }
            if pairs[..i].iter().any(|(k2, _)| k2 == k) {
                return Err(ApiError::invalid(format!(
                    "query parameter {k:?} given twice"
                )));
            }
        }
        Ok(Self(pairs))
    }
    fn get(&self, key: &str) -> Option<&str> {
        self.0
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }
    fn u64(&self, key: &str, default: u64, max: u64) -> Result<u64, ApiError> {
        match self.get(key) {
            None | Some("") => Ok(default),
            Some(v) => v.parse::<u64>().ok().filter(|n| *n <= max).ok_or_else(|| {
                ApiError::invalid(format!("{key} must be a whole number 0..={max}, got {v:?}"))
            }),
        }
    }
}

/// Parses method and path; `Err` is the HTTP answer (404 or 405).
pub fn route(method: &Method, path: &str) -> Result<Route, (StatusCode, String, &'static str)> {
    let not_allowed = |allow: &'static str| {
        Err((
            StatusCode::METHOD_NOT_ALLOWED,
            format!("{method} is not allowed on {path}; use {allow}"),
            allow,
        ))
    };
    let is_get = method == Method::GET || method == Method::HEAD;
    if let Some(asset) = assets::by_path(path) {
        return if is_get {
            Ok(Route::Asset(asset))
        } else {
            not_allowed("GET")
        };
    }
    let segs: Vec<&str> = match path.strip_prefix("/api/") {
        Some(rest) => rest.split('/').collect(),
        None => {
            return Err((
                StatusCode::NOT_FOUND,
                format!("nothing at {path}; the inspector is at / and its API under /api/"),
                "",
            ));
        }
    };
    let decode = |s: &str| percent_decode(s, false).unwrap_or_else(|_| s.to_string());
    match segs.as_slice() {
        ["session"] if is_get => Ok(Route::Session),
        ["session"] => not_allowed("GET"),
        ["skills"] if is_get => Ok(Route::List),
        ["skills"] if method == Method::POST => Ok(Route::Create),
        ["skills"] => not_allowed("GET, POST"),
        ["skills", name] if !name.is_empty() => {
            if is_get {
                Ok(Route::Get(decode(name)))
            } else if method == Method::DELETE {
                Ok(Route::Delete(decode(name)))
            } else {
                not_allowed("GET, DELETE")
            }
        }
        ["skills", name, "revisions"] if !name.is_empty() => {
            if is_get {
                Ok(Route::Revisions(decode(name)))
            } else {
                not_allowed("GET")
            }
        }
        ["skills", name, "reproduce"] if !name.is_empty() => {
            if method == Method::POST {
                Ok(Route::Reproduce(decode(name)))
            } else {
                not_allowed("POST")
            }
        }
        ["skills", name, "aliases", alias] if !name.is_empty() && !alias.is_empty() => {
            if method == Method::PUT {
                Ok(Route::SetAlias(decode(name), decode(alias)))
            } else {
                not_allowed("PUT")
            }
        }
        _ => Err((
            StatusCode::NOT_FOUND,
            format!("no API route {path}; see the inspector documentation for the routes"),
            "",
        )),
    }
}

#[allow(
    clippy::expect_used,
    reason = "a response built from constant, valid header names and values cannot fail"
)]
fn json_response(status: StatusCode, v: &Value) -> Resp {
    http::Response::builder()
        .status(status)
        .header(header::CONTENT_TYPE, "application/json")
        .header(header::CACHE_CONTROL, "no-store")
        .header("x-content-type-options", "nosniff")
        .body(Full::new(Bytes::from(v.to_string())))
        .expect("valid response")
}

fn error_response(e: &ApiError) -> Resp {
    let status = http_status(e.code);
    let mut r = json_response(
        status,
        &json!({"error": {
            "code": code_name(e.code),
            "http_status": status.as_u16(),
            "message": e.message,
        }}),
    );
    if e.code == tonic::Code::Unauthenticated {
        r.headers_mut().insert(
            header::WWW_AUTHENTICATE,
            http::HeaderValue::from_static("Bearer"),
        );
    }
    r
}

/// The inspector's request handler: the page, its assets and the JSON API.
pub struct App {
    engine: Engine,
    auth: Option<Arc<AuthConfig>>,
}

impl App {
    /// Handlers over `engine`, checking `auth` (None = authentication off).
    pub fn new(engine: Engine, auth: Option<Arc<AuthConfig>>) -> Self {
        Self { engine, auth }
    }

    /// Answers one request.
    pub async fn handle<B>(&self, req: http::Request<B>) -> Resp
    where
        B: hyper::body::Body<Data = Bytes> + Send,
        B::Error: Into<Box<dyn std::error::Error + Send + Sync>>,
    {
        let (parts, body) = req.into_parts();
        let route = match route(&parts.method, parts.uri.path()) {
            Ok(r) => r,
            Err((status, message, allow)) => {
                let code = if status == StatusCode::NOT_FOUND {
                    tonic::Code::NotFound
                } else {
                    tonic::Code::Unimplemented
                };
                let mut r = error_response(&ApiError::new(code, message));
                *r.status_mut() = status;
                if !allow.is_empty() {
                    r.headers_mut()
                        .insert(header::ALLOW, http::HeaderValue::from_static(allow));
                }
                return r;
            }
        };
        if let Route::Asset(path) = route {
            return assets::response(path, parts.method == Method::HEAD);
        }
        let principal = match self.authorize(&route, &parts.headers) {
            Ok(p) => p,
            Err(e) => {
                tracing::info!(path = parts.uri.path(), code = ?e.code, "inspector request refused");
                return error_response(&e);
            }
        };
        let body = match self.read_body(&parts.method, body).await {
            Ok(b) => b,
            Err(e) => return error_response(&e),
        };
        let query = parts.uri.query();
        match self.dispatch(route, query, &body, principal.as_ref()).await {
            Ok((status, v)) => json_response(status, &v),
            Err(e) => error_response(&e),
        }
    }

    /// The caller's token name (None when authentication is off).
    fn authorize(
        &self,
        route: &Route,
        headers: &http::HeaderMap,
    ) -> Result<Option<(String, &'static str)>, ApiError> {
        let (Some(config), Some(method)) = (&self.auth, route.grpc_method()) else {
            return Ok(None);
        };
        let header = headers
            .get(header::AUTHORIZATION)
            .and_then(|v| v.to_str().ok());
        let path = format!("/lfd.v1.SkillService/{method}");
        let name = config.authorize(&path, header)?.unwrap_or_default();
        // The highest scope this token has, for the page to show.
        let scope = if config
            .authorize("/lfd.v1.SkillService/DeleteSkill", header)
            .is_ok()
        {
            "admin"
        } else if config
            .authorize("/lfd.v1.SkillService/CreateSkill", header)
            .is_ok()
        {
            "write"
        } else {
            "read"
        };
        Ok(Some((name, scope)))
    }

    async fn read_body<B>(&self, method: &Method, body: B) -> Result<Bytes, ApiError>
    where
        B: hyper::body::Body<Data = Bytes> + Send,
        B::Error: Into<Box<dyn std::error::Error + Send + Sync>>,
    {
        if method == Method::GET || method == Method::HEAD || method == Method::DELETE {
            return Ok(Bytes::new());
        }
        let max = self.engine.limits().max_message_bytes;
        match Limited::new(body, max).collect().await {
            Ok(c) => Ok(c.to_bytes()),
            Err(e) if e.is::<http_body_util::LengthLimitError>() => Err(ApiError::new(
                tonic::Code::ResourceExhausted,
                format!(
                    "the request body is larger than the server's max_message_bytes ({max} bytes)"
                ),
            )),
            Err(e) => Err(ApiError::invalid(format!(
                "could not read the request body: {e}"
            ))),
        }
    }

    async fn dispatch(
        &self,
        route: Route,
        query: Option<&str>,
        body: &[u8],
        principal: Option<&(String, &'static str)>,
    ) -> Result<(StatusCode, Value), ApiError> {
        let ok = |v: Value| Ok((StatusCode::OK, v));
        match route {
            Route::Asset(_) => unreachable!("assets are answered before"),
            Route::Session => {
                Query::parse(query, &[])?;
                ok(match principal {
                    Some((name, scope)) => {
                        json!({"authentication": true, "token": name, "scope": scope})
                    }
                    None => json!({"authentication": false, "token": null, "scope": "admin"}),
                })
            }
            Route::List => ok(self.list(query).await?),
            Route::Create => {
                Query::parse(query, &[])?;
                let b: CreateBody = parse_body(body)?;
                let rec = self
                    .engine
                    .create_skill(NewSkill {
                        id: b.id,
                        description: b.description,
                        dimension: b.dimension,
                        robot: None,
                    })
                    .await?;
                log_write("create", &rec.id, principal);
                Ok((StatusCode::CREATED, summary(&rec.summary())))
            }
            Route::Get(name) => {
                let q = Query::parse(query, &["revision"])?;
                let revision = q.u64("revision", 0, u64::MAX)?;
                ok(self.get(&name, revision).await?)
            }
            Route::Delete(name) => {
                let q = Query::parse(query, &["etag"])?;
                self.engine.delete_skill(&name, q.get("etag")).await?;
                log_write("delete", &name, principal);
                ok(json!({"deleted": names::skill_name(&name)}))
            }
            Route::Revisions(name) => {
                let q = Query::parse(query, &["page_size", "page_token"])?;
                let size = q.u64("page_size", 0, u64::MAX)?;
                let page = self
                    .engine
                    .list_revisions(&name, size.min(1000) as usize, q.get("page_token"))
                    .await?;
                ok(json!({
                    "revisions": page.items.iter().map(summary).collect::<Vec<_>>(),
                    "next_page_token": page.next_page_token.unwrap_or_default(),
                }))
            }
            Route::Reproduce(name) => {
                Query::parse(query, &[])?;
                ok(self.reproduce(&name, body).await?)
            }
            Route::SetAlias(name, alias) => {
                Query::parse(query, &[])?;
                let b: AliasBody = parse_body(body)?;
                let rec = self
                    .engine
                    .set_alias(&name, &alias, b.revision, b.etag.as_deref())
                    .await?;
                log_write("set alias", &rec.id, principal);
                ok(summary(&rec.summary()))
            }
        }
    }

    /// One page of skills whose id or description contains `filter`
    /// (case-insensitive). Store pages are scanned until `page_size` matches
    /// are found, the store ends, or 20 store pages were read; a page may
    /// then hold fewer matches than asked for and `next_page_token` goes on
    /// from there.
    async fn list(&self, query: Option<&str>) -> Result<Value, ApiError> {
        let q = Query::parse(query, &["filter", "page_size", "page_token"])?;
        let size = match q.u64("page_size", 50, 1000)? {
            0 => 50,
            n => n as usize,
        };
        let filter = q.get("filter").unwrap_or("").trim().to_lowercase();
        let mut token = q.get("page_token").map(str::to_string);
        let mut found: Vec<SkillSummary> = vec![];
        for _ in 0..20 {
            let page = self
                .engine
                .list_skills(size - found.len(), token.as_deref())
                .await?;
            found.extend(page.items.into_iter().filter(|r| {
                filter.is_empty()
                    || r.id.to_lowercase().contains(&filter)
                    || r.description.to_lowercase().contains(&filter)
            }));
            token = page.next_page_token;
            if token.is_none() || found.len() >= size {
                break;
            }
        }
        Ok(json!({
            "skills": found.iter().map(summary).collect::<Vec<_>>(),
            "next_page_token": token.unwrap_or_default(),
        }))
    }

    async fn get(&self, name: &str, revision: u64) -> Result<Value, ApiError> {
        let rec = self.engine.get_skill(name, revision).await?;
        let mut v = summary(&rec.summary());
        v["demonstrations"] = rec
            .demonstrations
            .iter()
            .map(|d| {
                let demo = &d.demo;
                let samples: Vec<Value> = (0..demo.len())
                    .map(|i| {
                        let mut row = vec![demo.times()[i]];
                        row.extend_from_slice(demo.position(i));
                        json!(row)
                    })
                    .collect();
                json!({
                    "id": demo.id(),
                    "joint_space": d.joint_space,
                    "duration": demo.duration(),
                    "samples": samples,
                })
            })
            .collect();
        // The consistency figures of ListDemonstrations, per demonstration:
        // the DTW distance to the aligned mean, its robust score and the
        // outlier flag (absent when the set cannot be assessed).
        let figures = self
            .engine
            .list_demonstrations(&rec.id, rec.revision)
            .await
            .ok()
            .map(|l| l.demonstrations);
        if let (Some(figures), Some(list)) = (figures, v["demonstrations"].as_array_mut()) {
            for (d, f) in list.iter_mut().zip(figures) {
                let a = &f.assessment;
                d["dtw_distance"] = json!(a.dtw_distance);
                d["score"] = json!(a.score);
                d["outlier"] = json!(a.outlier);
            }
        }
        v["model"] = match &rec.model {
            Some(m) => model_json(m, rec.train_seconds),
            None => Value::Null,
        };
        // The reference: the same skill with no obstacles.
        v["reference"] = if rec.model.is_some() {
            let out = self
                .engine
                .reproduce(ReproduceRequest {
                    name: rec.id.clone(),
                    revision: rec.revision,
                    params: ReproduceParams::default(),
                    whole_arm: false,
                    heights: vec![],
                })
                .await?;
            waypoints_json(&out.reproduction.reference)
        } else {
            Value::Null
        };
        Ok(v)
    }

    async fn reproduce(&self, name: &str, body: &[u8]) -> Result<Value, ApiError> {
        let b: ReproduceBody = parse_body(body)?;
        let revision = b.revision.unwrap_or(0);
        let model = self.engine.model(name, revision).await?;
        let obstacles = match &b.obstacles {
            None => vec![],
            Some(list) => lfd_scenario::parse_obstacles(
                "request body",
                &json!({ "obstacles": list }).to_string(),
                model.dim,
            )
            .map_err(|e| ApiError::invalid(e.to_string()))?,
        };
        let d = ReproduceParams::default();
        let method = match b.method.as_deref() {
            None | Some("adaptive") => PlanMethod::Adaptive,
            Some("paper_eq27") => PlanMethod::PaperEq27,
            Some("classic_apf") => PlanMethod::ClassicApf,
            Some("modulation") => PlanMethod::Modulation,
            Some("none") => PlanMethod::None,
            Some(m) => {
                return Err(ApiError::invalid(format!(
                    "unknown method {m:?}; use adaptive, paper_eq27, classic_apf, modulation or none"
                )));
            }
        };
        let steps = match b.steps {
            None | Some(0) => d.steps,
            Some(n) => n,
        };
        let out = self
            .engine
            .reproduce(ReproduceRequest {
                name: name.to_string(),
                revision,
                params: ReproduceParams {
                    start: b.start,
                    goal: b.goal,
                    obstacles,
                    tool_radius: b.tool_radius.unwrap_or(d.tool_radius),
                    margin: b.margin.unwrap_or(d.margin),
                    steps,
                    method,
                    confidence: b.confidence.unwrap_or(d.confidence),
                },
                whole_arm: false,
                heights: vec![],
            })
            .await?;
        let mut v = lfd_scenario::reproduction_json(
            &out.reproduction,
            out.train_seconds,
            out.reproduce_seconds,
        );
        v["revision"] = json!(out.revision);
        Ok(v)
    }
}

fn log_write(what: &str, skill: &str, principal: Option<&(String, &'static str)>) {
    tracing::info!(
        skill,
        token = principal.map(|p| p.0.as_str()).unwrap_or(""),
        "inspector: {what}"
    );
}

fn parse_body<T: for<'de> Deserialize<'de>>(body: &[u8]) -> Result<T, ApiError> {
    if body.is_empty() {
        return Err(ApiError::invalid(
            "this route needs a JSON request body (Content-Type: application/json)",
        ));
    }
    serde_json::from_slice(body).map_err(|e| ApiError::invalid(format!("request body: {e}")))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CreateBody {
    id: String,
    dimension: usize,
    #[serde(default)]
    description: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct AliasBody {
    revision: u64,
    #[serde(default)]
    etag: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ReproduceBody {
    #[serde(default)]
    revision: Option<u64>,
    #[serde(default)]
    start: Option<Vec<f64>>,
    #[serde(default)]
    goal: Option<Vec<f64>>,
    #[serde(default)]
    tool_radius: Option<f64>,
    #[serde(default)]
    margin: Option<f64>,
    #[serde(default)]
    steps: Option<usize>,
    #[serde(default)]
    method: Option<String>,
    #[serde(default)]
    confidence: Option<f64>,
    #[serde(default)]
    obstacles: Option<Value>,
}

fn waypoints_json(w: &[Waypoint]) -> Value {
    w.iter()
        .map(|p| json!({"t": p.t, "position": p.position}))
        .collect()
}

/// What a list shows of a skill revision.
fn summary(r: &SkillSummary) -> Value {
    let state = match engine::state_of(r) {
        SkillState::Empty => "empty",
        SkillState::Untrained => "untrained",
        SkillState::Trained => "trained",
    };
    json!({
        "id": r.id,
        "name": names::skill_name(&r.id),
        "revision": r.revision,
        "etag": r.etag,
        "dimension": r.dimension,
        "description": r.description,
        "state": state,
        "create_time_ms": r.create_time_ms,
        "update_time_ms": r.update_time_ms,
        "demonstration_count": r.demonstrations,
        "sample_count": r.samples,
        "components": r.report.as_ref().map(|m| m.components),
        "aliases": r.aliases,
        "robot": r.robot.is_some(),
    })
}

/// The model: per component its weight, the phase mean and variance, and the
/// spatial mean and covariance (the ellipses of Eq. 22-23 are drawn from these).
fn model_json(m: &lfd_learn::TrainedModel, train_seconds: f64) -> Value {
    let d = m.dim;
    let comps: Vec<Value> = m
        .gmm
        .components()
        .iter()
        .map(|c| {
            let mean: Vec<f64> = (1..=d).map(|i| c.mean[i]).collect();
            let cov: Vec<Vec<f64>> = (1..=d)
                .map(|i| (1..=d).map(|j| c.covariance[(i, j)]).collect())
                .collect();
            json!({
                "weight": c.weight,
                "phase_mean": c.mean[0],
                "phase_variance": c.covariance[(0, 0)],
                "mean": mean,
                "covariance": cov,
            })
        })
        .collect();
    let r = &m.report;
    json!({
        "dimension": d,
        "duration": m.duration,
        "start": m.start,
        "goal": m.goal,
        "components": comps,
        "criterion": r.criterion.as_ref().map(|c| match c {
            lfd_learn::Criterion::Bic => "bic",
            lfd_learn::Criterion::Aic => "aic",
        }),
        "log_likelihood": r.log_likelihood,
        "mean_log_likelihood": r.mean_log_likelihood,
        "iterations": r.iterations,
        "converged": r.converged,
        "samples": r.samples,
        "train_seconds": train_seconds,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn routes_parse_and_refuse_wrong_methods() {
        assert_eq!(route(&Method::GET, "/"), Ok(Route::Asset("/")));
        assert_eq!(route(&Method::GET, "/api/skills"), Ok(Route::List));
        assert_eq!(route(&Method::POST, "/api/skills"), Ok(Route::Create));
        assert_eq!(
            route(&Method::GET, "/api/skills/sweep%40prod"),
            Ok(Route::Get("sweep@prod".into()))
        );
        assert_eq!(
            route(&Method::POST, "/api/skills/a/reproduce"),
            Ok(Route::Reproduce("a".into()))
        );
        assert_eq!(
            route(&Method::PUT, "/api/skills/a/aliases/prod"),
            Ok(Route::SetAlias("a".into(), "prod".into()))
        );
        let (s, _, allow) = route(&Method::GET, "/api/skills/a/reproduce").unwrap_err();
        assert_eq!((s, allow), (StatusCode::METHOD_NOT_ALLOWED, "POST"));
        let (s, _, _) = route(&Method::GET, "/api/nothing").unwrap_err();
        assert_eq!(s, StatusCode::NOT_FOUND);
        let (s, _, _) = route(&Method::POST, "/").unwrap_err();
        assert_eq!(s, StatusCode::METHOD_NOT_ALLOWED);
    }

    #[test]
    fn routes_need_the_scope_of_their_grpc_method() {
        use crate::auth::{Scope, required_scope};
        let scope = |r: Route| {
            r.grpc_method()
                .and_then(|m| required_scope(&format!("/lfd.v1.SkillService/{m}")))
        };
        assert_eq!(scope(Route::Asset("/")), None);
        for r in [
            Route::Session,
            Route::List,
            Route::Get("a".into()),
            Route::Revisions("a".into()),
            Route::Reproduce("a".into()),
        ] {
            assert_eq!(scope(r.clone()), Some(Scope::Read), "{r:?}");
        }
        assert_eq!(scope(Route::Create), Some(Scope::Write));
        assert_eq!(scope(Route::Delete("a".into())), Some(Scope::Admin));
        assert_eq!(
            scope(Route::SetAlias("a".into(), "p".into())),
            Some(Scope::Admin)
        );
    }

    #[test]
    fn queries_are_decoded_and_checked() {
        let q = Query::parse(Some("filter=a+b%2Fc&page_size=3"), &["filter", "page_size"]).unwrap();
        assert_eq!(q.get("filter"), Some("a b/c"));
        assert_eq!(q.u64("page_size", 50, 1000).unwrap(), 3);
        assert!(Query::parse(Some("bogus=1"), &["filter"]).is_err());
        assert!(Query::parse(Some("filter=1&filter=2"), &["filter"]).is_err());
        assert!(Query::parse(Some("filter=%zz"), &["filter"]).is_err());
        let q = Query::parse(Some("page_size=-1"), &["page_size"]).unwrap();
        let e = q.u64("page_size", 50, 1000).unwrap_err();
        assert!(e.message.contains("page_size"), "{}", e.message);
    }

    #[test]
    fn every_code_has_an_http_status() {
        assert_eq!(
            http_status(tonic::Code::PermissionDenied),
            StatusCode::FORBIDDEN
        );
        assert_eq!(
            http_status(tonic::Code::Unauthenticated),
            StatusCode::UNAUTHORIZED
        );
        assert_eq!(http_status(tonic::Code::NotFound), StatusCode::NOT_FOUND);
        assert_eq!(http_status(tonic::Code::Aborted), StatusCode::CONFLICT);
        assert_eq!(
            code_name(tonic::Code::FailedPrecondition),
            "FAILED_PRECONDITION"
        );
    }
}
