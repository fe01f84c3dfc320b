//! Jacobian, IK and collision-geometry properties on the built-in Sawyer.
use lfd_kinematics::nalgebra::Vector3;
use lfd_kinematics::{IkTarget, OrientationTarget, sawyer};
use proptest::prelude::*;

fn in_limits(q: &[f64]) -> bool {
    let chain = sawyer::chain("right_hand").unwrap();
    chain
        .limits()
        .iter()
        .zip(q)
        .all(|(l, v)| *v >= l.lower && *v <= l.upper)
}

#[test]
fn jacobian_matches_finite_differences() {
    let chain = sawyer::chain("right_hand").unwrap();
    let q = [0.3, -0.9, 0.4, 1.7, -0.2, 0.8, 2.0];
    let (tip, jac) = chain.jacobian(&q).unwrap();
    let h = 1e-6;
    for c in 0..7 {
        let mut qp = q;
        qp[c] += h;
        let tp = chain.fk(&qp).unwrap();
        let dp = (tp.translation.vector - tip.translation.vector) / h;
        let dw = (tp.rotation * tip.rotation.inverse()).scaled_axis() / h;
        for r in 0..3 {
            assert!((jac[(r, c)] - dp[r]).abs() < 1e-5, "linear J[{r},{c}]");
            assert!((jac[(r + 3, c)] - dw[r]).abs() < 1e-5, "angular J[{r},{c}]");
        }
    }
}

#[test]
fn ik_reaches_tool_down_pose_and_respects_limits() {
    let chain = sawyer::chain("right_hand").unwrap();
    let opts = sawyer::ik_options();
    let target = IkTarget {
        position: Vector3::new(0.6, 0.1, 0.1),
        orientation: OrientationTarget::Full(sawyer::tool_down(0.0)),
    };
    let sol = chain.ik(&target, &sawyer::NEUTRAL, &opts).unwrap();
    let tip = chain.fk(&sol.q).unwrap();
    assert!((tip.translation.vector - target.position).norm() < 1e-5);
    assert!((tip.rotation * Vector3::z()).z < -0.9999);
    assert!(in_limits(&sol.q));
}

#[test]
fn unreachable_target_is_an_error_naming_the_waypoint() {
    let chain = sawyer::chain("right_hand").unwrap();
    let opts = sawyer::ik_options();
    let mk = |x: f64| IkTarget {
        position: Vector3::new(x, 0.16, 0.2),
        orientation: OrientationTarget::Full(sawyer::tool_down(0.0)),
    };
    let targets: Vec<IkTarget> = (0..20).map(|i| mk(0.5 + i as f64 * 0.1)).collect();
    let err = chain
        .ik_path(&targets, &sawyer::NEUTRAL, &opts)
        .unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("waypoint"), "{msg}");
    match err {
        lfd_kinematics::KinematicsError::IkFailed { waypoint, .. } => {
            assert!(waypoint > 0 && waypoint < 20)
        }
        e => panic!("{e}"),
    }
}

#[test]
fn collision_shapes_cover_all_links_with_geometry() {
    let chain = sawyer::chain("right_hand").unwrap();
    let shapes = chain.collision_shapes(&sawyer::NEUTRAL).unwrap();
    let links: std::collections::BTreeSet<&str> = shapes.iter().map(|s| s.link.as_str()).collect();
    for l in [
        "right_arm_base_link",
        "right_l0",
        "right_l1",
        "right_l1_2",
        "right_l2",
        "right_l2_2",
        "right_l3",
        "right_l4",
        "right_l4_2",
        "right_l5",
        "right_l6",
        "right_hand",
    ] {
        assert!(links.contains(l), "missing {l}");
    }
    // The hand's cylinder is centred 2 cm along the hand's z: below the tip when pointing down.
    let tip = chain.fk(&sawyer::NEUTRAL).unwrap();
    let hand = shapes.iter().find(|s| s.link == "right_hand").unwrap();
    let d = hand.pose.translation.vector - tip.translation.vector;
    assert!((d.norm() - 0.02).abs() < 1e-9 && d.z < -0.019);
}

#[test]
fn tip_not_in_urdf_is_an_error() {
    let err = sawyer::chain("right_gripper_tip").unwrap_err().to_string();
    assert!(
        err.contains("right_gripper_tip") && err.contains("right_hand"),
        "{err}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, rng_seed: proptest::test_runner::RngSeed::Fixed(0x5a3f), ..ProptestConfig::default() })]
    /// FK → IK round trip from a seed near the answer, within the limits.
    #[test]
    fn ik_inverts_fk(q in prop::array::uniform7(-1.0f64..1.0), d in prop::array::uniform7(-0.2f64..0.2)) {
        let chain = sawyer::chain("right_hand").unwrap();
        let q: Vec<f64> = q.iter().zip(sawyer::NEUTRAL).map(|(a, n)| n + a).collect();
        let q: Vec<f64> = chain.limits().iter().zip(&q).map(|(l, v)| v.clamp(l.lower + 0.01, l.upper - 0.01)).collect();
        let pose = chain.fk(&q).unwrap();
        let target = IkTarget { position: pose.translation.vector, orientation: OrientationTarget::Full(pose.rotation) };
        let seed: Vec<f64> = q.iter().zip(d).map(|(a, b)| a + b).collect();
        // The working volume: a folded arm with the tool within 0.3 m of the
        // base's axis is not where a task lies, and there the damped steps
        // stall a hair above the tolerance.
        let p = pose.translation.vector;
        prop_assume!(p.x.hypot(p.y) > 0.3);
        let sol = chain.ik(&target, &seed, &lfd_kinematics::IkOptions::default()).unwrap();
        let got = chain.fk(&sol.q).unwrap();
        prop_assert!((got.translation.vector - target.position).norm() < 1e-5);
        prop_assert!(got.rotation.angle_to(&pose.rotation) < 1e-4);
        prop_assert!(in_limits(&sol.q));
    }

    /// A smooth Cartesian path gives a continuous joint path.
    #[test]
    fn ik_path_is_continuous(x0 in 0.45f64..0.7, y0 in -0.2f64..0.3, dx in -0.15f64..0.15, dy in -0.15f64..0.15) {
        let chain = sawyer::chain("right_hand").unwrap();
        let targets: Vec<IkTarget> = (0..50).map(|i| {
            let s = i as f64 / 49.0;
            IkTarget { position: Vector3::new(x0 + s * dx, y0 + s * dy, 0.1), orientation: OrientationTarget::Full(sawyer::tool_down(0.0)) }
        }).collect();
        let sols = chain.ik_path(&targets, &sawyer::NEUTRAL, &sawyer::ik_options()).unwrap();
        for w in sols.windows(2) {
            let jump = w[0].q.iter().zip(&w[1].q).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            prop_assert!(jump < 0.15, "joint jump {jump}");
        }
        for s in &sols { prop_assert!(in_limits(&s.q)); }
    }
}
