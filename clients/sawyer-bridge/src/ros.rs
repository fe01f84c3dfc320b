//! Live execution over ROS 1 (roslibrust native backend): enable, execute
//! (FollowJointTrajectory action topics or a 100 Hz JointCommand stream),
//! watch `/robot/joint_states` and `/robot/state`, stop on any fault.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use roslibrust::codegen::integral_types::{Duration as RosDuration, Time};
use roslibrust::ros1::NodeHandle;
use serde::Serialize;

use crate::Mode;
use crate::markers::MarkerScene;
use crate::msgs::{
    actionlib_msgs, control_msgs, intera_core_msgs, sensor_msgs, std_msgs, trajectory_msgs,
    visualization_msgs,
};
use crate::plan::{JointTrajectory, sample};

const JOINT_STATES: &str = "/robot/joint_states";
const ROBOT_STATE: &str = "/robot/state";
const ENABLE: &str = "/robot/set_super_enable";
const STOP: &str = "/robot/set_super_stop";
const JOINT_COMMAND: &str = "/robot/limb/right/joint_command";
const ACTION: &str = "/robot/limb/right/follow_joint_trajectory";
/// Joint states older than this mean the connection to the robot is lost.
const STALE: Duration = Duration::from_millis(500);

/// How a live execution ended (printed with `--json`).
#[derive(Debug, Clone, Serialize, Default)]
pub struct Report {
    /// `succeeded`, `stopped` (the robot was stopped: e-stop, fault, tracking) or `failed` (before motion).
    pub outcome: String,
    /// `action` or `stream`.
    pub mode: String,
    /// What happened, for a person.
    pub message: String,
    /// Seconds from the start of motion to the end.
    pub duration_s: f64,
    /// Points sent (the current state first).
    pub points: usize,
    /// Last measured joints, `joint_names` order.
    pub final_positions: Vec<f64>,
    /// Largest |measured − final| joint difference at the end, rad.
    pub final_error: f64,
    /// Largest measured deviation from the commanded trajectory, rad.
    pub max_joint_deviation: f64,
    /// Whether a stop was sent to the robot.
    pub stop_sent: bool,
}

/// A trajectory decided while it runs (`--obstacle-topic`): once the
/// planned trajectory (the approach) has ended, the 100 Hz stream asks it
/// for the joints of every tick.
pub trait Live: Send {
    /// The obstacle-marker topic to subscribe to, and the scene its messages update.
    fn markers(&self) -> (String, Arc<Mutex<MarkerScene>>);
    /// How long to wait for the topic's first message before refusing to
    /// move, seconds.
    fn first_markers_within(&self) -> f64;
    /// The joints to command `t` seconds into the live phase (0 at its
    /// first tick), starting from `q0`, the approach's final joints.
    fn step(&mut self, t: f64, q0: &[f64]) -> LiveStep;
}

/// What the live phase asks for at one tick.
pub enum LiveStep {
    /// Command these joints.
    Joints(Vec<f64>),
    /// At the goal: command these joints and settle there.
    Arrived(Vec<f64>),
    /// Stop the robot, for this reason.
    Failed(String),
}

#[derive(Default)]
struct Latest {
    joints: Option<(Instant, Vec<f64>)>,
    state: Option<intera_core_msgs::RobotAssemblyState>,
    result: Option<(u8, i32, String)>,
    /// The action server reported our goal active (or done).
    active: bool,
    missing: Option<String>,
}

fn now_time() -> Time {
    wall_time(SystemTime::now())
}

fn wall_time(at: SystemTime) -> Time {
    let d = at.duration_since(UNIX_EPOCH).unwrap_or_default();
    Time {
        secs: d.as_secs() as i32,
        nsecs: d.subsec_nanos() as i32,
    }
}

fn ros_duration(s: f64) -> RosDuration {
    let sec = s.floor();
    RosDuration {
        sec: sec as i32,
        nsec: ((s - sec) * 1e9).round().min(999_999_999.0) as i32,
    }
}

fn fault(state: &intera_core_msgs::RobotAssemblyState) -> Option<String> {
    if state.stopped {
        Some(format!(
            "robot stopped (e-stop asserted: estop_button={}, estop_source={})",
            state.estop_button, state.estop_source
        ))
    } else if state.error {
        Some("robot reports an error".into())
    } else if !state.enabled {
        Some("robot was disabled".into())
    } else {
        None
    }
}

async fn wait_connected(ok: impl Fn() -> bool, secs: f64) -> bool {
    let end = Instant::now() + Duration::from_secs_f64(secs);
    while Instant::now() < end {
        if ok() {
            return true;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    ok()
}

/// Connects, reads the current joints, asks `plan` for the trajectory (which
/// must start at them), enables the robot and executes. Never panics; every
/// outcome is a [`Report`].
pub async fn execute<F>(
    master: &str,
    mode: Mode,
    joint_tolerance: f64,
    plan: F,
    live: Option<&mut dyn Live>,
) -> Report
where
    F: FnOnce(&[f64]) -> Result<JointTrajectory, String>,
{
    let mode_name = match mode {
        Mode::Action => "action",
        Mode::Stream => "stream",
    };
    let mut report = Report {
        mode: mode_name.into(),
        ..Default::default()
    };
    match run(master, mode, joint_tolerance, plan, live, &mut report).await {
        Ok(()) => report.outcome = "succeeded".into(),
        Err(msg) => {
            if report.outcome.is_empty() {
                report.outcome = "failed".into();
            }
            report.message = msg;
        }
    }
    report
}

async fn run<F>(
    master: &str,
    mode: Mode,
    tol: f64,
    plan: F,
    mut live: Option<&mut dyn Live>,
    report: &mut Report,
) -> Result<(), String>
where
    F: FnOnce(&[f64]) -> Result<JointTrajectory, String>,
{
    let nh = tokio::time::timeout(
        Duration::from_secs(5),
        NodeHandle::new(master, &format!("/sawyer_bridge_{}", std::process::id())),
    )
    .await
    .map_err(|_| format!("ROS master at {master} did not answer within 5 s"))?
    .map_err(|e| format!("cannot reach the ROS master at {master}: {e}"))?;
    let names: Vec<String> = lfd_kinematics::sawyer::JOINT_NAMES
        .iter()
        .map(|s| s.to_string())
        .collect();
    let latest = Arc::new(Mutex::new(Latest::default()));

    let mut js = nh
        .subscribe::<sensor_msgs::JointState>(JOINT_STATES, 10)
        .await
        .map_err(|e| format!("subscribe {JOINT_STATES}: {e}"))?;
    let mut st = nh
        .subscribe::<intera_core_msgs::RobotAssemblyState>(ROBOT_STATE, 10)
        .await
        .map_err(|e| format!("subscribe {ROBOT_STATE}: {e}"))?;
    {
        let latest = latest.clone();
        let names = names.clone();
        tokio::spawn(async move {
            while let Some(m) = js.next().await {
                // Lagged(n): we were slow and n messages were dropped; the next
                // one is current, so keep going.
                let Ok(m) = m else { continue };
                let mut q = Vec::with_capacity(names.len());
                let mut missing = None;
                for n in &names {
                    match m
                        .name
                        .iter()
                        .position(|x| x == n)
                        .and_then(|i| m.position.get(i))
                    {
                        Some(v) => q.push(*v),
                        None => missing = Some(n.clone()),
                    }
                }
                let mut l = latest.lock().expect("lock");
                match missing {
                    Some(n) => l.missing = Some(n),
                    None => l.joints = Some((Instant::now(), q)),
                }
            }
        });
    }
    {
        let latest = latest.clone();
        tokio::spawn(async move {
            while let Some(m) = st.next().await {
                let Ok(m) = m else { continue };
                latest.lock().expect("lock").state = Some(m);
            }
        });
    }
    if let Some(l) = &live {
        let (topic, scene) = l.markers();
        let mut sub = nh
            .subscribe::<visualization_msgs::MarkerArray>(&topic, 10)
            .await
            .map_err(|e| format!("subscribe {topic}: {e}"))?;
        tokio::spawn(async move {
            while let Some(m) = sub.next().await {
                let Ok(m) = m else { continue };
                scene.lock().expect("lock").apply(&m);
            }
        });
    }
    let enable = nh
        .advertise::<std_msgs::Bool>(ENABLE, 1, false)
        .await
        .map_err(|e| format!("advertise {ENABLE}: {e}"))?;
    let stop = nh
        .advertise::<std_msgs::Empty>(STOP, 1, false)
        .await
        .map_err(|e| format!("advertise {STOP}: {e}"))?;

    // Current joints.
    let t0 = Instant::now();
    let current = loop {
        {
            let l = latest.lock().expect("lock");
            if let Some((_, q)) = &l.joints {
                break q.clone();
            }
            if let Some(n) = &l.missing {
                return Err(format!(
                    "{JOINT_STATES} has no joint {n:?}; is this a Sawyer (joints {names:?})?"
                ));
            }
        }
        if t0.elapsed() > Duration::from_secs(5) {
            return Err(format!(
                "no message on {JOINT_STATES} within 5 s; is the robot (or the driver) running?"
            ));
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    };
    let traj = plan(&current)?;
    report.points = traj.points.len();
    let mut final_q = traj
        .points
        .last()
        .map(|p| p.positions.clone())
        .unwrap_or_default();

    // Mode-specific publishers before enabling, so nothing waits later.
    let cmd_pub = match mode {
        Mode::Stream => Some(
            nh.advertise::<intera_core_msgs::JointCommand>(JOINT_COMMAND, 10, false)
                .await
                .map_err(|e| format!("advertise {JOINT_COMMAND}: {e}"))?,
        ),
        Mode::Action => None,
    };
    let (goal_pub, cancel_pub) = match mode {
        Mode::Action => {
            let g = nh
                .advertise::<control_msgs::FollowJointTrajectoryActionGoal>(
                    &format!("{ACTION}/goal"),
                    1,
                    false,
                )
                .await
                .map_err(|e| format!("advertise {ACTION}/goal: {e}"))?;
            let c = nh
                .advertise::<actionlib_msgs::GoalID>(&format!("{ACTION}/cancel"), 1, false)
                .await
                .map_err(|e| format!("advertise {ACTION}/cancel: {e}"))?;
            let mut res = nh
                .subscribe::<control_msgs::FollowJointTrajectoryActionResult>(
                    &format!("{ACTION}/result"),
                    10,
                )
                .await
                .map_err(|e| format!("subscribe {ACTION}/result: {e}"))?;
            let latest1 = latest.clone();
            tokio::spawn(async move {
                while let Some(m) = res.next().await {
                    let Ok(m) = m else { continue };
                    if m.status
                        .goal_id
                        .id
                        .starts_with(&format!("sawyer_bridge-{}-", std::process::id()))
                    {
                        latest1.lock().expect("lock").result = Some((
                            m.status.status,
                            m.result.error_code,
                            m.result.error_string.clone(),
                        ));
                    }
                }
            });
            let mut status = nh
                .subscribe::<actionlib_msgs::GoalStatusArray>(&format!("{ACTION}/status"), 10)
                .await
                .map_err(|e| format!("subscribe {ACTION}/status: {e}"))?;
            let latest2 = latest.clone();
            let mine = format!("sawyer_bridge-{}-", std::process::id());
            tokio::spawn(async move {
                while let Some(m) = status.next().await {
                    let Ok(m) = m else { continue };
                    // actionlib: 0 PENDING, 1 ACTIVE, 2.. terminal.
                    if m.status_list
                        .iter()
                        .any(|s| s.goal_id.id.starts_with(&mine) && s.status >= 1)
                    {
                        latest2.lock().expect("lock").active = true;
                    }
                }
            });
            (Some(g), Some(c))
        }
        Mode::Stream => (None, None),
    };

    if !wait_connected(|| stop.has_connected_clients(), 3.0).await {
        return Err(format!(
            "nothing subscribes to {STOP}: refusing to move a robot that cannot be stopped"
        ));
    }
    // Tracking obstacles the bridge has not yet heard of would start blind:
    // the robot is not enabled before the topic's first message.
    if let Some(l) = &live {
        let (topic, scene) = l.markers();
        let secs = l.first_markers_within();
        if !wait_connected(|| scene.lock().expect("lock").arrays > 0, secs).await {
            return Err(format!(
                "no MarkerArray on {topic} within {secs} s: refusing to track obstacles the bridge cannot see (a perception node publishes its scene periodically, an empty array when it sees nothing)"
            ));
        }
    }
    // Enable: Bool true on set_super_enable until /robot/state.enabled.
    if !wait_connected(|| enable.has_connected_clients(), 3.0).await {
        return Err(format!(
            "nothing subscribes to {ENABLE}; is the robot driver running?"
        ));
    }
    let t0 = Instant::now();
    loop {
        let s = latest.lock().expect("lock").state.clone();
        if let Some(s) = &s {
            if s.stopped {
                return Err(format!("cannot enable: {}", fault(s).unwrap_or_default()));
            }
            if s.enabled && !s.error {
                break;
            }
        }
        if t0.elapsed() > Duration::from_secs(5) {
            return Err(format!(
                "robot did not report enabled on {ROBOT_STATE} within 5 s"
            ));
        }
        let _ = enable.publish(&std_msgs::Bool { data: true }).await;
        tokio::time::sleep(Duration::from_millis(100)).await;
    }

    let goal_id = format!("sawyer_bridge-{}-{}", std::process::id(), now_time().secs);
    let end_t = traj.points.last().map(|p| p.time_from_start).unwrap_or(0.0);
    let mut goal_msg = None;
    if let Some(g) = &goal_pub {
        if !wait_connected(|| g.has_connected_clients(), 5.0).await {
            return Err(format!(
                "no FollowJointTrajectory action server on {ACTION} (nothing subscribes to its goal topic); try --mode stream"
            ));
        }
        let goal = control_msgs::FollowJointTrajectoryActionGoal {
            header: std_msgs::Header {
                seq: 0,
                stamp: now_time(),
                frame_id: String::new(),
            },
            goal_id: actionlib_msgs::GoalID {
                stamp: now_time(),
                id: goal_id.clone(),
            },
            goal: control_msgs::FollowJointTrajectoryGoal {
                trajectory: trajectory_msgs::JointTrajectory {
                    header: std_msgs::Header {
                        seq: 0,
                        stamp: Time { secs: 0, nsecs: 0 },
                        frame_id: String::new(),
                    },
                    joint_names: traj.joint_names.clone(),
                    points: traj
                        .points
                        .iter()
                        .map(|p| trajectory_msgs::JointTrajectoryPoint {
                            positions: p.positions.clone(),
                            velocities: p.velocities.clone(),
                            accelerations: p.accelerations.clone(),
                            effort: vec![],
                            time_from_start: ros_duration(p.time_from_start),
                        })
                        .collect(),
                },
                path_tolerance: vec![],
                goal_tolerance: vec![],
                goal_time_tolerance: ros_duration(1.0),
            },
        };
        g.publish(&goal)
            .await
            .map_err(|e| format!("publish goal: {e}"))?;
        goal_msg = Some(goal);
    }

    // Action mode: the clock starts when the server reports the goal active
    // (servers take a moment to accept a goal; tracking from the publish time
    // would count that latency as a tracking error).
    let mut start = Instant::now();
    // Wall-clock time of `start`: a streamed command is stamped with the
    // trajectory time it samples (start_wall + t), never with a second clock
    // read, so a preemption between the two cannot make the stamps disagree
    // with the positions (which a receiver would see as a velocity spike).
    let mut start_wall = SystemTime::now();
    let mut started = mode == Mode::Stream;
    let mut resent: u64 = 0;
    let mut tick = tokio::time::interval(Duration::from_millis(10));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut settle_since: Option<Instant> = None;
    // The live phase: when it began and when it reached the goal (stream time).
    let mut live_t0: Option<f64> = None;
    let mut arrived_at: Option<f64> = if live.is_some() { None } else { Some(end_t) };
    let outcome: Result<(), String> = loop {
        tick.tick().await;
        if !started {
            let (active, done, state, moved) = {
                let l = latest.lock().expect("lock");
                let moved = l.joints.as_ref().is_some_and(|(_, q)| {
                    q.iter().zip(&current).any(|(a, b)| (a - b).abs() > 0.005)
                });
                (l.active, l.result.is_some(), l.state.clone(), moved)
            };
            if let Some(s) = &state
                && let Some(f) = fault(s)
            {
                break Err(f);
            }
            if active || done || moved {
                started = true;
                start = Instant::now();
                start_wall = SystemTime::now();
            } else if start.elapsed() > Duration::from_secs(5) {
                break Err(format!(
                    "the action server on {ACTION} did not accept the goal within 5 s"
                ));
            } else {
                if let (Some(g), Some(goal)) = (&goal_pub, &goal_msg)
                    && start.elapsed() > Duration::from_millis(500 * (resent + 1))
                {
                    // A goal published while the server's subscription is still
                    // connecting can be lost; the same goal id again is harmless.
                    resent += 1;
                    let _ = g.publish(goal).await;
                }
                continue;
            }
        }
        let t = start.elapsed().as_secs_f64();
        let desired = match live.as_deref_mut() {
            Some(l) if t >= end_t && arrived_at.is_none() => {
                let t_live = *live_t0.get_or_insert(t);
                match l.step(t - t_live, &final_q) {
                    LiveStep::Joints(q) => q,
                    LiveStep::Arrived(q) => {
                        arrived_at = Some(t);
                        final_q = q.clone();
                        q
                    }
                    LiveStep::Failed(e) => break Err(e),
                }
            }
            Some(_) if arrived_at.is_some() => final_q.clone(),
            _ => sample(&traj.points, t).0,
        };
        if let Some(p) = &cmd_pub {
            let cmd = intera_core_msgs::JointCommand {
                header: std_msgs::Header {
                    seq: 0,
                    stamp: wall_time(start_wall + Duration::from_secs_f64(t)),
                    frame_id: String::new(),
                },
                mode: 1, // POSITION_MODE
                names: traj.joint_names.clone(),
                position: desired.clone(),
                velocity: vec![],
                acceleration: vec![],
                effort: vec![],
            };
            if let Err(e) = p.publish(&cmd).await {
                break Err(format!("publish joint command: {e}"));
            }
        }
        let (joints, state, result) = {
            let l = latest.lock().expect("lock");
            (l.joints.clone(), l.state.clone(), l.result.clone())
        };
        if let Some(s) = &state
            && let Some(f) = fault(s)
        {
            break Err(f);
        }
        let Some((stamp, q)) = joints else {
            break Err("lost joint states".into());
        };
        if stamp.elapsed() > STALE {
            break Err(format!(
                "lost connection: no {JOINT_STATES} for {:.1} s",
                stamp.elapsed().as_secs_f64()
            ));
        }
        report.final_positions = q.clone();
        let dev = q
            .iter()
            .zip(&desired)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        report.max_joint_deviation = report.max_joint_deviation.max(dev);
        if dev > tol {
            break Err(format!(
                "tracking error: joints are {dev:.3} rad from the commanded trajectory at t = {t:.2} s (tolerance {tol} rad)"
            ));
        }
        let final_err = q
            .iter()
            .zip(&final_q)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        report.final_error = final_err;
        if let Some((status, code, text)) = result {
            // actionlib: 3 SUCCEEDED.
            if status == 3 && code == 0 {
                break Ok(());
            }
            break Err(format!(
                "action server ended the goal with status {status}, error_code {code}: {text}"
            ));
        }
        if mode == Mode::Stream
            && let Some(done_t) = arrived_at
            && t >= done_t
        {
            if final_err < 0.01 {
                let since = *settle_since.get_or_insert_with(Instant::now);
                if since.elapsed() > Duration::from_millis(50) {
                    break Ok(());
                }
            }
            if t > done_t + 3.0 {
                break Err(format!(
                    "did not settle at the final joints: {final_err:.3} rad off 3 s after the end"
                ));
            }
        }
        if mode == Mode::Action && t > end_t + 10.0 {
            break Err("no result from the action server 10 s after the trajectory's end".into());
        }
    };
    report.duration_s = start.elapsed().as_secs_f64();
    match outcome {
        Ok(()) => {
            report.message = format!(
                "reached the final joints ({:.4} rad) in {:.2} s",
                report.final_error, report.duration_s
            );
            Ok(())
        }
        Err(e) => {
            if let Some(c) = &cancel_pub {
                let _ = c
                    .publish(&actionlib_msgs::GoalID {
                        stamp: Time { secs: 0, nsecs: 0 },
                        id: goal_id,
                    })
                    .await;
            }
            let _ = stop.publish(&std_msgs::Empty {}).await;
            report.stop_sent = true;
            report.outcome = "stopped".into();
            tokio::time::sleep(Duration::from_millis(100)).await;
            Err(format!("{e}; sent stop on {STOP}"))
        }
    }
}
