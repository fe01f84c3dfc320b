//! The page and its assets, embedded in the binary.
use http::header;
use http_body_util::Full;
use hyper::body::Bytes;

const INDEX_HTML: &str = include_str!("assets/index.html");
const APP_JS: &str = include_str!("assets/app.js");
const APP_CSS: &str = include_str!("assets/app.css");

/// Only this origin's scripts, styles and API; no framing.
const CSP: &str = "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; connect-src 'self'; form-action 'none'; frame-ancestors 'none'; base-uri 'none'";

/// The canonical path of an asset at `path`, if there is one.
pub fn by_path(path: &str) -> Option<&'static str> {
    match path {
        "/" | "/index.html" => Some("/"),
        "/app.js" => Some("/app.js"),
        "/app.css" => Some("/app.css"),
        "/favicon.ico" => Some("/favicon.ico"),
        _ => None,
    }
}

/// The answer for an asset (see [`by_path`]).
#[allow(
    clippy::expect_used,
    reason = "a response built from constant, valid header names and values cannot fail"
)]
pub fn response(path: &str, head: bool) -> http::Response<Full<Bytes>> {
    let (ctype, body): (&str, &'static str) = match path {
        "/" => ("text/html; charset=utf-8", INDEX_HTML),
        "/app.js" => ("text/javascript; charset=utf-8", APP_JS),
        "/app.css" => ("text/css; charset=utf-8", APP_CSS),
        _ => {
            return http::Response::builder()
                .status(http::StatusCode::NO_CONTENT)
                .body(Full::new(Bytes::new()))
                .expect("valid response");
        }
    };
    http::Response::builder()
        .header(header::CONTENT_TYPE, ctype)
        .header(header::CONTENT_LENGTH, body.len())
        .header(header::CACHE_CONTROL, "no-cache")
        .header(header::CONTENT_SECURITY_POLICY, CSP)
        .header("x-content-type-options", "nosniff")
        .header(header::REFERRER_POLICY, "no-referrer")
        .body(Full::new(if head {
            Bytes::new()
        } else {
            Bytes::from_static(body.as_bytes())
        }))
        .expect("valid response")
}
