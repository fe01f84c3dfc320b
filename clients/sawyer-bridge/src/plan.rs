//! From a task-space reproduction to a checked, time-parameterised joint
//! trajectory. Pure (no I/O).

use lfd_kinematics::nalgebra::{Rotation3, Vector3};
use lfd_kinematics::{Chain, IkOptions, IkTarget, OrientationTarget, sawyer};
use serde::Serialize;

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
    /// Seconds from the start.
    pub time_from_start: f64,
}

/// The trajectory as printed by `--dry-run --json` (CONTRACTS §5).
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
}

/// Settings of the planner.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanSettings {
    /// Fraction of each joint's velocity limit to use.
    pub speed_ratio: f64,
    /// Acceleration limit per joint = this × velocity limit (1/s) × speed ratio.
    pub accel_per_velocity: f64,
    /// Only the tool axis is constrained (pointing down), rotation about it free.
    pub free_yaw: bool,
    /// Largest FK-vs-path distance accepted, metres.
    pub tracking_tolerance: f64,
}

impl Default for PlanSettings {
    fn default() -> Self {
        Self {
            speed_ratio: 0.3,
            accel_per_velocity: 2.0,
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

/// Largest |velocity| and |acceleration| over a cubic Hermite segment.
fn hermite_peaks(p0: f64, p1: f64, v0: f64, v1: f64, h: f64) -> (f64, f64) {
    let d = p1 - p0;
    let a2 = (3.0 * d / h - 2.0 * v0 - v1) / h;
    let a3 = (-2.0 * d / h + v0 + v1) / (h * h);
    let mut vmax = v0.abs().max(v1.abs());
    if a3.abs() > 1e-15 {
        let ts = -a2 / (3.0 * a3);
        if ts > 0.0 && ts < h {
            vmax = vmax.max((v0 + 2.0 * a2 * ts + 3.0 * a3 * ts * ts).abs());
        }
    }
    let amax = (2.0 * a2).abs().max((2.0 * a2 + 6.0 * a3 * h).abs());
    (vmax, amax)
}

/// Point velocities for durations `dt` (Fritsch–Carlson-limited averages, zero
/// at both ends and where the motion reverses, so positions never overshoot).
fn point_velocities(q: &[Vec<f64>], dt: &[f64]) -> Vec<Vec<f64>> {
    let n = q.len();
    let dof = q.first().map(|v| v.len()).unwrap_or(0);
    let mut v = vec![vec![0.0; dof]; n];
    for i in 1..n.saturating_sub(1) {
        for j in 0..dof {
            let s0 = (q[i][j] - q[i - 1][j]) / dt[i - 1];
            let s1 = (q[i + 1][j] - q[i][j]) / dt[i];
            if s0 * s1 <= 0.0 {
                continue;
            }
            let avg = (s0 * dt[i] + s1 * dt[i - 1]) / (dt[i - 1] + dt[i]);
            let cap = 3.0 * s0.abs().min(s1.abs());
            v[i][j] = avg.signum() * avg.abs().min(cap);
        }
    }
    v
}

/// Time parameterisation.
///
/// 1. Path parameter τ = the time the path takes at full speed: each segment
///    lasts `Δτ = maxⱼ |Δqⱼ| / vmaxⱼ`, so a path speed `u = dτ/dt ≤ 1` keeps
///    every joint within its velocity limit; `u` is also capped so that no
///    segment is faster than the skill's own timing (`min_dt`).
/// 2. A trapezoidal speed profile along τ (forward and backward passes, path
///    acceleration ≤ min of `amaxⱼ / vmaxⱼ`), starting and ending at rest.
/// 3. Safety net on the actual interpolant: if any cubic Hermite segment's peak
///    velocity or acceleration exceeds a limit, all durations are stretched by
///    the same factor, until none does.
///
/// Returns the times of the points and their velocities.
pub fn time_parameterise(
    q: &[Vec<f64>],
    min_dt: &[f64],
    vmax: &[f64],
    amax: &[f64],
) -> (Vec<f64>, Vec<Vec<f64>>) {
    let n = q.len();
    if n < 2 {
        return (vec![0.0; n], vec![vec![0.0; vmax.len()]; n]);
    }
    // Headroom for the difference between the profile and the Hermite interpolant.
    let k_acc = 0.8
        * (0..vmax.len())
            .map(|j| amax[j] / vmax[j])
            .fold(f64::INFINITY, f64::min);
    let dtau: Vec<f64> = (0..n - 1)
        .map(|k| {
            (0..vmax.len())
                .map(|j| (q[k + 1][j] - q[k][j]).abs() / vmax[j])
                .fold(0.0, f64::max)
        })
        .collect();
    let cap: Vec<f64> = (0..n - 1)
        .map(|k| {
            let skill = min_dt.get(k).copied().unwrap_or(0.0);
            if skill > 0.0 {
                (0.95_f64).min(dtau[k] / skill)
            } else {
                0.95
            }
        })
        .collect();
    let mut u = vec![0.0_f64; n];
    for k in 0..n - 1 {
        u[k + 1] = cap[k].min((u[k] * u[k] + 2.0 * k_acc * dtau[k]).sqrt());
        if k + 1 < n - 1 {
            u[k + 1] = u[k + 1].min(cap[k + 1]);
        }
    }
    u[n - 1] = 0.0;
    for k in (0..n - 1).rev() {
        u[k] = u[k].min((u[k + 1] * u[k + 1] + 2.0 * k_acc * dtau[k]).sqrt());
    }
    let mut dt: Vec<f64> = (0..n - 1)
        .map(|k| {
            let s = u[k] + u[k + 1];
            let by_profile = if s > 1e-12 { 2.0 * dtau[k] / s } else { 0.0 };
            by_profile
                .max(min_dt.get(k).copied().unwrap_or(0.0))
                .max(1e-3)
        })
        .collect();
    // Safety net: one global stretch (keeps the profile's shape; velocities
    // scale with 1/c, accelerations with 1/c²) until no segment exceeds a limit.
    let mut v = point_velocities(q, &dt);
    for _ in 0..50 {
        let mut f: f64 = 1.0;
        for k in 0..n - 1 {
            for j in 0..vmax.len() {
                let (pv, pa) = hermite_peaks(q[k][j], q[k + 1][j], v[k][j], v[k + 1][j], dt[k]);
                f = f.max(pv / vmax[j]).max((pa / amax[j]).sqrt());
            }
        }
        if f <= 1.0 + 1e-9 {
            break;
        }
        dt.iter_mut().for_each(|d| *d *= f * 1.001);
        v = point_velocities(q, &dt);
    }
    let mut t = vec![0.0; n];
    for k in 0..n - 1 {
        t[k + 1] = t[k] + dt[k];
    }
    (t, v)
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

/// Solves IK along `cartesian` (tool pointing down), time-parameterises the
/// joint path and checks that FK of the result tracks the path within the
/// tolerance — all before anything moves. `times` are the skill's waypoint
/// times (the trajectory is never faster than the skill). With `current`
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
    let opts = IkOptions {
        rest: Some(sawyer::NEUTRAL.to_vec()),
        ..IkOptions::default()
    };
    let sols = chain
        .ik_path(&targets, seed, &opts)
        .map_err(|e| format!("unreachable path, nothing was sent to the robot: {e}"))?;
    let mut qs: Vec<Vec<f64>> = sols.into_iter().map(|s| s.q).collect();

    // Tracking check at every point and between points (joint interpolation).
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
    for k in 0..qs.len().saturating_sub(1) {
        let mid: Vec<f64> = qs[k]
            .iter()
            .zip(&qs[k + 1])
            .map(|(a, b)| 0.5 * (a + b))
            .collect();
        let pm = 0.5 * (cartesian[k] + cartesian[k + 1]);
        let e = (chain
            .fk(&mid)
            .map_err(|e| e.to_string())?
            .translation
            .vector
            - pm)
            .norm();
        if e > settings.tracking_tolerance {
            return Err(format!(
                "between waypoints {k} and {}: the joint path leaves the task path by {:.2} mm (tolerance {:.2} mm); use more steps; nothing was sent",
                k + 1,
                e * 1e3,
                settings.tracking_tolerance * 1e3
            ));
        }
    }

    let limits = chain.limits();
    let vmax: Vec<f64> = limits
        .iter()
        .map(|l| l.velocity * settings.speed_ratio)
        .collect();
    let amax: Vec<f64> = vmax
        .iter()
        .map(|v| v * settings.accel_per_velocity)
        .collect();
    let min_dt: Vec<f64> = times.windows(2).map(|w| (w[1] - w[0]).max(0.0)).collect();
    let mut points: Vec<TrajPoint> = Vec::new();
    if let Some(cur) = current {
        // Joint-space approach from the current joints to the first waypoint,
        // from rest to rest, then the skill.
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
            let (t, v) = time_parameterise(&approach, &[], &vmax, &amax);
            points.extend(approach.into_iter().zip(v).zip(t).map(
                |((positions, velocities), time_from_start)| TrajPoint {
                    positions,
                    velocities,
                    time_from_start,
                },
            ));
        } else {
            qs[0] = cur.to_vec();
        }
    }
    // The approach ends at rest at q0, which is also the skill's first point.
    let skip = usize::from(!points.is_empty());
    let t_off = points.last().map(|p| p.time_from_start).unwrap_or(0.0);
    let (t, v) = time_parameterise(&qs, &min_dt, &vmax, &amax);
    points.extend(qs.into_iter().zip(v).zip(t).skip(skip).map(
        |((positions, velocities), time_from_start)| TrajPoint {
            positions,
            velocities,
            time_from_start: time_from_start + t_off,
        },
    ));
    Ok(JointTrajectory {
        joint_names: chain.joint_names(),
        points,
        cartesian: cartesian.iter().map(|p| [p.x, p.y, p.z]).collect(),
        max_tracking_error: max_err,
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

    #[test]
    fn planned_trajectory_respects_velocity_and_tracks_path() {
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
        let limits = chain.limits();
        // Dense sampling of the executed (Hermite) trajectory.
        let end = traj.points.last().unwrap().time_from_start;
        let mut prev = sample(&traj.points, 0.0).0;
        let dt = 0.002;
        let mut tt = dt;
        while tt <= end + dt {
            let (p, v) = sample(&traj.points, tt);
            for j in 0..7 {
                let lim = limits[j].velocity * s.speed_ratio * 1.0001;
                assert!(
                    v[j].abs() <= lim,
                    "joint {j} velocity {} > {lim} at {tt}",
                    v[j]
                );
                assert!(((p[j] - prev[j]) / dt).abs() <= lim * 1.01);
                assert!(p[j] >= limits[j].lower && p[j] <= limits[j].upper);
            }
            prev = p;
            tt += dt;
        }
        // Starts at the current joints, ends still.
        assert_eq!(traj.points[0].positions, sawyer::NEUTRAL.to_vec());
        assert!(
            traj.points
                .last()
                .unwrap()
                .velocities
                .iter()
                .all(|v| *v == 0.0)
        );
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
