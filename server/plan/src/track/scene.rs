//! The scene as the tracker sees it: each obstacle at its current pose with
//! a velocity (sent by the client, or estimated from its recent poses),
//! predicted to move on at that velocity over the horizon. The future part
//! of any scripted motion is never seen.
//!
//! Clearance of a plan against a moving obstacle is exact in space and
//! time: between two control ticks both the tool and the predicted obstacle
//! move linearly, so the tool's path relative to the obstacle is a segment,
//! and its signed distance to the obstacle's shape at the current pose is
//! the smallest clearance over that interval.
use super::timing::Sample;
use crate::geometry::{V3, point_segment_distance};
use crate::{Collider, Obstacle, PlanError, Shape};
use std::collections::HashMap;

/// An obstacle slower than this is static for the path planner, m/s.
pub(crate) const STATIC_SPEED: f64 = 0.003;
/// A static obstacle becomes moving only above this speed, m/s: the band
/// between the two keeps an obstacle near the threshold (or a noisy
/// estimate of one) from flipping between a detour and a wait every update.
pub(crate) const MOVING_SPEED: f64 = 2.0 * STATIC_SPEED;

/// An obstacle at its current pose, with its predicted velocity.
#[derive(Debug, Clone)]
pub(crate) struct Tracked {
    /// The obstacle at its current pose.
    pub(crate) obstacle: Obstacle,
    collider: Collider,
    center: V3,
    radius: f64,
    /// Predicted velocity, m/s.
    pub(crate) velocity: V3,
    /// Whether the velocity was estimated (not sent).
    pub(crate) estimated: bool,
    /// Whether the path planner treats it as static (see [`MOVING_SPEED`]).
    stationary: bool,
}

fn v3(p: &[f64]) -> V3 {
    V3::from_fn(|i, _| p.get(i).copied().unwrap_or(0.0))
}

/// A point that moves with the shape (its pose reference).
pub(crate) fn anchor(o: &Obstacle) -> V3 {
    match &o.shape {
        Shape::Sphere { center, .. } | Shape::Box { center, .. } => v3(center),
        Shape::Capsule { a, .. } => v3(a),
        Shape::ConvexHull { points } => points.first().map(|p| v3(p)).unwrap_or_default(),
    }
}

/// A ball containing the shape.
fn bounding_ball(o: &Obstacle) -> (V3, f64) {
    match &o.shape {
        Shape::Sphere { center, radius } => (v3(center), *radius),
        Shape::Box {
            center,
            half_extents,
            ..
        } => (v3(center), v3(half_extents).norm()),
        Shape::Capsule { a, b, radius } => {
            let (a, b) = (v3(a), v3(b));
            ((a + b) * 0.5, (b - a).norm() * 0.5 + radius)
        }
        Shape::ConvexHull { points } => {
            let c = points.iter().map(|p| v3(p)).sum::<V3>() / points.len().max(1) as f64;
            let r = points
                .iter()
                .map(|p| (v3(p) - c).norm())
                .fold(0.0, f64::max);
            (c, r)
        }
    }
}

impl Tracked {
    /// Compiles `obstacle` (validated for `dim`) with `velocity`.
    pub(crate) fn new(
        obstacle: Obstacle,
        dim: usize,
        velocity: V3,
        estimated: bool,
    ) -> Result<Self, PlanError> {
        let collider = Collider::new(&obstacle, dim)?;
        let (center, radius) = bounding_ball(&obstacle);
        Ok(Self {
            obstacle,
            collider,
            center,
            radius,
            velocity,
            estimated,
            stationary: velocity.norm() < STATIC_SPEED,
        })
    }

    /// Sets whether the path planner treats it as static, given whether it
    /// was static at its last update (`None`: new) and its velocity now: a
    /// static obstacle stays static up to [`MOVING_SPEED`], a moving one
    /// moving down to [`STATIC_SPEED`].
    pub(crate) fn classify(&mut self, was_static: Option<bool>) {
        let speed = self.velocity.norm();
        self.stationary = match was_static {
            Some(true) => speed < MOVING_SPEED,
            Some(false) | None => speed < STATIC_SPEED,
        };
    }

    /// Whether the path planner treats it as static.
    pub(crate) fn is_static(&self) -> bool {
        self.stationary
    }

    /// Signed clearance (tool surface to obstacle surface) of the tool moving
    /// linearly from `a` at `ta` to `b` at `tb`, the obstacle predicted from
    /// its pose at `t_now` (held after `t_until`). `None` when a cheap bound
    /// shows it is at least `enough`.
    fn clearance(
        &self,
        a: &Sample,
        b: &Sample,
        t_now: f64,
        t_until: f64,
        tool: f64,
        enough: f64,
    ) -> Option<f64> {
        let off = |t: f64| self.velocity * (t.min(t_until) - t_now).max(0.0);
        let qa = a.p - off(a.t);
        let qb = b.p - off(b.t);
        let lower = point_segment_distance(&self.center, &qa, &qb) - self.radius - tool;
        if lower >= enough {
            return None;
        }
        Some(self.collider.segment_distance(qa.as_slice(), qb.as_slice()) - tool)
    }
}

/// Smallest clearance of `plan` (from index `from`, ticks up to `t_end`)
/// against `o`, exact; +∞ if nothing comes closer than `cap`.
pub(crate) fn min_clearance(
    plan: &[Sample],
    o: &Tracked,
    t_now: f64,
    t_until: f64,
    t_end: f64,
    tool: f64,
    cap: f64,
) -> f64 {
    let mut best = cap;
    for w in plan.windows(2) {
        if w[0].t > t_end {
            break;
        }
        if let Some(c) = o.clearance(&w[0], &w[1], t_now, t_until, tool, best) {
            best = best.min(c);
        }
    }
    if plan.len() == 1
        && let Some(c) = o.clearance(&plan[0], &plan[0], t_now, t_until, tool, best)
    {
        best = best.min(c);
    }
    if best >= cap { f64::INFINITY } else { best }
}

/// Whether `plan` keeps at least `need(o)` from every obstacle up to `t_end`.
/// Returns the first obstacle index that it does not.
pub(crate) fn first_violation(
    plan: &[Sample],
    scene: &[Tracked],
    need: &[f64],
    t_now: f64,
    t_end: f64,
    tool: f64,
) -> Option<usize> {
    for w in plan.windows(2) {
        if w[0].t > t_end {
            break;
        }
        for (i, o) in scene.iter().enumerate() {
            if let Some(c) = o.clearance(&w[0], &w[1], t_now, t_end, tool, need[i])
                && c < need[i]
            {
                return Some(i);
            }
        }
    }
    None
}

/// Velocity of each obstacle estimated from its recent poses (its anchor
/// point), for clients that send poses only.
#[derive(Debug, Clone, Default)]
pub(crate) struct VelocityEstimator {
    history: HashMap<String, Seen>,
}

/// What the estimator keeps of one obstacle.
#[derive(Debug, Clone, Default)]
struct Seen {
    /// Distinct poses (anchor points) with the time each was first seen.
    poses: Vec<(f64, V3)>,
    /// Whether it was static at its last update (`None` before the first).
    was_static: Option<bool>,
}

/// Poses older than this are dropped, seconds.
const HISTORY_S: f64 = 0.1;
/// The estimate spans at least this much time, seconds.
const MIN_SPAN_S: f64 = 0.03;
/// A pose repeated within this long adds no sample, seconds.
const REPEAT_S: f64 = 0.05;

impl VelocityEstimator {
    /// Records `o` at time `t` and returns its estimated velocity: the
    /// least-squares slope of its distinct poses over the last
    /// [`HISTORY_S`], each at the time it was first seen. A pose source
    /// slower than the updates repeats poses; counting the repeats would
    /// turn its motion into a staircase whose two-point slopes swing by the
    /// source's period over the window. A pose unchanged for [`REPEAT_S`]
    /// is a pose again (the obstacle has stopped).
    pub(crate) fn observe(&mut self, o: &Obstacle, t: f64) -> V3 {
        let h = &mut self.history.entry(o.id.clone()).or_default().poses;
        h.retain(|(tt, _)| *tt >= t - HISTORY_S && *tt < t);
        let p = anchor(o);
        let repeat = h.last().is_some_and(|(tl, q)| *q == p && t - tl < REPEAT_S);
        if !repeat {
            h.push((t, p));
        }
        let (t0, p0) = h[0];
        let (t1, p1) = h[h.len() - 1];
        if t1 - t0 < MIN_SPAN_S {
            // too short a span for a slope: the two-point difference
            return if t1 > t0 {
                (p1 - p0) / (t1 - t0)
            } else {
                V3::zeros()
            };
        }
        let n = h.len() as f64;
        let tm = h.iter().map(|(tt, _)| tt).sum::<f64>() / n;
        let pm = h.iter().map(|(_, q)| q).sum::<V3>() / n;
        let (mut num, mut den) = (V3::zeros(), 0.0);
        for (tt, q) in h.iter() {
            num += (q - pm) * (tt - tm);
            den += (tt - tm).powi(2);
        }
        num / den
    }

    /// Classifies `t` (obstacle `id`) as static or moving from its class at
    /// the last update ([`Tracked::classify`]) and remembers the class.
    pub(crate) fn classify(&mut self, id: &str, t: &mut Tracked) {
        let seen = self.history.entry(id.to_string()).or_default();
        t.classify(seen.was_static);
        seen.was_static = Some(t.is_static());
    }

    /// Forgets obstacles not in `ids`.
    pub(crate) fn keep(&mut self, ids: &[&str]) {
        self.history.retain(|k, _| ids.contains(&k.as_str()));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn disc(x: f64, y: f64, r: f64) -> Obstacle {
        Obstacle {
            id: "d".into(),
            shape: Shape::Sphere {
                center: vec![x, y],
                radius: r,
            },
        }
    }

    fn s(t: f64, x: f64, y: f64) -> Sample {
        Sample {
            t,
            s: 0.0,
            p: V3::new(x, y, 0.0),
        }
    }

    #[test]
    fn swept_in_space_and_time() {
        // the disc crosses y = 0 at x = 0.5 from below at 0.1 m/s, at t = 1 s
        let o = Tracked::new(disc(0.5, -0.1, 0.02), 2, V3::new(0.0, 0.1, 0.0), false).unwrap();
        // a tool passing x = 0.5 at t = 1 collides, passing at t = 3 does not
        let early = [s(0.9, 0.45, 0.0), s(1.1, 0.55, 0.0)];
        let late = [s(2.9, 0.45, 0.0), s(3.1, 0.55, 0.0)];
        assert!(min_clearance(&early, &o, 0.0, 10.0, 10.0, 0.004, 1.0) < 0.0);
        let c = min_clearance(&late, &o, 0.0, 10.0, 10.0, 0.004, 1.0);
        // relative to the disc the tool moves from (0.45, −0.29) to
        // (0.55, −0.31); the disc's centre is at (0.5, −0.1)
        let (qa, qb, m) = (
            V3::new(0.45, -0.29, 0.0),
            V3::new(0.55, -0.31, 0.0),
            V3::new(0.5, -0.1, 0.0),
        );
        let want = point_segment_distance(&m, &qa, &qb) - 0.02 - 0.004;
        assert!((c - want).abs() < 1e-9, "{c} vs {want}");
        // held after t_until = 1: the disc stays on the line
        assert!(min_clearance(&late, &o, 0.0, 1.0, 10.0, 0.004, 1.0) < 0.0);
        assert_eq!(
            first_violation(&early, &[o], &[0.001], 0.0, 10.0, 0.004),
            Some(0)
        );
    }

    #[test]
    fn estimates_velocity_from_recent_poses() {
        let mut e = VelocityEstimator::default();
        let mut v = V3::zeros();
        for k in 0..10 {
            let t = k as f64 * 0.01;
            v = e.observe(&disc(0.05 * t, 0.0, 0.01), t);
        }
        assert!((v.x - 0.05).abs() < 1e-9 && v.y.abs() < 1e-12, "{v}");
    }

    #[test]
    fn repeated_poses_of_a_slow_source_average_out() {
        // 100 Hz updates of a 50 Hz pose source moving at 4 mm/s: each pose
        // arrives twice; the two-point difference over the window swings by
        // a fifth of the speed, the slope by much less
        let mut e = VelocityEstimator::default();
        let (mut lo, mut hi) = (f64::INFINITY, 0.0_f64);
        for k in 0..200 {
            let t = k as f64 * 0.01;
            let seen = (k / 2 * 2) as f64 * 0.01;
            let v = e.observe(&disc(0.004 * seen, 0.0, 0.01), t).x;
            if k >= 20 {
                (lo, hi) = (lo.min(v), hi.max(v));
            }
        }
        assert!(lo > 0.0039 && hi < 0.0041, "{lo} .. {hi}");
        // a source that stops reads as stopped within the window
        let mut v = V3::zeros();
        for k in 0..30 {
            v = e.observe(&disc(0.008, 0.0, 0.01), 2.0 + k as f64 * 0.01);
        }
        assert!(v.norm() < 1e-12, "{v}");
    }

    #[test]
    fn the_static_class_holds_inside_the_band() {
        let at = |speed: f64| Tracked::new(disc(0.0, 0.0, 0.01), 2, V3::new(speed, 0.0, 0.0), true);
        let class = |speed: f64, was: Option<bool>| {
            let mut t = at(speed).unwrap();
            t.classify(was);
            t.is_static()
        };
        let mid = 0.5 * (STATIC_SPEED + MOVING_SPEED);
        // new obstacles: the plain threshold
        assert!(!class(mid, None));
        assert!(class(0.5 * STATIC_SPEED, None));
        // inside the band each keeps its class
        assert!(class(mid, Some(true)));
        assert!(!class(mid, Some(false)));
        // outside it the speed decides
        assert!(!class(1.1 * MOVING_SPEED, Some(true)));
        assert!(class(0.9 * STATIC_SPEED, Some(false)));
    }
}
