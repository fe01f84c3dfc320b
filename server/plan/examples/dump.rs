//! Prints the reproduction JSON of one scenario with every method (debugging aid):
//! `cargo run -p lfd-plan --example dump -- FILE.json`.
use lfd_plan::Method;
use lfd_scenario::{Scenario, reproduction_json};

fn main() {
    let path = std::env::args().nth(1).expect("usage: dump FILE.json");
    let text = std::fs::read_to_string(&path).expect("read");
    let s = Scenario::parse(&path, &text).unwrap_or_else(|e| panic!("{e}"));
    let model = s.train().unwrap_or_else(|e| panic!("{e}"));
    let mut out = serde_json::Map::new();
    let mut tuning = serde_json::to_value(lfd_plan::Tuning::default()).expect("json");
    if let Ok(t) = std::env::var("LFD_TUNE") {
        let over: serde_json::Value =
            serde_json::from_str(&t).expect("LFD_TUNE must be a JSON object");
        for (k, v) in over.as_object().expect("object") {
            tuning[k] = v.clone();
        }
    }
    let tuning: lfd_plan::Tuning = serde_json::from_value(tuning).expect("tuning");
    for m in [Method::Adaptive, Method::ClassicApf, Method::PaperEq27] {
        let t0 = std::time::Instant::now();
        let r =
            lfd_plan::reproduce_with(&model, &s.reproduce_params(m), &tuning).expect("reproduce");
        let t = t0.elapsed().as_secs_f64();
        out.insert(format!("{m:?}"), reproduction_json(&r, 0.0, t));
    }
    let ell = lfd_plan::ellipse::component_ellipses(model.gmm.components(), s.confidence);
    out.insert("ellipses".into(), serde_json::to_value(&ell).expect("json"));
    println!("{}", serde_json::Value::Object(out));
}
