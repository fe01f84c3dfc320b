//! Evaluates every method on a directory of scenario files and prints the
//! Markdown table: `cargo run --release -p lfd-scenario --example eval -- DIR`.
use lfd_scenario::Scenario;

fn main() {
    let dir = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "scenarios".into());
    let mut files: Vec<_> = match std::fs::read_dir(&dir) {
        Ok(rd) => rd
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "json"))
            .collect(),
        Err(e) => {
            eprintln!("{dir}: {e}");
            std::process::exit(2);
        }
    };
    files.sort();
    let mut scenarios = vec![];
    for f in &files {
        let name = f
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        match std::fs::read_to_string(f) {
            Ok(text) => match Scenario::parse(&name, &text) {
                Ok(s) => scenarios.push(s),
                Err(e) => {
                    eprintln!("{e}");
                    std::process::exit(1);
                }
            },
            Err(e) => {
                eprintln!("{name}: {e}");
                std::process::exit(2);
            }
        }
    }
    // optional overrides for experiments: LFD_TUNE='{"fade_length": 0.005}'
    let mut tuning = serde_json::to_value(lfd_plan::reproduce::Tuning::default()).expect("json");
    if let Ok(t) = std::env::var("LFD_TUNE") {
        let over: serde_json::Value =
            serde_json::from_str(&t).expect("LFD_TUNE must be a JSON object");
        for (k, v) in over.as_object().expect("object") {
            tuning[k] = v.clone();
        }
    }
    let tuning: lfd_plan::reproduce::Tuning = serde_json::from_value(tuning).expect("tuning");
    let table = lfd_scenario::eval::evaluate_with(&scenarios, &tuning);
    print!("{}", table.to_markdown());
}
