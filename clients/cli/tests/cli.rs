//! Integration tests of the `lfd` binary (CONTRACTS §4): output discipline,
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
