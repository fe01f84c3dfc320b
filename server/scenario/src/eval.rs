//! Side-by-side evaluation of the avoidance methods on scenarios: each
//! scenario's skill is trained once and reproduced with every method.

use crate::{Scenario, ScenarioError};
use lfd_plan::{
    Collider, Method, Reproduction, Smoothness, Tuning, path_smoothness, reproduce_with,
};
use serde::{Deserialize, Serialize};

/// Methods compared, in table order.
pub const METHODS: [Method; 5] = [
    Method::Adaptive,
    Method::Modulation,
    Method::None,
    Method::ClassicApf,
    Method::PaperEq27,
];

/// A path point counts as "far" when its reference point is more than this
/// from every obstacle surface, metres.
pub const FAR_DISTANCE: f64 = 0.03;
/// A far point is "unchanged" when it stays within this of the reference, metres.
pub const UNCHANGED_TOLERANCE: f64 = 0.001;

/// One scenario × method outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalRow {
    /// Scenario name.
    pub scenario: String,
    /// Method.
    pub method: Method,
    /// Verified success.
    pub success: bool,
    /// Swept minimum clearance, metres (+inf without obstacles).
    pub min_clearance: f64,
    /// RMS deviation from the reference, metres.
    pub rms_deviation: f64,
    /// Max deviation, metres.
    pub max_deviation: f64,
    /// Share of far points that stayed within 1 mm (None if no far points).
    pub far_unchanged: Option<f64>,
    /// Failure reason.
    pub reason: Option<String>,
    /// Reproduction wall time, seconds.
    pub reproduce_s: f64,
    /// Largest turn between 0.5 mm chords beyond the reference's own, degrees.
    pub turn_excess_deg: f64,
    /// A turn over 90° that the reference does not have.
    pub reversal: bool,
    /// Peak acceleration of the answer at its own time stamps, m/s².
    pub peak_acceleration: f64,
    /// That over the reference's peak acceleration at its time stamps.
    pub peak_acceleration_ratio: f64,
    /// Peak jerk of the answer, m/s³.
    pub peak_jerk: f64,
    /// Duration of the answer over the demonstrated duration.
    pub duration_ratio: f64,
}

/// Per-method summary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodSummary {
    /// Method.
    pub method: Method,
    /// Successes.
    pub successes: usize,
    /// Scenarios run.
    pub scenarios: usize,
    /// Smallest min clearance over scenarios with obstacles.
    pub min_clearance_min: f64,
    /// Median of the min clearances.
    pub min_clearance_median: f64,
    /// Median RMS deviation.
    pub rms_deviation_median: f64,
    /// Median max deviation.
    pub max_deviation_median: f64,
    /// Far points within 1 mm over all scenarios (pooled share).
    pub far_unchanged: f64,
    /// Successful answers with a reversal the reference does not have.
    pub reversals: usize,
    /// 95th percentile of the turn excess over the successful answers, degrees.
    pub turn_excess_p95_deg: f64,
    /// Median peak-acceleration ratio over the successful answers.
    pub peak_acceleration_ratio_median: f64,
    /// Median peak jerk over the successful answers, m/s³.
    pub peak_jerk_median: f64,
    /// Median duration ratio over the successful answers.
    pub duration_ratio_median: f64,
}

/// Result of [`evaluate`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalTable {
    /// Every scenario × method.
    pub rows: Vec<EvalRow>,
    /// One summary per method, in [`METHODS`] order.
    pub summaries: Vec<MethodSummary>,
    /// Scenarios that could not be run (training or request errors).
    pub errors: Vec<String>,
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Nearest-rank percentile `q` ∈ [0, 1] (NaN when empty).
fn percentile(mut v: Vec<f64>, q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let k = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len());
    v[k - 1]
}

/// Smoothness of a timed waypoint list, the way an outside check measures it.
fn smoothness(w: &[lfd_plan::Waypoint]) -> Smoothness {
    let t: Vec<f64> = w.iter().map(|w| w.t).collect();
    let x: Vec<Vec<f64>> = w.iter().map(|w| w.position.clone()).collect();
    path_smoothness(&t, &x)
}

fn far_counts(s: &Scenario, r: &Reproduction) -> (usize, usize) {
    let Ok(scene) = s
        .obstacles
        .iter()
        .map(|o| Collider::new(o, s.dimension))
        .collect::<Result<Vec<_>, _>>()
    else {
        return (0, 0);
    };
    let mut far = 0;
    let mut kept = 0;
    for (a, b) in r.trajectory.iter().zip(&r.reference) {
        if scene
            .iter()
            .all(|o| o.point_distance(&b.position) > FAR_DISTANCE)
        {
            far += 1;
            let d: f64 = a
                .position
                .iter()
                .zip(&b.position)
                .map(|(x, y)| (x - y) * (x - y))
                .sum::<f64>()
                .sqrt();
            if d <= UNCHANGED_TOLERANCE {
                kept += 1;
            }
        }
    }
    (far, kept)
}

/// Trains each scenario once and runs every method in [`METHODS`] on it.
pub fn evaluate(scenarios: &[Scenario]) -> EvalTable {
    evaluate_with(scenarios, &Tuning::default())
}

/// [`evaluate`] with explicit planner constants.
pub fn evaluate_with(scenarios: &[Scenario], tuning: &Tuning) -> EvalTable {
    let mut rows = vec![];
    let mut errors = vec![];
    let mut far_tot = [(0usize, 0usize); METHODS.len()];
    for s in scenarios {
        let demos = match s.demonstrations() {
            Ok(d) => d,
            Err(e) => {
                errors.push(e.to_string());
                continue;
            }
        };
        let model = match lfd_learn::train(&demos, &s.train_config(), &mut |_| {}) {
            Ok(m) => m,
            Err(e) => {
                errors.push(
                    ScenarioError::Train {
                        file: s.file.clone(),
                        source: e,
                    }
                    .to_string(),
                );
                continue;
            }
        };
        for (mi, m) in METHODS.iter().enumerate() {
            let t0 = std::time::Instant::now();
            let res = reproduce_with(&model, &s.reproduce_params(*m), tuning)
                .map(|r| (r, t0.elapsed().as_secs_f64()));
            match res {
                Ok((r, t)) => {
                    let (far, kept) = far_counts(s, &r);
                    far_tot[mi].0 += far;
                    far_tot[mi].1 += kept;
                    let v = &r.verification;
                    let (sa, sr) = (smoothness(&r.trajectory), smoothness(&r.reference));
                    let right = std::f64::consts::FRAC_PI_2;
                    rows.push(EvalRow {
                        scenario: s.name.clone(),
                        method: *m,
                        success: v.success,
                        min_clearance: v.min_clearance,
                        rms_deviation: v.rms_deviation,
                        max_deviation: v.max_deviation,
                        far_unchanged: if far > 0 {
                            Some(kept as f64 / far as f64)
                        } else {
                            None
                        },
                        reason: v.reason.clone(),
                        reproduce_s: t,
                        turn_excess_deg: (sa.max_turn - sr.max_turn).max(0.0).to_degrees(),
                        reversal: sa.max_turn > right && sr.max_turn <= right,
                        peak_acceleration: sa.peak_acceleration,
                        peak_acceleration_ratio: sa.peak_acceleration
                            / sr.peak_acceleration.max(1e-12),
                        peak_jerk: sa.peak_jerk,
                        duration_ratio: v.duration_ratio,
                    });
                }
                Err(e) => errors.push(e.to_string()),
            }
        }
    }
    let summaries = METHODS
        .iter()
        .enumerate()
        .map(|(mi, m)| {
            let rs: Vec<&EvalRow> = rows.iter().filter(|r| r.method == *m).collect();
            let ok: Vec<&&EvalRow> = rs.iter().filter(|r| r.success).collect();
            let of = |f: fn(&EvalRow) -> f64| ok.iter().map(|r| f(r)).collect::<Vec<f64>>();
            let clear: Vec<f64> = rs
                .iter()
                .map(|r| r.min_clearance)
                .filter(|c| c.is_finite())
                .collect();
            MethodSummary {
                method: *m,
                successes: rs.iter().filter(|r| r.success).count(),
                scenarios: rs.len(),
                min_clearance_min: clear.iter().copied().fold(f64::INFINITY, f64::min),
                min_clearance_median: median(clear),
                rms_deviation_median: median(rs.iter().map(|r| r.rms_deviation).collect()),
                max_deviation_median: median(rs.iter().map(|r| r.max_deviation).collect()),
                far_unchanged: if far_tot[mi].0 > 0 {
                    far_tot[mi].1 as f64 / far_tot[mi].0 as f64
                } else {
                    f64::NAN
                },
                reversals: ok.iter().filter(|r| r.reversal).count(),
                turn_excess_p95_deg: percentile(of(|r| r.turn_excess_deg), 0.95),
                peak_acceleration_ratio_median: median(of(|r| r.peak_acceleration_ratio)),
                peak_jerk_median: median(of(|r| r.peak_jerk)),
                duration_ratio_median: median(of(|r| r.duration_ratio)),
            }
        })
        .collect();
    EvalTable {
        rows,
        summaries,
        errors,
    }
}

fn name(m: Method) -> &'static str {
    match m {
        Method::Adaptive => "adaptive (ours)",
        Method::None => "plain GMR (no avoidance)",
        Method::ClassicApf => "classic APF",
        Method::PaperEq27 => "paper Eq. 27 literal",
        Method::Modulation => "DS modulation (Huber 2019)",
    }
}

fn mm(x: f64) -> String {
    if x.is_finite() {
        format!("{:.2}", x * 1000.0)
    } else {
        "—".into()
    }
}

impl EvalTable {
    /// Markdown: the summary table, then one line per scenario × method.
    pub fn to_markdown(&self) -> String {
        let mut s = String::new();
        s.push_str("| method | success | min clearance, min (mm) | min clearance, median (mm) | RMS deviation, median (mm) | max deviation, median (mm) | far (> 3 cm) points within 1 mm | reversals | turn excess p95 (°) | peak-accel ratio, median | peak jerk, median (m/s³) | duration ratio, median |\n");
        s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|\n");
        let fig = |x: f64, digits: usize| {
            if x.is_finite() {
                format!("{x:.digits$}")
            } else {
                "—".into()
            }
        };
        for m in &self.summaries {
            s.push_str(&format!(
                "| {} | {}/{} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
                name(m.method),
                m.successes,
                m.scenarios,
                mm(m.min_clearance_min),
                mm(m.min_clearance_median),
                mm(m.rms_deviation_median),
                mm(m.max_deviation_median),
                if m.far_unchanged.is_finite() {
                    format!("{:.1} %", m.far_unchanged * 100.0)
                } else {
                    "—".into()
                },
                m.reversals,
                fig(m.turn_excess_p95_deg, 1),
                fig(m.peak_acceleration_ratio_median, 2),
                fig(m.peak_jerk_median, 2),
                fig(m.duration_ratio_median, 2),
            ));
        }
        s.push_str("\nSmoothness columns are over the successful answers: the largest turn between 0.5 mm chords beyond the reference's own, and peaks at each path's own time stamps (the reference timed the same way).\n");
        s.push_str("\n| scenario | method | success | min clearance (mm) | RMS dev (mm) | max dev (mm) | far kept | turn excess (°) | peak accel (m/s²) | accel ratio | peak jerk (m/s³) | duration ratio | time (ms) | reason |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
        for r in &self.rows {
            s.push_str(&format!(
                "| {} | {} | {} | {} | {} | {} | {} | {:.1} | {:.3} | {:.2} | {:.2} | {:.2} | {:.2} | {} |\n",
                r.scenario,
                name(r.method),
                if r.success { "yes" } else { "no" },
                mm(r.min_clearance),
                mm(r.rms_deviation),
                mm(r.max_deviation),
                r.far_unchanged
                    .map(|f| format!("{:.0} %", f * 100.0))
                    .unwrap_or_else(|| "—".into()),
                r.turn_excess_deg,
                r.peak_acceleration,
                r.peak_acceleration_ratio,
                r.peak_jerk,
                r.duration_ratio,
                r.reproduce_s * 1000.0,
                r.reason.as_deref().unwrap_or("").replace('|', "/")
            ));
        }
        for e in &self.errors {
            s.push_str(&format!("\nerror: {e}\n"));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::{median, percentile};

    #[test]
    fn nearest_rank_percentile() {
        let v: Vec<f64> = (1..=20).map(f64::from).collect();
        assert_eq!(percentile(v.clone(), 0.95), 19.0);
        assert_eq!(percentile(v.clone(), 1.0), 20.0);
        assert_eq!(percentile(v, 0.0), 1.0);
        assert!(percentile(vec![], 0.5).is_nan());
        assert_eq!(median(vec![3.0, 1.0, 2.0, 4.0]), 2.5);
    }
}
