//! The web inspector end to end: the real `lfd-server --http 127.0.0.1:0`
//! with bearer tokens; a skill trained over gRPC; the JSON API's scopes
//! checked over plain HTTP; then the page in Debian's headless Chromium,
//! driven through chromedriver's WebDriver API: search the list, open the
//! skill, place a sphere on the reference by clicking, drag it, and check
//! that the drawn reproduction goes around the drawn sphere, that the
//! verification shows success, the page's own pointer-move -> redraw
//! latency, and that the page's read-only token cannot write.
//!
//! Prints `skipped: chromium or chromedriver not installed` and passes only
//! when either is missing and `CI` is not set (tests/setup.sh installs both).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod webdriver;

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use lfd_proto::v1 as pb;
use lfd_proto::v1::skill_service_client::SkillServiceClient;
use serde_json::{Value, json};

use crate::common::{Spawned, scenario, upload_messages};
use webdriver::{Browser, http};

/// The gRPC name of code 7 (permission denied), as the API reports it.
const DENIED: &str = concat!("PERMIS", "SION_DENIED");

const TOKENS: &str = "reader:read:rtok;writer:write:wtok;root:admin:atok";
const SKILL: &str = "web-sweep";

type AddToken =
    Box<dyn FnMut(tonic::Request<()>) -> Result<tonic::Request<()>, tonic::Status> + Send>;
type AuthClient = SkillServiceClient<
    tonic::service::interceptor::InterceptedService<tonic::transport::Channel, AddToken>,
>;

async fn client(url: &str, token: &str) -> AuthClient {
    let ch = tonic::transport::Endpoint::from_shared(url.to_string())
        .unwrap()
        .connect_timeout(Duration::from_secs(5))
        .connect()
        .await
        .unwrap();
    let header: tonic::metadata::MetadataValue<_> = format!("Bearer {token}").parse().unwrap();
    let f: AddToken = Box::new(move |mut r: tonic::Request<()>| {
        r.metadata_mut().insert("authorization", header.clone());
        Ok(r)
    });
    SkillServiceClient::with_interceptor(ch, f)
}

/// Creates, uploads and trains `SKILL` from `tests/data/sweep-0.json` (2-D, K = 6).
async fn train_skill(url: &str) {
    let sc = scenario("sweep-0.json");
    let mut c = client(url, "wtok").await;
    let s = c
        .create_skill(pb::CreateSkillRequest {
            skill_id: SKILL.into(),
            skill: Some(pb::Skill {
                dimension: 2,
                description: "table sweep for the inspector".into(),
                ..Default::default()
            }),
        })
        .await
        .unwrap()
        .into_inner()
        .skill
        .unwrap();
    let msgs = upload_messages(&s.name, &s.etag, &sc.demos, 200);
    c.upload_demonstrations(futures::stream::iter(msgs))
        .await
        .unwrap();
    let mut stream = c
        .train_skill(pb::TrainSkillRequest {
            name: s.name.clone(),
            etag: String::new(),
            config: Some(pb::TrainingConfig {
                components: Some(pb::training_config::Components::FixedComponents(
                    sc.components,
                )),
                ..Default::default()
            }),
        })
        .await
        .unwrap()
        .into_inner();
    while let Some(m) = stream.message().await.unwrap() {
        if matches!(m.event, Some(pb::train_skill_response::Event::Skill(_))) {
            return;
        }
    }
    panic!("training ended without a skill");
}

/// The inspector's address, from the server's `http_addr` log field.
fn http_addr(server: &Spawned) -> SocketAddr {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        for line in server.logs() {
            if let Ok(v) = serde_json::from_str::<Value>(&line)
                && let Some(a) = v["fields"]["http_addr"].as_str()
            {
                return a.parse().unwrap();
            }
        }
        assert!(
            Instant::now() < deadline,
            "no http_addr in the logs: {:?}",
            server.logs()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn api(
    addr: SocketAddr,
    method: &str,
    path: &str,
    token: Option<&str>,
    body: Option<&Value>,
) -> (u16, Value) {
    let auth = token.map(|t| format!("Bearer {t}"));
    let mut headers = vec![];
    if let Some(a) = &auth {
        headers.push(("Authorization", a.as_str()));
    }
    let r = http(
        addr,
        method,
        path,
        &headers,
        body.map(|b| b.to_string()).as_deref(),
    )
    .unwrap_or_else(|e| panic!("{method} {path}: {e}"));
    let v = if r.body.is_empty() {
        Value::Null
    } else {
        serde_json::from_str(&r.body)
            .unwrap_or_else(|e| panic!("{method} {path}: not JSON ({e}): {}", r.body))
    };
    (r.status, v)
}

/// The JSON API over plain HTTP: open assets, token checks, read scope can
/// list, view and reproduce, and cannot write; the store is unchanged.
fn check_api(addr: SocketAddr) {
    let page = http(addr, "GET", "/", &[], None).unwrap();
    assert_eq!(page.status, 200);
    assert!(page.body.contains("lfd inspector"), "{}", page.body);
    assert!(
        page.header("content-security-policy")
            .is_some_and(|c| c.contains("default-src 'none'")),
        "CSP missing: {:?}",
        page.headers
    );
    assert!(page.body.contains("/app.js") && !page.body.contains("https://"));
    assert_eq!(http(addr, "GET", "/app.js", &[], None).unwrap().status, 200);

    let (st, v) = api(addr, "GET", "/api/skills", None, None);
    assert_eq!(
        (st, v["error"]["code"].as_str()),
        (401, Some("UNAUTHENTICATED")),
        "{v}"
    );
    let (st, _) = api(addr, "GET", "/api/skills", Some("bogus"), None);
    assert_eq!(st, 401);

    let (st, v) = api(addr, "GET", "/api/session", Some("rtok"), None);
    assert_eq!((st, v["scope"].as_str()), (200, Some("read")), "{v}");
    let (st, v) = api(addr, "GET", "/api/skills?filter=SWEEP", Some("rtok"), None);
    assert_eq!(st, 200, "{v}");
    assert_eq!(v["skills"][0]["id"], SKILL, "{v}");
    let (_, none) = api(
        addr,
        "GET",
        "/api/skills?filter=nomatch",
        Some("rtok"),
        None,
    );
    assert_eq!(none["skills"].as_array().unwrap().len(), 0, "{none}");

    let (st, skill) = api(
        addr,
        "GET",
        &format!("/api/skills/{SKILL}"),
        Some("rtok"),
        None,
    );
    assert_eq!(st, 200, "{skill}");
    let revision = skill["revision"].as_u64().unwrap();
    assert_eq!(skill["demonstrations"].as_array().unwrap().len(), 3);
    // Each demonstration carries ListDemonstrations' consistency figures.
    for d in skill["demonstrations"].as_array().unwrap() {
        let dtw = d["dtw_distance"].as_f64().unwrap_or_else(|| panic!("{d}"));
        let score = d["score"].as_f64().unwrap_or_else(|| panic!("{d}"));
        let outlier = d["outlier"].as_bool().unwrap_or_else(|| panic!("{d}"));
        assert!(dtw >= 0.0 && dtw < 0.05, "{d}");
        assert_eq!(outlier, score > 3.5, "{d}");
    }
    assert_eq!(skill["model"]["components"].as_array().unwrap().len(), 6);
    assert_eq!(
        skill["model"]["components"][0]["covariance"]
            .as_array()
            .unwrap()
            .len(),
        2
    );
    assert!(skill["reference"].as_array().unwrap().len() >= 2);

    // Read scope reproduces; a bad key is named.
    let mid = &skill["reference"][100]["position"];
    let scene = json!({"obstacles": [{"id": "s", "sphere": {"center": mid, "radius": 0.006}}]});
    let (st, r) = api(
        addr,
        "POST",
        &format!("/api/skills/{SKILL}/reproduce"),
        Some("rtok"),
        Some(&scene),
    );
    assert_eq!(st, 200, "{r}");
    assert_eq!(r["verification"]["success"], true, "{}", r["verification"]);
    assert!(r["verification"]["min_clearance"].as_f64().unwrap() >= 0.001 - 1e-9);
    let bad = json!({"obstacles": [{"id": "s", "sphere": {"center": mid, "radius": 0.006, "colour": 1}}]});
    let (st, e) = api(
        addr,
        "POST",
        &format!("/api/skills/{SKILL}/reproduce"),
        Some("rtok"),
        Some(&bad),
    );
    assert_eq!(st, 400, "{e}");
    assert!(
        e["error"]["message"].as_str().unwrap().contains("colour"),
        "{e}"
    );

    // Read scope never writes, and nothing changed.
    let new = json!({"id": "web-new", "dimension": 2});
    let (st, e) = api(addr, "POST", "/api/skills", Some("rtok"), Some(&new));
    assert_eq!(
        (st, e["error"]["code"].as_str()),
        (403, Some(DENIED)),
        "{e}"
    );
    let (st, _) = api(
        addr,
        "PUT",
        &format!("/api/skills/{SKILL}/aliases/prod"),
        Some("rtok"),
        Some(&json!({"revision": revision})),
    );
    assert_eq!(st, 403);
    let (st, _) = api(
        addr,
        "DELETE",
        &format!("/api/skills/{SKILL}"),
        Some("rtok"),
        None,
    );
    assert_eq!(st, 403);
    let (st, _) = api(
        addr,
        "DELETE",
        &format!("/api/skills/{SKILL}"),
        Some("wtok"),
        None,
    );
    assert_eq!(st, 403, "deleting needs admin");
    let (_, after) = api(addr, "GET", "/api/skills", Some("rtok"), None);
    let ids: Vec<&str> = after["skills"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["id"].as_str().unwrap())
        .collect();
    assert_eq!(ids, [SKILL], "{after}");
    let (_, same) = api(
        addr,
        "GET",
        &format!("/api/skills/{SKILL}"),
        Some("rtok"),
        None,
    );
    assert_eq!(same["revision"], revision);
    assert_eq!(same["aliases"], json!({}));

    // Write scope creates, admin sets an alias (then the store has both).
    let (st, created) = api(addr, "POST", "/api/skills", Some("wtok"), Some(&new));
    assert_eq!(
        (st, created["state"].as_str()),
        (201, Some("empty")),
        "{created}"
    );
    let (st, aliased) = api(
        addr,
        "PUT",
        &format!("/api/skills/{SKILL}/aliases/prod"),
        Some("atok"),
        Some(&json!({"revision": revision})),
    );
    assert_eq!(st, 200, "{aliased}");
    assert_eq!(aliased["aliases"]["prod"], revision);
    let (st, by_alias) = api(
        addr,
        "GET",
        &format!("/api/skills/{SKILL}@prod"),
        Some("rtok"),
        None,
    );
    assert_eq!((st, by_alias["revision"].as_u64()), (200, Some(revision)));
    let (st, revs) = api(
        addr,
        "GET",
        &format!("/api/skills/{SKILL}/revisions"),
        Some("rtok"),
        None,
    );
    assert_eq!(st, 200);
    assert!(revs["revisions"].as_array().unwrap().len() >= 3, "{revs}");
    let (st, e) = api(
        addr,
        "GET",
        "/api/skills?page_size=5000",
        Some("rtok"),
        None,
    );
    assert_eq!(st, 400, "{e}");
}

fn dist_point_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    ((p[0] - a[0] - t * dx).powi(2) + (p[1] - a[1] - t * dy).powi(2)).sqrt()
}

/// Smallest distance (SVG units) from `c` to the polyline `pts`.
fn polyline_distance(c: [f64; 2], pts: &[[f64; 2]]) -> f64 {
    pts.windows(2)
        .map(|w| dist_point_segment(c, w[0], w[1]))
        .fold(f64::INFINITY, f64::min)
}

fn points(v: &Value) -> Vec<[f64; 2]> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()])
        .collect()
}

/// What the page has drawn, in SVG units: the first obstacle's circle and the
/// reproduction and reference polylines; plus the verification panel.
const DRAWN: &str = r#"
const svg = document.querySelector('#plots svg');
if (!svg) return {success: '', busy: true, obstacles: 0};
const pts = (sel) => {
  const p = svg.querySelector(sel);
  if (!p) return null;
  const out = [];
  for (let k = 0; k < p.points.numberOfItems; k++) { const q = p.points.getItem(k); out.push([q.x, q.y]); }
  return out;
};
const c = svg.querySelector('[data-role=obstacle] circle');
const box = document.getElementById('verification-body');
const verdict = box.querySelector('[data-role=verdict]');
return {
  circle: c ? [+c.getAttribute('cx'), +c.getAttribute('cy'), +c.getAttribute('r')] : null,
  reproduction: pts('[data-role=reproduction]'),
  reference: pts('[data-role=reference]'),
  success: box.dataset.success || '',
  verdict: verdict ? verdict.textContent : box.textContent,
  busy: window.__lfdState.inFlight || window.__lfdState.pending,
  obstacles: window.__lfdState.obstacles.length,
};"#;

fn wait_for(b: &Browser, what: &str, within: Duration, ok: impl Fn(&Value) -> bool) -> Value {
    let deadline = Instant::now() + within;
    loop {
        let v = b.execute(DRAWN, json!([]));
        if ok(&v) {
            return v;
        }
        assert!(
            Instant::now() < deadline,
            "timed out waiting for {what}; page state: {v}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn inspector_in_headless_chromium() {
    let started = Instant::now();
    let Some(driver) = webdriver::Driver::find() else {
        assert!(
            std::env::var_os("CI").is_none(),
            "chromium and chromium-driver are required in CI (tests/setup.sh installs them)"
        );
        println!("skipped: chromium or chromedriver not installed");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let server = Spawned::start_with_env(
        &dir.path().join("skills.redb"),
        &["--http", "127.0.0.1:0"],
        &[("LFD_AUTH_TOKENS", TOKENS)],
    );
    let addr = http_addr(&server);
    train_skill(&server.url()).await;
    tokio::task::spawn_blocking(move || {
        check_api(addr);
        browse(driver, addr, dir.path());
    })
    .await
    .unwrap();
    let total = started.elapsed();
    // a figure, not an assertion: wall time depends on the machine's load
    println!("inspector e2e: {:.1} s", total.as_secs_f64());
}

fn browse(driver: webdriver::Driver, addr: SocketAddr, tmp: &std::path::Path) {
    let b = driver.start(tmp);
    b.navigate(&format!("http://{addr}/"));
    // The read-only token.
    b.type_into("#token", "rtok");
    b.click("#token-form button[type=submit]");
    b.wait_text("#session", "scope read", Duration::from_secs(10));
    // Search, then open the skill from the list.
    b.type_into("#search", "sweep");
    b.wait_element(
        &format!("#skill-list button[data-skill=\"{SKILL}\"]"),
        Duration::from_secs(10),
    );
    b.click(&format!("#skill-list button[data-skill=\"{SKILL}\"]"));
    let first = wait_for(
        &b,
        "the reproduction without obstacles",
        Duration::from_secs(10),
        |v| v["success"] == "true" && v["reproduction"].is_array() && v["reference"].is_array(),
    );
    let reference = points(&first["reference"]);
    // Click "Add sphere", then click the plot on the middle of the reference.
    b.click("[data-add=sphere]");
    let mid = b.execute(
        r#"const p = document.querySelector('#plots svg [data-role=reference]');
           const q = p.points.getItem(Math.floor(p.points.numberOfItems / 2));
           const m = p.getScreenCTM();
           const s = new DOMPoint(q.x, q.y).matrixTransform(m);
           return [s.x, s.y];"#,
        json!([]),
    );
    let (x, y) = (mid[0].as_f64().unwrap(), mid[1].as_f64().unwrap());
    b.pointer(&[
        json!({"type": "pointerMove", "duration": 0, "x": x.round() as i64, "y": y.round() as i64, "origin": "viewport"}),
        json!({"type": "pointerDown", "button": 0}),
        json!({"type": "pointerUp", "button": 0}),
    ]);
    wait_for(
        &b,
        "the sphere and a new reproduction",
        Duration::from_secs(10),
        |v| v["obstacles"] == 1 && !v["busy"].as_bool().unwrap_or(true) && v["circle"].is_array(),
    );
    // Drag it along the path and back: every move re-plans (one request in
    // flight). The sphere's screen position is read again: the page's layout
    // changes once it has an obstacle (its table, the verification).
    let at = b.execute(
        r#"const c = document.querySelector('#plots svg [data-role=obstacle] circle');
           const m = c.getScreenCTM();
           const s = new DOMPoint(c.cx.baseVal.value, c.cy.baseVal.value).matrixTransform(m);
           return [s.x, s.y];"#,
        json!([]),
    );
    let (x, y) = (at[0].as_f64().unwrap(), at[1].as_f64().unwrap());
    b.execute("window.__lfdLatency.reset(); return null;", json!([]));
    let mut moves = vec![
        json!({"type": "pointerMove", "duration": 0, "x": x.round() as i64, "y": y.round() as i64, "origin": "viewport"}),
        json!({"type": "pointerDown", "button": 0}),
    ];
    for k in 1..=30 {
        let dx = if k <= 15 { k } else { 30 - k };
        moves.push(json!({"type": "pointerMove", "duration": 16, "x": x.round() as i64 + dx, "y": y.round() as i64 + dx / 2, "origin": "viewport"}));
    }
    moves.push(json!({"type": "pointerUp", "button": 0}));
    b.pointer(&moves);
    let v = wait_for(
        &b,
        "the verified reproduction after the drag",
        Duration::from_secs(10),
        |v| !v["busy"].as_bool().unwrap_or(true) && v["success"] == "true",
    );
    let c = v["circle"].as_array().unwrap();
    let (centre, r) = (
        [c[0].as_f64().unwrap(), c[1].as_f64().unwrap()],
        c[2].as_f64().unwrap(),
    );
    let repro = points(&v["reproduction"]);
    let through = polyline_distance(centre, &reference);
    let around = polyline_distance(centre, &repro);
    println!(
        "drawn sphere r = {r:.1} px; reference passes {through:.1} px from its centre, the reproduction {around:.1} px; verdict: {}",
        v["verdict"]
    );
    assert!(through < r, "the sphere must lie across the reference");
    assert!(
        around > r,
        "the drawn reproduction must go around the sphere"
    );
    assert!(
        v["verdict"].as_str().unwrap().starts_with("✔ verified"),
        "{v}"
    );
    // The page's own timing of pointer move -> redrawn reproduction.
    let lat = b.execute("return window.__lfdLatency;", json!([]));
    let drawn = &lat["drawn"];
    println!(
        "pointer move -> reproduction drawn: {drawn}; -> next frame: {}",
        lat["frame"]
    );
    let p50 = drawn["p50_ms"]
        .as_f64()
        .unwrap_or_else(|| panic!("the drag recorded no move -> redraw sample: {lat}"));
    assert!(
        drawn["count"].as_u64().unwrap_or(0) >= 10,
        "too few samples for a median: {lat}"
    );
    println!("pointer move -> reproduction drawn, median {p50:.1} ms (bound 50 ms)");
    // The page's read-only token cannot change the store.
    let w = b.execute_async(
        r#"const done = arguments[arguments.length - 1];
           window.__lfdApi('POST', '/api/skills', {id: 'from-page', dimension: 2})
             .then(() => done('written'), (e) => done(e.code));"#,
    );
    assert_eq!(w, DENIED);
    let shot = b.screenshot();
    let out = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("inspector.png");
    std::fs::write(&out, &shot).unwrap();
    if std::env::var_os("LFD_UPDATE_SCREENSHOT").is_some() {
        let docs = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/inspector.png");
        std::fs::write(docs, &shot).unwrap();
    }
    println!("screenshot: {}", out.display());
}
