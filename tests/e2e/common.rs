//! Helpers of the end-to-end tests: in-process servers on 127.0.0.1:0, the
//! real `lfd-server` binary as a child process, real tonic clients, and
//! scenario files from `tests/data/`.
#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use lfd_proto::v1 as pb;
use lfd_proto::v1::skill_service_client::SkillServiceClient;
use lfd_service::{Limits, ServerConfig, ServerHandle};
use serde_json::Value;
use tonic::transport::Channel;

/// A client of the skill service.
pub type Client = SkillServiceClient<Channel>;

/// `tests/data/NAME`.
pub fn data_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("data")
        .join(name)
}

/// A scenario file (docs/scenario.md), the parts the tests use.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// 2 or 3.
    pub dimension: usize,
    /// Demonstrations: rows `[t, x, y(, z)]`.
    pub demos: Vec<Vec<Vec<f64>>>,
    /// Fixed K (6 when absent).
    pub components: i32,
    /// Obstacles on the wire.
    pub obstacles: Vec<pb::Obstacle>,
    /// Waypoints.
    pub steps: i32,
    /// Tool radius.
    pub tool_radius: f64,
    /// Margin.
    pub margin: f64,
}

fn nums(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

/// Loads `tests/data/NAME`.
pub fn scenario(name: &str) -> Scenario {
    let text = std::fs::read_to_string(data_path(name)).expect("scenario file");
    let v: Value = serde_json::from_str(&text).expect("scenario JSON");
    let demos = v["demonstrations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| d["samples"].as_array().unwrap().iter().map(nums).collect())
        .collect();
    let obstacles = v["obstacles"]
        .as_array()
        .map(|a| a.iter().map(obstacle_from_json).collect())
        .unwrap_or_default();
    Scenario {
        dimension: v["dimension"].as_u64().unwrap() as usize,
        demos,
        components: v["train"]["components"].as_i64().unwrap_or(6) as i32,
        obstacles,
        steps: v["steps"].as_i64().unwrap_or(200) as i32,
        tool_radius: v["tool_radius"].as_f64().unwrap_or(0.004),
        margin: v["margin"].as_f64().unwrap_or(0.001),
    }
}

/// One obstacle of the scenario format on the wire.
pub fn obstacle_from_json(o: &Value) -> pb::Obstacle {
    use pb::obstacle::Shape;
    let id = o["id"].as_str().unwrap_or("").to_string();
    let shape = if let Some(s) = o.get("sphere") {
        Shape::Sphere(pb::Sphere {
            center: nums(&s["center"]),
            radius: s["radius"].as_f64().unwrap(),
        })
    } else if let Some(b) = o.get("box") {
        Shape::Box(pb::Box {
            center: nums(&b["center"]),
            half_extents: nums(&b["half_extents"]),
            yaw: b["yaw"].as_f64().unwrap_or(0.0),
            orientation: vec![],
        })
    } else if let Some(c) = o.get("capsule") {
        Shape::Capsule(pb::Capsule {
            a: nums(&c["a"]),
            b: nums(&c["b"]),
            radius: c["radius"].as_f64().unwrap(),
        })
    } else {
        panic!("unknown obstacle {o}")
    };
    pb::Obstacle {
        id,
        height: None,
        shape: Some(shape),
    }
}

/// An in-process server on a fresh embedded store.
pub struct InProc {
    /// The running server.
    pub handle: ServerHandle,
    /// The store directory (removed on drop).
    pub dir: tempfile::TempDir,
}

impl InProc {
    /// Starts with default limits.
    pub async fn start() -> Self {
        Self::with_limits(Limits::default()).await
    }
    /// Starts with `limits`.
    pub async fn with_limits(limits: Limits) -> Self {
        let dir = tempfile::tempdir().unwrap();
        let store = lfd_service::open_store(dir.path().join("skills.redb").to_str().unwrap())
            .await
            .unwrap();
        let config = ServerConfig {
            limits,
            ..ServerConfig::ephemeral()
        };
        let handle = lfd_service::spawn(config, store).await.unwrap();
        Self { handle, dir }
    }
    /// A new client.
    pub async fn client(&self) -> Client {
        connect(&self.handle.url()).await
    }
}

/// A client of `url`.
pub async fn connect(url: &str) -> Client {
    let ch = tonic::transport::Endpoint::from_shared(url.to_string())
        .unwrap()
        .connect_timeout(Duration::from_secs(5))
        .connect()
        .await
        .expect("connect to the server");
    SkillServiceClient::new(ch).max_decoding_message_size(64 << 20)
}

/// Creates an empty `dimension`-D skill.
pub async fn create(c: &mut Client, id: &str, dimension: i32) -> pb::Skill {
    c.create_skill(pb::CreateSkillRequest {
        skill_id: id.into(),
        skill: Some(pb::Skill {
            dimension,
            description: format!("e2e {id}"),
            ..Default::default()
        }),
    })
    .await
    .expect("create skill")
    .into_inner()
    .skill
    .unwrap()
}

/// Upload messages for `demos` (rows `[t, pos...]`), `chunk` samples per message.
pub fn upload_messages(
    skill: &str,
    etag: &str,
    demos: &[Vec<Vec<f64>>],
    chunk: usize,
) -> Vec<pb::UploadDemonstrationsRequest> {
    let mut out = vec![];
    for (i, d) in demos.iter().enumerate() {
        for part in d.chunks(chunk.max(1)) {
            out.push(pb::UploadDemonstrationsRequest {
                skill: if out.is_empty() {
                    skill.to_string()
                } else {
                    String::new()
                },
                etag: if out.is_empty() {
                    etag.to_string()
                } else {
                    String::new()
                },
                replace: false,
                chunk: Some(pb::DemonstrationChunk {
                    demonstration_id: format!("d{i}"),
                    space: pb::SampleSpace::Task as i32,
                    joint_names: vec![],
                    samples: part
                        .iter()
                        .map(|r| pb::Sample {
                            t: r[0],
                            values: r[1..].to_vec(),
                        })
                        .collect(),
                }),
            });
        }
    }
    out
}

/// Uploads `demos` in one stream.
pub async fn upload(
    c: &mut Client,
    skill: &str,
    etag: &str,
    demos: &[Vec<Vec<f64>>],
) -> Result<pb::UploadDemonstrationsResponse, tonic::Status> {
    let msgs = upload_messages(skill, etag, demos, 200);
    c.upload_demonstrations(futures::stream::iter(msgs))
        .await
        .map(|r| r.into_inner())
}

/// Trains with fixed K; returns (number of progress messages, final skill).
pub async fn train(
    c: &mut Client,
    skill: &str,
    k: i32,
) -> Result<(usize, pb::Skill), tonic::Status> {
    let req = pb::TrainSkillRequest {
        name: skill.into(),
        etag: String::new(),
        config: Some(pb::TrainingConfig {
            components: Some(pb::training_config::Components::FixedComponents(k)),
            ..Default::default()
        }),
    };
    let mut stream = c.train_skill(req).await?.into_inner();
    let mut progress = 0;
    while let Some(m) = stream.message().await? {
        match m.event {
            Some(pb::train_skill_response::Event::Progress(_)) => progress += 1,
            Some(pb::train_skill_response::Event::Skill(s)) => {
                // The final skill is the last message: the stream must end
                // right after it (a stream left open hangs plain clients such
                // as grpcurl and blocks graceful shutdown).
                let next = tokio::time::timeout(Duration::from_secs(10), stream.message())
                    .await
                    .map_err(|_| {
                        tonic::Status::internal("training stream stayed open after the final skill")
                    })??;
                if next.is_some() {
                    return Err(tonic::Status::internal(
                        "a message followed the final skill",
                    ));
                }
                return Ok((progress, s));
            }
            None => {}
        }
    }
    Err(tonic::Status::internal(
        "training stream ended without a skill",
    ))
}

/// A reproduce request for `sc` on `skill`.
pub fn reproduce_request(skill: &str, sc: &Scenario) -> pb::ReproduceRequest {
    pb::ReproduceRequest {
        name: skill.into(),
        obstacles: sc.obstacles.clone(),
        steps: sc.steps,
        tool_radius: Some(sc.tool_radius),
        margin: Some(sc.margin),
        ..Default::default()
    }
}

/// Creates, uploads and trains `id` from scenario `sc`.
pub async fn trained_skill(c: &mut Client, id: &str, sc: &Scenario) -> pb::Skill {
    let s = create(c, id, sc.dimension as i32).await;
    upload(c, &s.name, &s.etag, &sc.demos)
        .await
        .expect("upload");
    train(c, &s.name, sc.components).await.expect("train").1
}

/// The skill's latest revision (or the alias target for `skills/x@alias`).
pub async fn latest(c: &mut Client, skill: &str) -> pb::Skill {
    c.get_skill(pb::GetSkillRequest {
        name: skill.into(),
        revision: 0,
    })
    .await
    .expect("get skill")
    .into_inner()
    .skill
    .expect("GetSkill returned no skill")
}

/// The skill's current (revision, etag).
pub async fn version(c: &mut Client, skill: &str) -> (u64, String) {
    let s = latest(c, skill).await;
    (s.revision, s.etag)
}

/// Path of the built `lfd-server` binary (next to this test's `deps/`
/// directory, i.e. the same target dir and profile); built if missing.
pub fn server_binary() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let profile_dir = exe.parent().and_then(Path::parent).unwrap().to_path_buf();
    let bin = profile_dir.join("lfd-server");
    // Build (or confirm up to date) once per test run, so that a stale
    // binary is never tested; LFD_E2E_NO_BUILD=1 skips this. The whole
    // workspace's binaries, as the test suite's own build step makes them:
    // `-p lfd-service` alone would unify dependency features differently
    // and rebuild them.
    static BUILT: std::sync::Once = std::sync::Once::new();
    BUILT.call_once(|| {
        if std::env::var_os("LFD_E2E_NO_BUILD").is_some() && bin.exists() {
            return;
        }
        let status = Command::new(env!("CARGO"))
            .args(["build", "--workspace", "--bins"])
            .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap())
            .status()
            .expect("cargo build lfd-server");
        assert!(status.success(), "building lfd-server failed");
    });
    assert!(bin.exists(), "lfd-server not found at {}", bin.display());
    bin
}

/// The real `lfd-server` binary as a child process on 127.0.0.1:0.
pub struct Spawned {
    /// The child.
    pub child: Option<Child>,
    /// The bound address.
    pub addr: SocketAddr,
    logs: Arc<std::sync::Mutex<Vec<String>>>,
}

impl Spawned {
    /// Starts `lfd-server --store STORE` and waits until it listens.
    pub fn start(store: &Path, extra: &[&str]) -> Self {
        Self::start_with_env(store, extra, &[])
    }
    /// [`Spawned::start`] with extra environment variables.
    pub fn start_with_env(store: &Path, extra: &[&str], env: &[(&str, &str)]) -> Self {
        let mut child = Command::new(server_binary())
            .args([
                "--listen",
                "127.0.0.1:0",
                "--log-format",
                "json",
                "--health-interval",
                "0.2",
                "--store",
            ])
            .arg(store)
            .args(extra)
            .env("RUST_LOG", "info")
            .envs(env.iter().copied())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn lfd-server");
        let stderr = child.stderr.take().unwrap();
        let logs = Arc::new(std::sync::Mutex::new(Vec::new()));
        let (tx, rx) = std::sync::mpsc::channel::<SocketAddr>();
        let l2 = logs.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if let Ok(v) = serde_json::from_str::<Value>(&line)
                    && let Some(a) = v["fields"]["addr"].as_str().and_then(|a| a.parse().ok())
                {
                    let _ = tx.send(a);
                }
                l2.lock().unwrap().push(line);
            }
        });
        let addr = match rx.recv_timeout(Duration::from_secs(30)) {
            Ok(a) => a,
            Err(_) => {
                let _ = child.kill();
                panic!(
                    "lfd-server did not report its address; logs: {:?}",
                    logs.lock().unwrap()
                );
            }
        };
        Self {
            child: Some(child),
            addr,
            logs,
        }
    }
    /// `http://ADDR`.
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }
    /// Log lines so far.
    pub fn logs(&self) -> Vec<String> {
        self.logs.lock().unwrap().clone()
    }
    /// Sends `signal` (e.g. `-TERM`, `-KILL`) to the running server.
    pub fn signal(&self, signal: &str) {
        let child = self.child.as_ref().expect("running");
        let st = Command::new("kill")
            .arg(signal)
            .arg(child.id().to_string())
            .status()
            .unwrap();
        assert!(st.success(), "kill {signal} failed");
    }
    /// Waits (at most 20 s) for the exit code (None = killed by a signal).
    pub fn wait(&mut self) -> Option<i32> {
        let mut child = self.child.take().expect("running");
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            if let Some(s) = child.try_wait().unwrap() {
                return s.code();
            }
            if Instant::now() > deadline {
                let _ = child.kill();
                panic!("lfd-server did not exit within 20 s");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    /// Sends `signal` and waits for the exit code (None = killed by a signal).
    pub fn signal_and_wait(&mut self, signal: &str) -> Option<i32> {
        self.signal(signal);
        self.wait()
    }
}

impl Drop for Spawned {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// A test PKI made at test time: a CA, a server certificate for
/// `localhost` and `127.0.0.1`, a client certificate (`robot-1`); PEM text.
pub struct TestPki {
    /// The CA certificate.
    pub ca: String,
    /// Server (certificate, private key).
    pub server: (String, String),
    /// Client (certificate, private key).
    pub client: (String, String),
}

/// Makes a fresh [`TestPki`].
pub fn test_pki() -> TestPki {
    test_pki_for(&["localhost", "127.0.0.1"])
}

/// A fresh [`TestPki`] whose server certificate names `server_names`.
pub fn test_pki_for(server_names: &[&str]) -> TestPki {
    use rcgen::{
        BasicConstraints, CertificateParams, CertifiedIssuer, DnType, ExtendedKeyUsagePurpose,
        IsCa, KeyPair,
    };
    let mut ca_params = CertificateParams::new(Vec::<String>::new()).unwrap();
    ca_params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    ca_params
        .distinguished_name
        .push(DnType::CommonName, "lfd test CA");
    let ca = CertifiedIssuer::self_signed(ca_params, KeyPair::generate().unwrap()).unwrap();
    let leaf = |names: Vec<String>, eku: ExtendedKeyUsagePurpose| {
        let key = KeyPair::generate().unwrap();
        let mut p = CertificateParams::new(names).unwrap();
        p.extended_key_usages = vec![eku];
        let cert = p.signed_by(&key, &ca).unwrap();
        (cert.pem(), key.serialize_pem())
    };
    TestPki {
        server: leaf(
            server_names.iter().map(|s| s.to_string()).collect(),
            ExtendedKeyUsagePurpose::ServerAuth,
        ),
        client: leaf(vec!["robot-1".into()], ExtendedKeyUsagePurpose::ClientAuth),
        ca: ca.pem(),
    }
}

/// `GET path` over HTTP/1.0 from `addr` (Prometheus, the metrics endpoint);
/// (status code, body).
pub fn http_get(addr: SocketAddr, path: &str) -> std::io::Result<(u16, String)> {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect_timeout(&addr, Duration::from_secs(5))?;
    s.set_read_timeout(Some(Duration::from_secs(10)))?;
    write!(s, "GET {path} HTTP/1.0\r\nHost: {addr}\r\n\r\n")?;
    let mut raw = Vec::new();
    s.read_to_end(&mut raw)?;
    let text = String::from_utf8_lossy(&raw).into_owned();
    let (head, body) = text.split_once("\r\n\r\n").unwrap_or((&text, ""));
    let status = head
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    Ok((status, body.to_string()))
}

/// Percent-encodes a URL query value.
pub fn url_encode(s: &str) -> String {
    s.bytes()
        .map(|b| match b {
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'-' | b'_' | b'.' | b'~' => {
                (b as char).to_string()
            }
            _ => format!("%{b:02X}"),
        })
        .collect()
}

/// A free loopback port (bound and released; for servers that take a port
/// number rather than reporting the one they bound).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}
