//! Sawyer end-to-end test: a real ROS 1 master (`rosmaster --core`)
//! on a free loopback port, the fake Sawyer rospy node
//! (`tests/sawyer/fake_sawyer.py`), an `lfd-server`, a small trained 2-D
//! table skill, and the `sawyer-bridge` binary in dry-run, stream and action
//! modes, then an injected e-stop. Skips only if `rosmaster` is missing.

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use lfd_proto::v1 as pb;
use serde_json::Value;

const TABLE: &str = "0.65,0.0,0.05,0.0";

struct Kill(Child);
impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn which(bin: &str) -> Option<PathBuf> {
    std::env::var_os("PATH")?
        .to_str()?
        .split(':')
        .map(|d| Path::new(d).join(bin))
        .find(|p| p.is_file())
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn wait_port(port: u16, what: &str, child: &mut Child) {
    let t0 = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        if let Ok(Some(s)) = child.try_wait() {
            panic!("{what} exited early: {s}");
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "{what} did not listen on {port}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// target/debug/ (the test binary lives in target/debug/deps/).
fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.parent().unwrap().parent().unwrap().to_path_buf()
}

fn bin(name: &str) -> PathBuf {
    let p = bin_dir().join(name);
    assert!(
        p.is_file(),
        "{} not built: run `cargo build --bins` first",
        p.display()
    );
    p
}

fn record(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap_or_else(|_| "{}".into()))
        .unwrap_or(Value::Null)
}

fn run_bridge(args: &[&str], master: &str, timeout: Duration) -> (i32, Value, String) {
    let child = Command::new(bin("sawyer-bridge"))
        .args(args)
        .env("ROS_MASTER_URI", master)
        .env("ROS_IP", "127.0.0.1")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Read the pipes while waiting (a dry-run prints more than a pipe buffer).
    let pid = child.id();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    let out = match rx.recv_timeout(timeout) {
        Ok(o) => o.unwrap(),
        Err(_) => {
            let _ = Command::new("kill").arg("-9").arg(pid.to_string()).status();
            panic!("sawyer-bridge {args:?} did not finish within {timeout:?}");
        }
    };
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    let json = serde_json::from_str(stdout.trim()).unwrap_or(Value::Null);
    (out.status.code().unwrap_or(-1), json, stderr)
}

fn demo(k: usize) -> Vec<pb::Sample> {
    let n = 60;
    (0..n)
        .map(|i| {
            let s = i as f64 / (n - 1) as f64;
            let bump = 0.03 * (std::f64::consts::PI * s).sin() * (1.0 + 0.2 * k as f64);
            pb::Sample {
                t: 2.0 * s,
                values: vec![-0.12 + 0.24 * s, -0.1 + 0.2 * s + bump],
            }
        })
        .collect()
}

async fn train_skill(server: &str) {
    let mut c = pb::skill_service_client::SkillServiceClient::connect(server.to_string())
        .await
        .unwrap();
    let skill = pb::Skill {
        dimension: 2,
        description: "sawyer e2e".into(),
        robot: Some(pb::RobotBinding {
            model: "sawyer".into(),
            urdf: String::new(),
            tip_frame: "right_hand".into(),
            table: Some(pb::TableFrame {
                origin: vec![0.65, 0.0, 0.05],
                yaw: 0.0,
            }),
        }),
        ..Default::default()
    };
    c.create_skill(pb::CreateSkillRequest {
        skill_id: "sweep".into(),
        skill: Some(skill),
    })
    .await
    .unwrap();
    let msgs: Vec<pb::UploadDemonstrationsRequest> = (0..3)
        .map(|k| pb::UploadDemonstrationsRequest {
            skill: "skills/sweep".into(),
            chunk: Some(pb::DemonstrationChunk {
                demonstration_id: format!("d{k}"),
                space: pb::SampleSpace::Task as i32,
                joint_names: vec![],
                samples: demo(k),
            }),
            ..Default::default()
        })
        .collect();
    eprintln!("sawyer e2e: created; uploading");
    c.upload_demonstrations(tokio_stream::iter(msgs))
        .await
        .unwrap();
    eprintln!("sawyer e2e: uploaded; training");
    let mut stream = c
        .train_skill(pb::TrainSkillRequest {
            name: "skills/sweep".into(),
            config: Some(pb::TrainingConfig {
                components: Some(pb::training_config::Components::FixedComponents(3)),
                seed: 7,
                ..Default::default()
            }),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    // Stop reading at the final skill (the last message by contract).
    let mut trained = false;
    while let Some(m) = stream.message().await.unwrap() {
        if let Some(pb::train_skill_response::Event::Skill(_)) = m.event {
            trained = true;
            break;
        }
    }
    assert!(trained, "TrainSkill ended without the trained skill");
}

/// A ROS master on a free loopback port, the fake Sawyer (with `extra`
/// arguments) and an `lfd-server`, stopped when dropped.
struct Rig {
    master: String,
    server: String,
    record: PathBuf,
    estop: PathBuf,
    _procs: Vec<Kill>,
    _tmp: tempfile::TempDir,
}

impl Rig {
    fn start(extra: &[&str]) -> Rig {
        let repo = Path::new(env!("CARGO_MANIFEST_DIR"))
            .parent()
            .unwrap()
            .to_path_buf();
        let tmp = tempfile::tempdir().unwrap();
        let ros_home = tmp.path().join("ros");
        std::fs::create_dir_all(&ros_home).unwrap();
        let port = free_port();
        let master = format!("http://127.0.0.1:{port}");
        let mut m = Command::new("rosmaster")
            .args(["--core", "-p", &port.to_string()])
            .env("ROS_HOME", &ros_home)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        wait_port(port, "rosmaster", &mut m);
        let mut procs = vec![Kill(m)];
        let record = tmp.path().join("record.json");
        let estop = tmp.path().join("estop");
        let mut f = Command::new("/usr/bin/python3")
            .arg(repo.join("tests/sawyer/fake_sawyer.py"))
            .arg("--msgs")
            .arg(repo.join("clients/sawyer-bridge/msgs"))
            .arg("--record")
            .arg(&record)
            .arg("--estop-file")
            .arg(&estop)
            .arg("--gen-dir")
            .arg(tmp.path().join("genpy"))
            .args(extra)
            .env("ROS_MASTER_URI", &master)
            .env("ROS_IP", "127.0.0.1")
            .env("ROS_HOME", &ros_home)
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap();
        let t0 = Instant::now();
        while !record.is_file() {
            if let Ok(Some(s)) = f.try_wait() {
                panic!("fake_sawyer.py exited: {s}");
            }
            assert!(
                t0.elapsed() < Duration::from_secs(30),
                "fake Sawyer did not start"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        procs.push(Kill(f));
        let sport = free_port();
        let server = format!("http://127.0.0.1:{sport}");
        let mut s = Command::new(bin("lfd-server"))
            .args(["--listen", &format!("127.0.0.1:{sport}")])
            .arg("--store")
            .arg(tmp.path().join("store.redb"))
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap();
        wait_port(sport, "lfd-server", &mut s);
        procs.push(Kill(s));
        Rig {
            master,
            server,
            record,
            estop,
            _procs: procs,
            _tmp: tmp,
        }
    }
}

fn check_record(rec: &Value, what: &str) {
    assert_eq!(
        rec["velocity_violations"], 0,
        "{what}: velocity violations: {rec}"
    );
    assert_eq!(
        rec["position_violations"], 0,
        "{what}: position violations: {rec}"
    );
    let ratio = rec["max_velocity_ratio"].as_f64().unwrap();
    assert!(
        ratio <= 1.0,
        "{what}: a joint exceeded its velocity limit ({ratio} of the limit)"
    );
    assert!(ratio > 0.0, "{what}: nothing moved");
}

fn final_joints(rec: &Value) -> Vec<f64> {
    [
        "right_j0", "right_j1", "right_j2", "right_j3", "right_j4", "right_j5", "right_j6",
    ]
    .iter()
    .map(|n| rec["final_joints"][n].as_f64().unwrap())
    .collect()
}

#[tokio::test(flavor = "multi_thread")]
async fn bridge_executes_a_skill_on_the_fake_sawyer() {
    if which("rosmaster").is_none() {
        println!("skipped: rosmaster not installed");
        return;
    }
    let rig = Rig::start(&[]);
    let (master, server, rec_path, estop_path) = (
        rig.master.clone(),
        rig.server.clone(),
        rig.record.clone(),
        rig.estop.clone(),
    );
    eprintln!("sawyer e2e: training");
    tokio::time::timeout(Duration::from_secs(60), train_skill(&server))
        .await
        .expect("training the skill took over 60 s");
    eprintln!("sawyer e2e: trained; whole-arm check");
    {
        let mut c = pb::skill_service_client::SkillServiceClient::connect(server.clone())
            .await
            .unwrap();
        let r = c
            .reproduce(pb::ReproduceRequest {
                name: "skills/sweep".into(),
                obstacles: vec![pb::Obstacle {
                    id: "post".into(),
                    height: None,
                    shape: Some(pb::obstacle::Shape::Sphere(pb::Sphere {
                        center: vec![0.0, 0.08],
                        radius: 0.02,
                    })),
                }],
                whole_arm: true,
                ..Default::default()
            })
            .await
            .unwrap()
            .into_inner();
        let v = r.verification.unwrap();
        let arm = v.arm_min_clearance.expect("whole-arm clearance reported");
        assert!(
            arm.is_finite() && v.worst_link.starts_with("right_"),
            "{arm} {:?}",
            v.worst_link
        );
        // The arm check covers the tool's own clearance region too: never larger than it by more
        // than the hand's radius (3.5 cm) minus the tool radius.
        assert!(
            arm <= v.min_clearance + 0.035,
            "arm {arm} vs tool {}",
            v.min_clearance
        );
    }
    eprintln!("sawyer e2e: dry run");

    let base = [
        "--server", &server, "--skill", "sweep", "--table", TABLE, "--json",
    ];
    let long = Duration::from_secs(90);

    // Dry run: the trajectory, FK within 1 mm of the planned path.
    let mut a = base.to_vec();
    a.push("--dry-run");
    let (code, dry, err) = run_bridge(&a, &master, long);
    assert_eq!(code, 0, "dry run failed: {err}");
    let points = dry["points"].as_array().unwrap();
    let cart = dry["cartesian"].as_array().unwrap();
    assert_eq!(dry["joint_names"].as_array().unwrap().len(), 7);
    // The spline's two inserted knots (in the first and last segments, for
    // zero end accelerations) have no waypoint of their own.
    assert_eq!(points.len(), cart.len() + 2);
    let tracked: Vec<&Value> = std::iter::once(&points[0])
        .chain(&points[2..points.len() - 2])
        .chain(std::iter::once(&points[points.len() - 1]))
        .collect();
    assert!(dry["max_tracking_error"].as_f64().unwrap() < 1e-3);
    let chain = lfd_kinematics::sawyer::chain("right_hand").unwrap();
    for (p, c) in tracked.into_iter().zip(cart) {
        let q: Vec<f64> = p["positions"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let t = chain.fk(&q).unwrap().translation.vector;
        let d = ((t.x - c[0].as_f64().unwrap()).powi(2)
            + (t.y - c[1].as_f64().unwrap()).powi(2)
            + (t.z - c[2].as_f64().unwrap()).powi(2))
        .sqrt();
        assert!(d < 1e-3, "FK of a point is {d} m from the path");
        assert!(
            (t.z - 0.05).abs() < 1e-3,
            "2-D skill not on the table plane"
        );
    }
    let goal_q: Vec<f64> = points.last().unwrap()["positions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();

    eprintln!("sawyer e2e: stream mode");
    // Stream mode.
    let mut a = base.to_vec();
    a.extend(["--mode", "stream"]);
    let (code, rep, err) = run_bridge(&a, &master, long);
    assert_eq!(code, 0, "stream mode: {rep} {err}");
    assert_eq!(rep["outcome"], "succeeded", "{rep}");
    std::thread::sleep(Duration::from_millis(300));
    let rec = record(&rec_path);
    check_record(&rec, "stream");
    let fin = final_joints(&rec);
    for (a, b) in fin.iter().zip(&goal_q) {
        assert!(
            (a - b).abs() < 0.01,
            "stream: final joints {fin:?} vs planned {goal_q:?}"
        );
    }
    assert!(rec["commands_received"].as_u64().unwrap() > 50);

    eprintln!("sawyer e2e: action mode");
    // Action mode (from where stream mode ended: the approach goes back to the start).
    let mut a = base.to_vec();
    a.extend(["--mode", "action"]);
    let (code, rep, err) = run_bridge(&a, &master, long);
    assert_eq!(code, 0, "action mode: {rep} {err}");
    assert_eq!(rep["outcome"], "succeeded", "{rep}");
    std::thread::sleep(Duration::from_millis(300));
    let rec = record(&rec_path);
    check_record(&rec, "action");
    assert_eq!(rec["goals_succeeded"], 1, "{rec}");
    let fin = final_joints(&rec);
    for (a, b) in fin.iter().zip(&goal_q) {
        assert!(
            (a - b).abs() < 0.01,
            "action: final joints {fin:?} vs planned {goal_q:?}"
        );
    }

    eprintln!("sawyer e2e: e-stop");
    // E-stop during a run: the bridge stops with a clear error.
    let mut a = base.to_vec();
    a.extend(["--mode", "stream"]);
    let args: Vec<String> = a.iter().map(|s| s.to_string()).collect();
    let master2 = master.clone();
    let before = rec["commands_received"].as_u64().unwrap();
    let h = std::thread::spawn(move || {
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        run_bridge(&a, &master2, Duration::from_secs(90))
    });
    let t0 = Instant::now();
    while record(&rec_path)["commands_received"].as_u64().unwrap_or(0) < before + 30 {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "bridge never started streaming"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    std::fs::write(&estop_path, b"").unwrap();
    let (code, rep, err) = h.join().unwrap();
    assert_ne!(code, 0, "bridge did not fail on e-stop: {rep}");
    assert_eq!(rep["outcome"], "stopped", "{rep} {err}");
    let msg = rep["message"].as_str().unwrap();
    assert!(msg.contains("e-stop"), "{msg}");
    std::thread::sleep(Duration::from_millis(300));
    let rec = record(&rec_path);
    assert!(
        rec["stop_received"].as_u64().unwrap() >= 1,
        "no stop sent: {rec}"
    );
    check_record(&rec, "e-stop");
}

/// `--mode stream --obstacle-topic`: the fake Sawyer publishes a ball (a
/// `visualization_msgs/MarkerArray` SPHERE) that starts on the middle of
/// the skill's path and slides away across it; the bridge tracks the skill
/// through the service's Track stream and reaches the goal with 0 velocity
/// or position violations, and the tool (FK of every commanded joint
/// vector, 20 ms apart) keeps the margin from the ball where it was.
#[tokio::test(flavor = "multi_thread")]
async fn bridge_tracks_the_skill_around_a_moving_marker() {
    if which("rosmaster").is_none() {
        println!("skipped: rosmaster not installed");
        return;
    }

    // The table frame is TABLE (origin 0.65, 0, 0.05, yaw 0); the skill's
    // middle is near (0.65, 0.035) in the base frame, heading along
    // (0.77, 0.64). The ball (radius 3 cm, on the table plane) starts there
    // and moves 15 cm along the path's normal over 40 s (so it is still
    // there when the approach ends).
    const R: f64 = 0.03;
    let (c, n) = ([0.65, 0.035, 0.05], [-0.64, 0.77]);
    let path = format!(
        "{},{},{},{},{},{},40.0,{R}",
        c[0],
        c[1],
        c[2],
        c[0] + 0.15 * n[0],
        c[1] + 0.15 * n[1],
        c[2]
    );
    let rig = Rig::start(&[
        "--markers-topic",
        "/perception/obstacles",
        "--marker-path",
        &path,
    ]);
    let (master, server, rec_path) = (rig.master.clone(), rig.server.clone(), rig.record.clone());
    tokio::time::timeout(Duration::from_secs(60), train_skill(&server))
        .await
        .expect("training the skill took over 60 s");

    let args = [
        "--server",
        &server,
        "--skill",
        "sweep",
        "--table",
        TABLE,
        "--json",
        "--mode",
        "stream",
        "--obstacle-topic",
        "/perception/obstacles",
    ];
    // a topic nobody publishes: the bridge refuses to move blind and never
    // enables the robot
    let mut silent = args.to_vec();
    let at = silent.len() - 1;
    silent[at] = "/perception/nobody";
    silent.extend(["--marker-wait", "1"]);
    let (code, rep, err) = run_bridge(&silent, &master, Duration::from_secs(60));
    assert_ne!(code, 0, "a silent topic: {rep} {err}");
    let said = format!("{rep} {err}");
    assert!(
        said.contains("no MarkerArray on /perception/nobody within 1 s"),
        "{said}"
    );
    std::thread::sleep(Duration::from_millis(300));
    let rec = record(&rec_path);
    assert_eq!(rec["enable_received"], 0, "enabled for a blind run: {rec}");
    assert_eq!(rec["commands_received"], 0, "moved on a blind run: {rec}");

    let (code, rep, err) = run_bridge(&args, &master, Duration::from_secs(120));
    assert_eq!(code, 0, "tracking: {rep} {err}");
    assert_eq!(rep["outcome"], "succeeded", "{rep}");
    let tr = &rep["tracking"];
    assert_eq!(tr["obstacles"], 1, "{tr}");
    // the live phase lasts a few seconds at 100 Hz; on a loaded machine the
    // stream coalesces ticks, but it must keep answering
    assert!(tr["answers"].as_u64().unwrap() > 30, "{tr}");
    // the ball is detoured (its drift is slower than a moving obstacle's)
    // or waited for: either way it changed the plan
    assert!(
        tr["slowed_answers"].as_u64().unwrap() + tr["replanned_paths"].as_u64().unwrap() > 0,
        "the ball changed nothing: {tr}"
    );
    std::thread::sleep(Duration::from_millis(300));
    let rec = record(&rec_path);
    check_record(&rec, "tracking");
    // the tool kept the margin from the ball where it was (the ball is on
    // the table plane, so the 3-D distance is the footprint's at least)
    let chain = lfd_kinematics::sawyer::chain("right_hand").unwrap();
    let mut closest = f64::INFINITY;
    for s in rec["commanded"].as_array().unwrap() {
        let q: Vec<f64> = s["q"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let b: Vec<f64> = s["marker"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let p = chain.fk(&q).unwrap().translation.vector;
        let d = ((p.x - b[0]).powi(2) + (p.y - b[1]).powi(2) + (p.z - b[2]).powi(2)).sqrt();
        closest = closest.min(d - R - 0.004);
    }
    eprintln!("sawyer tracking: {tr}; closest {closest:.4} m");
    assert!(closest.is_finite());
    // 1 mm margin, less what the ball moves between a marker message
    // (50 Hz) and the command that used it
    assert!(
        closest >= 0.001 - 0.0005,
        "the tool came {closest} m from the ball"
    );
}
