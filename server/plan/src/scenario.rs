//! The scenario file format (CONTRACTS §1): parsed strictly (unknown keys are
//! errors naming the key).
//!
//! Every error names the file, the key path and what is wrong, e.g.
//! `paper-sweep.json: obstacles[1].box.half_extents: expected 2 numbers, got 3`.
//!
//! Keys beyond CONTRACTS §1 that are accepted (all optional):
//! `confidence` (ellipse scale in standard deviations, default 2),
//! `demonstrations[i].id`, `obstacles[i].box.orientation` (3-D quaternion
//! `[x, y, z, w]`), obstacle kind `convex_hull: {"points": [[..], ..]}`,
//! `train.min_components` (default 1), `train.seed`.

use crate::reproduce::{Method, ReproduceParams, Reproduction, reproduce};
use crate::{Obstacle, PlanError, Shape};
use lfd_learn::{ComponentChoice, Criterion, Demonstration, LearnError, TrainConfig, TrainedModel};
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value, json};
use thiserror::Error;

/// A malformed scenario, or a pipeline failure while running one.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ScenarioError {
    /// The file is not valid JSON or does not follow the format.
    #[error("{file}: {key}: {problem}")]
    Invalid {
        /// File name as given.
        file: String,
        /// Key path, e.g. `obstacles[1].box.half_extents` (`(root)` for the document).
        key: String,
        /// What is wrong.
        problem: String,
    },
    /// Training failed.
    #[error("{file}: training failed: {source}")]
    Train {
        /// File name.
        file: String,
        /// Learning error.
        source: LearnError,
    },
    /// Planning rejected the request.
    #[error("{file}: reproduction failed: {source}")]
    Plan {
        /// File name.
        file: String,
        /// Planner error.
        source: PlanError,
    },
}

/// How the scenario asks for K.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum TrainSpec {
    /// Fixed K.
    Components(usize),
    /// Select K by a criterion over `min..=max`.
    Select {
        /// Criterion.
        criterion: Criterion,
        /// Smallest K tried.
        min_components: usize,
        /// Largest K tried.
        max_components: usize,
    },
}

/// A parsed, validated scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scenario {
    /// Name (`name` key, or the file name without `.json`).
    pub name: String,
    /// File name it was parsed from.
    pub file: String,
    /// 2 or 3.
    pub dimension: usize,
    /// Demonstrations: (id, rows `[t, x, y(, z)]`).
    pub demonstrations: Vec<(String, Vec<Vec<f64>>)>,
    /// Training choice.
    pub train: TrainSpec,
    /// EM seed.
    pub seed: u64,
    /// Start (None = mean start of the demonstrations).
    pub start: Option<Vec<f64>>,
    /// Goal (None = mean goal).
    pub goal: Option<Vec<f64>>,
    /// Tool radius, metres.
    pub tool_radius: f64,
    /// Margin, metres.
    pub margin: f64,
    /// Waypoints.
    pub steps: usize,
    /// Ellipse confidence scale.
    pub confidence: f64,
    /// Obstacles.
    pub obstacles: Vec<Obstacle>,
}

struct P<'a> {
    file: &'a str,
}

impl P<'_> {
    fn err(&self, key: &str, problem: impl Into<String>) -> ScenarioError {
        ScenarioError::Invalid {
            file: self.file.to_string(),
            key: if key.is_empty() {
                "(root)".into()
            } else {
                key.to_string()
            },
            problem: problem.into(),
        }
    }
    fn obj<'v>(
        &self,
        key: &str,
        v: &'v Value,
        allowed: &[&str],
        required: &[&str],
    ) -> Result<&'v Map<String, Value>, ScenarioError> {
        let m = v
            .as_object()
            .ok_or_else(|| self.err(key, format!("expected an object, got {}", kind(v))))?;
        for k in m.keys() {
            if !allowed.contains(&k.as_str()) {
                return Err(self.err(
                    &join(key, k),
                    format!("unknown key (expected one of: {})", allowed.join(", ")),
                ));
            }
        }
        for r in required {
            if !m.contains_key(*r) {
                return Err(self.err(&join(key, r), "missing required key"));
            }
        }
        Ok(m)
    }
    fn num(&self, key: &str, v: &Value) -> Result<f64, ScenarioError> {
        let x = v
            .as_f64()
            .ok_or_else(|| self.err(key, format!("expected a number, got {}", kind(v))))?;
        if !x.is_finite() {
            return Err(self.err(key, "expected a finite number"));
        }
        Ok(x)
    }
    fn nonneg(&self, key: &str, v: &Value) -> Result<f64, ScenarioError> {
        let x = self.num(key, v)?;
        if x < 0.0 {
            return Err(self.err(key, format!("must be ≥ 0, got {x}")));
        }
        Ok(x)
    }
    fn positive(&self, key: &str, v: &Value) -> Result<f64, ScenarioError> {
        let x = self.num(key, v)?;
        if x <= 0.0 {
            return Err(self.err(key, format!("must be > 0, got {x}")));
        }
        Ok(x)
    }
    fn uint(&self, key: &str, v: &Value) -> Result<u64, ScenarioError> {
        v.as_u64().ok_or_else(|| {
            self.err(
                key,
                format!("expected a non-negative integer, got {}", short(v)),
            )
        })
    }
    fn vec(&self, key: &str, v: &Value, n: usize) -> Result<Vec<f64>, ScenarioError> {
        let a = v
            .as_array()
            .ok_or_else(|| self.err(key, format!("expected {n} numbers, got {}", kind(v))))?;
        if a.len() != n {
            return Err(self.err(key, format!("expected {n} numbers, got {}", a.len())));
        }
        a.iter()
            .enumerate()
            .map(|(i, x)| self.num(&format!("{key}[{i}]"), x))
            .collect()
    }
    fn arr<'v>(&self, key: &str, v: &'v Value) -> Result<&'v Vec<Value>, ScenarioError> {
        v.as_array()
            .ok_or_else(|| self.err(key, format!("expected an array, got {}", kind(v))))
    }
}

fn join(a: &str, b: &str) -> String {
    if a.is_empty() {
        b.to_string()
    } else {
        format!("{a}.{b}")
    }
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

fn short(v: &Value) -> String {
    let s = v.to_string();
    if s.len() > 40 {
        format!("{}…", &s[..40])
    } else {
        s
    }
}

impl Scenario {
    /// Parses and validates a scenario file's text. `file_name` only names
    /// the file in error messages (and the scenario when `name` is absent).
    pub fn parse(file_name: &str, text: &str) -> Result<Scenario, ScenarioError> {
        let p = P { file: file_name };
        let root: Value =
            serde_json::from_str(text).map_err(|e| p.err("", format!("not valid JSON: {e}")))?;
        let m = p.obj(
            "",
            &root,
            &[
                "name",
                "dimension",
                "demonstrations",
                "train",
                "start",
                "goal",
                "tool_radius",
                "margin",
                "steps",
                "obstacles",
                "confidence",
            ],
            &["dimension", "demonstrations"],
        )?;
        let name = match m.get("name") {
            Some(Value::String(s)) => s.clone(),
            Some(v) => return Err(p.err("name", format!("expected a string, got {}", kind(v)))),
            None => file_name
                .rsplit('/')
                .next()
                .unwrap_or(file_name)
                .trim_end_matches(".json")
                .to_string(),
        };
        let dimension = p.uint("dimension", &m["dimension"])? as usize;
        if dimension != 2 && dimension != 3 {
            return Err(p.err("dimension", format!("must be 2 or 3, got {dimension}")));
        }
        let demos = p.arr("demonstrations", &m["demonstrations"])?;
        if demos.is_empty() {
            return Err(p.err("demonstrations", "at least one demonstration is needed"));
        }
        let mut demonstrations = Vec::with_capacity(demos.len());
        for (i, d) in demos.iter().enumerate() {
            let key = format!("demonstrations[{i}]");
            let dm = p.obj(&key, d, &["samples", "id"], &["samples"])?;
            let id = match dm.get("id") {
                Some(Value::String(s)) => s.clone(),
                Some(v) => {
                    return Err(p.err(
                        &format!("{key}.id"),
                        format!("expected a string, got {}", kind(v)),
                    ));
                }
                None => format!("demo-{i}"),
            };
            let samples = p.arr(&format!("{key}.samples"), &dm["samples"])?;
            let mut rows = Vec::with_capacity(samples.len());
            for (j, s) in samples.iter().enumerate() {
                let skey = format!("{key}.samples[{j}]");
                let a = s.as_array().ok_or_else(|| {
                    p.err(
                        &skey,
                        format!("expected [t, {} coordinates], got {}", dimension, kind(s)),
                    )
                })?;
                if a.len() != dimension + 1 {
                    return Err(p.err(
                        &skey,
                        format!(
                            "expected {} numbers [t, {}], got {}",
                            dimension + 1,
                            if dimension == 2 { "x, y" } else { "x, y, z" },
                            a.len()
                        ),
                    ));
                }
                rows.push(
                    a.iter()
                        .enumerate()
                        .map(|(c, x)| p.num(&format!("{skey}[{c}]"), x))
                        .collect::<Result<Vec<f64>, _>>()?,
                );
            }
            // validate now so that errors name the file and key
            Demonstration::from_rows(id.clone(), &rows)
                .map_err(|e| p.err(&format!("{key}.samples"), e.to_string()))?;
            demonstrations.push((id, rows));
        }
        let (train, seed) = match m.get("train") {
            None => (TrainSpec::Components(6), 0),
            Some(t) => {
                let tm = p.obj(
                    "train",
                    t,
                    &[
                        "components",
                        "criterion",
                        "max_components",
                        "min_components",
                        "seed",
                    ],
                    &[],
                )?;
                let seed = tm
                    .get("seed")
                    .map(|v| p.uint("train.seed", v))
                    .transpose()?
                    .unwrap_or(0);
                if let Some(k) = tm.get("components") {
                    if let Some(other) = ["criterion", "max_components", "min_components"]
                        .iter()
                        .find(|k| tm.contains_key(**k))
                    {
                        return Err(p.err(
                            &format!("train.{other}"),
                            "not allowed together with train.components (fixed K)",
                        ));
                    }
                    let k = p.uint("train.components", k)? as usize;
                    if k == 0 {
                        return Err(p.err("train.components", "must be ≥ 1"));
                    }
                    (TrainSpec::Components(k), seed)
                } else {
                    let criterion = match tm.get("criterion") {
                        None => Criterion::Bic,
                        Some(Value::String(s)) if s.eq_ignore_ascii_case("bic") => Criterion::Bic,
                        Some(Value::String(s)) if s.eq_ignore_ascii_case("aic") => Criterion::Aic,
                        Some(v) => {
                            return Err(p.err(
                                "train.criterion",
                                format!("expected \"bic\" or \"aic\", got {}", short(v)),
                            ));
                        }
                    };
                    let max = tm
                        .get("max_components")
                        .map(|v| p.uint("train.max_components", v))
                        .transpose()?
                        .unwrap_or(10) as usize;
                    let min = tm
                        .get("min_components")
                        .map(|v| p.uint("train.min_components", v))
                        .transpose()?
                        .unwrap_or(1) as usize;
                    if min == 0 || max < min {
                        return Err(p.err(
                            "train.max_components",
                            format!("need 1 ≤ min_components ({min}) ≤ max_components ({max})"),
                        ));
                    }
                    (
                        TrainSpec::Select {
                            criterion,
                            min_components: min,
                            max_components: max,
                        },
                        seed,
                    )
                }
            }
        };
        let start = m
            .get("start")
            .map(|v| p.vec("start", v, dimension))
            .transpose()?;
        let goal = m
            .get("goal")
            .map(|v| p.vec("goal", v, dimension))
            .transpose()?;
        let d = ReproduceParams::default();
        let tool_radius = m
            .get("tool_radius")
            .map(|v| p.nonneg("tool_radius", v))
            .transpose()?
            .unwrap_or(d.tool_radius);
        let margin = m
            .get("margin")
            .map(|v| p.nonneg("margin", v))
            .transpose()?
            .unwrap_or(d.margin);
        let confidence = m
            .get("confidence")
            .map(|v| p.positive("confidence", v))
            .transpose()?
            .unwrap_or(d.confidence);
        let steps = m
            .get("steps")
            .map(|v| p.uint("steps", v))
            .transpose()?
            .unwrap_or(d.steps as u64) as usize;
        if !(2..=crate::reproduce::MAX_STEPS).contains(&steps) {
            return Err(p.err(
                "steps",
                format!(
                    "must be between 2 and {}, got {steps}",
                    crate::reproduce::MAX_STEPS
                ),
            ));
        }
        let obstacles = match m.get("obstacles") {
            None => vec![],
            Some(v) => parse_obstacles_value(&p, "obstacles", v, dimension)?,
        };
        Ok(Scenario {
            name,
            file: file_name.to_string(),
            dimension,
            demonstrations,
            train,
            seed,
            start,
            goal,
            tool_radius,
            margin,
            steps,
            confidence,
            obstacles,
        })
    }

    /// The demonstrations as validated [`Demonstration`]s.
    pub fn demonstrations(&self) -> Result<Vec<Demonstration>, ScenarioError> {
        self.demonstrations
            .iter()
            .enumerate()
            .map(|(i, (id, rows))| {
                Demonstration::from_rows(id.clone(), rows).map_err(|e| ScenarioError::Invalid {
                    file: self.file.clone(),
                    key: format!("demonstrations[{i}].samples"),
                    problem: e.to_string(),
                })
            })
            .collect()
    }

    /// The training configuration (defaults of [`TrainConfig`] otherwise).
    pub fn train_config(&self) -> TrainConfig {
        let components = match &self.train {
            TrainSpec::Components(k) => ComponentChoice::Fixed(*k),
            TrainSpec::Select {
                criterion,
                min_components,
                max_components,
            } => ComponentChoice::Select {
                criterion: *criterion,
                min: *min_components,
                max: *max_components,
            },
        };
        TrainConfig {
            components,
            seed: self.seed,
            ..TrainConfig::default()
        }
    }

    /// The reproduction request for `method`.
    pub fn reproduce_params(&self, method: Method) -> ReproduceParams {
        ReproduceParams {
            start: self.start.clone(),
            goal: self.goal.clone(),
            obstacles: self.obstacles.clone(),
            tool_radius: self.tool_radius,
            margin: self.margin,
            steps: self.steps,
            method,
            confidence: self.confidence,
        }
    }
}

/// Parses an obstacles document `{"obstacles": [...]}` (the CLI's
/// `--obstacles FILE.json`) strictly, for a skill of dimension `dim`.
pub fn parse_obstacles(
    file_name: &str,
    text: &str,
    dim: usize,
) -> Result<Vec<Obstacle>, ScenarioError> {
    let p = P { file: file_name };
    let root: Value =
        serde_json::from_str(text).map_err(|e| p.err("", format!("not valid JSON: {e}")))?;
    let m = p.obj("", &root, &["obstacles"], &["obstacles"])?;
    parse_obstacles_value(&p, "obstacles", &m["obstacles"], dim)
}

fn parse_obstacles_value(
    p: &P,
    key: &str,
    v: &Value,
    dim: usize,
) -> Result<Vec<Obstacle>, ScenarioError> {
    let arr = p.arr(key, v)?;
    let mut out = Vec::with_capacity(arr.len());
    let mut ids = std::collections::HashSet::new();
    for (i, o) in arr.iter().enumerate() {
        let ok = format!("{key}[{i}]");
        let om = p.obj(
            &ok,
            o,
            &["id", "sphere", "box", "capsule", "convex_hull"],
            &[],
        )?;
        let id = match om.get("id") {
            Some(Value::String(s)) => s.clone(),
            Some(v) => {
                return Err(p.err(
                    &format!("{ok}.id"),
                    format!("expected a string, got {}", kind(v)),
                ));
            }
            None => format!("obstacle-{i}"),
        };
        if !ids.insert(id.clone()) {
            return Err(p.err(&format!("{ok}.id"), format!("duplicate obstacle id {id:?}")));
        }
        let kinds: Vec<&String> = om.keys().filter(|k| k.as_str() != "id").collect();
        if kinds.len() != 1 {
            return Err(p.err(
                &ok,
                format!(
                    "expected exactly one shape key (sphere, box, capsule or convex_hull), got {}",
                    kinds.len()
                ),
            ));
        }
        let k = kinds[0].as_str();
        let sk = format!("{ok}.{k}");
        let sv = &om[k];
        let shape = match k {
            "sphere" => {
                let s = p.obj(&sk, sv, &["center", "radius"], &["center", "radius"])?;
                Shape::Sphere {
                    center: p.vec(&format!("{sk}.center"), &s["center"], dim)?,
                    radius: p.positive(&format!("{sk}.radius"), &s["radius"])?,
                }
            }
            "box" => {
                let allowed: &[&str] = if dim == 2 {
                    &["center", "half_extents", "yaw"]
                } else {
                    &["center", "half_extents", "orientation"]
                };
                let s = p.obj(&sk, sv, allowed, &["center", "half_extents"])?;
                let he = p.vec(&format!("{sk}.half_extents"), &s["half_extents"], dim)?;
                for (j, h) in he.iter().enumerate() {
                    if *h <= 0.0 {
                        return Err(p.err(
                            &format!("{sk}.half_extents[{j}]"),
                            format!("must be > 0, got {h}"),
                        ));
                    }
                }
                let yaw = s
                    .get("yaw")
                    .map(|v| p.num(&format!("{sk}.yaw"), v))
                    .transpose()?
                    .unwrap_or(0.0);
                let orientation = match s.get("orientation") {
                    Some(v) => {
                        let q = p.vec(&format!("{sk}.orientation"), v, 4)?;
                        if q.iter().map(|x| x * x).sum::<f64>() < 1e-18 {
                            return Err(p.err(
                                &format!("{sk}.orientation"),
                                "the quaternion [x, y, z, w] must not be zero",
                            ));
                        }
                        Some([q[0], q[1], q[2], q[3]])
                    }
                    None => None,
                };
                Shape::Box {
                    center: p.vec(&format!("{sk}.center"), &s["center"], dim)?,
                    half_extents: he,
                    yaw,
                    orientation,
                }
            }
            "capsule" => {
                let s = p.obj(&sk, sv, &["a", "b", "radius"], &["a", "b", "radius"])?;
                Shape::Capsule {
                    a: p.vec(&format!("{sk}.a"), &s["a"], dim)?,
                    b: p.vec(&format!("{sk}.b"), &s["b"], dim)?,
                    radius: p.positive(&format!("{sk}.radius"), &s["radius"])?,
                }
            }
            _ => {
                let s = p.obj(&sk, sv, &["points"], &["points"])?;
                let pts = p.arr(&format!("{sk}.points"), &s["points"])?;
                let points = pts
                    .iter()
                    .enumerate()
                    .map(|(j, q)| p.vec(&format!("{sk}.points[{j}]"), q, dim))
                    .collect::<Result<Vec<_>, _>>()?;
                Shape::ConvexHull { points }
            }
        };
        let obstacle = Obstacle { id, shape };
        obstacle
            .validate(dim)
            .map_err(|e| p.err(&sk, e.to_string()))?;
        out.push(obstacle);
    }
    Ok(out)
}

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
    let demos = scenario.demonstrations()?;
    let t0 = std::time::Instant::now();
    let model =
        lfd_learn::train(&demos, &scenario.train_config(), &mut |_| {}).map_err(|source| {
            ScenarioError::Train {
                file: scenario.file.clone(),
                source,
            }
        })?;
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

/// The CONTRACTS §4 "Reproduction result" JSON document. `reason` is the
/// empty string on success. Extra keys (allowed by the contract):
/// `verification.clearances` (per obstacle).
pub fn reproduction_json(r: &Reproduction, train_s: f64, reproduce_s: f64) -> Value {
    let wps = |w: &[crate::Waypoint]| -> Value {
        Value::Array(
            w.iter()
                .map(|p| json!({"t": p.t, "position": p.position}))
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
            "reason": v.reason.clone().unwrap_or_default(),
            "clearances": v.clearances.iter().map(|c| json!({"obstacle_id": c.obstacle_id, "clearance": finite(c.clearance)})).collect::<Vec<_>>(),
        },
        "timing": {"train_s": train_s, "reproduce_s": reproduce_s},
    })
}
