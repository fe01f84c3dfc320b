//! Side-by-side evaluation of the avoidance methods on scenarios: each
//! scenario's skill is trained once and reproduced with every method.

use crate::{Scenario, ScenarioError};
use lfd_plan::{Collider, Method, Reproduction, Tuning, reproduce_with};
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
        s.push_str("| method | success | min clearance, min (mm) | min clearance, median (mm) | RMS deviation, median (mm) | max deviation, median (mm) | far (> 3 cm) points within 1 mm |\n");
        s.push_str("|---|---|---|---|---|---|---|\n");
        for m in &self.summaries {
            s.push_str(&format!(
                "| {} | {}/{} | {} | {} | {} | {} | {} |\n",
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
                }
            ));
        }
        s.push_str("\n| scenario | method | success | min clearance (mm) | RMS dev (mm) | max dev (mm) | far kept | time (ms) | reason |\n|---|---|---|---|---|---|---|---|---|\n");
        for r in &self.rows {
            s.push_str(&format!(
                "| {} | {} | {} | {} | {} | {} | {} | {:.2} | {} |\n",
                r.scenario,
                name(r.method),
                if r.success { "yes" } else { "no" },
                mm(r.min_clearance),
                mm(r.rms_deviation),
                mm(r.max_deviation),
                r.far_unchanged
                    .map(|f| format!("{:.0} %", f * 100.0))
                    .unwrap_or_else(|| "—".into()),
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
