//! Obstacles from `visualization_msgs/MarkerArray`, the message perception
//! nodes publish for RViz (`--obstacle-topic`). Pure (no I/O).
//!
//! Marker types and the obstacles they become (in the robot's base frame):
//! - `SPHERE` (2): a sphere of radius max(scale)/2 (an ellipsoid inside its
//!   largest ball);
//! - `CUBE` (1): a box with half extents scale/2 and the marker's orientation;
//! - `CYLINDER` (3): a capsule along the marker's z axis from −scale.z/2 to
//!   +scale.z/2, radius max(scale.x, scale.y)/2 (its round caps cover the
//!   cylinder's edges);
//! - every other type (arrows, lines, text, meshes, …) is not an obstacle and
//!   is skipped.
//!
//! Actions: ADD/MODIFY (0) sets the marker with that `ns` and `id`, DELETE (2)
//! removes it, DELETEALL (3) removes every marker. The obstacle id is
//! `ns/id` (`marker/id` when `ns` is empty). Markers in another frame than the
//! base frame (empty `frame_id` counts as the base frame) are skipped: the
//! bridge has no transform tree.
//!
//! For a 2-D (table) skill each shape is projected onto the table plane in
//! the task frame: a sphere becomes a disc, a box the convex hull of its
//! eight corners, a capsule a 2-D capsule between its projected end points.
//! That is conservative: a projected shape blocks the tool at any height.
use std::collections::BTreeMap;

use lfd_kinematics::nalgebra::{Quaternion, Rotation3, UnitQuaternion, Vector3};
use lfd_plan::{Obstacle, Shape};

use crate::msgs::visualization_msgs::{Marker, MarkerArray};
use crate::plan::Table;

const CUBE: i32 = 1;
const SPHERE: i32 = 2;
const CYLINDER: i32 = 3;
const DELETE: i32 = 2;
const DELETEALL: i32 = 3;

/// The obstacles the markers seen so far describe, keyed by `ns/id`.
#[derive(Debug, Default)]
pub struct MarkerScene {
    /// The robot's base link: the one frame markers may be in.
    pub base_frame: String,
    shapes: BTreeMap<String, Obstacle>,
    /// Markers skipped (type or frame), for one warning each.
    pub skipped: BTreeMap<String, String>,
    /// MarkerArray messages applied so far.
    pub arrays: u64,
}

fn key(m: &Marker) -> String {
    let ns = if m.ns.is_empty() { "marker" } else { &m.ns };
    format!("{ns}/{}", m.id)
}

impl MarkerScene {
    /// No markers yet; markers must be in `base_frame`.
    pub fn new(base_frame: &str) -> Self {
        Self {
            base_frame: base_frame.to_string(),
            ..Default::default()
        }
    }

    /// Applies one MarkerArray.
    pub fn apply(&mut self, array: &MarkerArray) {
        self.arrays += 1;
        let base_frame = self.base_frame.clone();
        for m in &array.markers {
            let k = key(m);
            match m.action {
                DELETEALL => self.shapes.clear(),
                DELETE => {
                    self.shapes.remove(&k);
                }
                _ => {
                    let frame = m.header.frame_id.trim_start_matches('/');
                    if !frame.is_empty() && frame != base_frame.as_str() {
                        self.shapes.remove(&k);
                        self.skipped.insert(
                            k,
                            format!("frame {frame:?} is not the base frame {base_frame:?}"),
                        );
                        continue;
                    }
                    match shape_of(m) {
                        Some(shape) => {
                            let o = Obstacle {
                                id: k.clone(),
                                shape,
                            };
                            if o.validate(3).is_ok() {
                                self.shapes.insert(k, o);
                            } else {
                                self.shapes.remove(&k);
                                self.skipped.insert(k, "not finite or of zero size".into());
                            }
                        }
                        None => {
                            self.shapes.remove(&k);
                            self.skipped
                                .insert(k, format!("type {} is not a solid", m.r#type));
                        }
                    }
                }
            }
        }
    }

    /// The obstacles in the skill's task frame: 3-D as they are, 2-D
    /// projected onto the table (module docs).
    pub fn obstacles(&self, table: Option<Table>) -> Vec<Obstacle> {
        self.shapes
            .values()
            .map(|o| match table {
                Some(t) => project(o, t),
                None => o.clone(),
            })
            .collect()
    }
}

fn shape_of(m: &Marker) -> Option<Shape> {
    let p = &m.pose.position;
    let c = vec![p.x, p.y, p.z];
    let s = [m.scale.x, m.scale.y, m.scale.z];
    let q = &m.pose.orientation;
    // An all-zero quaternion (a common default) means no rotation.
    let q = if q.x == 0.0 && q.y == 0.0 && q.z == 0.0 && q.w == 0.0 {
        [0.0, 0.0, 0.0, 1.0]
    } else {
        [q.x, q.y, q.z, q.w]
    };
    match m.r#type {
        SPHERE => Some(Shape::Sphere {
            center: c,
            radius: s.iter().copied().fold(0.0, f64::max) / 2.0,
        }),
        CUBE => Some(Shape::Box {
            center: c,
            half_extents: s.iter().map(|x| x / 2.0).collect(),
            yaw: 0.0,
            orientation: Some(q),
        }),
        CYLINDER => {
            let r = rotation(q);
            let axis = r * Vector3::new(0.0, 0.0, s[2] / 2.0);
            Some(Shape::Capsule {
                a: (0..3).map(|i| c[i] - axis[i]).collect(),
                b: (0..3).map(|i| c[i] + axis[i]).collect(),
                radius: s[0].max(s[1]) / 2.0,
            })
        }
        _ => None,
    }
}

fn rotation(q: [f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2]))
}

/// A base-frame point in the table's task frame (x, y).
fn to_task(p: &[f64], t: Table) -> Vec<f64> {
    let r = Rotation3::from_axis_angle(&Vector3::z_axis(), -t.yaw);
    let v = r * Vector3::new(p[0] - t.origin[0], p[1] - t.origin[1], p[2] - t.origin[2]);
    vec![v.x, v.y]
}

/// The shape's footprint on the table plane, in the task frame.
fn project(o: &Obstacle, t: Table) -> Obstacle {
    let shape = match &o.shape {
        Shape::Sphere { center, radius } => Shape::Sphere {
            center: to_task(center, t),
            radius: *radius,
        },
        Shape::Capsule { a, b, radius } => Shape::Capsule {
            a: to_task(a, t),
            b: to_task(b, t),
            radius: *radius,
        },
        Shape::Box {
            center,
            half_extents: h,
            orientation,
            ..
        } => {
            let r = rotation(orientation.unwrap_or([0.0, 0.0, 0.0, 1.0]));
            let mut points = Vec::with_capacity(8);
            for sx in [-1.0, 1.0] {
                for sy in [-1.0, 1.0] {
                    for sz in [-1.0, 1.0] {
                        let v = r * Vector3::new(sx * h[0], sy * h[1], sz * h[2]);
                        points.push(to_task(
                            &[center[0] + v.x, center[1] + v.y, center[2] + v.z],
                            t,
                        ));
                    }
                }
            }
            Shape::ConvexHull { points }
        }
        Shape::ConvexHull { points } => Shape::ConvexHull {
            points: points.iter().map(|p| to_task(p, t)).collect(),
        },
    };
    Obstacle {
        id: o.id.clone(),
        shape,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msgs::{geometry_msgs, std_msgs};

    fn marker(id: i32, type_: i32, action: i32, at: [f64; 3], scale: [f64; 3]) -> Marker {
        Marker {
            header: std_msgs::Header {
                frame_id: "base".into(),
                ..Default::default()
            },
            ns: "cam".into(),
            id,
            r#type: type_,
            action,
            pose: geometry_msgs::Pose {
                position: geometry_msgs::Point {
                    x: at[0],
                    y: at[1],
                    z: at[2],
                },
                orientation: geometry_msgs::Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                    w: 1.0,
                },
            },
            scale: geometry_msgs::Vector3 {
                x: scale[0],
                y: scale[1],
                z: scale[2],
            },
            ..Default::default()
        }
    }

    fn array(markers: Vec<Marker>) -> MarkerArray {
        MarkerArray { markers }
    }

    #[test]
    fn solids_become_obstacles_and_actions_apply() {
        let mut s = MarkerScene::new("base");
        s.apply(&array(vec![
            marker(1, SPHERE, 0, [0.6, 0.1, 0.1], [0.02, 0.04, 0.02]),
            marker(2, CUBE, 0, [0.7, 0.0, 0.1], [0.02, 0.04, 0.06]),
            marker(3, CYLINDER, 0, [0.5, 0.0, 0.1], [0.02, 0.02, 0.1]),
            marker(4, 9, 0, [0.5, 0.0, 0.1], [0.02, 0.02, 0.1]),
        ]));
        let o = s.obstacles(None);
        assert_eq!(o.len(), 3);
        assert_eq!(o[0].id, "cam/1");
        assert!(
            matches!(&o[0].shape, Shape::Sphere { radius, .. } if (*radius - 0.02).abs() < 1e-12)
        );
        assert!(
            matches!(&o[1].shape, Shape::Box { half_extents, .. } if half_extents == &vec![0.01, 0.02, 0.03])
        );
        match &o[2].shape {
            Shape::Capsule { a, b, radius } => {
                assert!((a[2] - 0.05).abs() < 1e-12 && (b[2] - 0.15).abs() < 1e-12);
                assert!((radius - 0.01).abs() < 1e-12);
            }
            other => panic!("{other:?}"),
        }
        assert!(s.skipped.contains_key("cam/4"));
        // a move replaces, a delete removes, a delete-all clears
        s.apply(&array(vec![marker(
            1,
            SPHERE,
            0,
            [0.6, 0.2, 0.1],
            [0.02; 3],
        )]));
        assert!(
            matches!(&s.obstacles(None)[0].shape, Shape::Sphere { center, .. } if center[1] == 0.2)
        );
        s.apply(&array(vec![marker(2, CUBE, DELETE, [0.0; 3], [0.0; 3])]));
        assert_eq!(s.obstacles(None).len(), 2);
        s.apply(&array(vec![marker(0, 0, DELETEALL, [0.0; 3], [0.0; 3])]));
        assert!(s.obstacles(None).is_empty());
    }

    #[test]
    fn other_frames_and_bad_numbers_are_skipped() {
        let mut s = MarkerScene::new("base");
        let mut m = marker(1, SPHERE, 0, [0.6, 0.1, 0.1], [0.02; 3]);
        m.header.frame_id = "camera_link".into();
        let bad = marker(2, SPHERE, 0, [f64::NAN, 0.1, 0.1], [0.02; 3]);
        let zero = marker(3, CUBE, 0, [0.6, 0.1, 0.1], [0.0, 0.02, 0.02]);
        s.apply(&array(vec![m, bad, zero]));
        assert!(s.obstacles(None).is_empty());
        assert_eq!(s.skipped.len(), 3);
    }

    #[test]
    fn table_skills_get_the_footprint_in_the_task_frame() {
        let t = Table {
            origin: [0.6, 0.0, 0.1],
            yaw: std::f64::consts::FRAC_PI_2,
        };
        let mut s = MarkerScene::new("base");
        s.apply(&array(vec![
            marker(1, SPHERE, 0, [0.6, 0.05, 0.3], [0.02; 3]),
            marker(2, CUBE, 0, [0.7, 0.0, 0.1], [0.02, 0.04, 0.06]),
        ]));
        let o = s.obstacles(Some(t));
        // base +y is task +x when the task frame is turned by 90°
        match &o[0].shape {
            Shape::Sphere { center, .. } => {
                assert!(
                    (center[0] - 0.05).abs() < 1e-12 && center[1].abs() < 1e-12,
                    "{center:?}"
                );
            }
            other => panic!("{other:?}"),
        }
        match &o[1].shape {
            Shape::ConvexHull { points } => {
                assert_eq!(points.len(), 8);
                let xs: Vec<f64> = points.iter().map(|p| p[0]).collect();
                let ys: Vec<f64> = points.iter().map(|p| p[1]).collect();
                let span = |v: &[f64]| {
                    v.iter().copied().fold(f64::MIN, f64::max)
                        - v.iter().copied().fold(f64::MAX, f64::min)
                };
                // the base-frame x extent (0.02) is the task frame's y extent
                assert!((span(&xs) - 0.04).abs() < 1e-12 && (span(&ys) - 0.02).abs() < 1e-12);
            }
            other => panic!("{other:?}"),
        }
    }
}
