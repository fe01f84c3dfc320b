//! Whole-arm planning for a skill bound to a robot arm (beyond the paper):
//! the obstacles as 3-D shapes in the robot's base frame, IK along the
//! planned tool path with a null-space repulsion of the links
//! ([`lfd_kinematics::Chain::ik_path_avoiding`]), and a verification of every
//! link against every obstacle.
//!
//! * 3-D skills give their obstacles in the base frame.
//! * 2-D (table) skills give them in the table's task frame; each is extruded
//!   from the table plane up to its `height` (default [`DEFAULT_HEIGHT_2D`]).
//!   A disc becomes an upright cylinder, a box an upright box (turned by its
//!   yaw), a capsule or hull the prism over a circumscribing outline.
//! * The tool keeps pointing straight down (base −z); its rotation about that
//!   axis is left to the solver.
//! * The tip link itself is the tool of the task-space check (its swept disc
//!   or ball of `tool_radius`); every other link with collision geometry is
//!   checked here.
//!
//! [`reproduce_whole_arm`] plans the task path and the joints together: where
//! the null space cannot keep a link clear, it bends the tool path away from
//! the obstacle (see its module).
//!
//! A plan whose links come closer than the margin to an obstacle, leave the
//! joint or velocity limits, or tilt the tool by more than
//! [`MAX_TOOL_TILT`] is a failure, and [`apply_to_verification`] turns the
//! task-space verification into a failure naming the link and the obstacle.

use lfd_kinematics::nalgebra::{
    Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3,
};
use lfd_kinematics::parry3d_f64::shape::SharedShape;
use lfd_kinematics::{
    ArmGeometry, ArmObstacle, AvoidOptions, Chain, IkOptions, IkTarget, OrientationTarget,
};
use serde::{Deserialize, Serialize};

use crate::{Obstacle, Shape, Verification, Waypoint};

mod bend;
pub use bend::{MAX_BENDS, WholeArmError, reproduce_whole_arm};

/// Height a 2-D obstacle without `height` is extruded to, metres above the
/// table plane.
pub const DEFAULT_HEIGHT_2D: f64 = 0.3;

/// Largest height accepted for a 2-D obstacle, metres.
pub const MAX_HEIGHT: f64 = 10.0;

/// Largest tilt of the tool axis from straight down in an accepted plan, radians (1°).
pub const MAX_TOOL_TILT: f64 = std::f64::consts::PI / 180.0;

/// Where a skill's task frame lies in the robot's base frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TaskFrame {
    /// 3-D skills: positions are in the base frame.
    Base,
    /// 2-D skills: the table plane, its origin (base frame) and its rotation
    /// about the base z axis.
    Table {
        /// Origin of the task frame in the base frame, metres.
        origin: [f64; 3],
        /// Rotation about the base z axis, radians.
        yaw: f64,
    },
}

impl TaskFrame {
    /// Dimension of the skills this frame serves.
    pub fn dimension(&self) -> usize {
        match self {
            TaskFrame::Base => 3,
            TaskFrame::Table { .. } => 2,
        }
    }

    /// A task-space position in the base frame.
    pub fn to_base(&self, p: &[f64]) -> Vector3<f64> {
        match *self {
            TaskFrame::Base => Vector3::new(p[0], p[1], p[2]),
            TaskFrame::Table { origin, yaw } => {
                Vector3::from(origin)
                    + UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
                        * Vector3::new(p[0], p[1], 0.0)
            }
        }
    }
}

/// Smallest distance between one link and one obstacle over the plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinkClearance {
    /// Link name (URDF).
    pub link: String,
    /// Obstacle id.
    pub obstacle_id: String,
    /// Smallest signed distance, metres (negative = penetration depth).
    pub clearance: f64,
}

/// One point of the joint trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointPoint {
    /// Seconds from the start (the task waypoint's time).
    pub t: f64,
    /// Joint positions, radians (chain order).
    pub positions: Vec<f64>,
    /// Joint velocities, rad/s (central differences; 0 at the ends).
    pub velocities: Vec<f64>,
}

/// The whole-arm answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArmPlan {
    /// Actuated joints, base to tip.
    pub joint_names: Vec<String>,
    /// One point per task waypoint.
    pub points: Vec<JointPoint>,
    /// Per link and obstacle: the smallest distance over the plan (at every
    /// waypoint and every joint-space midpoint between waypoints).
    pub clearances: Vec<LinkClearance>,
    /// Smallest of `clearances` (+inf without obstacles).
    pub min_clearance: f64,
    /// Link of the smallest clearance (empty without obstacles).
    pub worst_link: String,
    /// Obstacle of the smallest clearance (empty without obstacles).
    pub worst_obstacle: String,
    /// Largest angle of the tool axis from straight down, radians.
    pub max_tool_tilt: f64,
    /// Largest joint speed over its limit (|Δq|/Δt / limit, ≤ 1 is within).
    pub max_velocity_ratio: f64,
    /// True if every link keeps the margin and every limit is kept.
    pub success: bool,
    /// Why not, when not.
    pub reason: Option<String>,
    /// The link whose clearance made the tool path bend away from an
    /// obstacle ([`reproduce_whole_arm`]); empty when the tool path is the
    /// task-space plan.
    #[serde(default)]
    pub bent_for_link: String,
    /// The obstacle it bent away from (empty when not bent).
    #[serde(default)]
    pub bent_for_obstacle: String,
    /// Duration of executing the joint path rest to rest with the default
    /// joint limits ([`lfd_kinematics::retime`], the Sawyer bridge's time
    /// parameterisation): the skill's time stamps wherever the limits allow,
    /// slowed down locally elsewhere; seconds (0 for fewer than 2 points).
    #[serde(default)]
    pub executed_duration: f64,
}

/// What can be wrong with a whole-arm request.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ArmError {
    /// An obstacle cannot be placed for the arm (names the obstacle).
    #[error("obstacle {id}: {problem}")]
    InvalidObstacle {
        /// Obstacle id.
        id: String,
        /// What is wrong.
        problem: String,
    },
    /// The tool path cannot be followed by the arm.
    #[error("whole-arm planning: {0}")]
    Unreachable(String),
}

/// How to solve the joints along the path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArmMode {
    /// Null-space repulsion of the links (the service's answer).
    Avoid,
    /// Plain IK (rest-posture pull only), for comparison.
    Plain,
}

/// A robot arm ready for whole-arm planning; built once per skill and cached.
#[derive(Debug, Clone)]
pub struct WholeArm {
    chain: Chain,
    geometry: ArmGeometry,
    frame: TaskFrame,
    rest: Vec<f64>,
    avoid: AvoidOptions,
}

impl WholeArm {
    /// Replaces the avoidance settings (the influence distance is raised to
    /// at least the margin + 4 cm at planning time).
    pub fn with_avoid_options(mut self, avoid: AvoidOptions) -> Self {
        self.avoid = avoid;
        self
    }

    /// The arm of `chain` with the task frame `frame` and the rest posture
    /// `rest` (also the first IK seed; its length must be the chain's dof).
    pub fn new(chain: Chain, frame: TaskFrame, rest: Vec<f64>) -> Result<Self, ArmError> {
        if rest.len() != chain.dof() {
            return Err(ArmError::Unreachable(format!(
                "rest posture has {} values for {} joints",
                rest.len(),
                chain.dof()
            )));
        }
        let tip = chain.tip_name().to_string();
        let geometry = ArmGeometry::new(&chain, &[tip.as_str()]);
        Ok(Self {
            chain,
            geometry,
            frame,
            rest,
            avoid: AvoidOptions::default(),
        })
    }

    /// The chain.
    pub fn chain(&self) -> &Chain {
        &self.chain
    }

    /// The task frame.
    pub fn frame(&self) -> TaskFrame {
        self.frame
    }

    /// Links checked against the obstacles.
    pub fn links(&self) -> &[String] {
        self.geometry.links()
    }

    /// The obstacles as 3-D shapes in the base frame. `heights` is parallel
    /// to `obstacles` (missing entries = None) and only allowed for 2-D skills.
    pub fn obstacles(
        &self,
        obstacles: &[Obstacle],
        heights: &[Option<f64>],
    ) -> Result<Vec<ArmObstacle>, ArmError> {
        obstacles
            .iter()
            .enumerate()
            .map(|(i, o)| {
                let (pose, shape) =
                    obstacle_shape(o, self.frame, heights.get(i).copied().flatten())?;
                Ok(ArmObstacle {
                    id: o.id.clone(),
                    pose,
                    shape,
                })
            })
            .collect()
    }

    /// Joint trajectory along `trajectory` (task waypoints) and its check
    /// against `obstacles` with `margin` (metres).
    pub fn plan(
        &self,
        trajectory: &[Waypoint],
        obstacles: &[Obstacle],
        heights: &[Option<f64>],
        margin: f64,
        mode: ArmMode,
    ) -> Result<ArmPlan, ArmError> {
        let dim = self.frame.dimension();
        for w in trajectory {
            if w.position.len() != dim {
                return Err(ArmError::Unreachable(format!(
                    "waypoint at t={} has {} coordinates, the skill is {dim}-D",
                    w.t,
                    w.position.len()
                )));
            }
        }
        let shapes = self.obstacles(obstacles, heights)?;
        let down = OrientationTarget::Axis {
            tool_axis: Vector3::z(),
            direction: -Vector3::z(),
        };
        let targets: Vec<IkTarget> = trajectory
            .iter()
            .map(|w| IkTarget {
                position: self.frame.to_base(&w.position),
                orientation: down,
            })
            .collect();
        let opts = IkOptions {
            rest: Some(self.rest.clone()),
            ..IkOptions::default()
        };
        let sols = match mode {
            ArmMode::Avoid => {
                let mut avoid = self.avoid.clone();
                avoid.influence = avoid.influence.max(margin + 0.04);
                avoid.critical = avoid.critical.max(margin + 0.005);
                let times: Vec<f64> = trajectory.iter().map(|w| w.t).collect();
                self.chain.ik_path_avoiding(
                    &self.geometry,
                    &targets,
                    Some(&times),
                    &self.rest,
                    &opts,
                    &shapes,
                    &avoid,
                )
            }
            ArmMode::Plain => self.chain.ik_path(&targets, &self.rest, &opts),
        }
        .map_err(|e| ArmError::Unreachable(e.to_string()))?;
        let qs: Vec<Vec<f64>> = sols.into_iter().map(|s| s.q).collect();
        self.verify(trajectory, &qs, &shapes, margin)
    }

    /// Checks a joint trajectory (one configuration per waypoint of
    /// `trajectory`): clearances, limits, tool tilt.
    pub fn verify(
        &self,
        trajectory: &[Waypoint],
        qs: &[Vec<f64>],
        shapes: &[ArmObstacle],
        margin: f64,
    ) -> Result<ArmPlan, ArmError> {
        let chain = &self.chain;
        let n = chain.dof();
        let limits = chain.limits();
        let names = chain.joint_names();
        let err = |e: lfd_kinematics::KinematicsError| ArmError::Unreachable(e.to_string());
        // Clearances at the waypoints and the joint-space midpoints.
        let links = self.geometry.links();
        let mut table = vec![vec![f64::INFINITY; shapes.len()]; links.len()];
        let mut fold = |q: &[f64]| -> Result<(), ArmError> {
            self.geometry
                .fold_clearances(chain, q, shapes, &mut table)
                .map_err(err)
        };
        if !shapes.is_empty() {
            for (k, q) in qs.iter().enumerate() {
                fold(q)?;
                if let Some(next) = qs.get(k + 1) {
                    let mid: Vec<f64> = q.iter().zip(next).map(|(a, b)| 0.5 * (a + b)).collect();
                    fold(&mid)?;
                }
            }
        }
        let mut clearances = Vec::with_capacity(links.len() * shapes.len());
        let (mut min_c, mut worst_link, mut worst_obstacle) =
            (f64::INFINITY, String::new(), String::new());
        for (li, row) in table.iter().enumerate() {
            for (oi, &d) in row.iter().enumerate() {
                clearances.push(LinkClearance {
                    link: links[li].clone(),
                    obstacle_id: shapes[oi].id.clone(),
                    clearance: d,
                });
                if d < min_c {
                    min_c = d;
                    worst_link = links[li].clone();
                    worst_obstacle = shapes[oi].id.clone();
                }
            }
        }
        // Tool tilt.
        let mut tilt: f64 = 0.0;
        for q in qs {
            let tip = chain.fk(q).map_err(err)?;
            let z = tip.rotation * Vector3::z();
            tilt = tilt.max((-z.z).clamp(-1.0, 1.0).acos());
        }
        // Limits and velocities.
        let mut reasons: Vec<String> = Vec::new();
        if min_c < margin - 1e-9 {
            reasons.push(if min_c < 0.0 {
                format!(
                    "link {worst_link} collides with obstacle {worst_obstacle} ({:.1} mm deep)",
                    -min_c * 1e3
                )
            } else {
                format!(
                    "link {worst_link} comes within {:.1} mm of obstacle {worst_obstacle} (margin {:.1} mm)",
                    min_c * 1e3,
                    margin * 1e3
                )
            });
        }
        for q in qs {
            for i in 0..n {
                if q[i] < limits[i].lower - 1e-12 || q[i] > limits[i].upper + 1e-12 {
                    reasons.push(format!("joint {} leaves its limits", names[i]));
                }
            }
        }
        let mut points: Vec<JointPoint> = trajectory
            .iter()
            .zip(qs)
            .map(|(w, q)| JointPoint {
                t: w.t,
                positions: q.clone(),
                velocities: vec![0.0; n],
            })
            .collect();
        let mut vratio: f64 = 0.0;
        let mut vworst = (0.0, 0usize, 0usize);
        for k in 0..qs.len().saturating_sub(1) {
            let dt = trajectory[k + 1].t - trajectory[k].t;
            for i in 0..n {
                let v = (qs[k + 1][i] - qs[k][i]).abs() / dt.max(1e-12);
                let r = v / limits[i].velocity;
                if r > vratio {
                    vratio = r;
                    vworst = (v, i, k);
                }
            }
        }
        for k in 1..qs.len().saturating_sub(1) {
            let dt = trajectory[k + 1].t - trajectory[k - 1].t;
            if dt > 0.0 {
                for i in 0..n {
                    points[k].velocities[i] = (qs[k + 1][i] - qs[k - 1][i]) / dt;
                }
            }
        }
        let executed_duration = executed_duration(qs, trajectory, &limits);
        if vratio > 1.0 {
            reasons.push(format!(
                "joint {} would move at {:.2} rad/s after waypoint {} (limit {:.2} rad/s)",
                names[vworst.1], vworst.0, vworst.2, limits[vworst.1].velocity
            ));
        }
        if tilt > MAX_TOOL_TILT {
            reasons.push(format!(
                "the tool tilts {:.2} degrees from straight down",
                tilt.to_degrees()
            ));
        }
        reasons.dedup();
        Ok(ArmPlan {
            joint_names: names,
            points,
            clearances,
            min_clearance: min_c,
            worst_link,
            worst_obstacle,
            max_tool_tilt: tilt,
            max_velocity_ratio: vratio,
            success: reasons.is_empty(),
            reason: (!reasons.is_empty()).then(|| reasons.join("; ")),
            bent_for_link: String::new(),
            bent_for_obstacle: String::new(),
            executed_duration,
        })
    }
}

/// Rest-to-rest duration of the joint path `qs` at the waypoints' times,
/// timed with the default limits derived from the joints' velocity limits.
fn executed_duration(
    qs: &[Vec<f64>],
    trajectory: &[crate::Waypoint],
    limits: &[lfd_kinematics::JointLimits],
) -> f64 {
    use lfd_kinematics::retime::{Limits, RetimeOptions, retime};
    if qs.len() < 2 {
        return 0.0;
    }
    let nominal: Vec<f64> = trajectory.windows(2).map(|w| w[1].t - w[0].t).collect();
    let urdf: Vec<f64> = limits.iter().map(|l| l.velocity).collect();
    retime(
        qs,
        &nominal,
        &Limits::default_for(&urdf),
        &RetimeOptions::default(),
    )
    .ok()
    .and_then(|t| t.times.last().copied())
    .unwrap_or(0.0)
}

/// Makes the task-space verification tell the whole-arm outcome: a plan whose
/// arm fails is a failure, with the arm's reason added to any other.
pub fn apply_to_verification(v: &mut Verification, arm: &ArmPlan) {
    if arm.success {
        return;
    }
    v.success = false;
    let r = format!("whole arm: {}", arm.reason.as_deref().unwrap_or("failed"));
    v.reason = Some(match v.reason.take() {
        Some(prev) if !prev.is_empty() => format!("{prev}; {r}"),
        _ => r,
    });
}

/// An obstacle as a parry shape in the base frame.
fn obstacle_shape(
    o: &Obstacle,
    frame: TaskFrame,
    height: Option<f64>,
) -> Result<(Isometry3<f64>, SharedShape), ArmError> {
    let bad = |what: &str| ArmError::InvalidObstacle {
        id: o.id.clone(),
        problem: what.to_string(),
    };
    let (origin, tyaw) = match frame {
        TaskFrame::Base => {
            if height.is_some() {
                return Err(bad(
                    "height applies to obstacles of 2-D (table) skills; a 3-D skill gives 3-D shapes",
                ));
            }
            return shape_3d(o);
        }
        TaskFrame::Table { origin, yaw } => (origin, yaw),
    };
    let h = height.unwrap_or(DEFAULT_HEIGHT_2D);
    if !(h.is_finite() && h > 0.0 && h <= MAX_HEIGHT) {
        return Err(bad(&format!(
            "height must be a number in (0, {MAX_HEIGHT}] metres above the table, got {h}"
        )));
    }
    let rot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), tyaw);
    let to_base =
        |x: f64, y: f64, z: f64| Point3::from(Vector3::from(origin) + rot * Vector3::new(x, y, z));
    let p2 = |v: &[f64]| -> Result<(f64, f64), ArmError> {
        if v.len() == 2 {
            Ok((v[0], v[1]))
        } else {
            Err(bad("expected 2 coordinates"))
        }
    };
    let prism = |outline: &[(f64, f64)]| -> Result<SharedShape, ArmError> {
        let pts: Vec<Point3<f64>> = outline
            .iter()
            .flat_map(|&(x, y)| [to_base(x, y, 0.0), to_base(x, y, h)])
            .collect();
        SharedShape::convex_hull(&pts).ok_or_else(|| bad("degenerate outline"))
    };
    // Circumscribed 24-gon, so the prism contains the disc.
    let circle = |cx: f64, cy: f64, r: f64| -> Vec<(f64, f64)> {
        let rr = r / (std::f64::consts::PI / 24.0).cos();
        (0..24)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / 24.0;
                (cx + rr * a.cos(), cy + rr * a.sin())
            })
            .collect()
    };
    Ok(match &o.shape {
        Shape::Sphere { center, radius } => {
            let (x, y) = p2(center)?;
            let c = to_base(x, y, h / 2.0);
            // parry cylinders run along y: turn onto z.
            let iso = Isometry3::from_parts(
                Translation3::from(c.coords),
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2),
            );
            (iso, SharedShape::cylinder(h / 2.0, *radius))
        }
        Shape::Box {
            center,
            half_extents,
            yaw,
            ..
        } => {
            let (x, y) = p2(center)?;
            let (hx, hy) = p2(half_extents)?;
            let c = to_base(x, y, h / 2.0);
            let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), tyaw + yaw);
            (
                Isometry3::from_parts(Translation3::from(c.coords), r),
                SharedShape::cuboid(hx, hy, h / 2.0),
            )
        }
        Shape::Capsule { a, b, radius } => {
            let (ax, ay) = p2(a)?;
            let (bx, by) = p2(b)?;
            let mut outline = circle(ax, ay, *radius);
            outline.extend(circle(bx, by, *radius));
            (Isometry3::identity(), prism(&outline)?)
        }
        Shape::ConvexHull { points } => {
            let outline: Vec<(f64, f64)> =
                points.iter().map(|p| p2(p)).collect::<Result<_, _>>()?;
            (Isometry3::identity(), prism(&outline)?)
        }
    })
}

fn shape_3d(o: &Obstacle) -> Result<(Isometry3<f64>, SharedShape), ArmError> {
    let bad = |what: &str| ArmError::InvalidObstacle {
        id: o.id.clone(),
        problem: what.to_string(),
    };
    let p3 = |v: &[f64]| -> Result<Point3<f64>, ArmError> {
        if v.len() == 3 {
            Ok(Point3::new(v[0], v[1], v[2]))
        } else {
            Err(bad("expected 3 coordinates"))
        }
    };
    Ok(match &o.shape {
        Shape::Sphere { center, radius } => (
            Isometry3::from(p3(center)?.coords),
            SharedShape::ball(*radius),
        ),
        Shape::Box {
            center,
            half_extents,
            orientation,
            ..
        } => {
            let c = p3(center)?;
            let h = p3(half_extents)?;
            let r = match orientation {
                Some([x, y, z, w]) => {
                    UnitQuaternion::from_quaternion(Quaternion::new(*w, *x, *y, *z))
                }
                None => UnitQuaternion::identity(),
            };
            (
                Isometry3::from_parts(Translation3::from(c.coords), r),
                SharedShape::cuboid(h.x, h.y, h.z),
            )
        }
        Shape::Capsule { a, b, radius } => (
            Isometry3::identity(),
            SharedShape::capsule(p3(a)?, p3(b)?, *radius),
        ),
        Shape::ConvexHull { points } => {
            let pts: Vec<Point3<f64>> = points.iter().map(|p| p3(p)).collect::<Result<_, _>>()?;
            (
                Isometry3::identity(),
                SharedShape::convex_hull(&pts).ok_or_else(|| bad("degenerate convex hull"))?,
            )
        }
    })
}
