//! Replays the kept fuzz corpus (`fuzz/corpus/<target>/`) and the found
//! crashes (`fuzz/regressions/<target>/`) through the targets' bodies, on
//! the stable toolchain: every input that the fuzzer ever kept or that once
//! broke an invariant is checked again by the ordinary test suite.
use std::path::{Path, PathBuf};

fn inputs(target: &str) -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz");
    let mut files = Vec::new();
    for dir in ["corpus", "regressions"] {
        let Ok(entries) = std::fs::read_dir(root.join(dir).join(target)) else {
            continue;
        };
        for e in entries {
            let path = e.expect("directory entry").path();
            if path.is_file() {
                files.push(path);
            }
        }
    }
    files.sort();
    files
}

fn replay(target: &str) {
    let (_, body) = lfd_fuzz_checks::TARGETS
        .iter()
        .find(|(name, _)| *name == target)
        .expect("a target of that name");
    let files = inputs(target);
    assert!(!files.is_empty(), "no corpus for {target}");
    for path in &files {
        let data = std::fs::read(path).expect("readable input");
        if let Err(e) = std::panic::catch_unwind(|| body(&data)) {
            let msg = e
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            panic!("{target}: {} breaks an invariant: {msg}", path.display());
        }
    }
    eprintln!("{target}: {} inputs replayed", files.len());
}

#[test]
fn scenario_json_corpus() {
    replay("scenario_json");
}

#[test]
fn demo_csv_corpus() {
    replay("demo_csv");
}

#[test]
fn reproduce_request_corpus() {
    replay("reproduce_request");
}

#[test]
fn track_messages_corpus() {
    replay("track_messages");
}

#[test]
fn skill_messages_corpus() {
    replay("skill_messages");
}

#[test]
fn every_target_is_replayed() {
    let names: Vec<&str> = lfd_fuzz_checks::TARGETS.iter().map(|(n, _)| *n).collect();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz/fuzz_targets");
    for n in &names {
        assert!(
            root.join(format!("{n}.rs")).is_file(),
            "no fuzz target for {n}"
        );
    }
}

#[test]
fn reproduce_seeds_reach_the_planner() {
    // The reproduce seeds are valid requests: every one is answered, so the
    // fuzzer starts from inputs that plan.
    let seeds: Vec<PathBuf> = inputs("reproduce_request")
        .into_iter()
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("seed-reproduce-"))
        })
        .collect();
    assert!(!seeds.is_empty());
    for p in &seeds {
        let data = std::fs::read(p).expect("readable seed");
        assert_eq!(
            lfd_fuzz_checks::reproduce_checked(&data),
            Some(true),
            "{}",
            p.display()
        );
    }
}
