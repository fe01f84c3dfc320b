//! Scenario files on the client side: loading (strict parsing is
//! `lfd_scenario`'s), the `scenario run` pipeline over the RPCs, and `eval`.
use crate::MethodArg;
use crate::convert::{obstacle_to_pb, response_to_domain};
use crate::moving::{self, ClosedLoop};
use crate::rpc::{self, Client, KChoice};
use crate::ui::Ui;
use anyhow::{Context, Result};
use lfd_demo_csv::{DemoFile, Space};
use lfd_plan::{Obstacle, Reproduction};
use lfd_proto::v1 as pb;
pub use lfd_scenario::{Scenario, TrainSpec};
use std::path::Path;

/// Loads and strictly validates a scenario file; errors name the file and key.
pub fn load(path: &Path) -> Result<Scenario> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    Ok(Scenario::parse(&path.display().to_string(), &text)?)
}

/// Loads an obstacles file `{"obstacles": [...]}` (scenario format, strict).
pub fn load_obstacles(path: &Path) -> Result<Vec<Obstacle>> {
    Ok(load_obstacles_with_heights(path)?.0)
}

/// [`load_obstacles`] with each 2-D obstacle's `height` (None when absent).
pub fn load_obstacles_with_heights(path: &Path) -> Result<(Vec<Obstacle>, Vec<Option<f64>>)> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    let dim = infer_dimension(&text);
    Ok(lfd_scenario::parse_obstacles_with_heights(
        &path.display().to_string(),
        &text,
        dim,
    )?)
}

/// The dimension of an obstacles file, from the first obstacle's first
/// coordinate list (2 when there is none); the strict parser then checks
/// every obstacle against it, and the server checks it against the skill.
fn infer_dimension(text: &str) -> usize {
    let v: serde_json::Value = serde_json::from_str(text).unwrap_or_default();
    let first = &v["obstacles"][0];
    for (shape, key) in [("sphere", "center"), ("box", "center"), ("capsule", "a")] {
        if let Some(a) = first[shape][key].as_array() {
            return a.len();
        }
    }
    first["convex_hull"]["points"][0]
        .as_array()
        .map(|a| a.len())
        .unwrap_or(2)
}

/// The scenario's demonstrations as upload files (`demo-0`, `demo-1`, ...).
pub fn demo_files(sc: &Scenario) -> Vec<DemoFile> {
    sc.demonstrations
        .iter()
        .map(|(id, rows)| DemoFile {
            id: id.clone(),
            space: Space::Task,
            columns: ["x", "y", "z"][..sc.dimension]
                .iter()
                .map(|s| s.to_string())
                .collect(),
            times: rows.iter().map(|r| r[0]).collect(),
            values: rows.iter().map(|r| r[1..].to_vec()).collect(),
        })
        .collect()
}

/// How the scenario's `train` section chooses K.
pub fn k_choice(sc: &Scenario) -> KChoice {
    use lfd_learn::Criterion;
    match &sc.train {
        TrainSpec::Components(k) => KChoice::Fixed(*k as i32),
        TrainSpec::Select {
            criterion,
            max_components: max,
            ..
        } => KChoice::Select {
            criterion: match criterion {
                Criterion::Aic => pb::Criterion::Aic,
                _ => pb::Criterion::Bic,
            },
            max: *max as i32,
        },
    }
}

/// A fresh, valid skill id for a scenario run.
pub fn fresh_skill_id(sc: &Scenario) -> String {
    let base: String = sc
        .name
        .to_ascii_lowercase()
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' {
                c
            } else {
                '-'
            }
        })
        .take(30)
        .collect();
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    format!(
        "scenario-{base}-{}-{:x}",
        std::process::id(),
        nanos & 0xffff_ffff
    )
}

/// The Reproduce request of a scenario for skill `name`.
pub fn reproduce_request(sc: &Scenario, name: &str, method: MethodArg) -> pb::ReproduceRequest {
    pb::ReproduceRequest {
        name: name.to_string(),
        revision: 0,
        start: sc.start.clone().unwrap_or_default(),
        goal: sc.goal.clone().unwrap_or_default(),
        obstacles: sc.obstacles.iter().map(obstacle_to_pb).collect(),
        tool_radius: Some(sc.tool_radius),
        margin: Some(sc.margin),
        steps: sc.steps as i32,
        method: method.pb() as i32,
        confidence: sc.confidence,
        whole_arm: false,
    }
}

/// What `scenario run` produced.
pub struct ScenarioRun {
    /// The reproduction: for a moving scenario, the plan at t = 0 with the
    /// verification of what the simulated robot executed.
    pub repro: Reproduction,
    /// `(train_s, reproduce_s)`; for a moving scenario `reproduce_s` is the
    /// time to the plan at t = 0.
    pub timing: (f64, f64),
    /// The trained model.
    pub model: Option<pb::Model>,
    /// The closed loop of a moving scenario.
    pub closed_loop: Option<ClosedLoop>,
}

/// Creates a fresh skill, uploads, trains and reproduces through `client`:
/// one `Reproduce` for a static scenario, the closed loop over `Track` for
/// a moving one. With `cleanup` the skill is deleted afterwards.
pub async fn run_via_rpc(
    client: &mut Client,
    ui: &Ui,
    sc: &Scenario,
    method: MethodArg,
    cleanup: bool,
    pace: moving::Pace,
) -> Result<ScenarioRun> {
    let id = fresh_skill_id(sc);
    let skill = rpc::create(
        client,
        &id,
        sc.dimension as i32,
        &format!("scenario {}", sc.name),
    )
    .await?;
    let name = skill.name.clone();
    ui.line(format!("created {name}"));
    let out = async {
        rpc::upload(client, ui, &name, &demo_files(sc)).await?;
        let trained = rpc::train(client, ui, &name, &k_choice(sc), sc.seed).await?;
        if let Some(r) = &trained.training_report {
            ui.line(rpc::report_table(r).trim_end());
        }
        if sc.is_moving() {
            return closed_loop(client, ui, sc, &name, trained.model, pace).await;
        }
        ui.line("reproducing");
        let r = client
            .reproduce(reproduce_request(sc, &name, method))
            .await?
            .into_inner();
        let (repro, timing) = response_to_domain(&r);
        Ok::<_, anyhow::Error>(ScenarioRun {
            repro,
            timing,
            model: trained.model,
            closed_loop: None,
        })
    }
    .await;
    if cleanup && let Err(e) = rpc::delete(client, &name).await {
        ui.line(format!("warning: could not delete {name}: {e}"));
    }
    out
}

/// The closed loop of a moving scenario on the trained skill `name`, and
/// the verification of what was executed against each obstacle where it
/// was at each instant (deviation measured from the obstacle-free GMR mean).
async fn closed_loop(
    client: &mut Client,
    ui: &Ui,
    sc: &Scenario,
    name: &str,
    model: Option<pb::Model>,
    pace: moving::Pace,
) -> Result<ScenarioRun> {
    let mut free = reproduce_request(sc, name, MethodArg::None);
    free.obstacles.clear();
    let r = client.reproduce(free).await?.into_inner();
    let (mean, (train_s, _)) = response_to_domain(&r);
    let run = moving::run(client, ui, sc, name, pace).await?;
    let reference: Vec<Vec<f64>> = mean.reference.iter().map(|w| w.position.clone()).collect();
    let goal = match &sc.goal {
        Some(g) => g.clone(),
        None => mean
            .trajectory
            .last()
            .map(|w| w.position.clone())
            .context("the GMR mean has no waypoints")?,
    };
    let verification =
        lfd_scenario::verify_executed(sc, &run.executed, &reference, &goal, run.stopped)?;
    Ok(ScenarioRun {
        repro: Reproduction {
            trajectory: run.first_plan.clone(),
            reference: mean.reference,
            verification,
        },
        timing: (train_s, run.open_s),
        model,
        closed_loop: Some(run),
    })
}

/// `eval DIR`: every `*.json` scenario in `dir`, in name order, through
/// `lfd_scenario::eval::evaluate`. Returns (JSON, markdown).
pub fn eval_dir(dir: &Path) -> Result<(serde_json::Value, String)> {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .with_context(|| format!("{}: cannot read the directory", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    files.sort();
    anyhow::ensure!(
        !files.is_empty(),
        "{}: no *.json scenario files",
        dir.display()
    );
    let scenarios = files.iter().map(|f| load(f)).collect::<Result<Vec<_>>>()?;
    let table = lfd_scenario::eval::evaluate(&scenarios);
    let json = serde_json::to_value(&table)?;
    Ok((json, table.to_markdown()))
}
