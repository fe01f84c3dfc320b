//! IK along a 200-waypoint table path (target ≤ 20 ms).
use criterion::{Criterion, criterion_group, criterion_main};
use lfd_kinematics::nalgebra::Vector3;
use lfd_kinematics::{IkTarget, OrientationTarget, sawyer};

fn bench(c: &mut Criterion) {
    let chain = sawyer::chain("right_hand").unwrap();
    let opts = sawyer::ik_options();
    let targets: Vec<IkTarget> = (0..200)
        .map(|i| {
            let s = i as f64 / 199.0;
            IkTarget {
                position: Vector3::new(
                    0.5 + 0.2 * s,
                    -0.1 + 0.3 * s + 0.05 * (6.0 * s).sin(),
                    0.05,
                ),
                orientation: OrientationTarget::Full(sawyer::tool_down(0.0)),
            }
        })
        .collect();
    c.bench_function("ik_path_200_waypoints", |b| {
        b.iter(|| {
            chain
                .ik_path(std::hint::black_box(&targets), &sawyer::NEUTRAL, &opts)
                .unwrap()
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
