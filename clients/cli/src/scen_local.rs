//! Temporary stand-in for `lfd_plan::scenario` while it is being written:
//! the same strict parsing of CONTRACTS §1 (unknown keys are errors).
#![allow(dead_code)]
use lfd_learn::{ComponentChoice, Criterion, Demonstration};
use lfd_plan::{Obstacle, Shape};
use serde::Deserialize;

/// A parsed scenario.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// Name.
    pub name: String,
    /// 2 or 3.
    pub dimension: usize,
    /// Demonstrations.
    pub demonstrations: Vec<Demonstration>,
    /// How K is chosen.
    pub train: ComponentChoice,
    /// Start.
    pub start: Option<Vec<f64>>,
    /// Goal.
    pub goal: Option<Vec<f64>>,
    /// Tool radius.
    pub tool_radius: f64,
    /// Margin.
    pub margin: f64,
    /// Steps.
    pub steps: usize,
    /// Obstacles.
    pub obstacles: Vec<Obstacle>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Raw {
    name: String,
    dimension: usize,
    demonstrations: Vec<RawDemo>,
    #[serde(default)]
    train: Option<RawTrain>,
    #[serde(default)]
    start: Option<Vec<f64>>,
    #[serde(default)]
    goal: Option<Vec<f64>>,
    #[serde(default = "tr")]
    tool_radius: f64,
    #[serde(default = "mg")]
    margin: f64,
    #[serde(default = "st")]
    steps: usize,
    #[serde(default)]
    obstacles: Vec<RawObstacle>,
}
fn tr() -> f64 { 0.004 }
fn mg() -> f64 { 0.001 }
fn st() -> usize { 200 }

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDemo {
    samples: Vec<Vec<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTrain {
    components: Option<usize>,
    criterion: Option<String>,
    max_components: Option<usize>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawObstacle {
    id: String,
    sphere: Option<RawSphere>,
    #[serde(rename = "box")]
    bx: Option<RawBox>,
    capsule: Option<RawCapsule>,
    convex_hull: Option<RawHull>,
}
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSphere { center: Vec<f64>, radius: f64 }
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBox { center: Vec<f64>, half_extents: Vec<f64>, #[serde(default)] yaw: f64, orientation: Option<[f64; 4]> }
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCapsule { a: Vec<f64>, b: Vec<f64>, radius: f64 }
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHull { points: Vec<Vec<f64>> }

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawObstacles { obstacles: Vec<RawObstacle> }

fn obstacles(raw: Vec<RawObstacle>, dim: usize) -> Result<Vec<Obstacle>, String> {
    raw.into_iter().enumerate().map(|(i, o)| {
        let mut shapes = Vec::new();
        if let Some(s) = o.sphere { shapes.push(Shape::Sphere { center: s.center, radius: s.radius }); }
        if let Some(b) = o.bx { shapes.push(Shape::Box { center: b.center, half_extents: b.half_extents, yaw: b.yaw, orientation: b.orientation }); }
        if let Some(c) = o.capsule { shapes.push(Shape::Capsule { a: c.a, b: c.b, radius: c.radius }); }
        if let Some(h) = o.convex_hull { shapes.push(Shape::ConvexHull { points: h.points }); }
        if shapes.len() != 1 {
            return Err(format!("obstacles[{i}] ('{}'): exactly one of sphere, box, capsule, convex_hull expected, got {}", o.id, shapes.len()));
        }
        let ob = Obstacle { id: o.id, shape: shapes.pop().expect("one") };
        ob.validate(dim).map_err(|e| format!("obstacles[{i}]: {e}"))?;
        Ok(ob)
    }).collect()
}

/// Parses a scenario strictly.
pub fn parse_scenario(text: &str) -> Result<Scenario, String> {
    let r: Raw = serde_json::from_str(text).map_err(|e| e.to_string())?;
    if r.dimension != 2 && r.dimension != 3 {
        return Err(format!("dimension: must be 2 or 3, got {}", r.dimension));
    }
    let mut demos = Vec::new();
    for (i, d) in r.demonstrations.into_iter().enumerate() {
        let mut times = Vec::new();
        let mut pos = Vec::new();
        for (j, s) in d.samples.into_iter().enumerate() {
            if s.len() != r.dimension + 1 {
                return Err(format!("demonstrations[{i}].samples[{j}]: expected {} numbers [t, x, y{}], got {}", r.dimension + 1, if r.dimension == 3 { ", z" } else { "" }, s.len()));
            }
            times.push(s[0]);
            pos.push(s[1..].to_vec());
        }
        demos.push(Demonstration::new(format!("demo-{i}"), times, pos).map_err(|e| format!("demonstrations[{i}]: {e}"))?);
    }
    let train = match r.train {
        None => ComponentChoice::Fixed(6),
        Some(RawTrain { components: Some(k), criterion: None, max_components: None }) => ComponentChoice::Fixed(k),
        Some(RawTrain { components: None, criterion, max_components }) => {
            let c = match criterion.as_deref() {
                None | Some("bic") => Criterion::Bic,
                Some("aic") => Criterion::Aic,
                Some(o) => return Err(format!("train.criterion: '{o}' is not bic or aic")),
            };
            ComponentChoice::Select { criterion: c, min: 1, max: max_components.unwrap_or(10) }
        }
        Some(_) => return Err("train: give either components or criterion/max_components, not both".into()),
    };
    Ok(Scenario {
        name: r.name, dimension: r.dimension, demonstrations: demos, train,
        start: r.start, goal: r.goal, tool_radius: r.tool_radius, margin: r.margin, steps: r.steps,
        obstacles: obstacles(r.obstacles, r.dimension)?,
    })
}

/// Parses `{"obstacles": [...]}` strictly; dimension from the first obstacle.
pub fn parse_obstacles_file(text: &str) -> Result<Vec<Obstacle>, String> {
    let r: RawObstacles = serde_json::from_str(text).map_err(|e| e.to_string())?;
    let dim = r.obstacles.first().map(|o| {
        o.sphere.as_ref().map(|s| s.center.len())
            .or(o.bx.as_ref().map(|b| b.center.len()))
            .or(o.capsule.as_ref().map(|c| c.a.len()))
            .or(o.convex_hull.as_ref().and_then(|h| h.points.first().map(|p| p.len())))
            .unwrap_or(2)
    }).unwrap_or(2);
    obstacles(r.obstacles, dim)
}
