//! Integration tests of the `lfd` binary (docs/cli.md): output discipline, exit statuses,
//! in-process scenario runs, strict input errors, global options.
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn lfd(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_lfd"))
        .args(args)
        .env_remove("LFD_SERVER")
        .output()
        .expect("lfd runs")
}

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Parses stdout as exactly one JSON document (trailing whitespace allowed).
fn one_json(o: &Output) -> serde_json::Value {
    let text = String::from_utf8(o.stdout.clone()).expect("utf-8 stdout");
    let mut it = serde_json::Deserializer::from_str(&text).into_iter::<serde_json::Value>();
    let v = it.next().expect("one JSON document").expect("valid JSON");
    assert!(
        it.next().is_none(),
        "more than one JSON document on stdout:\n{text}"
    );
    v
}

#[test]
fn scenario_run_in_process_prints_one_reproduction_document() {
    let f = data("sweep-0.json");
    let o = lfd(&["scenario", "run", f.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "stderr: {}", stderr(&o));
    let v = one_json(&o);
    let traj = v["trajectory"].as_array().expect("trajectory");
    assert_eq!(traj.len(), 200);
    assert_eq!(v["reference"].as_array().expect("reference").len(), 200);
    assert_eq!(traj[0]["position"].as_array().unwrap().len(), 2);
    let ver = &v["verification"];
    for k in [
        "success",
        "min_clearance",
        "goal_error",
        "max_deviation",
        "rms_deviation",
        "adjusted_components",
        "reason",
    ] {
        assert!(ver.get(k).is_some(), "verification.{k} missing: {ver}");
    }
    assert_eq!(ver["success"], true, "{ver}");
    assert!(ver["min_clearance"].as_f64().unwrap() >= 0.001 - 1e-9);
    assert!(v["timing"]["train_s"].is_number() && v["timing"]["reproduce_s"].is_number());
}

#[test]
fn malformed_scenario_names_file_and_key() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(data("sweep-0.json")).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["tool_radiuss"] = serde_json::json!(0.004);
    let p = dir.path().join("typo.json");
    std::fs::write(&p, serde_json::to_string(&v).unwrap()).unwrap();
    let o = lfd(&["scenario", "run", p.to_str().unwrap(), "--json"]);
    assert!(!o.status.success());
    assert!(o.stdout.is_empty(), "stdout must stay empty on error");
    let e = stderr(&o);
    assert!(e.contains("typo.json") && e.contains("tool_radiuss"), "{e}");
}

#[test]
fn bad_csv_names_file_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("demo-bad.csv");
    std::fs::write(&p, "t,x,y\n0,0,0\n0.1,0.2,oops\n").unwrap();
    let o = lfd(&[
        "--server",
        "http://127.0.0.1:1",
        "demo",
        "upload",
        "s",
        p.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(e.contains("demo-bad.csv:3:3") && e.contains("oops"), "{e}");
}

#[test]
fn server_option_before_or_after_the_subcommand() {
    for args in [
        vec!["--server", "http://127.0.0.1:1", "skill", "list", "--json"],
        vec!["skill", "list", "--server", "http://127.0.0.1:1", "--json"],
        vec!["skill", "--server", "http://127.0.0.1:1", "list"],
    ] {
        let o = lfd(&args);
        assert!(!o.status.success(), "{args:?}");
        assert!(o.stdout.is_empty());
        let e = stderr(&o);
        assert!(
            e.contains("127.0.0.1:1") && e.starts_with("error:"),
            "{args:?}: {e}"
        );
    }
    // The environment variable is the fallback.
    let o = Command::new(env!("CARGO_BIN_EXE_lfd"))
        .args(["skill", "list"])
        .env("LFD_SERVER", "http://127.0.0.1:2")
        .output()
        .unwrap();
    assert!(stderr(&o).contains("127.0.0.1:2"), "{}", stderr(&o));
}

#[test]
fn bad_obstacles_file_is_rejected_before_connecting() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("obs.json");
    std::fs::write(&p, r#"{"obstacles": [{"id": "o1", "sphere": {"center": [0, 0], "radius": 0.01, "colour": 1}}]}"#).unwrap();
    let o = lfd(&[
        "--server",
        "http://127.0.0.1:1",
        "reproduce",
        "s",
        "--obstacles",
        p.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(e.contains("obs.json") && e.contains("colour"), "{e}");
}

/// A server in this test process (its own runtime) for the RPC commands.
struct TestServer {
    url: String,
    _rt: tokio::runtime::Runtime,
    _handle: lfd_service::ServerHandle,
    _dir: tempfile::TempDir,
}

fn test_server() -> TestServer {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.redb").display().to_string();
    let handle = rt.block_on(async {
        let store = lfd_service::open_store(&path).await.unwrap();
        lfd_service::spawn(lfd_service::ServerConfig::ephemeral(), store)
            .await
            .unwrap()
    });
    TestServer {
        url: handle.url(),
        _rt: rt,
        _handle: handle,
        _dir: dir,
    }
}

#[test]
fn skill_lifecycle_over_rpc_with_json_output() {
    let srv = test_server();
    let dir = tempfile::tempdir().unwrap();
    // Demonstrations as CSV files, from the small test scenario.
    let sc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data("sweep-0.json")).unwrap()).unwrap();
    let mut files = vec![];
    for (i, d) in sc["demonstrations"].as_array().unwrap().iter().enumerate() {
        let mut text = String::from("t,x,y\n");
        for s in d["samples"].as_array().unwrap() {
            let s: Vec<String> = s
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.to_string())
                .collect();
            text.push_str(&s.join(","));
            text.push('\n');
        }
        let p = dir.path().join(format!("demo-{i}.csv"));
        std::fs::write(&p, text).unwrap();
        files.push(p.display().to_string());
    }
    let obs = dir.path().join("obstacles.json");
    std::fs::write(
        &obs,
        serde_json::json!({"obstacles": sc["obstacles"]}).to_string(),
    )
    .unwrap();
    let s = srv.url.as_str();

    let o = lfd(&[
        "--server",
        s,
        "--json",
        "skill",
        "create",
        "cli-test",
        "--dimension",
        "2",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(one_json(&o)["name"], "skills/cli-test");
    let o = lfd(&["skill", "create", "cli-test", "--server", s]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).starts_with("error: ALREADY_EXISTS: "),
        "{}",
        stderr(&o)
    );

    let mut up = vec!["demo", "upload", "cli-test", "--server", s, "--json"];
    up.extend(files.iter().map(|f| f.as_str()));
    let o = lfd(&up);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(one_json(&o)["demonstrations_received"], 3);

    let o = lfd(&[
        "train",
        "cli-test",
        "--components",
        "6",
        "--server",
        s,
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v = one_json(&o);
    assert_eq!(v["state"], "trained");
    assert_eq!(v["training_report"]["components"], 6);

    let o = lfd(&[
        "reproduce",
        "cli-test",
        "--obstacles",
        obs.to_str().unwrap(),
        "--steps",
        "120",
        "--server",
        s,
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v = one_json(&o);
    assert_eq!(v["trajectory"].as_array().unwrap().len(), 120);
    assert_eq!(v["verification"]["success"], true, "{}", v["verification"]);

    let o = lfd(&["--json", "skill", "list", "--server", s]);
    assert!(o.status.success());
    assert_eq!(one_json(&o)["skills"].as_array().unwrap().len(), 1);

    let png = dir.path().join("p.svg");
    let o = lfd(&[
        "plot",
        "cli-test",
        "--obstacles",
        obs.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
        "--server",
        s,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(std::fs::read_to_string(&png).unwrap().starts_with("<svg"));

    // scenario run through the RPCs of the given server.
    let o = lfd(&[
        "scenario",
        "run",
        data("sweep-0.json").to_str().unwrap(),
        "--server",
        s,
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(one_json(&o)["verification"]["success"], true);

    let o = lfd(&["skill", "delete", "cli-test", "--server", s]);
    assert!(o.status.success());
    let o = lfd(&["skill", "get", "cli-test", "--server", s]);
    assert!(
        stderr(&o).starts_with("error: NOT_FOUND: "),
        "{}",
        stderr(&o)
    );
}

/// The sweep-0 scenario with a wall across the whole path: every plan fails.
fn walled_scenario(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(data("sweep-0.json")).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let demo = v["demonstrations"][0]["samples"]
        .as_array()
        .unwrap()
        .clone();
    let mid = &demo[demo.len() / 2];
    v["obstacles"] = serde_json::json!([{"id": "wall", "box": {
        "center": [mid[1], mid[2]], "half_extents": [0.004, 0.5], "yaw": 0.0}}]);
    let p = dir.join("walled.json");
    std::fs::write(&p, v.to_string()).unwrap();
    p
}

#[test]
fn exit_statuses_say_what_failed() {
    let dir = tempfile::tempdir().unwrap();
    // 1: usage and input errors.
    let o = lfd(&["reproduce"]);
    assert_eq!(o.status.code(), Some(1), "usage: {}", stderr(&o));
    let o = lfd(&["scenario", "run", "/nonexistent/scenario.json"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    // 0: help and version.
    assert_eq!(lfd(&["--help"]).status.code(), Some(0));
    assert!(String::from_utf8_lossy(&lfd(&["--help"]).stdout).contains("Exit status:"));
    // 2: no server there.
    let o = lfd(&["--server", "http://127.0.0.1:1", "skill", "list"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    // 3: planned, verification failed; the reason is on stderr, the figures on stdout.
    let walled = walled_scenario(dir.path());
    let o = lfd(&["scenario", "run", walled.to_str().unwrap(), "--json"]);
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    let v = one_json(&o);
    assert_eq!(v["verification"]["success"], false);
    let e = stderr(&o);
    assert!(
        e.contains("failed its verification") && e.contains("wall"),
        "{e}"
    );
    let o = lfd(&[
        "scenario",
        "run",
        walled.to_str().unwrap(),
        "--json",
        "--allow-failed",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(one_json(&o)["verification"]["success"], false);
}

#[test]
fn reproduce_exit_3_and_a_point_tool_over_rpc() {
    let srv = test_server();
    let s = srv.url.as_str();
    let dir = tempfile::tempdir().unwrap();
    let o = lfd(&[
        "scenario",
        "run",
        data("sweep-0.json").to_str().unwrap(),
        "--server",
        s,
        "--keep",
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let skills = one_json(&lfd(&["skill", "list", "--server", s, "--json"]));
    let name = skills["skills"][0]["name"].as_str().unwrap().to_string();
    let o = lfd(&["skill", "get", &format!("{name}-missing"), "--server", s]);
    assert_eq!(o.status.code(), Some(1), "NOT_FOUND is an input error");

    let sc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(walled_scenario(dir.path())).unwrap())
            .unwrap();
    let wall = dir.path().join("wall.json");
    std::fs::write(
        &wall,
        serde_json::json!({"obstacles": sc["obstacles"]}).to_string(),
    )
    .unwrap();
    let o = lfd(&[
        "reproduce",
        &name,
        "--obstacles",
        wall.to_str().unwrap(),
        "--server",
        s,
    ]);
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).starts_with("FAILED"));
    assert!(
        stderr(&o).contains("collision with obstacle wall"),
        "{}",
        stderr(&o)
    );
    let o = lfd(&[
        "reproduce",
        &name,
        "--obstacles",
        wall.to_str().unwrap(),
        "--allow-failed",
        "--server",
        s,
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));

    // A point tool: an explicit 0 is planned as 0, not as the default 4 mm.
    let obs = dir.path().join("obstacles.json");
    let orig: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data("sweep-0.json")).unwrap()).unwrap();
    std::fs::write(
        &obs,
        serde_json::json!({"obstacles": orig["obstacles"]}).to_string(),
    )
    .unwrap();
    let run = |extra: &[&str]| {
        let mut args = vec!["reproduce", &name, "--obstacles", obs.to_str().unwrap()];
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--server", s, "--json"]);
        let o = lfd(&args);
        assert_eq!(o.status.code(), Some(0), "{extra:?}: {}", stderr(&o));
        one_json(&o)
    };
    let default = run(&[]);
    let point = run(&["--tool-radius", "0"]);
    let explicit = run(&["--tool-radius", "0.004"]);
    assert_eq!(point["verification"]["success"], true);
    assert_eq!(default["trajectory"], explicit["trajectory"]);
    assert_ne!(point["trajectory"], default["trajectory"]);
}

#[test]
fn completions_and_man_pages() {
    for shell in ["bash", "zsh", "fish"] {
        let o = lfd(&["completions", shell]);
        assert_eq!(o.status.code(), Some(0), "{shell}");
        let text = String::from_utf8_lossy(&o.stdout);
        assert!(
            text.contains("reproduce") && text.contains("allow-failed"),
            "{shell}"
        );
    }
    let o = lfd(&["completions", "tcsh"]);
    assert_eq!(o.status.code(), Some(1));
    let o = lfd(&["man"]);
    assert!(String::from_utf8_lossy(&o.stdout).contains(".SH NAME"));
    let dir = tempfile::tempdir().unwrap();
    let o = lfd(&["man", "--dir", dir.path().to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(dir.path().join("lfd-reproduce.1").is_file());
    assert!(dir.path().join("lfd-scenario-run.1").is_file());
}

#[test]
fn a_reader_that_goes_away_ends_the_output_quietly() {
    // `lfd scenario run … --json | head -c 64`: the pipe closes long before
    // the document is written
    use std::io::Read;
    let f = data("sweep-0.json");
    let mut child = Command::new(env!("CARGO_BIN_EXE_lfd"))
        .args(["scenario", "run", f.to_str().unwrap(), "--json"])
        .env_remove("LFD_SERVER")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("lfd runs");
    let mut head = [0u8; 64];
    child
        .stdout
        .take()
        .expect("stdout")
        .read_exact(&mut head)
        .expect("the first bytes");
    // the read end is dropped here
    let o = child.wait_with_output().expect("lfd ends");
    assert_eq!(o.status.code(), Some(0), "stderr: {}", stderr(&o));
    assert!(!stderr(&o).contains("panicked"), "{}", stderr(&o));
    assert!(head.starts_with(b"{"));
}

/// `lfd bench` over real gRPC (an in-process server on a fresh store): the
/// RPC figures are consistent with each other, and the load generator's
/// own CPU use is reported apart from the whole process's.
#[test]
fn bench_rpc_reports_latency_throughput_and_cpu_use() {
    let file = data("sweep-0.json");
    let o = lfd(&[
        "bench",
        "--scenario",
        file.to_str().unwrap(),
        "--repeats",
        "1",
        "--clients",
        "2",
        "--rpc-seconds",
        "0.5",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v = one_json(&o);
    let r = &v["rpc"];
    let f = |k: &str| r[k].as_f64().unwrap_or_else(|| panic!("rpc.{k} in {r}"));
    let n = r["requests"].as_u64().unwrap();
    assert!(n > 0, "{r}");
    assert_eq!(r["clients"], 2);
    assert!(f("p50_s") > 0.0 && f("p50_s") <= f("p99_s"), "{r}");
    // two clients one request at a time: at most two in flight
    assert!(f("throughput_per_s") <= 2.0 / f("p50_s") * 2.0, "{r}");
    // the server's planning is part of each round trip
    assert!(f("planning_per_request_s") > 0.0, "{r}");
    assert!(f("planning_per_request_s") < f("p99_s"), "{r}");
    let cores = std::thread::available_parallelism().map_or(64, |c| c.get()) as f64;
    let (load, all) = (f("load_generator_cpu_share"), f("process_cpu_share"));
    assert!(
        load >= 0.0 && load <= all + 0.05 && all <= cores + 0.1,
        "{r}"
    );
    assert!(f("process_cpu_per_request_s") > 0.0, "{r}");
}
