//! Tests of the whole pipeline on hand-made skills; `line_model` is the
//! fixture other tests of the crate share.

use super::*;
use crate::{Obstacle, Shape};
use lfd_learn::{Component, TrainingReport};
use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;

/// A hand-made 2-D skill: K components along the line (0,0) → (0.12, 0.10),
/// long along the path and thin across it, as trained skills are.
pub(crate) fn line_model(k: usize, dim: usize) -> TrainedModel {
    let end = [0.12, 0.10, 0.03];
    let mut comps = vec![];
    let len: f64 = end[..dim].iter().map(|e| e * e).sum::<f64>().sqrt();
    let u: Vec<f64> = end[..dim].iter().map(|e| e / len).collect();
    for i in 0..k {
        let s = (i as f64 + 0.5) / k as f64;
        let mut mean = vec![s];
        mean.extend(end[..dim].iter().map(|e| e * s));
        let d = dim + 1;
        let mut cov = DMatrix::<f64>::zeros(d, d);
        let st = 0.5 / k as f64;
        cov[(0, 0)] = st * st;
        // position follows time: x = s·end (slope), plus across noise
        for a in 0..dim {
            cov[(0, a + 1)] = st * st * end[a];
            cov[(a + 1, 0)] = st * st * end[a];
            for b in 0..dim {
                let along = st * st * end[a] * end[b];
                let across = if a == b { 1e-6 } else { 0.0 } - 1e-6 * u[a] * u[b];
                cov[(a + 1, b + 1)] = along + across + if a == b { 1e-8 } else { 0.0 };
            }
        }
        comps.push(Component {
            weight: 1.0 / k as f64,
            mean: DVector::from_vec(mean),
            covariance: cov,
        });
    }
    let gmm = Gmm::new(comps).expect("valid model");
    TrainedModel {
        gmm,
        dim,
        duration: 4.0,
        start: vec![0.0; dim],
        goal: end[..dim].to_vec(),
        report: TrainingReport {
            components: k,
            criterion: None,
            table: vec![],
            log_likelihood: 0.0,
            mean_log_likelihood: 0.0,
            iterations: 0,
            converged: true,
            seed: 0,
            demonstration_ids: vec![],
            samples: 0,
            effective_samples: 0.0,
            excluded_demonstration_ids: vec![],
            warm_started: false,
            warm_start_revision: None,
        },
    }
}

fn disc(id: &str, c: [f64; 2], r: f64) -> Obstacle {
    Obstacle {
        id: id.into(),
        shape: Shape::Sphere {
            center: c.to_vec(),
            radius: r,
        },
    }
}

fn params(obstacles: Vec<Obstacle>, method: Method) -> ReproduceParams {
    ReproduceParams {
        obstacles,
        method,
        ..ReproduceParams::default()
    }
}

#[test]
fn plain_gmr_collides_and_says_so() {
    let m = line_model(6, 2);
    let r = reproduce(
        &m,
        &params(vec![disc("o1", [0.06, 0.05], 0.01)], Method::None),
    )
    .unwrap();
    assert!(!r.verification.success);
    assert!(r.verification.min_clearance < 0.0);
    assert!(r.verification.reason.as_deref().unwrap().contains("o1"));
    assert_eq!(r.verification.rms_deviation, 0.0);
}

#[test]
fn adaptive_clears_a_disc_on_the_path_and_keeps_far_part() {
    let m = line_model(6, 2);
    let p = params(vec![disc("o1", [0.06, 0.05], 0.01)], Method::Adaptive);
    let r = reproduce(&m, &p).unwrap();
    let v = &r.verification;
    assert!(v.success, "{:?}", v.reason);
    assert!(v.min_clearance >= p.margin);
    assert!(
        !v.adjusted_components.is_empty() && v.adjusted_components.len() < 6,
        "{:?}",
        v.adjusted_components
    );
    // far from the obstacle the path stays on the reference: the
    // displacement decays exponentially (beam on an elastic foundation)
    let far = r.trajectory.iter().zip(&r.reference).filter(|(_, b)| {
        ((b.position[0] - 0.06).powi(2) + (b.position[1] - 0.05).powi(2)).sqrt() > 0.05
    });
    let mut worst: f64 = 0.0;
    for (a, b) in far {
        let d = ((a.position[0] - b.position[0]).powi(2) + (a.position[1] - b.position[1]).powi(2))
            .sqrt();
        worst = worst.max(d);
    }
    assert!(worst < 1e-4, "far part moved by {worst} m");
    // time stamps strictly increasing, the demonstrated timing far away
    assert!(r.trajectory.windows(2).all(|w| w[1].t > w[0].t));
    assert!((r.trajectory[1].t / r.reference[1].t - 1.0).abs() < 1e-3);
}

#[test]
fn unaffected_components_are_bit_identical() {
    let m = line_model(8, 2);
    let p = params(vec![disc("o1", [0.03, 0.026], 0.006)], Method::Adaptive);
    let (g, moved) = adjusted_gmm(&m, &p, &Tuning::default()).unwrap();
    assert!(!moved.is_empty());
    for i in 0..8 {
        let (a, b) = (&g.components()[i], &m.gmm.components()[i]);
        if moved.contains(&i) {
            assert_ne!(a.mean, b.mean);
        } else {
            assert_eq!(a, b, "component {i} changed");
        }
        assert_eq!(a.covariance, b.covariance);
        assert_eq!(a.weight.to_bits(), b.weight.to_bits());
        assert_eq!(a.mean[0].to_bits(), b.mean[0].to_bits());
    }
    // the answer names the same components and their moved spatial means
    let v = reproduce(&m, &p).unwrap().verification;
    assert_eq!(v.adjusted_components, moved);
    assert_eq!(v.adjusted_means.len(), moved.len());
    for (&i, mu) in moved.iter().zip(&v.adjusted_means) {
        assert_eq!(mu.len(), 2);
        for d in 0..2 {
            assert_eq!(mu[d].to_bits(), g.components()[i].mean[d + 1].to_bits());
        }
    }
    let none = reproduce(&m, &params(p.obstacles.clone(), Method::ClassicApf)).unwrap();
    assert!(none.verification.adjusted_means.is_empty());
}

#[test]
fn thin_capsule_across_the_path() {
    let m = line_model(6, 2);
    // a 3 mm thick bar lying across the path, off-centre
    let cap = Obstacle {
        id: "bar".into(),
        shape: Shape::Capsule {
            a: vec![0.045, 0.07],
            b: vec![0.075, 0.035],
            radius: 0.0015,
        },
    };
    let r = reproduce(&m, &params(vec![cap], Method::Adaptive)).unwrap();
    assert!(r.verification.success, "{:?}", r.verification.reason);
    // and a box in 3-D with an orientation
    let m3 = line_model(6, 3);
    let q = nalgebra::UnitQuaternion::from_euler_angles(0.3, 0.2, 0.9);
    let b = Obstacle {
        id: "b".into(),
        shape: Shape::Box {
            center: vec![0.06, 0.05, 0.015],
            half_extents: vec![0.006, 0.01, 0.004],
            yaw: 0.0,
            orientation: Some([q.i, q.j, q.k, q.w]),
        },
    };
    let r = reproduce(&m3, &params(vec![b], Method::Adaptive)).unwrap();
    assert!(r.verification.success, "{:?}", r.verification.reason);
}

#[test]
fn convex_hulls_in_2d_and_3d() {
    let m = line_model(6, 2);
    let hull = Obstacle {
        id: "h".into(),
        shape: Shape::ConvexHull {
            points: vec![
                vec![0.05, 0.035],
                vec![0.07, 0.045],
                vec![0.06, 0.06],
                vec![0.052, 0.05],
            ],
        },
    };
    let r = reproduce(&m, &params(vec![hull], Method::Adaptive)).unwrap();
    assert!(r.verification.success, "{:?}", r.verification.reason);
    let m3 = line_model(6, 3);
    let tet = Obstacle {
        id: "t".into(),
        shape: Shape::ConvexHull {
            points: vec![
                vec![0.05, 0.04, 0.005],
                vec![0.07, 0.045, 0.01],
                vec![0.06, 0.06, 0.012],
                vec![0.06, 0.05, 0.03],
            ],
        },
    };
    let cap = Obstacle {
        id: "c".into(),
        shape: Shape::Capsule {
            a: vec![0.09, 0.06, 0.0],
            b: vec![0.09, 0.09, 0.04],
            radius: 0.003,
        },
    };
    let r = reproduce(&m3, &params(vec![tet, cap], Method::Adaptive)).unwrap();
    assert!(r.verification.success, "{:?}", r.verification.reason);
    assert_eq!(r.verification.clearances.len(), 2);
}

#[test]
fn goal_inside_an_obstacle_fails_with_that_reason() {
    let m = line_model(6, 2);
    let r = reproduce(
        &m,
        &params(vec![disc("dustpan", [0.12, 0.10], 0.002)], Method::Adaptive),
    )
    .unwrap();
    assert!(!r.verification.success);
    assert!(
        r.verification
            .reason
            .as_deref()
            .unwrap()
            .contains("goal is inside obstacle dustpan")
    );
    assert_eq!(r.trajectory.last().unwrap().position, vec![0.12, 0.10]);
}

#[test]
fn invalid_requests_name_the_parameter() {
    let m = line_model(4, 2);
    let mut p = params(vec![], Method::Adaptive);
    p.steps = 1;
    assert!(reproduce(&m, &p).unwrap_err().to_string().contains("steps"));
    p.steps = 10;
    p.goal = Some(vec![0.0, 0.0, 0.0]);
    assert!(reproduce(&m, &p).unwrap_err().to_string().contains("goal"));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn start_and_goal_are_exact(sx in -0.01f64..0.01, sy in -0.01f64..0.01, gx in 0.10f64..0.14, gy in 0.08f64..0.12, steps in 2usize..300, mi in 0usize..4) {
        let m = line_model(5, 2);
        let method = [Method::Adaptive, Method::None, Method::ClassicApf, Method::PaperEq27][mi];
        let mut p = params(vec![disc("o1", [0.06, 0.05], 0.008)], method);
        p.start = Some(vec![sx, sy]);
        p.goal = Some(vec![gx, gy]);
        p.steps = steps;
        let r = reproduce(&m, &p).unwrap();
        prop_assert_eq!(r.trajectory.len(), steps);
        prop_assert_eq!(r.reference.len(), steps);
        prop_assert_eq!(&r.trajectory[0].position, &vec![sx, sy]);
        prop_assert_eq!(&r.trajectory[steps - 1].position, &vec![gx, gy]);
        prop_assert_eq!(r.trajectory[0].t, 0.0);
        prop_assert_eq!(r.reference[steps - 1].t, m.duration);
        // the demonstrated duration, stretched only where the path is longer
        prop_assert!(r.trajectory.windows(2).all(|w| w[1].t > w[0].t));
        prop_assert!(r.trajectory[steps - 1].t >= m.duration * (1.0 - 1e-12));
        prop_assert!((r.trajectory[steps - 1].t / m.duration - r.verification.duration_ratio).abs() < 1e-9);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    /// The adaptive method verifies its answer to choose it, and the answer
    /// carries that verification: it is the one an independent check of the
    /// returned path gives, on scenes that succeed and scenes that fail.
    #[test]
    fn the_reported_verification_is_that_of_the_returned_path(
        discs in proptest::collection::vec((0.02f64..0.10, -0.01f64..0.01, 0.004f64..0.02), 1..4),
        tool in 0.0f64..0.006,
    ) {
        let m = line_model(6, 2);
        let obstacles: Vec<Obstacle> = discs
            .iter()
            .enumerate()
            .map(|(i, &(s, across, r))| {
                // at x = s on the line (0,0) → (0.12, 0.10), shifted across it
                let (x, y) = (s, s * 0.10 / 0.12);
                disc(&format!("o{i}"), [x - across * 0.64, y + across * 0.77], r)
            })
            .collect();
        let mut p = params(obstacles.clone(), Method::Adaptive);
        p.tool_radius = tool;
        let r = reproduce(&m, &p).unwrap();
        let path: Vec<Vec<f64>> = r.trajectory.iter().map(|w| w.position.clone()).collect();
        let reference: Vec<Vec<f64>> = r.reference.iter().map(|w| w.position.clone()).collect();
        let v = verify_path(2, &path, &reference, &m.goal, &obstacles, tool, p.margin).unwrap();
        let got = &r.verification;
        prop_assert_eq!(got.success, v.success);
        prop_assert_eq!(got.min_clearance, v.min_clearance);
        prop_assert_eq!(got.max_deviation, v.max_deviation);
        prop_assert_eq!(got.rms_deviation, v.rms_deviation);
        prop_assert_eq!(&got.reason, &v.reason);
    }
}

/// Largest vertex turn (degrees) of the answer's waypoints.
fn largest_vertex_turn(r: &Reproduction) -> f64 {
    r.trajectory
        .windows(3)
        .map(|w| {
            let a: Vec<f64> = (0..2)
                .map(|k| w[1].position[k] - w[0].position[k])
                .collect();
            let b: Vec<f64> = (0..2)
                .map(|k| w[2].position[k] - w[1].position[k])
                .collect();
            let c =
                (a[0] * b[0] + a[1] * b[1]) / ((a[0].hypot(a[1]) * b[0].hypot(b[1])).max(1e-300));
            c.clamp(-1.0, 1.0).acos().to_degrees()
        })
        .fold(0.0, f64::max)
}

#[test]
fn an_obstacle_beside_the_start_tilts_the_first_chord() {
    // the disc takes the line 5-15 mm after the start: the path must leave
    // the start sideways. The simply supported ends let it leave at a slope;
    // with the displacement's slope held at 0 there the path went along the
    // line for one waypoint and then turned by 22°.
    let m = line_model(6, 2);
    let p = params(vec![disc("o1", [0.010, 0.006], 0.005)], Method::Adaptive);
    let r = reproduce(&m, &p).unwrap();
    assert!(r.verification.success, "{:?}", r.verification.reason);
    let turn = largest_vertex_turn(&r);
    assert!(turn < 10.0, "largest vertex turn {turn:.1}°");
    // the first chord leaves the line's direction (0.77, 0.64)
    let first = &r.trajectory[1].position;
    let cos =
        (first[0] * 0.12 + first[1] * 0.10) / (first[0].hypot(first[1]) * 0.12f64.hypot(0.10));
    assert!(cos < 0.95, "first chord along the line (cos {cos:.3})");
}

#[test]
fn the_smoothing_ladder_shortens_by_quarters() {
    let tu = Tuning::default();
    let l = adaptive::smoothing_ladder(&tu);
    assert_eq!(l.len(), tu.smoothing_retries + 1);
    assert_eq!(l[0], tu.smoothing_length);
    for (k, x) in l.iter().enumerate() {
        assert!((x - tu.smoothing_length * (1.0 - 0.25 * k as f64)).abs() < 1e-15);
    }
    let none = Tuning {
        smoothing_retries: 0,
        ..Tuning::default()
    };
    assert_eq!(
        adaptive::smoothing_ladder(&none),
        vec![none.smoothing_length]
    );
    let many = Tuning {
        smoothing_retries: 9,
        ..Tuning::default()
    };
    assert_eq!(
        adaptive::smoothing_ladder(&many).len(),
        4,
        "never below a quarter"
    );
}

#[test]
fn a_detour_larger_than_the_skill_is_no_reproduction() {
    // a 10 cm straight skill and a clear path that swings 12 cm away from it
    let reference: Vec<Vec<f64>> = (0..11).map(|j| vec![0.01 * j as f64, 0.0]).collect();
    let path: Vec<Vec<f64>> = (0..11)
        .map(|j| {
            let s = j as f64 / 10.0;
            vec![0.1 * s, 0.12 * (std::f64::consts::PI * s).sin()]
        })
        .collect();
    let v = verify_path(2, &path, &reference, &[0.1, 0.0], &[], 0.0, 0.0).unwrap();
    assert!(!v.success);
    assert!(
        v.reason.as_deref().unwrap().contains("strays 0.120000 m"),
        "{:?}",
        v.reason
    );
    // the same swing at 9 cm stays within the skill's extent (10 cm)
    let near: Vec<Vec<f64>> = path.iter().map(|p| vec![p[0], 0.75 * p[1]]).collect();
    let v = verify_path(2, &near, &reference, &[0.1, 0.0], &[], 0.0, 0.0).unwrap();
    assert!(v.success, "{:?}", v.reason);
}
