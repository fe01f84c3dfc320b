//! `sawyer-bridge`: asks the skill service for a reproduction, turns it into a
//! Sawyer joint trajectory (IK with the tool pointing down, velocity- and
//! acceleration-limited timing, FK tracking check) and prints it (`--dry-run`)
//! or executes it over ROS 1 (user guide: `docs/sawyer.md`).
#![warn(missing_docs)]

mod markers;
mod msgs;
mod obstacles;
mod plan;
mod ros;
mod track;

use std::path::PathBuf;

use anyhow::{Context, anyhow, bail};
use clap::{Parser, ValueEnum};
use lfd_kinematics::Chain;
use lfd_proto::v1 as pb;
use serde_json::Value;

/// How the trajectory is executed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Mode {
    /// control_msgs/FollowJointTrajectory action of the Intera trajectory server.
    Action,
    /// intera_core_msgs/JointCommand stream at 100 Hz.
    Stream,
}

/// Command line (`docs/sawyer.md`).
#[derive(Debug, Parser)]
#[command(
    name = "sawyer-bridge",
    version,
    about = "Executes a learned skill on a Rethink Sawyer over ROS 1"
)]
pub struct Args {
    /// Skill service URL.
    #[arg(long, env = "LFD_SERVER", default_value = "http://127.0.0.1:50051")]
    pub server: String,
    /// Skill name (`NAME`, `skills/NAME` or `skills/NAME@alias`).
    #[arg(long, required_unless_present = "reproduction")]
    pub skill: Option<String>,
    /// Offline: read the reproduction from a JSON file (`{"trajectory": [{"t": s, "position": [..]}, ..]}`,
    /// the ReproduceResponse JSON) instead of calling the service.
    #[arg(long, conflicts_with = "skill")]
    pub reproduction: Option<PathBuf>,
    /// Skill revision (0 = latest).
    #[arg(long, default_value_t = 0)]
    pub revision: u64,
    /// Start in the skill's task frame, comma-separated (default: the skill's mean start).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub start: Vec<f64>,
    /// Goal in the skill's task frame, comma-separated (default: the skill's mean goal).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub goal: Vec<f64>,
    /// Obstacles: a JSON array of scenario-style obstacles, or an object with "obstacles".
    #[arg(long)]
    pub obstacles: Option<PathBuf>,
    /// Tool radius, metres (default: the service's, 0.004; 0 is a point tool).
    #[arg(long)]
    pub tool_radius: Option<f64>,
    /// Number of waypoints (0 = the service's default, 200).
    #[arg(long, default_value_t = 0)]
    pub steps: i32,
    /// Robot URDF (default: the built-in Sawyer model).
    #[arg(long)]
    pub urdf: Option<PathBuf>,
    /// Base link.
    #[arg(long, default_value = "base")]
    pub base_frame: String,
    /// Tool link.
    #[arg(long, default_value = "right_hand")]
    pub tip_frame: String,
    /// 2-D skills: task frame in the base frame, `x,y,z,yaw` (default: the skill's binding).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub table: Vec<f64>,
    /// Fraction of the joint velocity limits to use.
    #[arg(long, default_value_t = 0.3)]
    pub speed_ratio: f64,
    /// Acceleration limit as a multiple of the (scaled) velocity limit, 1/s.
    #[arg(long, default_value_t = 2.0)]
    pub accel_ratio: f64,
    /// Jerk limit as a multiple of the acceleration limit, 1/s.
    #[arg(long, default_value_t = 10.0)]
    pub jerk_ratio: f64,
    /// Constrain only the tool axis (pointing down); rotation about it is free.
    #[arg(long)]
    pub free_yaw: bool,
    /// Dry run: plan as if the robot were at these joints (7 numbers), prepending them
    /// with a joint-space approach, as a live run does with the measured joints.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub from_joints: Vec<f64>,
    /// Do not ask the service for a whole-arm plan (by default it is asked
    /// whenever the skill has a robot binding in the same frame, and its
    /// joint trajectory is what runs).
    #[arg(long)]
    no_whole_arm: bool,
    /// Print the trajectory instead of moving the robot.
    #[arg(long)]
    pub dry_run: bool,
    /// Move the robot even when the service's verification of the plan failed
    /// (a collision of the tool or of a link): by default such a plan is
    /// refused before anything is sent.
    #[arg(long)]
    pub allow_failed: bool,
    /// Machine-readable output.
    #[arg(long)]
    pub json: bool,
    /// ROS master.
    #[arg(long, env = "ROS_MASTER_URI")]
    pub ros_master: Option<String>,
    /// Execution mode.
    #[arg(long, value_enum, default_value_t = Mode::Action)]
    pub mode: Mode,
    /// Live, `--mode stream`: track the skill while obstacles move. Subscribes to this
    /// `visualization_msgs/MarkerArray` topic (markers in the base frame; SPHERE, CUBE and
    /// CYLINDER markers are obstacles, docs/sawyer.md), sends the obstacles to the service's
    /// Track stream every 10 ms and streams its re-planned trajectories as joint commands.
    #[arg(long, value_name = "TOPIC")]
    pub obstacle_topic: Option<String>,
    /// With `--obstacle-topic`: stop the run when no collision-free continuation has existed
    /// for this long, seconds (the robot holds still meanwhile).
    #[arg(long, default_value_t = 5.0)]
    pub stop_timeout: f64,
    /// With `--obstacle-topic`: the robot is not enabled until the topic's first
    /// MarkerArray has arrived; the run fails when none has within this long, seconds.
    #[arg(long, default_value_t = 5.0)]
    pub marker_wait: f64,
    /// Live: largest joint deviation from the commanded trajectory before stopping, rad.
    #[arg(long, default_value_t = 0.15)]
    pub joint_tolerance: f64,
}

fn vec3(v: &Value, key: &str, ctx: &str) -> anyhow::Result<Vec<f64>> {
    let a = v
        .get(key)
        .and_then(Value::as_array)
        .ok_or_else(|| anyhow!("{ctx}: missing array {key:?}"))?;
    a.iter()
        .map(|x| {
            x.as_f64()
                .ok_or_else(|| anyhow!("{ctx}: {key:?} must hold numbers"))
        })
        .collect()
}

/// What the service returned, ready for planning.
struct Reproduction {
    /// The skill's mean demonstration duration (None offline).
    demonstrated: Option<f64>,
    times: Vec<f64>,
    positions: Vec<Vec<f64>>,
    table: Option<plan::Table>,
    /// The service's whole-arm joint trajectory (one point per waypoint, in
    /// the driver's joint order), when it planned one.
    joints: Option<Vec<Vec<f64>>>,
}

fn table_arg(args: &Args) -> anyhow::Result<Option<plan::Table>> {
    if args.table.is_empty() {
        return Ok(None);
    }
    if args.table.len() != 4 {
        bail!(
            "--table takes x,y,z,yaw (4 numbers), got {}",
            args.table.len()
        );
    }
    Ok(Some(plan::Table {
        origin: [args.table[0], args.table[1], args.table[2]],
        yaw: args.table[3],
    }))
}

fn reproduction_file(path: &std::path::Path, args: &Args) -> anyhow::Result<Reproduction> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let v: Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    let traj = v
        .get("trajectory")
        .and_then(Value::as_array)
        .ok_or_else(|| {
            anyhow!(
                "{}: expected {{\"trajectory\": [{{\"t\": .., \"position\": [..]}}, ..]}}",
                path.display()
            )
        })?;
    let mut times = Vec::new();
    let mut positions = Vec::new();
    for (i, w) in traj.iter().enumerate() {
        times.push(w.get("t").and_then(Value::as_f64).unwrap_or(0.0));
        positions.push(vec3(
            w,
            "position",
            &format!("{}: waypoint {i}", path.display()),
        )?);
    }
    Ok(Reproduction {
        demonstrated: None,
        times,
        positions,
        table: table_arg(args)?,
        joints: None,
    })
}

type Client = pb::skill_service_client::SkillServiceClient<tonic::transport::Channel>;

/// Connects to the service and reads `--skill` at `--revision`; returns the
/// client, the resource name and the skill.
async fn fetch_skill(args: &Args) -> anyhow::Result<(Client, String, pb::Skill)> {
    let skill = args.skill.clone().unwrap_or_default();
    let name = if skill.starts_with("skills/") {
        skill
    } else {
        format!("skills/{skill}")
    };
    let mut client = Client::connect(args.server.clone())
        .await
        .with_context(|| format!("cannot connect to the skill service at {}", args.server))?;
    let skill = client
        .get_skill(pb::GetSkillRequest {
            name: name.clone(),
            revision: args.revision,
        })
        .await
        .map_err(|s| anyhow!("GetSkill {name}: {}: {}", s.code(), s.message()))?
        .into_inner()
        .skill
        .ok_or_else(|| anyhow!("GetSkill {name}: empty answer"))?;
    Ok((client, name, skill))
}

/// The table frame of the skill's robot binding, if it has one.
fn bound_table(skill: &pb::Skill) -> Option<plan::Table> {
    skill
        .robot
        .as_ref()
        .and_then(|r| r.table.as_ref())
        .filter(|t| t.origin.len() == 3)
        .map(|t| plan::Table {
            origin: [t.origin[0], t.origin[1], t.origin[2]],
            yaw: t.yaw,
        })
}

async fn reproduce(args: &Args) -> anyhow::Result<Reproduction> {
    if let Some(p) = &args.reproduction {
        return reproduction_file(p, args);
    }
    let (mut client, name, skill) = fetch_skill(args).await?;
    let dim = skill.dimension as usize;
    let obstacles = match &args.obstacles {
        Some(p) => obstacles::load(p, dim)?,
        None => vec![],
    };
    for (what, v) in [("--start", &args.start), ("--goal", &args.goal)] {
        if !v.is_empty() && v.len() != dim {
            bail!("{what} has {} numbers but skill {name} is {dim}-D", v.len());
        }
    }
    let table = match table_arg(args)? {
        Some(t) => Some(t),
        None => bound_table(&skill),
    };
    if dim == 3 && !args.table.is_empty() {
        bail!(
            "skill {name} is 3-D (already in the base frame): --table applies to 2-D skills only"
        );
    }
    let table = if dim == 3 { None } else { table };
    // Whole-arm planning on the service when the skill's binding places the
    // task in the same base frame the bridge uses.
    let bound_table = bound_table(&skill);
    let whole_arm = !args.no_whole_arm
        && skill.robot.is_some()
        && (dim == 3 || (bound_table.is_some() && bound_table == table));
    if !whole_arm && !args.no_whole_arm && skill.robot.is_some() && dim == 2 {
        eprintln!(
            "warning: --table differs from the skill's robot binding: no whole-arm plan from the service; only the tool is kept clear"
        );
    }
    let resp = client
        .reproduce(pb::ReproduceRequest {
            name: name.clone(),
            revision: args.revision,
            start: args.start.clone(),
            goal: args.goal.clone(),
            obstacles,
            tool_radius: args.tool_radius,
            steps: args.steps,
            whole_arm,
            ..Default::default()
        })
        .await
        .map_err(|s| anyhow!("Reproduce {name}: {}: {}", s.code(), s.message()))?
        .into_inner();
    if let Some(v) = &resp.verification
        && !v.success
    {
        if !args.dry_run && !args.allow_failed {
            return Err(anyhow!(
                "the service's verification of {name} failed: {}; nothing sent to the robot (--allow-failed runs it anyway)",
                v.reason
            ));
        }
        eprintln!("warning: the service's verification failed: {}", v.reason);
    }
    let joints = match &resp.joint_trajectory {
        Some(jt) => Some(joints_in_driver_order(jt).map_err(|e| anyhow!("Reproduce {name}: {e}"))?),
        None => None,
    };
    Ok(Reproduction {
        demonstrated: skill.model.as_ref().map(|m| m.duration),
        times: resp.trajectory.iter().map(|w| w.t).collect(),
        positions: resp.trajectory.into_iter().map(|w| w.position).collect(),
        table,
        joints,
    })
}

/// The joint trajectory of a whole-arm answer in the driver's joint order
/// (matched by name).
fn joints_in_driver_order(jt: &pb::JointTrajectory) -> Result<Vec<Vec<f64>>, String> {
    let cols: Vec<usize> = lfd_kinematics::sawyer::JOINT_NAMES
        .iter()
        .map(|n| {
            jt.joint_names.iter().position(|x| x == n).ok_or_else(|| {
                format!(
                    "the joint trajectory lacks joint {n} (it has {:?})",
                    jt.joint_names
                )
            })
        })
        .collect::<Result<_, _>>()?;
    jt.points
        .iter()
        .enumerate()
        .map(|(k, p)| {
            if p.positions.len() != jt.joint_names.len() {
                return Err(format!(
                    "joint point {k} has {} positions for {} joints",
                    p.positions.len(),
                    jt.joint_names.len()
                ));
            }
            Ok(cols.iter().map(|&c| p.positions[c]).collect())
        })
        .collect()
}

/// The joint-space planning settings of the command line.
fn plan_settings(args: &Args) -> plan::PlanSettings {
    plan::PlanSettings {
        speed_ratio: args.speed_ratio,
        accel_per_velocity: args.accel_ratio,
        jerk_per_acceleration: args.jerk_ratio,
        free_yaw: args.free_yaw,
        ..Default::default()
    }
}

fn load_chain(args: &Args) -> anyhow::Result<Chain> {
    let chain = match &args.urdf {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("cannot read URDF {}", p.display()))?;
            Chain::from_urdf_str(&text, &args.base_frame, &args.tip_frame)
                .map_err(|e| anyhow!("URDF {}: {e}", p.display()))?
        }
        None => Chain::from_urdf_str(
            lfd_kinematics::sawyer::SAWYER_URDF,
            &args.base_frame,
            &args.tip_frame,
        )
        .map_err(|e| anyhow!("built-in Sawyer model: {e}"))?,
    };
    plan::check_joint_names(&chain).map_err(|e| anyhow!(e))?;
    Ok(chain)
}

async fn run(args: &Args) -> anyhow::Result<()> {
    if !(args.speed_ratio > 0.0 && args.speed_ratio <= 1.0) {
        bail!("--speed-ratio must be in (0, 1], got {}", args.speed_ratio);
    }
    for (flag, v) in [
        ("--accel-ratio", args.accel_ratio),
        ("--jerk-ratio", args.jerk_ratio),
    ] {
        if !(v.is_finite() && v > 0.0) {
            bail!("{flag} must be a number > 0, got {v}");
        }
    }
    let chain = load_chain(args)?;
    if let Some(topic) = &args.obstacle_topic {
        return track_live(args, chain, topic).await;
    }
    let rep = reproduce(args).await?;
    let cartesian = plan::to_base_frame(&rep.positions, rep.table).map_err(|e| anyhow!(e))?;
    let yaw = rep.table.map(|t| t.yaw).unwrap_or(0.0);
    let settings = plan_settings(args);
    if args.dry_run {
        let current = match args.from_joints.len() {
            0 => None,
            7 => Some(args.from_joints.as_slice()),
            n => bail!("--from-joints takes 7 joint values, got {n}"),
        };
        let seed = current.unwrap_or(&lfd_kinematics::sawyer::NEUTRAL);
        let mut traj = match &rep.joints {
            Some(qs) => plan::plan_joints(
                &chain,
                &cartesian,
                &rep.times,
                qs.clone(),
                current,
                &settings,
            ),
            None => plan::plan(
                &chain, &cartesian, &rep.times, yaw, seed, current, &settings,
            ),
        }
        .map_err(|e| anyhow!(e))?;
        traj.demonstrated_duration = rep.demonstrated;
        if args.json {
            println!("{}", serde_json::to_string(&traj)?);
        } else {
            let end = traj.points.last().map(|p| p.time_from_start).unwrap_or(0.0);
            let pace = match rep.demonstrated {
                Some(d) if d > 0.0 => {
                    format!(" ({:.2}x the demonstrated {d:.2} s)", end / d)
                }
                _ => String::new(),
            };
            println!(
                "{} points over {end:.2} s{pace}, max tracking error {:.3} mm (dry run: nothing sent)",
                traj.points.len(),
                traj.max_tracking_error * 1e3
            );
        }
        return Ok(());
    }
    let master = args.ros_master.clone().ok_or_else(|| {
        anyhow!("no ROS master: pass --ros-master URL or set ROS_MASTER_URI (or use --dry-run)")
    })?;
    let report = ros::execute(
        &master,
        args.mode,
        args.joint_tolerance,
        |current| {
            match &rep.joints {
                // The service's whole-arm joints, with the approach from the
                // current joints prepended.
                Some(qs) => plan::plan_joints(
                    &chain,
                    &cartesian,
                    &rep.times,
                    qs.clone(),
                    Some(current),
                    &settings,
                ),
                None => plan::plan(
                    &chain,
                    &cartesian,
                    &rep.times,
                    yaw,
                    // The same IK seed as a dry run: what was dry-run is what runs;
                    // the approach from the current joints is prepended.
                    &lfd_kinematics::sawyer::NEUTRAL,
                    Some(current),
                    &settings,
                ),
            }
        },
        None,
    )
    .await;
    let ok = report.outcome == "succeeded";
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else if ok {
        println!("succeeded: {}", report.message);
    } else {
        eprintln!("{}: {}", report.outcome, report.message);
    }
    if !ok {
        std::process::exit(1);
    }
    Ok(())
}

/// `--mode stream --obstacle-topic TOPIC`: an approach to the plan's start,
/// then the Track stream fed with the topic's obstacles (see `track`).
async fn track_live(args: &Args, chain: Chain, topic: &str) -> anyhow::Result<()> {
    if args.dry_run || args.reproduction.is_some() {
        bail!(
            "--obstacle-topic tracks a live robot: it needs --skill, and no --dry-run or --reproduction"
        );
    }
    if args.mode != Mode::Stream {
        bail!(
            "--obstacle-topic needs --mode stream (the re-planned trajectory is streamed as joint commands)"
        );
    }
    if !(args.stop_timeout.is_finite() && args.stop_timeout > 0.0) {
        bail!(
            "--stop-timeout must be a number of seconds > 0, got {}",
            args.stop_timeout
        );
    }
    if !(args.marker_wait.is_finite() && args.marker_wait >= 0.0) {
        bail!(
            "--marker-wait must be a number of seconds >= 0, got {}",
            args.marker_wait
        );
    }
    let master = args
        .ros_master
        .clone()
        .ok_or_else(|| anyhow!("no ROS master: pass --ros-master URL or set ROS_MASTER_URI"))?;
    let (mut client, name, sk) = fetch_skill(args).await?;
    let dim = sk.dimension as usize;
    let table = match (dim, table_arg(args)?) {
        (3, Some(_)) => bail!(
            "skill {name} is 3-D (already in the base frame): --table applies to 2-D skills only"
        ),
        (3, None) => None,
        (_, Some(t)) => Some(t),
        (_, None) => bound_table(&sk),
    };
    if dim == 2 && table.is_none() {
        bail!(
            "the skill is 2-D (a table skill): give --table x,y,z,yaw to place its task frame in the robot's base frame"
        );
    }
    let yaw = table.map(|t| t.yaw).unwrap_or(0.0);
    let orientation = track::tool_orientation(args.free_yaw, yaw);
    let open = pb::TrackOpen {
        name: name.clone(),
        revision: args.revision,
        start: args.start.clone(),
        goal: args.goal.clone(),
        tool_radius: args.tool_radius,
        steps: args.steps,
        ..Default::default()
    };
    // Joint steps are clamped to 95 % of the URDF velocity limits.
    let mut tracking = track::Tracking::open(
        &mut client,
        open,
        topic,
        &args.base_frame,
        chain.clone(),
        table,
        orientation,
        0.95,
        args.stop_timeout,
        args.marker_wait,
    )
    .await
    .map_err(|e| anyhow!(e))?;
    let settings = plan_settings(args);
    let start = tracking.start;
    let report = ros::execute(
        &master,
        args.mode,
        args.joint_tolerance,
        |current| {
            // the joint-space approach to the plan's start, then the live phase
            plan::plan(
                &chain,
                &[start],
                &[0.0],
                yaw,
                &lfd_kinematics::sawyer::NEUTRAL,
                Some(current),
                &settings,
            )
        },
        Some(&mut tracking),
    )
    .await;
    let summary = tracking.summary();
    let ok = report.outcome == "succeeded";
    if args.json {
        let mut v = serde_json::to_value(&report)?;
        v["tracking"] = serde_json::to_value(&summary)?;
        println!("{v}");
    } else {
        if ok {
            println!("succeeded: {}", report.message);
        } else {
            eprintln!("{}: {}", report.outcome, report.message);
        }
        println!(
            "tracking: {} updates answered, round trip p50 {:.2} ms, p99 {:.2} ms; {} clamped ticks; {} obstacles on {topic}",
            summary.answers,
            summary.latency_p50_s * 1e3,
            summary.latency_p99_s * 1e3,
            summary.clamped_ticks,
            summary.obstacles
        );
    }
    if !ok {
        std::process::exit(1);
    }
    Ok(())
}

#[tokio::main]
async fn main() {
    let args = Args::parse();
    if let Err(e) = run(&args).await {
        if args.json {
            println!("{}", serde_json::json!({"error": format!("{e:#}")}));
        }
        eprintln!("error: {e:#}");
        std::process::exit(2);
    }
}
