//! From a task-space reproduction to a checked, time-parameterised joint
//! trajectory. Pure (no I/O).

use lfd_kinematics::nalgebra::{Rotation3, Vector3};
use lfd_kinematics::{Chain, IkOptions, IkTarget, OrientationTarget, sawyer};
use serde::Serialize;

use lfd_kinematics::retime::{
    DEFAULT_ACCEL_PER_VELOCITY, DEFAULT_JERK_PER_ACCELERATION, DEFAULT_SPEED_RATIO, Limits,
    RetimeOptions, Timed, retime,
};

/// Where a 2-D task frame lies in the base frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Table {
    /// Origin in the base frame, metres.
    pub origin: [f64; 3],
    /// Rotation about base z, radians.
    pub yaw: f64,
}

/// One point of the trajectory sent to the robot.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrajPoint {
    /// Joint positions, radians, in `joint_names` order.
    pub positions: Vec<f64>,
    /// Joint velocities, rad/s.
    pub velocities: Vec<f64>,
    /// Joint accelerations, rad/s².
    pub accelerations: Vec<f64>,
    /// Seconds from the start.
    pub time_from_start: f64,
}

/// The trajectory as printed by `--dry-run --json` (`docs/sawyer.md`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct JointTrajectory {
    /// Joint names.
    pub joint_names: Vec<String>,
    /// Points.
    pub points: Vec<TrajPoint>,
    /// Task-space path tracked, base frame.
    pub cartesian: Vec<[f64; 3]>,
    /// Largest distance between FK of `points` and `cartesian`, metres.
    pub max_tracking_error: f64,
    /// The skill's demonstrated duration (mean over its demonstrations),
    /// seconds, when known: compare with the last `time_from_start`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub demonstrated_duration: Option<f64>,
}

/// Settings of the planner.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanSettings {
    /// Fraction of each joint's velocity limit to use.
    pub speed_ratio: f64,
    /// Acceleration limit per joint = this × velocity limit (1/s) × speed ratio.
    pub accel_per_velocity: f64,
    /// Jerk limit per joint = this × acceleration limit (1/s).
    pub jerk_per_acceleration: f64,
    /// Only the tool axis is constrained (pointing down), rotation about it free.
    pub free_yaw: bool,
    /// Largest FK-vs-path distance accepted, metres.
    pub tracking_tolerance: f64,
}

impl Default for PlanSettings {
    fn default() -> Self {
        Self {
            speed_ratio: DEFAULT_SPEED_RATIO,
            accel_per_velocity: DEFAULT_ACCEL_PER_VELOCITY,
            jerk_per_acceleration: DEFAULT_JERK_PER_ACCELERATION,
            free_yaw: false,
            tracking_tolerance: 1e-3,
        }
    }
}

/// Maps reproduction positions to the base frame: 2-D skills through the table
/// frame (z = table height, tool pointing down), 3-D skills unchanged.
pub fn to_base_frame(
    positions: &[Vec<f64>],
    table: Option<Table>,
) -> Result<Vec<Vector3<f64>>, String> {
    let dim = positions.first().map(|p| p.len()).unwrap_or(0);
    match (dim, table) {
        (2, Some(t)) => {
            let r = Rotation3::from_axis_angle(&Vector3::z_axis(), t.yaw);
            let o = Vector3::from(t.origin);
            Ok(positions.iter().map(|p| o + r * Vector3::new(p[0], p[1], 0.0)).collect())
        }
        (2, None) => Err("the skill is 2-D (a table skill): give --table x,y,z,yaw to place its task frame in the robot's base frame (or attach a table frame to the skill's robot binding)".into()),
        (3, None) => Ok(positions.iter().map(|p| Vector3::new(p[0], p[1], p[2])).collect()),
        (3, Some(_)) => Err("the skill is 3-D (already in the base frame): --table applies to 2-D skills only; drop it".into()),
        (d, _) => Err(format!("the skill's trajectory has dimension {d}; the bridge handles 2-D table skills and 3-D skills")),
    }
}

/// Checks that `chain` has the Sawyer driver's joints, in order.
pub fn check_joint_names(chain: &Chain) -> Result<(), String> {
    let names = chain.joint_names();
    if names != sawyer::JOINT_NAMES {
        return Err(format!(
            "the URDF chain {} -> {} has joints {:?}, but the Sawyer driver expects {:?}; pass the Sawyer URDF and a tip frame on its right arm",
            chain.base_name(),
            chain.tip_name(),
            names,
            sawyer::JOINT_NAMES
        ));
    }
    Ok(())
}

/// Cubic Hermite segment: position, velocity at time `t ∈ [0, h]`.
pub fn hermite(p0: f64, p1: f64, v0: f64, v1: f64, h: f64, t: f64) -> (f64, f64) {
    let d = p1 - p0;
    let a2 = (3.0 * d / h - 2.0 * v0 - v1) / h;
    let a3 = (-2.0 * d / h + v0 + v1) / (h * h);
    (
        p0 + v0 * t + a2 * t * t + a3 * t * t * t,
        v0 + 2.0 * a2 * t + 3.0 * a3 * t * t,
    )
}

/// Samples the trajectory (cubic Hermite between points) at time `t`.
pub fn sample(points: &[TrajPoint], t: f64) -> (Vec<f64>, Vec<f64>) {
    let last = points.last().expect("non-empty trajectory");
    if t >= last.time_from_start {
        return (last.positions.clone(), vec![0.0; last.positions.len()]);
    }
    let k = points
        .partition_point(|p| p.time_from_start <= t)
        .saturating_sub(1);
    let (a, b) = (&points[k], &points[k + 1]);
    let h = b.time_from_start - a.time_from_start;
    let s = t - a.time_from_start;
    let mut pos = Vec::with_capacity(a.positions.len());
    let mut vel = Vec::with_capacity(a.positions.len());
    for j in 0..a.positions.len() {
        let (p, v) = hermite(
            a.positions[j],
            b.positions[j],
            a.velocities[j],
            b.velocities[j],
            h,
            s,
        );
        pos.push(p);
        vel.push(v);
    }
    (pos, vel)
}

/// The joint limits the trajectory is timed for: the URDF velocity limits ×
/// the speed ratio, and acceleration and jerk limits derived from them.
pub fn timing_limits(chain: &Chain, settings: &PlanSettings) -> Limits {
    let urdf: Vec<f64> = chain.limits().iter().map(|l| l.velocity).collect();
    Limits::scaled(
        &urdf,
        settings.speed_ratio,
        settings.accel_per_velocity,
        settings.jerk_per_acceleration,
    )
}

/// Points of a timed spline, shifted by `t_off`, skipping the first `skip`.
fn points_of(timed: Timed, t_off: f64, skip: usize) -> impl Iterator<Item = TrajPoint> {
    timed
        .positions
        .into_iter()
        .zip(timed.velocities)
        .zip(timed.accelerations)
        .zip(timed.times)
        .skip(skip)
        .map(
            move |(((positions, velocities), accelerations), t)| TrajPoint {
                positions,
                velocities,
                accelerations,
                time_from_start: t + t_off,
            },
        )
}

/// Distance from `p` to the segment `a`–`b`.
fn to_segment(p: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let d = b - a;
    let l2 = d.norm_squared();
    let s = if l2 > 0.0 {
        ((p - a).dot(&d) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - (a + d * s)).norm()
}

/// Solves IK along `cartesian` (tool pointing down), times the joint path
/// (see [`lfd_kinematics::retime`]: the skill's time stamps wherever the velocity,
/// acceleration and jerk limits allow, local slowdowns elsewhere) and checks
/// that FK of the result tracks the path within the tolerance — all before
/// anything moves. `times` are the skill's waypoint times. With `current`
/// (live mode), the current joints are prepended with a joint-space approach.
pub fn plan(
    chain: &Chain,
    cartesian: &[Vector3<f64>],
    times: &[f64],
    yaw: f64,
    seed: &[f64],
    current: Option<&[f64]>,
    settings: &PlanSettings,
) -> Result<JointTrajectory, String> {
    if cartesian.is_empty() {
        return Err("the reproduction has no waypoints".into());
    }
    let orientation = if settings.free_yaw {
        OrientationTarget::Axis {
            tool_axis: Vector3::z(),
            direction: -Vector3::z(),
        }
    } else {
        OrientationTarget::Full(sawyer::tool_down(yaw))
    };
    let targets: Vec<IkTarget> = cartesian
        .iter()
        .map(|p| IkTarget {
            position: *p,
            orientation,
        })
        .collect();
    // The first waypoint is solved with the pull toward the neutral pose (so
    // the posture does not depend on where the arm happens to be); the rest
    // without it: each solution is then the smallest joint change from the
    // previous one, and the self-motion along the path is as smooth as the
    // path itself (a pull applied only while far from converged would kink
    // it where the waypoints get dense).
    let first = chain
        .ik(
            &targets[0],
            seed,
            &IkOptions {
                rest: Some(sawyer::NEUTRAL.to_vec()),
                ..IkOptions::default()
            },
        )
        .or_else(|_| {
            chain
                .ik_path(&targets[..1], seed, &sawyer::ik_options())
                .map(|mut v| v.remove(0))
        })
        .map_err(|e| format!("unreachable path, nothing was sent to the robot: {e}"))?;
    let opts = IkOptions {
        rest: None,
        ..IkOptions::default()
    };
    let sols = chain
        .ik_path(&targets, &first.q, &opts)
        .map_err(|e| format!("unreachable path, nothing was sent to the robot: {e}"))?;
    // Polished: the timing differentiates the joint path three times, so
    // solver tolerance would show up as jerk.
    let mut qs: Vec<Vec<f64>> = sols.into_iter().map(|s| s.q).collect();
    for (q, t) in qs.iter_mut().zip(&targets) {
        chain.refine(t, q, 3).map_err(|e| e.to_string())?;
    }
    plan_joints(chain, cartesian, times, qs, current, settings)
}

/// Times a joint path that tracks `cartesian` point by point (from IK, or
/// the joint trajectory of a whole-arm answer) and checks the tracking.
pub fn plan_joints(
    chain: &Chain,
    cartesian: &[Vector3<f64>],
    times: &[f64],
    mut qs: Vec<Vec<f64>>,
    current: Option<&[f64]>,
    settings: &PlanSettings,
) -> Result<JointTrajectory, String> {
    if qs.len() != cartesian.len() {
        return Err(format!(
            "{} joint points for {} waypoints",
            qs.len(),
            cartesian.len()
        ));
    }
    let mut max_err: f64 = 0.0;
    for (k, (q, p)) in qs.iter().zip(cartesian).enumerate() {
        let e = (chain.fk(q).map_err(|e| e.to_string())?.translation.vector - p).norm();
        if e > settings.tracking_tolerance {
            return Err(format!(
                "waypoint {k}: FK of the IK solution is {:.2} mm from the path (tolerance {:.2} mm); nothing was sent",
                e * 1e3,
                settings.tracking_tolerance * 1e3
            ));
        }
        max_err = max_err.max(e);
    }
    let limits = timing_limits(chain, settings);
    let ropts = RetimeOptions::default();
    let mut points: Vec<TrajPoint> = Vec::new();
    if let Some(cur) = current {
        // Joint-space approach from the current joints to the first waypoint,
        // from rest to rest, as fast as the limits allow; then the skill.
        let gap = cur
            .iter()
            .zip(&qs[0])
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        if gap > 1e-6 {
            let steps = ((gap / 0.02).ceil() as usize).max(1);
            let approach: Vec<Vec<f64>> = (0..=steps)
                .map(|i| {
                    let s = i as f64 / steps as f64;
                    cur.iter()
                        .zip(&qs[0])
                        .map(|(a, b)| a + s * (b - a))
                        .collect()
                })
                .collect();
            let timed = retime(&approach, &vec![0.0; steps], &limits, &ropts)?;
            points.extend(points_of(timed, 0.0, 0));
        } else {
            qs[0] = cur.to_vec();
        }
    }
    if qs.len() == 1 {
        if points.is_empty() {
            points.push(TrajPoint {
                positions: qs[0].clone(),
                velocities: vec![0.0; qs[0].len()],
                accelerations: vec![0.0; qs[0].len()],
                time_from_start: 0.0,
            });
        }
    } else {
        let nominal: Vec<f64> = (0..qs.len() - 1)
            .map(|k| match (times.get(k), times.get(k + 1)) {
                (Some(a), Some(b)) => b - a,
                _ => 0.0,
            })
            .collect();
        let timed = retime(&qs, &nominal, &limits, &ropts)?;
        // Tracking between the points: FK of the spline at every segment's
        // midpoint against the task path between the waypoints around it.
        let mut way = 0;
        for k in 0..timed.times.len() - 1 {
            if let Some(i) = timed.source[k] {
                way = i;
            }
            let h = timed.times[k + 1] - timed.times[k];
            let mid: Vec<f64> = (0..qs[0].len())
                .map(|j| {
                    hermite(
                        timed.positions[k][j],
                        timed.positions[k + 1][j],
                        timed.velocities[k][j],
                        timed.velocities[k + 1][j],
                        h,
                        h / 2.0,
                    )
                    .0
                })
                .collect();
            let p = chain
                .fk(&mid)
                .map_err(|e| e.to_string())?
                .translation
                .vector;
            let next = (way + 1).min(cartesian.len() - 1);
            let e = to_segment(&p, &cartesian[way], &cartesian[next]);
            if e > settings.tracking_tolerance {
                return Err(format!(
                    "between waypoints {way} and {next}: the joint path leaves the task path by {:.2} mm (tolerance {:.2} mm); use more steps; nothing was sent",
                    e * 1e3,
                    settings.tracking_tolerance * 1e3
                ));
            }
            max_err = max_err.max(e);
        }
        // The approach ends at rest at q0, which is also the skill's first point.
        let skip = usize::from(!points.is_empty());
        let t_off = points.last().map(|p| p.time_from_start).unwrap_or(0.0);
        points.extend(points_of(timed, t_off, skip));
    }
    Ok(JointTrajectory {
        joint_names: chain.joint_names(),
        points,
        cartesian: cartesian.iter().map(|p| [p.x, p.y, p.z]).collect(),
        max_tracking_error: max_err,
        demonstrated_duration: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(n: usize) -> (Vec<Vector3<f64>>, Vec<f64>) {
        let c = (0..n)
            .map(|i| Vector3::new(0.55 + 0.15 * i as f64 / (n - 1) as f64, 0.1, 0.1))
            .collect();
        let t = (0..n).map(|i| i as f64 * 0.01).collect();
        (c, t)
    }

    #[test]
    fn table_frame_maps_and_dimension_errors() {
        let t = Table {
            origin: [0.6, 0.1, -0.05],
            yaw: std::f64::consts::FRAC_PI_2,
        };
        let p = to_base_frame(&[vec![0.1, 0.0]], Some(t)).unwrap();
        assert!((p[0] - Vector3::new(0.6, 0.2, -0.05)).norm() < 1e-12);
        assert!(
            to_base_frame(&[vec![0.1, 0.0]], None)
                .unwrap_err()
                .contains("--table")
        );
        assert!(
            to_base_frame(&[vec![0.1, 0.0, 0.2]], Some(t))
                .unwrap_err()
                .contains("3-D")
        );
    }

    /// Independent check of a trajectory: positions sampled every 2 ms
    /// (cubic Hermite between points, as the followers interpolate) and
    /// finite differences for velocity, acceleration and jerk.
    fn check_by_finite_differences(traj: &JointTrajectory, lim: &Limits) {
        let chain = sawyer::chain("right_hand").unwrap();
        let limits = chain.limits();
        let end = traj.points.last().unwrap().time_from_start;
        let dt = 0.002;
        let n = (end / dt).ceil() as usize + 1;
        let p: Vec<Vec<f64>> = (0..n)
            .map(|i| sample(&traj.points, i as f64 * dt).0)
            .collect();
        for i in 3..n {
            for j in 0..7 {
                let v = (p[i][j] - p[i - 1][j]) / dt;
                let a = (p[i][j] - 2.0 * p[i - 1][j] + p[i - 2][j]) / (dt * dt);
                let jk = (p[i][j] - 3.0 * p[i - 1][j] + 3.0 * p[i - 2][j] - p[i - 3][j])
                    / (dt * dt * dt);
                assert!(v.abs() <= lim.velocity[j] * 1.01, "joint {j} v {v} at {i}");
                assert!(
                    a.abs() <= lim.acceleration[j] * 1.02,
                    "joint {j} a {a} at {i}"
                );
                assert!(jk.abs() <= lim.jerk[j] * 1.05, "joint {j} jerk {jk} at {i}");
                assert!(p[i][j] >= limits[j].lower && p[i][j] <= limits[j].upper);
            }
        }
    }

    #[test]
    fn planned_trajectory_respects_the_limits_and_tracks_path() {
        let chain = sawyer::chain("right_hand").unwrap();
        let (c, t) = line(60);
        let s = PlanSettings::default();
        let traj = plan(
            &chain,
            &c,
            &t,
            0.0,
            &sawyer::NEUTRAL,
            Some(&sawyer::NEUTRAL),
            &s,
        )
        .unwrap();
        assert!(traj.max_tracking_error < 1e-4);
        check_by_finite_differences(&traj, &timing_limits(&chain, &s));
        // Starts at the current joints, ends still.
        assert_eq!(traj.points[0].positions, sawyer::NEUTRAL.to_vec());
        let last = traj.points.last().unwrap();
        assert!(last.velocities.iter().all(|v| v.abs() < 1e-12));
        assert!(last.accelerations.iter().all(|a| a.abs() < 1e-9));
    }

    #[test]
    fn a_smooth_skill_keeps_its_timing() {
        // A table sweep with a smooth 3 cm bump, 200 waypoints over 3.6 s
        // (the demonstrated pace of the paper's sweep).
        let chain = sawyer::chain("right_hand").unwrap();
        let n = 200;
        let c: Vec<Vector3<f64>> = (0..n)
            .map(|i| {
                let s = i as f64 / (n - 1) as f64;
                // Minimum-jerk progress along the path, as a person moves.
                let u = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
                Vector3::new(
                    0.55 + 0.25 * u,
                    -0.1 + 0.03 * (std::f64::consts::PI * u).sin(),
                    0.1,
                )
            })
            .collect();
        let t: Vec<f64> = (0..n).map(|i| 3.6 * i as f64 / (n - 1) as f64).collect();
        let s = PlanSettings::default();
        let traj = plan(&chain, &c, &t, 0.0, &sawyer::NEUTRAL, None, &s).unwrap();
        let end = traj.points.last().unwrap().time_from_start;
        assert!(end <= 3.6 * 1.2, "executed {end} s for a 3.6 s skill");
        check_by_finite_differences(&traj, &timing_limits(&chain, &s));
    }

    #[test]
    fn unreachable_goal_names_the_waypoint() {
        let chain = sawyer::chain("right_hand").unwrap();
        let c: Vec<Vector3<f64>> = (0..30)
            .map(|i| Vector3::new(0.6 + i as f64 * 0.05, 0.1, 0.1))
            .collect();
        let t: Vec<f64> = (0..30).map(|i| i as f64 * 0.1).collect();
        let err = plan(
            &chain,
            &c,
            &t,
            0.0,
            &sawyer::NEUTRAL,
            None,
            &PlanSettings::default(),
        )
        .unwrap_err();
        assert!(
            err.contains("waypoint") && err.contains("nothing was sent"),
            "{err}"
        );
    }

    #[test]
    fn wrong_joint_names_are_rejected() {
        let urdf = sawyer::SAWYER_URDF.replace("right_j3", "elbow");
        let chain = Chain::from_urdf_str(&urdf, "base", "right_hand").unwrap();
        assert!(check_joint_names(&chain).unwrap_err().contains("elbow"));
    }
}
