//! The check of an executed motion in a moving scenario: the tool against
//! each obstacle where it was at that instant, swept in space and time.
//!
//! Between two samples the tool moves linearly, and between two motion
//! entries each obstacle translates linearly, so on every interval cut at
//! both the tool's path relative to the obstacle is a segment; its exact
//! signed distance to the obstacle's written shape (the pose at offset 0) is
//! the smallest clearance over that interval. After the last sample the tool
//! stays where it is while the obstacles finish their motion; the clearance
//! counts until the last motion entry.
use crate::{Scenario, ScenarioError};
use lfd_plan::{Collider, ObstacleClearance, Verification, path_smoothness};

/// An executed motion ends this close to the goal to have reached it, metres.
pub const EXECUTED_GOAL_TOLERANCE: f64 = 1e-6;

/// Distance from `p` to the polyline `path`.
fn polyline_distance(p: &[f64], path: &[Vec<f64>]) -> f64 {
    let d2 =
        |a: &[f64], b: &[f64]| -> f64 { a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum() };
    if path.len() == 1 {
        return d2(p, &path[0]).sqrt();
    }
    path.windows(2)
        .map(|w| {
            let (a, b) = (&w[0], &w[1]);
            let ab: Vec<f64> = b.iter().zip(a).map(|(x, y)| x - y).collect();
            let ap: Vec<f64> = p.iter().zip(a).map(|(x, y)| x - y).collect();
            let l2: f64 = ab.iter().map(|x| x * x).sum();
            let u = if l2 > 0.0 {
                (ap.iter().zip(&ab).map(|(x, y)| x * y).sum::<f64>() / l2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let q: Vec<f64> = a.iter().zip(&ab).map(|(x, y)| x + u * y).collect();
            d2(p, &q)
        })
        .fold(f64::INFINITY, f64::min)
        .sqrt()
}

/// Largest speed over consecutive samples of `executed`, m/s.
pub fn peak_speed(executed: &[(f64, Vec<f64>)]) -> f64 {
    executed
        .windows(2)
        .map(|w| {
            let d: f64 = w[1]
                .1
                .iter()
                .zip(&w[0].1)
                .map(|(a, b)| (a - b) * (a - b))
                .sum();
            d.sqrt() / (w[1].0 - w[0].0).max(1e-12)
        })
        .fold(0.0, f64::max)
}

/// Verifies an executed motion (`(t, position)` samples in time order) of
/// `scenario` against its obstacles as they moved: per-obstacle swept
/// clearance (space and time), the goal reached, the deviation from the
/// `reference` path (distance to it, since the timing differs), the
/// smoothness at the samples' own times and the duration over the
/// demonstrated one. `stopped` says the run ended by a stop (or ran out of
/// time), which fails it.
pub fn verify_executed(
    scenario: &Scenario,
    executed: &[(f64, Vec<f64>)],
    reference: &[Vec<f64>],
    goal: &[f64],
    stopped: bool,
) -> Result<Verification, ScenarioError> {
    let dim = scenario.dimension;
    let plan_err = |source| ScenarioError::Plan {
        file: scenario.file.clone(),
        source,
    };
    if executed.is_empty() || reference.is_empty() {
        return Err(plan_err(lfd_plan::PlanError::InvalidParameter {
            name: "executed",
            problem: "the executed motion and the reference must be non-empty".into(),
        }));
    }
    let tool = scenario.tool_radius;
    let margin = scenario.margin;
    let t_last = executed[executed.len() - 1].0;
    let end = scenario.motion_end().max(t_last);
    let mut clearances = vec![];
    let mut reasons = vec![];
    for (o, m) in scenario.obstacles.iter().zip(&scenario.motions) {
        let collider = Collider::new(o, dim).map_err(plan_err)?;
        let offset = |t: f64| match m {
            Some(m) => m.offset_at(t),
            None => vec![0.0; dim],
        };
        let rel = |t: f64, p: &[f64]| -> Vec<f64> {
            p.iter().zip(offset(t)).map(|(x, d)| x - d).collect()
        };
        let breaks: Vec<f64> = m.as_ref().map(|m| m.times().collect()).unwrap_or_default();
        // the tool at time t: linear between samples, held after the last
        let tool_at = |k: usize, t: f64| -> Vec<f64> {
            if k + 1 >= executed.len() {
                return executed[executed.len() - 1].1.clone();
            }
            let (t0, p0) = (&executed[k].0, &executed[k].1);
            let (t1, p1) = (&executed[k + 1].0, &executed[k + 1].1);
            let u = ((t - t0) / (t1 - t0).max(1e-12)).clamp(0.0, 1.0);
            p0.iter().zip(p1).map(|(a, b)| a + u * (b - a)).collect()
        };
        let mut best = f64::INFINITY;
        let mut worst_t = 0.0;
        let mut interval = |k: usize, ta: f64, tb: f64| {
            let mut cuts = vec![ta];
            cuts.extend(breaks.iter().copied().filter(|&b| b > ta && b < tb));
            cuts.push(tb);
            for w in cuts.windows(2) {
                let a = rel(w[0], &tool_at(k, w[0]));
                let b = rel(w[1], &tool_at(k, w[1]));
                let d = collider.segment_distance(&a, &b) - tool;
                if d < best {
                    best = d;
                    worst_t = w[0];
                }
            }
        };
        if executed.len() == 1 {
            interval(0, t_last, t_last);
        }
        for k in 0..executed.len().saturating_sub(1) {
            interval(k, executed[k].0, executed[k + 1].0);
        }
        if end > t_last {
            interval(executed.len() - 1, t_last, end);
        }
        if best < margin - 1e-9 {
            let what = if best < 0.0 {
                "collision with"
            } else {
                "margin not kept to"
            };
            reasons.push(format!(
                "{what} obstacle {} where it was at t = {worst_t:.2} s: clearance {best:.6} m < margin {margin:.6} m",
                o.id
            ));
        }
        clearances.push(ObstacleClearance {
            obstacle_id: o.id.clone(),
            clearance: best,
        });
    }
    let last = &executed[executed.len() - 1].1;
    let goal_error = last
        .iter()
        .zip(goal)
        .map(|(a, b)| (a - b) * (a - b))
        .sum::<f64>()
        .sqrt();
    if stopped {
        reasons.insert(
            0,
            format!("stopped at t = {t_last:.2} s, {goal_error:.6} m from the goal"),
        );
    } else if goal_error > EXECUTED_GOAL_TOLERANCE {
        reasons.push(format!(
            "goal not reached: the motion ended {goal_error:.6} m from the goal"
        ));
    }
    let (mut max_dev, mut sum2) = (0.0f64, 0.0);
    for (_, p) in executed {
        let d = polyline_distance(p, reference);
        max_dev = max_dev.max(d);
        sum2 += d * d;
    }
    let t: Vec<f64> = executed.iter().map(|e| e.0).collect();
    let x: Vec<Vec<f64>> = executed.iter().map(|e| e.1.clone()).collect();
    let sm = path_smoothness(&t, &x);
    let demonstrated = scenario.demonstrated_duration();
    let success = reasons.is_empty();
    Ok(Verification {
        success,
        min_clearance: clearances
            .iter()
            .map(|c| c.clearance)
            .fold(f64::INFINITY, f64::min),
        goal_error,
        max_deviation: max_dev,
        rms_deviation: (sum2 / executed.len() as f64).sqrt(),
        adjusted_components: vec![],
        adjusted_means: vec![],
        reason: (!success).then(|| reasons.join("; ")),
        clearances,
        max_turn: sm.max_turn,
        peak_acceleration: sm.peak_acceleration,
        peak_jerk: sm.peak_jerk,
        duration_ratio: if demonstrated > 0.0 {
            (t_last - t[0]) / demonstrated
        } else {
            0.0
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A scene whose disc crosses the straight path from (0, 0) to (1, 0)
    /// at x = 0.5, moving up through y = 0 at t = 1 s.
    fn scenario() -> Scenario {
        let text = r#"{"name": "x", "dimension": 2,
          "demonstrations": [{"samples": [[0, 0, 0], [0.5, 0.25, 0], [1, 0.5, 0], [2, 1, 0]]}],
          "train": {"components": 1}, "tool_radius": 0.01, "margin": 0.001,
          "obstacles": [{"id": "d", "sphere": {"center": [0.5, -1.0], "radius": 0.1},
                         "motion": [[0, 0, 0], [2, 0, 2]]}]}"#;
        Scenario::parse("x.json", text).unwrap()
    }

    fn line(t_end: f64, n: usize, x_end: f64) -> Vec<(f64, Vec<f64>)> {
        (0..=n)
            .map(|k| {
                let u = k as f64 / n as f64;
                (u * t_end, vec![u * x_end, 0.0])
            })
            .collect()
    }

    #[test]
    fn crossing_at_the_same_instant_collides_between_samples() {
        let sc = scenario();
        let reference = vec![vec![0.0, 0.0], vec![1.0, 0.0]];
        // at t = 1 the tool is at x = 0.5 where the disc is: a collision,
        // found even with samples only at t = 0 and 2 s
        let v = verify_executed(&sc, &line(2.0, 1, 1.0), &reference, &[1.0, 0.0], false).unwrap();
        assert!(!v.success);
        assert!(v.min_clearance < -0.1, "{}", v.min_clearance);
        assert!(v.reason.unwrap().contains("collision with obstacle d"));
    }

    #[test]
    fn waiting_for_the_disc_keeps_the_margin() {
        let sc = scenario();
        let reference = vec![vec![0.0, 0.0], vec![1.0, 0.0]];
        // hold at the start until t = 2 (the disc has passed), then go
        let mut e: Vec<(f64, Vec<f64>)> =
            (0..=20).map(|k| (k as f64 * 0.1, vec![0.0, 0.0])).collect();
        for (t, p) in line(2.0, 20, 1.0).into_iter().skip(1) {
            e.push((2.0 + t, p));
        }
        let v = verify_executed(&sc, &e, &reference, &[1.0, 0.0], false).unwrap();
        assert!(v.success, "{:?}", v.reason);
        // closest approach: the disc passing (0.5, 0) at t = 1 while the
        // tool holds at the origin
        assert!(
            (v.min_clearance - (0.5 - 0.1 - 0.01)).abs() < 1e-9,
            "{}",
            v.min_clearance
        );
        assert!(v.max_deviation < 1e-12);
        assert!((v.duration_ratio - 2.0).abs() < 1e-12);
        assert!((peak_speed(&e) - 0.5).abs() < 1e-9);
    }

    #[test]
    fn a_held_tool_is_checked_until_the_motion_ends() {
        let sc = scenario();
        let reference = vec![vec![0.0, 0.0], vec![1.0, 0.0]];
        // stopped at (0.5, 0) at t = 0.5: the disc runs into it at t = 1
        let e = vec![(0.0, vec![0.4, 0.0]), (0.5, vec![0.5, 0.0])];
        let v = verify_executed(&sc, &e, &reference, &[1.0, 0.0], true).unwrap();
        assert!(!v.success);
        assert!(v.min_clearance < -0.1);
        let reason = v.reason.unwrap();
        assert!(reason.starts_with("stopped at t = 0.50 s"), "{reason}");
        assert!(
            reason.contains("t = 1.00 s") || reason.contains("collision"),
            "{reason}"
        );
    }
}
