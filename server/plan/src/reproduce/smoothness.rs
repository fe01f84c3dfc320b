//! Smoothness figures of a timed path, computed the way an outside check
//! does from `t` and `position` alone: the largest turn between
//! consecutive 0.5 mm chords, and the peak acceleration and jerk from
//! divided differences of the waypoints at their own time stamps.
use super::scene::v3;
use crate::geometry::V3;
use serde::{Deserialize, Serialize};

/// Chord length of the turn measure, metres.
pub const TURN_CHORD: f64 = 5e-4;

/// Smoothness of a timed path.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Smoothness {
    /// Largest turn between consecutive [`TURN_CHORD`] chords, radians.
    pub max_turn: f64,
    /// Largest |acceleration| (second divided differences), m/s².
    pub peak_acceleration: f64,
    /// Largest |jerk| (third divided differences), m/s³.
    pub peak_jerk: f64,
}

/// Largest turn between consecutive chords of length `chord` along the
/// polyline (resampled by arc length; a path shorter than two chords has 0).
pub(crate) fn max_turn(path: &[V3], chord: f64) -> f64 {
    let mut pts: Vec<V3> = Vec::with_capacity(path.len() * 2);
    let Some(first) = path.first() else {
        return 0.0;
    };
    pts.push(*first);
    let mut carry = 0.0; // arc length since the last sample
    for w in path.windows(2) {
        let seg = w[1] - w[0];
        let len = seg.norm();
        if len <= 0.0 {
            continue;
        }
        let mut at = chord - carry;
        while at <= len {
            pts.push(w[0] + seg * (at / len));
            at += chord;
        }
        carry = len - (at - chord);
    }
    let mut worst: f64 = 0.0;
    for w in pts.windows(3) {
        let a = w[1] - w[0];
        let b = w[2] - w[1];
        let (na, nb) = (a.norm(), b.norm());
        if na > 0.0 && nb > 0.0 {
            let c = (a.dot(&b) / (na * nb)).clamp(-1.0, 1.0);
            worst = worst.max(c.acos());
        }
    }
    worst
}

/// Peak acceleration and jerk from divided differences at the time stamps.
pub(crate) fn peaks(t: &[f64], x: &[V3]) -> (f64, f64) {
    let n = x.len();
    if n < 3 {
        return (0.0, 0.0);
    }
    // first divided differences (velocities at chord midpoints)
    let v: Vec<V3> = (0..n - 1)
        .map(|j| (x[j + 1] - x[j]) / (t[j + 1] - t[j]).max(1e-12))
        .collect();
    let a: Vec<V3> = (0..n - 2)
        .map(|j| (v[j + 1] - v[j]) * (2.0 / (t[j + 2] - t[j]).max(1e-12)))
        .collect();
    let peak_a = a.iter().map(|a| a.norm()).fold(0.0, f64::max);
    let peak_j = (0..a.len().saturating_sub(1))
        .map(|j| {
            let dt = 0.5 * (t[j + 3] - t[j + 1] + t[j + 2] - t[j]);
            ((a[j + 1] - a[j]) / dt.max(1e-12)).norm()
        })
        .fold(0.0, f64::max);
    (peak_a, peak_j)
}

/// Smoothness of the planner vectors at their time stamps.
pub(crate) fn smoothness_v3(t: &[f64], x: &[V3]) -> Smoothness {
    let (peak_acceleration, peak_jerk) = peaks(t, x);
    Smoothness {
        max_turn: max_turn(x, TURN_CHORD),
        peak_acceleration,
        peak_jerk,
    }
}

/// Smoothness of any timed path (positions of 2 or 3 coordinates).
pub fn path_smoothness(t: &[f64], path: &[Vec<f64>]) -> Smoothness {
    let x: Vec<V3> = path.iter().map(|p| v3(p)).collect();
    let n = t.len().min(x.len());
    smoothness_v3(&t[..n], &x[..n])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn turns_and_peaks_of_known_paths() {
        // a right angle
        let p = vec![
            V3::new(0.0, 0.0, 0.0),
            V3::new(0.01, 0.0, 0.0),
            V3::new(0.01, 0.01, 0.0),
        ];
        let turn = max_turn(&p, TURN_CHORD);
        assert!((turn - std::f64::consts::FRAC_PI_2).abs() < 1e-9, "{turn}");
        // a straight line has none
        let l: Vec<V3> = (0..50)
            .map(|i| V3::new(i as f64 * 0.001, 0.0, 0.0))
            .collect();
        assert!(max_turn(&l, TURN_CHORD) < 1e-9);
        // x = t² has acceleration 2 and no jerk
        let t: Vec<f64> = (0..30).map(|i| i as f64 * 0.1).collect();
        let x: Vec<V3> = t.iter().map(|&s| V3::new(s * s, 0.0, 0.0)).collect();
        let (a, j) = peaks(&t, &x);
        assert!((a - 2.0).abs() < 1e-9 && j < 1e-6, "{a} {j}");
    }
}
