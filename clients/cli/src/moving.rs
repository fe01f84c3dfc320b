//! The closed loop of a moving scenario (`lfd scenario run`, `lfd plot
//! --scenario` and `lfd bench --moving` on a scenario whose obstacles move):
//! a simulated robot at 100 Hz follows the latest plan of a `Track` stream.
//! Every control period it sends the obstacles where they are now, their
//! current velocities and its own position, never where the obstacles will
//! be, and takes the re-planned remainder, which the server splices one
//! period later.
//!
//! The loop runs in lock step on the simulated clock (an update, then its
//! answer before the next tick), so a run gives the same motion whatever
//! the machine's load. The wall time of each round trip is recorded: it is
//! the replan latency a robot would see, and whether it fits in a control
//! period is what its percentiles say.
use crate::convert::{obstacle_to_pb, verification_to_domain, waypoints};
use crate::rpc::Client;
use crate::scen::Scenario;
use crate::ui::Ui;
use anyhow::{Context, Result, bail};
use lfd_plan::{Verification, Waypoint};
use lfd_proto::v1 as pb;
use serde_json::{Value, json};
use std::time::Instant;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;

/// Control period of the simulated robot and of the scene updates, seconds.
pub const CONTROL_PERIOD: f64 = 0.01;

/// The tracker's speed limit as a multiple of the demonstrated peak speed
/// (the executed speed must stay within twice it).
pub const SPEED_FACTOR: f64 = 1.9;

/// The loop gives up at this multiple of the demonstrated duration.
pub const TIME_LIMIT_FACTOR: f64 = 3.0;

/// When the scene updates of a closed loop are sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pace {
    /// Each as soon as the previous one is answered: the run takes only as
    /// long as the planning and the round trips (`scenario run`).
    Asap,
    /// On the wall clock, one every control period from the plan at t = 0,
    /// as a robot's controller sends them (`bench --moving`): the round
    /// trip then includes waking the threads that were idle in between.
    RealTime,
}

/// What a closed-loop run did.
#[derive(Debug, Clone)]
pub struct ClosedLoop {
    /// The plan at t = 0 (the answer to the opening).
    pub first_plan: Vec<Waypoint>,
    /// Its verification against the obstacles at t = 0.
    pub first_verification: Verification,
    /// Wall time from opening the stream to the plan at t = 0, seconds.
    pub open_s: f64,
    /// What the simulated robot did: `(t, position)` every control period from t = 0.
    pub executed: Vec<(f64, Vec<f64>)>,
    /// Round-trip wall time of every answered update, seconds.
    pub latencies: Vec<f64>,
    /// The server's own time per answered update, seconds.
    pub server_latencies: Vec<f64>,
    /// Whether the robot reached the goal.
    pub arrived: bool,
    /// Whether the run ended by a safe stop or by running out of time.
    pub stopped: bool,
    /// Answers per status: following, slowing, waiting, stopping.
    pub statuses: [usize; 4],
    /// Answers whose path was recomputed (a static obstacle appeared, left or moved).
    pub replanned_paths: usize,
    /// Wall time from the plan at t = 0 to the end of the loop, seconds.
    pub loop_s: f64,
}

/// The position a plan commands at time `t` (one waypoint per control
/// period from its first; held before and after).
fn plan_at(plan: &[Waypoint], t: f64) -> Vec<f64> {
    let k = ((t - plan[0].t) / CONTROL_PERIOD).round().max(0.0) as usize;
    plan[k.min(plan.len() - 1)].position.clone()
}

/// Whether a plan holds still: every waypoint at the first one's position.
fn at_rest(plan: &[Waypoint]) -> bool {
    plan.iter().all(|w| {
        w.position
            .iter()
            .zip(&plan[0].position)
            .all(|(a, b)| (a - b).abs() < 1e-12)
    })
}

fn obstacles_pb(sc: &Scenario, t: f64) -> (Vec<pb::Obstacle>, Vec<pb::ObstacleVelocity>) {
    let obstacles = sc.obstacles_at(t);
    let velocities = obstacles
        .iter()
        .zip(sc.velocities_at(t))
        .map(|(o, v)| pb::ObstacleVelocity {
            obstacle_id: o.id.clone(),
            velocity: v,
            estimated: false,
        })
        .collect();
    (obstacles.iter().map(obstacle_to_pb).collect(), velocities)
}

fn update(sc: &Scenario, t: f64, position: Vec<f64>) -> pb::TrackRequest {
    let (obstacles, velocities) = obstacles_pb(sc, t);
    pb::TrackRequest {
        request: Some(pb::track_request::Request::Update(pb::SceneUpdate {
            t,
            obstacles,
            velocities,
            position,
        })),
    }
}

/// Runs the closed loop of `sc` on the trained skill `name`.
pub async fn run(
    client: &mut Client,
    ui: &Ui,
    sc: &Scenario,
    name: &str,
    pace: Pace,
) -> Result<ClosedLoop> {
    let (obstacles, velocities) = obstacles_pb(sc, 0.0);
    let open = pb::TrackRequest {
        request: Some(pb::track_request::Request::Open(pb::TrackOpen {
            name: name.to_string(),
            revision: 0,
            start: sc.start.clone().unwrap_or_default(),
            goal: sc.goal.clone().unwrap_or_default(),
            obstacles,
            velocities,
            tool_radius: Some(sc.tool_radius),
            margin: Some(sc.margin),
            steps: sc.steps as i32,
            confidence: sc.confidence,
            max_speed: Some(SPEED_FACTOR * sc.demonstrated_peak_speed()),
            max_acceleration: None,
            control_period: Some(CONTROL_PERIOD),
            horizon: None,
        })),
    };
    let (tx, rx) = mpsc::channel(4);
    let t0 = Instant::now();
    tx.send(open).await.context("opening the Track stream")?;
    let mut answers = client
        .track(ReceiverStream::new(rx))
        .await
        .context("Track")?
        .into_inner();
    let first = answers
        .message()
        .await
        .context("Track: the plan at t = 0")?
        .context("Track: the stream ended before the plan at t = 0")?;
    let open_s = t0.elapsed().as_secs_f64();
    if first.trajectory.is_empty() {
        bail!(crate::exit::ServerFault(
            "Track answered the opening with an empty plan".into()
        ));
    }
    let first_plan = waypoints(&first.trajectory);
    let first_verification = verification_to_domain(&first.verification.unwrap_or_default());
    let limit = TIME_LIMIT_FACTOR * sc.demonstrated_duration();
    let motion_end = sc.motion_end();
    ui.line(format!(
        "closed loop: {} Hz, at most {limit:.1} s, obstacles move until {motion_end:.1} s",
        (1.0 / CONTROL_PERIOD).round()
    ));

    let mut run = ClosedLoop {
        first_plan: first_plan.clone(),
        first_verification,
        open_s,
        executed: vec![(0.0, first_plan[0].position.clone())],
        latencies: vec![],
        server_latencies: vec![],
        arrived: false,
        stopped: false,
        statuses: [0; 4],
        replanned_paths: 0,
        loop_s: 0.0,
    };
    let mut plan = first_plan;
    let mut k = 0u64;
    let clock = tokio::time::Instant::now();
    loop {
        k += 1;
        let t = k as f64 * CONTROL_PERIOD;
        let p = plan_at(&plan, t);
        run.executed.push((t, p.clone()));
        if t > limit + 1e-9 {
            run.stopped = true;
            break;
        }
        if pace == Pace::RealTime {
            tokio::time::sleep_until(clock + std::time::Duration::from_secs_f64(t)).await;
        }
        let sent = Instant::now();
        tx.send(update(sc, t, p))
            .await
            .context("Track: the server closed the stream")?;
        let a = answers
            .message()
            .await
            .with_context(|| format!("Track: the update at t = {t:.2} s"))?
            .with_context(|| format!("Track: no answer to the update at t = {t:.2} s"))?;
        run.latencies.push(sent.elapsed().as_secs_f64());
        run.server_latencies.push(a.latency_s);
        if a.sequence != k || a.trajectory.is_empty() {
            bail!(crate::exit::ServerFault(format!(
                "Track answered update {k} with sequence {} and {} waypoints",
                a.sequence,
                a.trajectory.len()
            )));
        }
        run.replanned_paths += usize::from(a.replanned_path);
        plan = waypoints(&a.trajectory);
        use pb::TrackStatus as S;
        match S::try_from(a.status).unwrap_or(S::Unspecified) {
            S::Arrived => {
                // the splice, one period on, is at the goal and at rest
                run.executed
                    .push((t + CONTROL_PERIOD, plan[0].position.clone()));
                run.arrived = true;
                break;
            }
            S::Following => run.statuses[0] += 1,
            S::Slowing => run.statuses[1] += 1,
            S::Waiting => run.statuses[2] += 1,
            S::Stopping | S::Unspecified => run.statuses[3] += 1,
        }
        // a safe stop ends the run once the robot holds still and nothing
        // will move any more (waiting then would wait for ever)
        let holding = a.stopped || a.status == S::Waiting as i32;
        let still = at_rest(&plan) && plan[0].position == run.executed[run.executed.len() - 1].1;
        if holding && still && t >= motion_end {
            run.executed
                .push((t + CONTROL_PERIOD, plan[0].position.clone()));
            run.stopped = true;
            break;
        }
        if k.is_multiple_of(100) {
            ui.line(format!(
                "  t = {t:.1} s: {} answers, last {:.2} ms",
                k,
                run.latencies[run.latencies.len() - 1] * 1e3
            ));
        }
    }
    drop(tx);
    run.loop_s = clock.elapsed().as_secs_f64();
    Ok(run)
}

/// Nearest-rank percentile of a copy of `v` (0 when there is none: a run
/// that arrived without an update).
pub fn percentile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    crate::bench::percentile(&mut v.to_vec(), q)
}

/// The closed-loop keys of a moving scenario's result document: `executed`,
/// `replans`, `replan_latency` (round trip; the server's own share as
/// `server_p50_s`/`server_p99_s`), `stopped`, and `closed_loop` (arrival,
/// answers per status, recomputed paths, the plan at t = 0's clearance).
pub fn add_json(doc: &mut Value, run: &ClosedLoop) {
    doc["executed"] = Value::Array(
        run.executed
            .iter()
            .map(|(t, p)| json!({"t": t, "position": p}))
            .collect(),
    );
    doc["replans"] = json!(run.latencies.len());
    doc["replan_latency"] = json!({
        "p50_s": percentile(&run.latencies, 0.5),
        "p99_s": percentile(&run.latencies, 0.99),
        "server_p50_s": percentile(&run.server_latencies, 0.5),
        "server_p99_s": percentile(&run.server_latencies, 0.99),
    });
    doc["stopped"] = json!(run.stopped);
    let [following, slowing, waiting, stopping] = run.statuses;
    doc["closed_loop"] = json!({
        "arrived": run.arrived,
        "executed_s": run.executed.last().map(|e| e.0).unwrap_or(0.0),
        "planned_s": run.first_plan.last().map(|w| w.t).unwrap_or(0.0),
        "answers": {"following": following, "slowing": slowing, "waiting": waiting, "stopping": stopping},
        "replanned_paths": run.replanned_paths,
        "open_s": run.open_s,
        "plan_min_clearance": finite(run.first_verification.min_clearance),
    });
}

/// A clearance for JSON (which cannot carry ±∞).
fn finite(x: f64) -> f64 {
    x.clamp(
        -lfd_scenario::NO_OBSTACLE_CLEARANCE,
        lfd_scenario::NO_OBSTACLE_CLEARANCE,
    )
}

/// One line for the terminal.
pub fn summary(run: &ClosedLoop, v: &Verification) -> String {
    let [following, slowing, waiting, stopping] = run.statuses;
    format!(
        "closed loop: {} after {:.2} s (the plan at t = 0 took {:.2} s); {} updates answered, replan latency p50 {:.2} ms, p99 {:.2} ms; answers following {following}, slowing {slowing}, waiting {waiting}, stopping {stopping}; executed min clearance {:.3} mm",
        if run.arrived { "arrived" } else { "stopped" },
        run.executed.last().map(|e| e.0).unwrap_or(0.0),
        run.first_plan.last().map(|w| w.t).unwrap_or(0.0),
        run.latencies.len(),
        percentile(&run.latencies, 0.5) * 1e3,
        percentile(&run.latencies, 0.99) * 1e3,
        v.min_clearance * 1e3,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wp(t: f64, x: f64) -> Waypoint {
        Waypoint {
            t,
            position: vec![x, 0.0],
            velocity: vec![],
            acceleration: vec![],
        }
    }

    #[test]
    fn a_plan_is_sampled_per_period_and_held_outside() {
        let plan: Vec<_> = (0..5)
            .map(|i| wp(0.5 + 0.01 * i as f64, i as f64))
            .collect();
        assert_eq!(plan_at(&plan, 0.52)[0], 2.0);
        assert_eq!(plan_at(&plan, 0.4)[0], 0.0);
        assert_eq!(plan_at(&plan, 9.0)[0], 4.0);
        assert!(!at_rest(&plan));
        assert!(at_rest(&[wp(0.0, 1.0), wp(0.01, 1.0)]));
    }
}
