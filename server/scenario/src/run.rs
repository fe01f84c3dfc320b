//! Running a scenario in-process (train, then reproduce) and the JSON
//! document of a reproduction result.
use crate::{Scenario, ScenarioError};
use lfd_learn::TrainedModel;
use lfd_plan::{Method, Reproduction, reproduce};
use serde_json::{Value, json};

/// Result of [`run_scenario`].
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioOutcome {
    /// The trained model.
    pub model: TrainedModel,
    /// The verified reproduction.
    pub reproduction: Reproduction,
    /// Training wall time, seconds.
    pub train_s: f64,
    /// Reproduction wall time, seconds.
    pub reproduce_s: f64,
}

/// Trains the scenario's skill in-process and reproduces it with `method`.
pub fn run_scenario(scenario: &Scenario, method: Method) -> Result<ScenarioOutcome, ScenarioError> {
    let t0 = std::time::Instant::now();
    let model = scenario.train()?;
    let train_s = t0.elapsed().as_secs_f64();
    let (reproduction, reproduce_s) = reproduce_timed(&model, scenario, method)?;
    Ok(ScenarioOutcome {
        model,
        reproduction,
        train_s,
        reproduce_s,
    })
}

/// Reproduces a scenario with an already trained model; returns the answer and its wall time.
pub fn reproduce_timed(
    model: &TrainedModel,
    scenario: &Scenario,
    method: Method,
) -> Result<(Reproduction, f64), ScenarioError> {
    let t1 = std::time::Instant::now();
    let r = reproduce(model, &scenario.reproduce_params(method)).map_err(|source| {
        ScenarioError::Plan {
            file: scenario.file.clone(),
            source,
        }
    })?;
    Ok((r, t1.elapsed().as_secs_f64()))
}

/// `min_clearance` written to JSON when there are no obstacles (the struct
/// holds +∞, which JSON cannot carry): 1e9 m.
pub const NO_OBSTACLE_CLEARANCE: f64 = 1.0e9;

fn finite(x: f64) -> f64 {
    if x.is_finite() {
        x
    } else if x > 0.0 {
        NO_OBSTACLE_CLEARANCE
    } else {
        -NO_OBSTACLE_CLEARANCE
    }
}

/// The reproduction result JSON document (`lfd reproduce --json`, `lfd scenario run --json`). `reason` is the
/// empty string on success. Extra keys (allowed by the contract):
/// `verification.clearances` (per obstacle).
pub fn reproduction_json(r: &Reproduction, train_s: f64, reproduce_s: f64) -> Value {
    let wps = |w: &[lfd_plan::Waypoint]| -> Value {
        Value::Array(
            w.iter()
                .map(|p| {
                    let mut w = json!({"t": p.t, "position": p.position});
                    if !p.velocity.is_empty() {
                        w["velocity"] = json!(p.velocity);
                        w["acceleration"] = json!(p.acceleration);
                    }
                    w
                })
                .collect(),
        )
    };
    let v = &r.verification;
    json!({
        "trajectory": wps(&r.trajectory),
        "reference": wps(&r.reference),
        "verification": {
            "success": v.success,
            "min_clearance": finite(v.min_clearance),
            "goal_error": v.goal_error,
            "max_deviation": v.max_deviation,
            "rms_deviation": v.rms_deviation,
            "adjusted_components": v.adjusted_components,
            "adjusted_means": v.adjusted_means,
            "reason": v.reason.clone().unwrap_or_default(),
            "clearances": v.clearances.iter().map(|c| json!({"obstacle_id": c.obstacle_id, "clearance": finite(c.clearance)})).collect::<Vec<_>>(),
            "max_turn": v.max_turn,
            "peak_acceleration": v.peak_acceleration,
            "peak_jerk": v.peak_jerk,
            "duration_ratio": v.duration_ratio,
        },
        "timing": {"train_s": train_s, "reproduce_s": reproduce_s},
    })
}
