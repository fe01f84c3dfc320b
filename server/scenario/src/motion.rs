//! Moving obstacles: a piecewise-linear offset of an obstacle's whole shape
//! over time (`"motion": [[t, dx, dy(, dz)], ...]`, seconds from the start
//! of execution).
//!
//! The written shape is the pose at offset 0. At time t the shape is moved
//! by the offset interpolated linearly between the entries; before the first
//! entry and after the last the offset is held. Entries are non-empty, with
//! strictly increasing t ≥ 0.
use crate::ScenarioError;
use crate::json::P;
use lfd_plan::{Obstacle, Shape};
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// One entry of a motion: the offset at time `t`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MotionEntry {
    /// Seconds from the start of execution.
    pub t: f64,
    /// Offset of the whole shape, metres (the scene's dimension).
    pub offset: Vec<f64>,
}

/// A validated piecewise-linear motion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Motion {
    entries: Vec<MotionEntry>,
}

impl Motion {
    /// The entries, in increasing time.
    pub fn entries(&self) -> &[MotionEntry] {
        &self.entries
    }

    /// Validates entries (non-empty, same dimension, finite, strictly
    /// increasing t ≥ 0) for a scene of dimension `dim`.
    pub fn new(entries: Vec<MotionEntry>, dim: usize) -> Result<Self, String> {
        if entries.is_empty() {
            return Err("a motion needs at least one entry [t, offset...]".into());
        }
        let mut last = f64::NEG_INFINITY;
        for (i, e) in entries.iter().enumerate() {
            if e.offset.len() != dim {
                return Err(format!(
                    "entry {i}: expected {dim} offset coordinates, got {}",
                    e.offset.len()
                ));
            }
            if !e.t.is_finite() || e.offset.iter().any(|x| !x.is_finite()) {
                return Err(format!("entry {i}: all numbers must be finite"));
            }
            if e.t < 0.0 {
                return Err(format!("entry {i}: t must be ≥ 0, got {}", e.t));
            }
            if e.t <= last {
                return Err(format!(
                    "entry {i}: t must be strictly greater than the previous entry's ({last}), got {}",
                    e.t
                ));
            }
            last = e.t;
        }
        Ok(Self { entries })
    }

    /// Time of the last entry: after it the obstacle stays where it is.
    pub fn end(&self) -> f64 {
        self.entries.last().map(|e| e.t).unwrap_or(0.0)
    }

    /// The entry times (the breakpoints of the offset).
    pub fn times(&self) -> impl Iterator<Item = f64> + '_ {
        self.entries.iter().map(|e| e.t)
    }

    /// The offset at time `t` (linear between entries, held outside).
    pub fn offset_at(&self, t: f64) -> Vec<f64> {
        let e = &self.entries;
        let first = &e[0];
        if t <= first.t {
            return first.offset.clone();
        }
        for w in e.windows(2) {
            if t <= w[1].t {
                let u = (t - w[0].t) / (w[1].t - w[0].t);
                return w[0]
                    .offset
                    .iter()
                    .zip(&w[1].offset)
                    .map(|(a, b)| a + u * (b - a))
                    .collect();
            }
        }
        e[e.len() - 1].offset.clone()
    }

    /// The velocity at time `t`: the slope of the segment that holds `t`
    /// (the later one at a breakpoint); zero outside the entries.
    pub fn velocity_at(&self, t: f64) -> Vec<f64> {
        for w in self.entries.windows(2) {
            if t >= w[0].t && t < w[1].t {
                let dt = w[1].t - w[0].t;
                return w[0]
                    .offset
                    .iter()
                    .zip(&w[1].offset)
                    .map(|(a, b)| (b - a) / dt)
                    .collect();
            }
        }
        vec![0.0; self.entries[0].offset.len()]
    }

    /// Largest speed over the motion's segments, m/s.
    pub fn peak_speed(&self) -> f64 {
        self.entries
            .windows(2)
            .map(|w| {
                let d2: f64 = w[0]
                    .offset
                    .iter()
                    .zip(&w[1].offset)
                    .map(|(a, b)| (b - a) * (b - a))
                    .sum();
                d2.sqrt() / (w[1].t - w[0].t)
            })
            .fold(0.0, f64::max)
    }
}

/// `obstacle` with its whole shape moved by `offset`.
pub fn translated(obstacle: &Obstacle, offset: &[f64]) -> Obstacle {
    let add = |p: &[f64]| -> Vec<f64> {
        p.iter()
            .enumerate()
            .map(|(i, x)| x + offset.get(i).copied().unwrap_or(0.0))
            .collect()
    };
    let shape = match &obstacle.shape {
        Shape::Sphere { center, radius } => Shape::Sphere {
            center: add(center),
            radius: *radius,
        },
        Shape::Box {
            center,
            half_extents,
            yaw,
            orientation,
        } => Shape::Box {
            center: add(center),
            half_extents: half_extents.clone(),
            yaw: *yaw,
            orientation: *orientation,
        },
        Shape::Capsule { a, b, radius } => Shape::Capsule {
            a: add(a),
            b: add(b),
            radius: *radius,
        },
        Shape::ConvexHull { points } => Shape::ConvexHull {
            points: points.iter().map(|p| add(p)).collect(),
        },
    };
    Obstacle {
        shape,
        ..obstacle.clone()
    }
}

/// Parses `key` = `[[t, dx, dy(, dz)], ...]`.
pub(crate) fn parse_motion(
    p: &P,
    key: &str,
    v: &Value,
    dim: usize,
) -> Result<Motion, ScenarioError> {
    let arr = p.arr(key, v)?;
    if arr.is_empty() {
        return Err(p.err(key, "a motion needs at least one entry [t, dx, dy(, dz)]"));
    }
    let mut entries = Vec::with_capacity(arr.len());
    let mut last = f64::NEG_INFINITY;
    for (i, e) in arr.iter().enumerate() {
        let ek = format!("{key}[{i}]");
        let want = if dim == 2 {
            "[t, dx, dy]"
        } else {
            "[t, dx, dy, dz]"
        };
        let row = p.vec(&ek, e, dim + 1).map_err(|_| {
            p.err(
                &ek,
                format!(
                    "expected {} numbers {want}, got {}",
                    dim + 1,
                    crate::json::short(e)
                ),
            )
        })?;
        let t = row[0];
        if t < 0.0 {
            return Err(p.err(&format!("{ek}[0]"), format!("t must be ≥ 0, got {t}")));
        }
        if t <= last {
            return Err(p.err(
                &format!("{ek}[0]"),
                format!("t must be strictly greater than the previous entry's ({last}), got {t}"),
            ));
        }
        last = t;
        entries.push(MotionEntry {
            t,
            offset: row[1..].to_vec(),
        });
    }
    Motion::new(entries, dim).map_err(|e| p.err(key, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m() -> Motion {
        Motion::new(
            vec![
                MotionEntry {
                    t: 1.0,
                    offset: vec![0.0, 0.0],
                },
                MotionEntry {
                    t: 3.0,
                    offset: vec![0.1, -0.2],
                },
            ],
            2,
        )
        .unwrap()
    }

    #[test]
    fn held_outside_linear_between() {
        let m = m();
        assert_eq!(m.offset_at(0.0), vec![0.0, 0.0]);
        assert_eq!(m.offset_at(9.0), vec![0.1, -0.2]);
        let o = m.offset_at(2.0);
        assert!((o[0] - 0.05).abs() < 1e-15 && (o[1] + 0.1).abs() < 1e-15);
        assert_eq!(m.velocity_at(0.5), vec![0.0, 0.0]);
        assert_eq!(m.velocity_at(1.0), vec![0.05, -0.1]);
        assert_eq!(m.velocity_at(3.0), vec![0.0, 0.0]);
        assert!((m.peak_speed() - 0.05f64.hypot(0.1)).abs() < 1e-15);
        assert_eq!(m.end(), 3.0);
    }

    #[test]
    fn rejects_bad_entries() {
        let e = |t: f64, x: f64| MotionEntry {
            t,
            offset: vec![x, 0.0],
        };
        assert!(Motion::new(vec![], 2).is_err());
        assert!(Motion::new(vec![e(-1.0, 0.0)], 2).is_err());
        assert!(Motion::new(vec![e(1.0, 0.0), e(1.0, 1.0)], 2).is_err());
        assert!(Motion::new(vec![e(0.0, 0.0)], 3).is_err());
        assert!(Motion::new(vec![e(0.0, f64::NAN)], 2).is_err());
    }

    #[test]
    fn translation_moves_every_point() {
        let o = Obstacle {
            id: "c".into(),
            shape: Shape::Capsule {
                a: vec![0.0, 0.0],
                b: vec![1.0, 0.0],
                radius: 0.1,
            },
        };
        match translated(&o, &[0.5, 0.25]).shape {
            Shape::Capsule { a, b, radius } => {
                assert_eq!((a, b, radius), (vec![0.5, 0.25], vec![1.5, 0.25], 0.1));
            }
            _ => unreachable!(),
        }
    }
}
