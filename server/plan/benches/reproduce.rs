//! Criterion bench: `reproduce` with 3 obstacles and 200 steps (paper-sweep).
use criterion::{Criterion, criterion_group, criterion_main};
use lfd_plan::Method;
use lfd_scenario::Scenario;

fn bench(c: &mut Criterion) {
    let text = include_str!("../../scenario/tests/data/paper-sweep.json");
    let s = Scenario::parse("paper-sweep.json", text).expect("scenario");
    let model = s.train().unwrap_or_else(|e| panic!("{e}"));
    for m in [Method::Adaptive, Method::ClassicApf, Method::None] {
        let p = s.reproduce_params(m);
        c.bench_function(&format!("reproduce/{m:?}/3-obstacles/200-steps"), |b| {
            b.iter(|| lfd_plan::reproduce(&model, &p).expect("reproduce"))
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
