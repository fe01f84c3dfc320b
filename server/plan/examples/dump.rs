//! Prints the reproduction JSON of one scenario with every method (debugging aid):
//! `cargo run -p lfd-plan --example dump -- FILE.json`.
use lfd_plan::Method;
use lfd_plan::scenario::{Scenario, reproduce_timed, reproduction_json};

fn main() {
    let path = std::env::args().nth(1).expect("usage: dump FILE.json");
    let text = std::fs::read_to_string(&path).expect("read");
    let s = Scenario::parse(&path, &text).unwrap_or_else(|e| panic!("{e}"));
    let model = lfd_learn::train(
        &s.demonstrations().expect("demos"),
        &s.train_config(),
        &mut |_| {},
    )
    .expect("train");
    let mut out = serde_json::Map::new();
    for m in [Method::Adaptive, Method::ClassicApf, Method::PaperEq27] {
        let (r, t) = reproduce_timed(&model, &s, m).expect("reproduce");
        out.insert(format!("{m:?}"), reproduction_json(&r, 0.0, t));
    }
    let ell = lfd_plan::ellipse::component_ellipses(model.gmm.components(), s.confidence);
    out.insert("ellipses".into(), serde_json::to_value(&ell).expect("json"));
    println!("{}", serde_json::Value::Object(out));
}
