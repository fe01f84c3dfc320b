//! `lfd`: the command-line client of the skill service (user guide:
//! `docs/cli.md`).
//!
//! Every command takes the global `--server URL` (default
//! `http://127.0.0.1:50051`, env `LFD_SERVER`) before or after the
//! subcommand, and `--json`, with which exactly one JSON document is printed
//! on stdout (progress and logs go to stderr, and are silenced by `--json`).
//! Errors go to stderr as `error: ...` (gRPC errors as
//! `error: <code>: <message>`); the exit status says which kind of failure it
//! was (see [`exit`]).
#![warn(missing_docs)]

mod bench;
mod convert;
mod exit;
mod inproc;
mod moving;
mod plot;
mod rpc;
mod scen;
mod shell;
mod store_bench;
mod ui;

use anyhow::{Context, Result, bail};
use clap::{Args, CommandFactory, Parser, Subcommand, ValueEnum};
use convert::{reproduction_json, response_to_domain, short_name, skill_json};
use exit::Exit;
use lfd_proto::v1 as pb;
use moving::Pace;
use serde_json::json;
use std::path::PathBuf;
use ui::Ui;

/// Default server address.
pub const DEFAULT_SERVER: &str = "http://127.0.0.1:50051";

#[derive(Parser, Debug)]
#[command(
    name = "lfd",
    version,
    about = "Client of the lfd skill service: skills, demonstrations, training, collision-free reproduction, scenarios, benchmarks, plots.",
    after_help = EXIT_HELP
)]
struct Cli {
    /// Server address [default: http://127.0.0.1:50051]
    #[arg(long, global = true, env = "LFD_SERVER", value_name = "URL")]
    server: Option<String>,
    /// Print exactly one JSON document on stdout (progress and logs are silenced).
    #[arg(long, global = true)]
    json: bool,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Create, list, read and delete skills.
    #[command(subcommand)]
    Skill(SkillCmd),
    /// Upload, list and remove demonstrations.
    #[command(subcommand)]
    Demo(DemoCmd),
    /// Train a skill on its demonstrations (progress shown).
    Train(TrainArgs),
    /// Plan a collision-free reproduction of a trained skill.
    Reproduce(ReproduceArgs),
    /// Run scenario files.
    #[command(subcommand)]
    Scenario(ScenarioCmd),
    /// Benchmark fit, GMR, reproduce and RPC on a scenario (the figures are described in docs/results.md).
    Bench(bench::BenchArgs),
    /// Run every scenario in a directory and print the comparison table.
    Eval(EvalArgs),
    /// Draw demonstrations, GMM ellipses, reference, reproduction and obstacles (SVG or PNG).
    Plot(PlotArgs),
    /// Print a shell completion script: `lfd completions bash > ~/.local/share/bash-completion/completions/lfd`.
    Completions {
        /// Shell to complete in.
        #[arg(value_enum)]
        shell: clap_complete::Shell,
    },
    /// Print the man page (`lfd man | man -l -`), or with --dir write one page per command.
    Man {
        /// Write lfd.1, lfd-skill-create.1, ... into this directory (e.g. /usr/local/share/man/man1).
        #[arg(long, value_name = "DIR")]
        dir: Option<PathBuf>,
    },
}

/// The exit statuses, shown under `lfd --help` (and in docs/cli.md).
const EXIT_HELP: &str = "Exit status:
  0  success (also: a failed plan under --allow-failed; any moving-scenario run)
  1  usage or input error: fix the command, a file, or the request the server refused
     (INVALID_ARGUMENT, NOT_FOUND, ALREADY_EXISTS, FAILED_PRECONDITION, ...)
  2  server or connection error: no server at --server, or it failed (UNAVAILABLE, INTERNAL, ...)
  3  planned, but the plan failed its own verification; the reason is printed on stderr
     (reproduce, scenario run; --allow-failed exits 0 instead)

Docs: docs/cli.md in the repository.";

#[derive(Subcommand, Debug)]
enum SkillCmd {
    /// Create an empty skill.
    Create {
        /// Skill id: 1-63 characters of [a-z0-9-_.].
        name: String,
        /// Task-space dimension (2 = table plane, 3 = space).
        #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(i32).range(2..=3))]
        dimension: i32,
        /// Free-text description.
        #[arg(long, default_value = "")]
        description: String,
        /// Bind the skill to a robot: the built-in model `sawyer` (for
        /// joint-space demonstrations and whole-arm reproductions).
        #[arg(long, value_name = "MODEL")]
        robot: Option<String>,
        /// With --robot: a URDF file overriding the built-in model.
        #[arg(long, requires = "robot")]
        urdf: Option<PathBuf>,
        /// With --robot: the tool link (default right_hand).
        #[arg(long, requires = "robot")]
        tip_frame: Option<String>,
        /// With --robot, 2-D skills: where the task plane lies in the robot's
        /// base frame, origin x,y,z (metres) and yaw about the base z (radians).
        #[arg(long, requires = "robot", value_parser = parse_table, allow_hyphen_values = true, value_name = "X,Y,Z,YAW")]
        table: Option<[f64; 4]>,
    },
    /// List skills.
    List,
    /// Show one skill (with its model and training report).
    Get {
        /// Skill id.
        name: String,
    },
    /// Delete a skill and all its revisions.
    Delete {
        /// Skill id.
        name: String,
    },
}

#[derive(Subcommand, Debug)]
enum DemoCmd {
    /// Upload CSV demonstrations (t,x,y | t,x,y,z | t,right_j0..right_j6), one file per demonstration.
    Upload {
        /// Skill id.
        name: String,
        /// CSV files.
        #[arg(required = true)]
        files: Vec<PathBuf>,
    },
    /// List the demonstrations: samples, duration, path length, DTW distance
    /// to the time-aligned mean and the outlier flag (--json: an array).
    List {
        /// Skill id (or `skill@alias`).
        name: String,
    },
    /// Remove demonstrations by id (a new revision; the skill must be trained again).
    Rm {
        /// Skill id.
        name: String,
        /// Ids of the demonstrations to remove.
        #[arg(required = true, value_name = "ID")]
        ids: Vec<String>,
    },
}

#[derive(ValueEnum, Clone, Copy, Debug)]
enum CriterionArg {
    Bic,
    Aic,
}

#[derive(Args, Debug)]
struct TrainArgs {
    /// Skill id.
    name: String,
    /// Fixed number of components K.
    #[arg(long, conflicts_with_all = ["criterion", "max_components"])]
    components: Option<i32>,
    /// Choose K by this criterion (default bic).
    #[arg(long, value_enum)]
    criterion: Option<CriterionArg>,
    /// Largest K tried by the criterion (default 10).
    #[arg(long)]
    max_components: Option<i32>,
    /// Seed of every random choice.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Continue EM from the skill's newest model (its K) on the current demonstrations.
    #[arg(long, conflicts_with_all = ["components", "criterion", "max_components"])]
    warm_start: bool,
    /// Train on the demonstrations that are not outliers (as `lfd demo list` flags them).
    #[arg(long)]
    exclude_outliers: bool,
}

/// Avoidance method.
#[derive(ValueEnum, Clone, Copy, Debug, Default)]
pub enum MethodArg {
    /// Component adjustment + modified APF (default).
    #[default]
    Adaptive,
    /// The paper's Eq. 27 literally.
    PaperEq27,
    /// Classic Khatib APF.
    ClassicApf,
    /// Plain GMR mean.
    None,
}

impl MethodArg {
    /// Proto enum.
    pub fn pb(self) -> pb::PlanningMethod {
        match self {
            MethodArg::Adaptive => pb::PlanningMethod::Adaptive,
            MethodArg::PaperEq27 => pb::PlanningMethod::PaperEq27,
            MethodArg::ClassicApf => pb::PlanningMethod::ClassicApf,
            MethodArg::None => pb::PlanningMethod::None,
        }
    }
}

fn parse_table(s: &str) -> std::result::Result<[f64; 4], String> {
    let v: std::result::Result<Vec<f64>, _> =
        s.split(',').map(|p| p.trim().parse::<f64>()).collect();
    match v {
        Ok(v) if v.len() == 4 && v.iter().all(|x| x.is_finite()) => Ok([v[0], v[1], v[2], v[3]]),
        _ => Err(format!(
            "'{s}' is not a table frame; write x,y,z,yaw (metres, radians)"
        )),
    }
}

fn parse_point(s: &str) -> std::result::Result<Vec<f64>, String> {
    let v: std::result::Result<Vec<f64>, _> =
        s.split(',').map(|p| p.trim().parse::<f64>()).collect();
    match v {
        Ok(v) if (2..=3).contains(&v.len()) && v.iter().all(|x| x.is_finite()) => Ok(v),
        _ => Err(format!(
            "'{s}' is not a point; write x,y or x,y,z in metres"
        )),
    }
}

#[derive(Args, Debug)]
struct ReproduceArgs {
    /// Skill id (or `skill@alias`).
    name: String,
    /// Start x,y or x,y,z (default: mean start of the demonstrations).
    #[arg(long, value_parser = parse_point, allow_hyphen_values = true)]
    start: Option<Vec<f64>>,
    /// Goal x,y or x,y,z (default: mean goal of the demonstrations).
    #[arg(long, value_parser = parse_point, allow_hyphen_values = true)]
    goal: Option<Vec<f64>>,
    /// JSON file `{"obstacles": [...]}` in the scenario format.
    #[arg(long)]
    obstacles: Option<PathBuf>,
    /// Number of waypoints (start and goal included).
    #[arg(long, default_value_t = 200)]
    steps: i32,
    /// Tool radius, metres; 0 is a point tool [default: 0.004, the server's]
    #[arg(long, value_name = "R")]
    tool_radius: Option<f64>,
    /// Clearance asked for beyond touching, metres; 0 allows touching [default: 0.001, the server's]
    #[arg(long, value_name = "M")]
    margin: Option<f64>,
    /// Avoidance method.
    #[arg(long, value_enum, default_value_t = MethodArg::Adaptive)]
    method: MethodArg,
    /// Confidence scale of the component ellipses, standard deviations.
    #[arg(long, default_value_t = 2.0)]
    confidence: f64,
    /// Exit 0 even when the plan fails its verification (the result and the reason are printed either way).
    #[arg(long)]
    allow_failed: bool,
    /// Also plan the robot's joints keeping every link clear of the obstacles
    /// (skills bound to a robot); prints the joint trajectory and per-link clearances.
    #[arg(long)]
    whole_arm: bool,
}

#[derive(Subcommand, Debug)]
enum ScenarioCmd {
    /// Create a fresh skill from the scenario, train, reproduce, print the result.
    /// With --server every step goes through the RPCs; without it, in-process on a temporary store.
    Run {
        /// Scenario file.
        file: PathBuf,
        /// Also draw the result to this .svg/.png file.
        #[arg(long)]
        plot: Option<PathBuf>,
        /// Avoidance method.
        #[arg(long, value_enum, default_value_t = MethodArg::Adaptive)]
        method: MethodArg,
        /// With --server: keep the created skill instead of deleting it afterwards.
        #[arg(long)]
        keep: bool,
        /// Exit 0 even when a static scenario's plan fails its verification (moving scenarios always exit 0).
        #[arg(long)]
        allow_failed: bool,
    },
}

#[derive(Args, Debug)]
struct EvalArgs {
    /// Directory of scenario files (*.json).
    dir: PathBuf,
}

#[derive(Args, Debug)]
struct PlotArgs {
    /// Skill id on the server (draws model, reference and reproduction; the server keeps no raw samples).
    #[arg(required_unless_present = "scenario", conflicts_with = "scenario")]
    name: Option<String>,
    /// Scenario file: trains and reproduces in-process and draws everything, demonstrations included.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// With NAME: obstacles file for the reproduction.
    #[arg(long)]
    obstacles: Option<PathBuf>,
    /// Output file, .svg or .png.
    #[arg(long)]
    out: PathBuf,
    /// Ellipse confidence scale, standard deviations.
    #[arg(long, default_value_t = 2.0)]
    confidence: f64,
    /// Avoidance method.
    #[arg(long, value_enum, default_value_t = MethodArg::Adaptive)]
    method: MethodArg,
}

/// Writes a line to stdout; when the reader has gone (`lfd … | head`) the
/// process ends quietly with status 0, as Unix tools do, instead of a panic.
macro_rules! out {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        if let Err(e) = writeln!(std::io::stdout().lock(), $($arg)*) {
            stdout_failed(&e);
        }
    }};
}

/// Writes already formatted text (tables that end in a newline) to stdout,
/// with the same handling of a reader that has gone as [`out!`].
fn out_text(text: &str) {
    use std::io::Write as _;
    if let Err(e) = std::io::stdout().lock().write_all(text.as_bytes()) {
        stdout_failed(&e);
    }
}

fn stdout_failed(e: &std::io::Error) -> ! {
    if e.kind() == std::io::ErrorKind::BrokenPipe {
        std::process::exit(Exit::Success.code());
    }
    eprintln!("error: cannot write to stdout: {e}");
    std::process::exit(Exit::Input.code());
}

fn print_json(v: &serde_json::Value) {
    out!("{}", serde_json::to_string_pretty(v).expect("serialisable"));
}

/// Formats an error for stderr: gRPC statuses as `<code>: <message>`.
fn describe(e: &anyhow::Error) -> String {
    for cause in e.chain() {
        if let Some(s) = cause.downcast_ref::<tonic::Status>() {
            let code = format!("{:?}", s.code());
            let code = snake_upper(&code);
            let ctx = if e.to_string() != s.to_string() && !e.to_string().starts_with("status:") {
                format!(" ({e})")
            } else {
                String::new()
            };
            return format!("{code}: {}{ctx}", s.message());
        }
    }
    format!("{e:#}")
}

fn snake_upper(camel: &str) -> String {
    let mut out = String::new();
    for (i, c) in camel.chars().enumerate() {
        if c.is_uppercase() && i > 0 {
            out.push('_');
        }
        out.push(c.to_ascii_uppercase());
    }
    out
}

fn main() {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        // --help and --version print and exit 0; usage errors exit 1, not
        // clap's 2 (which here means a server or connection error).
        Err(e) => {
            let _ = e.print();
            std::process::exit(if e.use_stderr() {
                Exit::Input.code()
            } else {
                Exit::Success.code()
            });
        }
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .expect("tokio runtime");
    let code = match rt.block_on(run(cli)) {
        Ok(exit) => exit.code(),
        Err(e) => {
            eprintln!("error: {}", describe(&e));
            exit::of_error(&e).code()
        }
    };
    std::process::exit(code);
}

async fn run(cli: Cli) -> Result<Exit> {
    let mut exit = Exit::Success;
    let ui = Ui::new(cli.json);
    let server = cli.server.clone();
    let url = || server.clone().unwrap_or_else(|| DEFAULT_SERVER.to_string());
    match cli.cmd {
        Cmd::Skill(c) => {
            let mut client = rpc::connect(&url()).await?;
            match c {
                SkillCmd::Create {
                    name,
                    dimension,
                    description,
                    robot,
                    urdf,
                    tip_frame,
                    table,
                } => {
                    let s = match robot {
                        None => rpc::create(&mut client, &name, dimension, &description).await?,
                        Some(model) => {
                            let urdf = match &urdf {
                                Some(p) => std::fs::read_to_string(p)
                                    .with_context(|| format!("{}: cannot read", p.display()))?,
                                None => String::new(),
                            };
                            let binding = pb::RobotBinding {
                                model,
                                urdf,
                                tip_frame: tip_frame.unwrap_or_default(),
                                table: table.map(|t| pb::TableFrame {
                                    origin: t[..3].to_vec(),
                                    yaw: t[3],
                                }),
                            };
                            rpc::create_bound(&mut client, &name, dimension, &description, binding)
                                .await?
                        }
                    };
                    if cli.json {
                        print_json(&skill_json(&s));
                    } else {
                        out!(
                            "created {} (dimension {}, revision {})",
                            s.name,
                            s.dimension,
                            s.revision
                        );
                    }
                }
                SkillCmd::List => {
                    let skills = rpc::list(&mut client).await?;
                    if cli.json {
                        print_json(
                            &json!({"skills": skills.iter().map(skill_json).collect::<Vec<_>>()}),
                        );
                    } else {
                        out!(
                            "{:<40} {:>3} {:>9} {:>10}",
                            "NAME",
                            "DIM",
                            "REVISION",
                            "STATE"
                        );
                        for s in &skills {
                            out!(
                                "{:<40} {:>3} {:>9} {:>10}",
                                short_name(&s.name),
                                s.dimension,
                                s.revision,
                                skill_json(s)["state"].as_str().unwrap_or(""),
                            );
                        }
                    }
                }
                SkillCmd::Get { name } => {
                    let s = rpc::get(&mut client, &name).await?;
                    if cli.json {
                        print_json(&skill_json(&s));
                    } else {
                        let j = skill_json(&s);
                        out!(
                            "{}  dimension {}  revision {}  etag {}  state {}",
                            s.name,
                            s.dimension,
                            s.revision,
                            s.etag,
                            j["state"].as_str().unwrap_or("")
                        );
                        if !s.description.is_empty() {
                            out!("  {}", s.description);
                        }
                        for d in &s.demonstrations {
                            out!(
                                "  demo {:<24} {:>6} samples {:>8.3} s",
                                d.id,
                                d.samples,
                                d.duration
                            );
                        }
                        if let Some(r) = &s.training_report {
                            out_text(&rpc::report_table(r));
                        }
                    }
                }
                SkillCmd::Delete { name } => {
                    rpc::delete(&mut client, &name).await?;
                    if cli.json {
                        print_json(&json!({"deleted": convert::resource_name(&name)}));
                    } else {
                        out!("deleted {}", convert::resource_name(&name));
                    }
                }
            }
        }
        Cmd::Demo(DemoCmd::Upload { name, files }) => {
            let demos = files
                .iter()
                .map(|f| lfd_demo_csv::read(f))
                .collect::<Result<Vec<_>>>()?;
            let mut client = rpc::connect(&url()).await?;
            let r = rpc::upload(&mut client, &ui, &name, &demos).await?;
            if cli.json {
                print_json(&json!({
                    "skill": r.skill.as_ref().map(skill_json),
                    "demonstrations_received": r.demonstrations_received,
                    "samples_received": r.samples_received,
                }));
            }
        }
        Cmd::Demo(DemoCmd::List { name }) => {
            let mut client = rpc::connect(&url()).await?;
            let r = rpc::list_demonstrations(&mut client, &name).await?;
            if cli.json {
                print_json(&convert::demonstrations_json(&r));
            } else {
                out_text(&convert::demonstrations_table(&r));
                let n = r.demonstrations.iter().filter(|d| d.outlier).count();
                out!(
                    "{} revision {}: {} demonstration(s), {n} outlier(s) (score > {})",
                    r.name,
                    r.revision,
                    r.demonstrations.len(),
                    r.outlier_threshold
                );
            }
        }
        Cmd::Demo(DemoCmd::Rm { name, ids }) => {
            let mut client = rpc::connect(&url()).await?;
            let r = rpc::delete_demonstrations(&mut client, &name, &ids).await?;
            let s = r.skill.as_ref().ok_or_else(|| {
                anyhow::Error::from(exit::ServerFault("server returned no skill".into()))
            })?;
            if cli.json {
                print_json(&json!({"skill": skill_json(s), "deleted_ids": r.deleted_ids}));
            } else {
                out!(
                    "removed {} from {} (revision {}, {} demonstration(s) left; train it again)",
                    r.deleted_ids.join(", "),
                    s.name,
                    s.revision,
                    s.demonstrations.len()
                );
            }
        }
        Cmd::Train(a) => {
            let k = match (a.components, a.criterion, a.max_components) {
                (Some(k), _, _) => rpc::KChoice::Fixed(k),
                (None, None, None) => rpc::KChoice::Default,
                (None, c, m) => rpc::KChoice::Select {
                    criterion: match c {
                        Some(CriterionArg::Aic) => pb::Criterion::Aic,
                        _ => pb::Criterion::Bic,
                    },
                    max: m.unwrap_or(0),
                },
            };
            let mut client = rpc::connect(&url()).await?;
            let flags = rpc::TrainFlags {
                warm_start: a.warm_start,
                exclude_outliers: a.exclude_outliers,
            };
            let s = rpc::train_with(&mut client, &ui, &a.name, &k, a.seed, flags).await?;
            if cli.json {
                print_json(&skill_json(&s));
            } else {
                out!("trained {} (revision {})", s.name, s.revision);
                if let Some(r) = &s.training_report {
                    out_text(&rpc::report_table(r));
                }
            }
        }
        Cmd::Reproduce(a) => {
            let (obstacles, heights) = match &a.obstacles {
                Some(p) => scen::load_obstacles_with_heights(p)?,
                None => (vec![], vec![]),
            };
            let mut client = rpc::connect(&url()).await?;
            let req = pb::ReproduceRequest {
                name: convert::resource_name(&a.name),
                revision: 0,
                start: a.start.unwrap_or_default(),
                goal: a.goal.unwrap_or_default(),
                obstacles: obstacles
                    .iter()
                    .zip(heights.iter().chain(std::iter::repeat(&None)))
                    .map(|(o, h)| pb::Obstacle {
                        height: *h,
                        ..convert::obstacle_to_pb(o)
                    })
                    .collect(),
                tool_radius: a.tool_radius,
                margin: a.margin,
                steps: a.steps,
                method: a.method.pb() as i32,
                confidence: a.confidence,
                whole_arm: a.whole_arm,
            };
            let r = client.reproduce(req).await?.into_inner();
            let (repro, (train_s, repro_s)) = response_to_domain(&r);
            if cli.json {
                let mut doc = reproduction_json(&repro, train_s, repro_s);
                convert::add_whole_arm_json(&mut doc, &r);
                print_json(&doc);
            } else {
                print_summary(&repro, repro_s);
                print_arm_summary(&r);
            }
            let v = &repro.verification;
            exit = exit::of_verification(v.success, v.reason.as_deref(), a.allow_failed);
        }
        Cmd::Scenario(ScenarioCmd::Run {
            file,
            plot,
            method,
            keep,
            allow_failed,
        }) => {
            let sc = scen::load(&file)?;
            let run = match &server {
                Some(u) => {
                    let mut client = rpc::connect(u).await?;
                    scen::run_via_rpc(&mut client, &ui, &sc, method, !keep, Pace::Asap).await?
                }
                None => {
                    let srv = inproc::InProcServer::start().await?;
                    let mut client = rpc::connect(&srv.url).await?;
                    let out =
                        scen::run_via_rpc(&mut client, &ui, &sc, method, false, Pace::Asap).await;
                    srv.shutdown().await;
                    out?
                }
            };
            let repro = &run.repro;
            if let Some(p) = &plot {
                plot::write(p, &plot::Figure::of_run(&sc, &run, 2.0))?;
                ui.line(format!("wrote {}", p.display()));
            }
            if cli.json {
                let mut doc = reproduction_json(repro, run.timing.0, run.timing.1);
                if let Some(cl) = &run.closed_loop {
                    moving::add_json(&mut doc, cl);
                }
                print_json(&doc);
            } else {
                print_summary(repro, run.timing.1);
                if let Some(cl) = &run.closed_loop {
                    out!("{}", moving::summary(cl, &repro.verification));
                }
            }
            // A moving scenario exits 0 whatever happened (its figures tell);
            // a static plan that failed its verification exits 3.
            if !sc.is_moving() {
                let v = &repro.verification;
                exit = exit::of_verification(v.success, v.reason.as_deref(), allow_failed);
            }
        }
        Cmd::Bench(a) if a.store_scale.is_some() => {
            let v = store_bench::run(&a, a.store_scale.unwrap_or(1), &ui).await?;
            if cli.json {
                print_json(&v);
            } else {
                out!("{}", store_bench::table(&v));
            }
        }
        Cmd::Bench(a) => {
            let v = bench::run(&a, &ui).await?;
            if cli.json {
                print_json(&v);
            } else {
                out!("{}", bench::table(&v));
            }
        }
        Cmd::Eval(a) => {
            let v = scen::eval_dir(&a.dir)?;
            if cli.json {
                print_json(&v.0);
            } else {
                out!("{}", v.1);
            }
        }
        Cmd::Plot(a) => {
            let fig = if let Some(f) = &a.scenario {
                let sc = scen::load(f)?;
                let srv = inproc::InProcServer::start().await?;
                let mut client = rpc::connect(&srv.url).await?;
                let out =
                    scen::run_via_rpc(&mut client, &ui, &sc, a.method, false, Pace::Asap).await;
                srv.shutdown().await;
                plot::Figure::of_run(&sc, &out?, a.confidence)
            } else {
                let name = a
                    .name
                    .clone()
                    .context("give a skill NAME or --scenario FILE")?;
                let mut client = rpc::connect(&url()).await?;
                let skill = rpc::get(&mut client, &name).await?;
                let Some(model) = skill.model.clone() else {
                    bail!(
                        "skill {} is not trained; run `lfd train {}` first",
                        skill.name,
                        short_name(&skill.name)
                    );
                };
                let obstacles = match &a.obstacles {
                    Some(p) => scen::load_obstacles(p)?,
                    None => vec![],
                };
                let r = client
                    .reproduce(pb::ReproduceRequest {
                        name: skill.name.clone(),
                        obstacles: obstacles.iter().map(convert::obstacle_to_pb).collect(),
                        method: a.method.pb() as i32,
                        confidence: a.confidence,
                        ..Default::default()
                    })
                    .await?
                    .into_inner();
                let (repro, _) = response_to_domain(&r);
                let mut fig =
                    plot::Figure::from_parts(None, Some(&model), Some(&repro), a.confidence);
                fig.set_obstacles(&obstacles);
                fig.title = short_name(&skill.name).to_string();
                fig
            };
            plot::write(&a.out, &fig)?;
            if cli.json {
                print_json(&json!({"out": a.out.display().to_string()}));
            } else {
                out!("wrote {}", a.out.display());
            }
        }
        Cmd::Completions { shell } => {
            shell::completions(&mut Cli::command(), shell, &mut std::io::stdout())?;
        }
        Cmd::Man { dir } => {
            let files = shell::man(Cli::command(), dir.as_deref(), &mut std::io::stdout())?;
            if cli.json {
                print_json(&json!({"written": files}));
            } else if let Some(d) = &dir {
                out!("wrote {} man pages to {}", files.len(), d.display());
            }
        }
    }
    Ok(exit)
}

fn print_summary(r: &lfd_plan::Reproduction, reproduce_s: f64) {
    let v = &r.verification;
    out!(
        "{}: {} waypoints; min clearance {}; goal error {:.4} mm; deviation max {:.3} mm, rms {:.3} mm; adjusted components {:?}; planned in {:.2} ms",
        if v.success { "success" } else { "FAILED" },
        r.trajectory.len(),
        if v.min_clearance.is_finite() {
            format!("{:.3} mm", v.min_clearance * 1e3)
        } else {
            "n/a (no obstacles)".into()
        },
        v.goal_error * 1e3,
        v.max_deviation * 1e3,
        v.rms_deviation * 1e3,
        v.adjusted_components,
        reproduce_s * 1e3,
    );
    for c in &v.clearances {
        out!(
            "  clearance to {:<12} {:.3} mm",
            c.obstacle_id,
            c.clearance * 1e3
        );
    }
    if let Some(reason) = &v.reason {
        out!("  reason: {reason}");
    }
}

fn print_arm_summary(r: &pb::ReproduceResponse) {
    let Some(jt) = &r.joint_trajectory else {
        return;
    };
    let v = r.verification.clone().unwrap_or_default();
    out!(
        "  whole arm: {} joint points ({}); closest link {}; tool tilt at most {:.3} deg",
        jt.points.len(),
        jt.joint_names.join(", "),
        match v.arm_min_clearance {
            Some(c) if c.is_finite() => format!(
                "{} at {:.3} mm from {}",
                v.worst_link,
                c * 1e3,
                v.worst_obstacle
            ),
            _ => "n/a (no obstacles)".into(),
        },
        jt.max_tool_tilt.to_degrees(),
    );
    let demonstrated = r.reference.last().map(|w| w.t).unwrap_or(0.0);
    if jt.executed_duration > 0.0 && demonstrated > 0.0 {
        out!(
            "  on the robot (default joint limits, rest to rest): {:.2} s, {:.2}x the demonstrated {:.2} s",
            jt.executed_duration,
            jt.executed_duration / demonstrated,
            demonstrated
        );
    }
    if !jt.bent_for_link.is_empty() {
        out!(
            "  tool path bent away from {}: the arm's null space alone could not keep {} clear",
            jt.bent_for_obstacle,
            jt.bent_for_link
        );
    }
    for c in v.clearances.iter().filter(|c| !c.link.is_empty()) {
        out!(
            "  link {:<14} to {:<12} {:.3} mm",
            c.link,
            c.obstacle_id,
            c.clearance * 1e3
        );
    }
}
