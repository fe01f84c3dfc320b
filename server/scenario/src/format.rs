//! The scenario file: demonstrations, training choice, start, goal, tool,
//! margin, steps and obstacles, parsed strictly (unknown keys are errors
//! naming the key).
//!
//! Every error names the file, the key path and what is wrong, e.g.
//! `paper-sweep.json: obstacles[1].box.half_extents: expected 2 numbers, got 3`.
//!
//! Any obstacle may carry a `motion` (see [`crate::Motion`]); a scenario with
//! at least one is a moving scenario.
//!
//! Keys beyond the documented format that are accepted (all optional):
//! `confidence` (ellipse scale in standard deviations, default 2),
//! `demonstrations[i].id`, `obstacles[i].box.orientation` (3-D quaternion
//! `[x, y, z, w]`), obstacle kind `convex_hull: {"points": [[..], ..]}`,
//! `train.min_components` (default 1), `train.seed`.

use crate::ScenarioError;
use crate::json::{P, kind, short};
use crate::motion::{Motion, translated};
use crate::obstacles::parse_obstacles_value;
use lfd_learn::{ComponentChoice, Criterion, Demonstration, TrainConfig, TrainedModel};
use lfd_plan::{Method, Obstacle, ReproduceParams};
use serde::{Deserialize, Serialize};
use serde_json::Value;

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
    /// The motion of each obstacle (same order; None = static).
    pub motions: Vec<Option<Motion>>,
    /// The height of each 2-D obstacle above the table for whole-arm
    /// requests (same order; None = not given).
    #[serde(default)]
    pub heights: Vec<Option<f64>>,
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
                        .find(|k| tm.contains_key(k))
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
        if !(2..=lfd_plan::reproduce::MAX_STEPS).contains(&steps) {
            return Err(p.err(
                "steps",
                format!(
                    "must be between 2 and {}, got {steps}",
                    lfd_plan::reproduce::MAX_STEPS
                ),
            ));
        }
        let (obstacles, motions, heights) = match m.get("obstacles") {
            None => (vec![], vec![], vec![]),
            Some(v) => {
                let parsed = parse_obstacles_value(&p, "obstacles", v, dimension, true)?;
                let mut o = Vec::with_capacity(parsed.len());
                let mut mo = Vec::with_capacity(parsed.len());
                let mut h = Vec::with_capacity(parsed.len());
                for (a, b, c) in parsed {
                    o.push(a);
                    mo.push(b);
                    h.push(c);
                }
                (o, mo, h)
            }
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
            motions,
            heights,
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

    /// Trains the scenario's skill in-process: its demonstrations with its
    /// [`Scenario::train_config`].
    pub fn train(&self) -> Result<TrainedModel, ScenarioError> {
        lfd_learn::train(&self.demonstrations()?, &self.train_config(), &mut |_| {}).map_err(
            |source| ScenarioError::Train {
                file: self.file.clone(),
                source,
            },
        )
    }

    /// Whether any obstacle moves.
    pub fn is_moving(&self) -> bool {
        self.motions.iter().any(Option::is_some)
    }

    /// The obstacles where they are at time `t` (seconds from the start of
    /// execution).
    pub fn obstacles_at(&self, t: f64) -> Vec<Obstacle> {
        self.obstacles
            .iter()
            .zip(&self.motions)
            .map(|(o, m)| match m {
                Some(m) => translated(o, &m.offset_at(t)),
                None => o.clone(),
            })
            .collect()
    }

    /// Each obstacle's velocity at time `t` (zero for static ones).
    pub fn velocities_at(&self, t: f64) -> Vec<Vec<f64>> {
        self.motions
            .iter()
            .map(|m| match m {
                Some(m) => m.velocity_at(t),
                None => vec![0.0; self.dimension],
            })
            .collect()
    }

    /// Time of the last motion entry of any obstacle (0 when none moves).
    pub fn motion_end(&self) -> f64 {
        self.motions
            .iter()
            .flatten()
            .map(Motion::end)
            .fold(0.0, f64::max)
    }

    /// The demonstrated peak speed: the largest speed over 0.2 s chords of
    /// any demonstration (a demonstration shorter than 0.2 s counts with its
    /// whole chord), m/s.
    pub fn demonstrated_peak_speed(&self) -> f64 {
        let mut peak: f64 = 0.0;
        for (_, rows) in &self.demonstrations {
            let mut j = 0;
            for i in 0..rows.len() {
                while j < rows.len() && rows[j][0] - rows[i][0] < 0.2 - 1e-12 {
                    j += 1;
                }
                let k = if j < rows.len() {
                    j
                } else if i == 0 {
                    rows.len() - 1
                } else {
                    break;
                };
                let dt = rows[k][0] - rows[i][0];
                if dt > 0.0 {
                    let d: f64 = rows[k][1..]
                        .iter()
                        .zip(&rows[i][1..])
                        .map(|(a, b)| (a - b) * (a - b))
                        .sum();
                    peak = peak.max(d.sqrt() / dt);
                }
            }
        }
        peak
    }

    /// The mean demonstration duration, seconds.
    pub fn demonstrated_duration(&self) -> f64 {
        let n = self.demonstrations.len().max(1) as f64;
        self.demonstrations
            .iter()
            .map(|(_, r)| {
                r.last().map(|l| l[0]).unwrap_or(0.0) - r.first().map(|f| f[0]).unwrap_or(0.0)
            })
            .sum::<f64>()
            / n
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
