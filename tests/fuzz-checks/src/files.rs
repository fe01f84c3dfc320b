//! The file parsers: scenario and obstacles JSON, demonstration CSV.
use lfd_plan::{Obstacle, Shape};

fn shape_is_finite(o: &Obstacle) -> bool {
    let all = |v: &[f64]| v.iter().all(|x| x.is_finite());
    match &o.shape {
        Shape::Sphere { center, radius } => all(center) && radius.is_finite(),
        Shape::Box {
            center,
            half_extents,
            yaw,
            orientation,
        } => {
            all(center)
                && all(half_extents)
                && yaw.is_finite()
                && orientation.is_none_or(|q| all(&q))
        }
        Shape::Capsule { a, b, radius } => all(a) && all(b) && radius.is_finite(),
        Shape::ConvexHull { points } => points.iter().all(|p| all(p)),
    }
}

/// Target `scenario_json`: the bytes as a scenario file
/// ([`lfd_scenario::Scenario::parse`]) and as an obstacles file of a 2-D
/// and of a 3-D skill ([`lfd_scenario::parse_obstacles_with_heights`]).
/// An accepted scenario has a valid dimension, finite numbers, one motion
/// and one height per obstacle, and demonstrations that validate.
pub fn scenario_json(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(s) = lfd_scenario::Scenario::parse("fuzz.json", text) {
        assert!(s.dimension == 2 || s.dimension == 3, "{}", s.dimension);
        assert_eq!(s.motions.len(), s.obstacles.len());
        assert!(s.heights.is_empty() || s.heights.len() == s.obstacles.len());
        assert!(s.obstacles.iter().all(shape_is_finite), "{:?}", s.obstacles);
        assert!(
            s.tool_radius.is_finite() && s.margin.is_finite() && s.confidence.is_finite(),
            "{} {} {}",
            s.tool_radius,
            s.margin,
            s.confidence
        );
        let points = s.start.iter().chain(&s.goal).flatten();
        assert!(points.clone().all(|x| x.is_finite()));
        // The demonstrations either validate or are refused with an error.
        let _ = s.demonstrations();
        let _ = s.is_moving();
        let _ = s.motion_end();
        let _ = s.obstacles_at(0.5);
        let _ = s.velocities_at(0.5);
        let _ = s.demonstrated_peak_speed();
        let _ = s.demonstrated_duration();
    }
    for dim in [2, 3] {
        if let Ok((obstacles, heights)) =
            lfd_scenario::parse_obstacles_with_heights("fuzz.json", text, dim)
        {
            assert_eq!(obstacles.len(), heights.len());
            assert!(obstacles.iter().all(shape_is_finite), "{obstacles:?}");
            assert!(heights.iter().flatten().all(|h| h.is_finite()));
        }
    }
}

/// Target `demo_csv`: the bytes as a demonstration CSV file
/// ([`lfd_demo_csv::parse`]). An accepted file has at least two samples,
/// strictly increasing finite times, and rows of finite numbers as wide as
/// its columns (2 or 3 in task space, 7 in joint space).
pub fn demo_csv(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match lfd_demo_csv::parse("fuzz.csv", "fuzz", text) {
        Ok(d) => {
            let width = d.columns.len();
            match d.space {
                lfd_demo_csv::Space::Task => assert!(width == 2 || width == 3, "{width}"),
                lfd_demo_csv::Space::Joint => assert_eq!(width, 7),
            }
            assert!(d.times.len() >= 2);
            assert_eq!(d.times.len(), d.values.len());
            assert!(d.times.iter().all(|t| t.is_finite()));
            assert!(d.times.windows(2).all(|w| w[0] < w[1]), "{:?}", d.times);
            assert!(
                d.values
                    .iter()
                    .all(|r| r.len() == width && r.iter().all(|x| x.is_finite()))
            );
        }
        Err(e) => {
            // Every error names the file.
            assert!(e.to_string().starts_with("fuzz.csv"), "{e}");
        }
    }
}
