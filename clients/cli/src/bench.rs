//! `lfd bench --scenario FILE --json`: the benchmark figures of docs/results.md,
//! measured in one process.
//!
//! - `fit`: the fixed EM workload (X = `[t/T, x, y(, z)]` per demonstration
//!   sample, no alignment, K = `train.components` or 6, full covariances,
//!   ridge 1e-6, k-means++ seeding, tolerance 1e-3 on the mean
//!   log-likelihood gain, at most 100 iterations), median wall time.
//!   Also the EM cost per iteration and per sample-component (from the
//!   iteration callbacks, so the k-means++ start is excluded).
//! - `sweep` (with `--sweep`): the BIC sweep K = 1..10 over the fit workload's
//!   rows (textbook BIC on the rows, n_eff = n), total wall time.
//! - `gmr`: conditional mean and covariance (Eq. 5-7) at `steps` phases, as
//!   nalgebra results (`regress_phase`) and into flat buffers
//!   (`regress_phase_into`).
//! - `reproduce`: the whole planner (`lfd_plan::reproduce`: GMR, adjustment,
//!   APF, verification), no RPC.
//! - `rpc`: `Reproduce` over loopback gRPC against an in-process server on
//!   127.0.0.1:0; several concurrent clients (one HTTP/2 connection each)
//!   for a fixed duration; latency percentiles and total throughput. The
//!   extra `empty_rpc` figure is the floor: `grpc.health.v1.Health/Check`
//!   latency on one connection.
use crate::inproc::InProcServer;
use crate::moving::Pace;
use crate::ui::Ui;
use crate::{MethodArg, rpc, scen};
use anyhow::{Context, Result};
use clap::Args;
use lfd_learn::GmmParams;
use serde_json::{Value, json};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Options of `lfd bench`.
#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Scenario file (default: the `--moving` one).
    #[arg(long, required_unless_present_any = ["moving", "store_scale"])]
    pub scenario: Option<PathBuf>,
    /// Also run a moving scenario's closed loop (scene updates every 10 ms
    /// of wall time over the `Track` stream of an in-process server, then
    /// once more with each update sent as soon as the last is answered) and
    /// report the replan latency.
    #[arg(long, value_name = "FILE")]
    pub moving: Option<PathBuf>,
    /// Repeats of the fit, GMR and reproduce measurements.
    #[arg(long, default_value_t = 11)]
    pub repeats: usize,
    /// Concurrent RPC clients (one connection each).
    #[arg(long, default_value_t = 8)]
    pub clients: usize,
    /// Seconds of RPC load.
    #[arg(long, default_value_t = 3.0)]
    pub rpc_seconds: f64,
    /// Skip the RPC measurement.
    #[arg(long)]
    pub no_rpc: bool,
    /// Also time the BIC sweep K = 1..10 over the fit workload's rows.
    #[arg(long)]
    pub sweep: bool,
    /// Instead of the other figures: fill a store with N skills (each with
    /// --store-revisions revisions of 3 demonstrations × 1000 samples) and
    /// time ListSkills, GetSkill and Reproduce over gRPC on it, with the
    /// store's size on disk.
    #[arg(long, value_name = "N")]
    pub store_scale: Option<usize>,
    /// With --store-scale: the store to fill, an empty PostgreSQL database
    /// (`postgres://…`) or a new embedded store file; default a temporary
    /// embedded store.
    #[arg(long, value_name = "URL", requires = "store_scale")]
    pub store: Option<String>,
    /// With --store-scale: revisions per skill.
    #[arg(long, default_value_t = 10, requires = "store_scale")]
    pub store_revisions: usize,
}

/// Median of durations, seconds.
pub fn median(v: &mut [f64]) -> f64 {
    percentile(v, 0.5)
}

/// Nearest-rank percentile of `v` (sorted in place), `q` in [0, 1].
pub fn percentile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let rank = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len());
    v[rank - 1]
}

/// The fit workload's data matrix: one row `[t/T, x, y(, z)]` per sample.
pub fn fit_rows(sc: &crate::scen::Scenario) -> Vec<Vec<f64>> {
    let mut rows = Vec::new();
    for (_, demo) in &sc.demonstrations {
        let t0 = demo[0][0];
        let dur = demo[demo.len() - 1][0] - t0;
        for s in demo {
            let mut r = vec![(s[0] - t0) / dur];
            r.extend_from_slice(&s[1..]);
            rows.push(r);
        }
    }
    rows
}

fn bench_k(sc: &crate::scen::Scenario) -> usize {
    match &sc.train {
        scen::TrainSpec::Components(k) => *k,
        _ => 6,
    }
}

/// Runs every measurement and returns the JSON document.
pub async fn run(a: &BenchArgs, ui: &Ui) -> Result<Value> {
    let file = a
        .scenario
        .as_ref()
        .or(a.moving.as_ref())
        .context("give --scenario FILE or --moving FILE")?;
    let sc = scen::load(file)?;
    let moving = match &a.moving {
        Some(m) => {
            let msc = scen::load(m)?;
            anyhow::ensure!(
                msc.is_moving(),
                "{}: no obstacle has a `motion`; --moving needs a moving scenario",
                m.display()
            );
            Some(msc)
        }
        None => None,
    };
    let repeats = a.repeats.max(1);

    // fit
    let rows = fit_rows(&sc);
    let k = bench_k(&sc);
    let params = GmmParams {
        n_components: k,
        max_iter: 100,
        tolerance: 1e-3,
        reg_covar: 1e-6,
        n_init: 1,
        seed: 0,
    };
    ui.line(format!(
        "bench: fit K={k} on {} samples x {} repeats",
        rows.len(),
        repeats
    ));
    let mut times = Vec::new();
    let mut iter_times = Vec::new();
    let mut last = None;
    for _ in 0..repeats {
        let mut stamps = Vec::with_capacity(params.max_iter);
        let t0 = Instant::now();
        let r = params
            .fit(&rows, &mut |_, _| stamps.push(Instant::now()))
            .context("fit workload failed")?;
        times.push(t0.elapsed().as_secs_f64());
        if stamps.len() >= 2 {
            let span = (stamps[stamps.len() - 1] - stamps[0]).as_secs_f64();
            iter_times.push(span / (stamps.len() - 1) as f64);
        }
        last = Some(r.1);
    }
    let fit_report = last.expect("at least one repeat");
    let em_iter_s = median(&mut iter_times);
    let fit = json!({
        "median_s": median(&mut times),
        "iterations": fit_report.iterations,
        "mean_log_likelihood": fit_report.mean_log_likelihood,
        "samples": fit_report.samples,
        "components": k,
        "em_iteration_s": em_iter_s,
        "em_ns_per_sample_component": em_iter_s * 1e9 / (fit_report.samples * k) as f64,
    });
    let sweep = if a.sweep {
        ui.line(format!(
            "bench: BIC sweep K=1..10 on {} samples x {} repeats",
            rows.len(),
            repeats
        ));
        Some(bench_sweep(&rows, &params, repeats)?)
    } else {
        None
    };

    // gmr, on the skill trained as the scenario says
    let demos = sc.demonstrations()?;
    let model = lfd_learn::train(&demos, &sc.train_config(), &mut |_| {})
        .context("training the scenario's skill failed")?;
    let steps = sc.steps.max(2);
    let phases: Vec<f64> = (0..steps).map(|i| i as f64 / (steps - 1) as f64).collect();
    let mut times = Vec::new();
    let mut flat_times = Vec::new();
    let (mut means, mut covs) = (Vec::new(), Vec::new());
    for _ in 0..repeats.max(5) {
        let t0 = Instant::now();
        let c = model.gmm.regress_phase(&phases);
        times.push(t0.elapsed().as_secs_f64());
        std::hint::black_box(c);
        let t0 = Instant::now();
        model.gmm.regress_phase_into(&phases, &mut means, &mut covs);
        flat_times.push(t0.elapsed().as_secs_f64());
        std::hint::black_box((&means, &covs));
    }
    let gmr = json!({
        "median_s": median(&mut times),
        "flat_median_s": median(&mut flat_times),
        "points": steps,
        "components": model.gmm.n_components(),
    });

    // reproduce, no RPC
    let rp = sc.reproduce_params(lfd_plan::Method::Adaptive);
    let mut times = Vec::new();
    for _ in 0..repeats {
        let t0 = Instant::now();
        let r = lfd_plan::reproduce(&model, &rp).context("reproduce failed")?;
        times.push(t0.elapsed().as_secs_f64());
        std::hint::black_box(r);
    }
    let reproduce = json!({"median_s": median(&mut times), "obstacles": sc.obstacles.len()});

    let mut out = json!({"fit": fit, "gmr": gmr, "reproduce": reproduce});
    if let Some(sw) = sweep {
        out["sweep"] = sw;
    }
    if !a.no_rpc {
        let (rpc, empty) = bench_rpc(&sc, a, ui).await?;
        out["rpc"] = rpc;
        out["empty_rpc"] = empty;
    }
    if let Some(msc) = &moving {
        let mut m = bench_moving(msc, ui, Pace::RealTime).await?;
        let asap = bench_moving(msc, ui, Pace::Asap).await?;
        m["back_to_back"] = json!({
            "p50_s": asap["p50_s"],
            "p99_s": asap["p99_s"],
            "server_p50_s": asap["server_p50_s"],
            "server_p99_s": asap["server_p99_s"],
            "updates": asap["updates"],
            "loop_s": asap["loop_s"],
        });
        out["moving"] = m;
    }
    out["scenario"] = json!(sc.name);
    Ok(out)
}

/// The closed loop of a moving scenario against an in-process server: the
/// round-trip latency of every scene update (update sent → new plan in),
/// with the updates sent at `pace`.
async fn bench_moving(sc: &crate::scen::Scenario, ui: &Ui, pace: Pace) -> Result<Value> {
    let how = match pace {
        Pace::RealTime => "updates every 10 ms of wall time",
        Pace::Asap => "each update as soon as the last is answered",
    };
    ui.line(format!("bench: closed loop of {}, {how}", sc.name));
    let srv = InProcServer::start().await?;
    let run = async {
        let mut client = rpc::connect(&srv.url).await?;
        let quiet = Ui {
            json: true,
            tty: false,
        };
        scen::run_via_rpc(&mut client, &quiet, sc, MethodArg::Adaptive, true, pace).await
    }
    .await;
    srv.shutdown().await;
    let run = run?;
    let cl = run
        .closed_loop
        .context("the moving scenario ran without a closed loop")?;
    use crate::moving::percentile as pct;
    let v = &run.repro.verification;
    Ok(json!({
        "p50_s": pct(&cl.latencies, 0.5),
        "p99_s": pct(&cl.latencies, 0.99),
        "updates": cl.latencies.len(),
        "loop_s": cl.loop_s,
        "server_p50_s": pct(&cl.server_latencies, 0.5),
        "server_p99_s": pct(&cl.server_latencies, 0.99),
        "arrived": cl.arrived,
        "stopped": cl.stopped,
        "executed_s": cl.executed.last().map(|e| e.0).unwrap_or(0.0),
        "min_clearance": v.min_clearance,
        "success": v.success,
        "scenario": sc.name,
    }))
}

/// The BIC sweep K = 1..10 over `rows` (each K fitted as the fit workload
/// with that K; K beyond the distinct rows ends the sweep), repeated;
/// median total time, the table of the last repeat and the K chosen.
fn bench_sweep(rows: &[Vec<f64>], base: &GmmParams, repeats: usize) -> Result<Value> {
    let dim = rows.first().map_or(0, Vec::len);
    let mut times = Vec::new();
    let mut table = Vec::new();
    for _ in 0..repeats {
        table.clear();
        let t0 = Instant::now();
        for k in 1..=10 {
            let params = GmmParams {
                n_components: k,
                ..base.clone()
            };
            let (_, rep) = match params.fit(rows, &mut |_, _| {}) {
                Ok(r) => r,
                Err(lfd_learn::LearnError::InvalidParameter {
                    name: "components", ..
                }) if k > 1 => break,
                Err(e) => return Err(e).context("sweep fit failed"),
            };
            table.push(lfd_learn::select::score(
                k,
                dim,
                rep.log_likelihood,
                rep.samples,
                rep.samples as f64,
                rep.iterations,
                rep.converged,
            ));
        }
        times.push(t0.elapsed().as_secs_f64());
    }
    let best = lfd_learn::select::choose(&table, lfd_learn::Criterion::Bic);
    Ok(json!({
        "median_s": median(&mut times),
        "best_k": best,
        "samples": rows.len(),
        "table": table.iter().map(|s| json!({
            "components": s.components,
            "log_likelihood": s.log_likelihood,
            "bic": s.bic,
            "iterations": s.iterations,
        })).collect::<Vec<_>>(),
    }))
}

async fn bench_rpc(sc: &crate::scen::Scenario, a: &BenchArgs, ui: &Ui) -> Result<(Value, Value)> {
    let srv = InProcServer::start().await?;
    let result = async {
        let mut client = rpc::connect(&srv.url).await?;
        let quiet = Ui { json: true, tty: false };
        let id = scen::fresh_skill_id(sc);
        let skill = rpc::create(&mut client, &id, sc.dimension as i32, "bench").await?;
        rpc::upload(&mut client, &quiet, &skill.name, &scen::demo_files(sc)).await?;
        rpc::train(&mut client, &quiet, &skill.name, &scen::k_choice(sc), 0).await?;
        let req = scen::reproduce_request(sc, &skill.name, MethodArg::Adaptive);
        // Warm-up (model cache, connection).
        for _ in 0..20 {
            client.reproduce(req.clone()).await?;
        }
        let clients = a.clients.max(1);
        ui.line(format!("bench: rpc Reproduce, {clients} clients for {:.1} s", a.rpc_seconds));
        let deadline = Duration::from_secs_f64(a.rpc_seconds.max(0.1));
        // The load generator runs on its own thread (a single-threaded
        // runtime), so that its CPU time is its own: the server keeps the
        // process's runtime and planning pool.
        let url = srv.url.clone();
        let process0 = cpu_seconds("/proc/self/stat");
        let generator = std::thread::spawn(move || -> Result<Load> {
            let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
            let cpu0 = cpu_seconds("/proc/thread-self/stat");
            let start = Instant::now();
            let lat = rt.block_on(async {
                let mut tasks = Vec::new();
                for _ in 0..clients {
                    let mut c = rpc::connect(&url).await?;
                    let req = req.clone();
                    tasks.push(tokio::spawn(async move {
                        let mut lat = Vec::new();
                        while start.elapsed() < deadline {
                            let t0 = Instant::now();
                            let r = c.reproduce(req.clone()).await?.into_inner();
                            let planning = r.timing.map_or(0.0, |t| t.reproduce_s);
                            lat.push((t0.elapsed().as_secs_f64(), planning));
                        }
                        Ok::<_, tonic::Status>(lat)
                    }));
                }
                let mut lat = Vec::new();
                for t in tasks {
                    lat.extend(t.await??);
                }
                Ok::<_, anyhow::Error>(lat)
            })?;
            let wall = start.elapsed().as_secs_f64();
            let cpu = cpu_seconds("/proc/thread-self/stat")
                .zip(cpu0)
                .map(|(b, a)| b - a);
            Ok((lat, wall, cpu))
        });
        let (samples, wall, generator_cpu) = tokio::task::spawn_blocking(move || generator.join())
            .await?
            .map_err(|_| anyhow::anyhow!("the RPC load generator panicked"))??;
        let process_cpu = cpu_seconds("/proc/self/stat")
            .zip(process0)
            .map(|(b, a)| b - a);
        let n = samples.len();
        let planning: f64 = samples.iter().map(|s| s.1).sum();
        let mut lat: Vec<f64> = samples.iter().map(|s| s.0).collect();
        let rpc = json!({
            "p50_s": percentile(&mut lat, 0.5),
            "p99_s": percentile(&mut lat, 0.99),
            "throughput_per_s": n as f64 / wall,
            "clients": clients,
            "requests": n,
            "obstacles": sc.obstacles.len(),
            "steps": sc.steps,
            "planning_per_request_s": planning / n.max(1) as f64,
            "process_cpu_per_request_s": process_cpu.map(|c| c / n.max(1) as f64),
            "load_generator_cpu_share": generator_cpu.map(|c| c / wall),
            "process_cpu_share": process_cpu.map(|c| c / wall),
        });
        // Empty-RPC floor: health Check, one connection, sequential.
        let ch = rpc::channel(&srv.url).await?;
        let mut h = tonic_health::pb::health_client::HealthClient::new(ch);
        let hreq = tonic_health::pb::HealthCheckRequest { service: String::new() };
        for _ in 0..50 {
            h.check(hreq.clone()).await?;
        }
        let mut hl = Vec::new();
        for _ in 0..2000 {
            let t0 = Instant::now();
            h.check(hreq.clone()).await?;
            hl.push(t0.elapsed().as_secs_f64());
        }
        let empty = json!({"p50_s": percentile(&mut hl, 0.5), "p99_s": percentile(&mut hl, 0.99), "requests": hl.len()});
        Ok::<_, anyhow::Error>((rpc, empty))
    }
    .await;
    srv.shutdown().await;
    result
}

/// What the load generator measured: (round trip, server planning time)
/// per request, the wall time of the load, its own CPU time.
type Load = (Vec<(f64, f64)>, f64, Option<f64>);

/// User + system CPU seconds of a process or thread from its `stat` file
/// under /proc (fields 14 and 15, in the kernel's USER_HZ = 100 ticks);
/// None where there is no /proc.
fn cpu_seconds(stat: &str) -> Option<f64> {
    let text = std::fs::read_to_string(stat).ok()?;
    // the fields after the command name, which is in parentheses; the
    // first of them is field 3
    let rest = text.get(text.rfind(')')? + 1..)?;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

fn fmt_s(v: &Value) -> String {
    match v.as_f64() {
        Some(s) if s < 1e-3 => format!("{:.1} µs", s * 1e6),
        Some(s) if s < 1.0 => format!("{:.3} ms", s * 1e3),
        Some(s) => format!("{s:.3} s"),
        None => "-".into(),
    }
}

/// Human-readable table of the figures.
pub fn table(v: &Value) -> String {
    let mut s = String::new();
    s.push_str("| figure | value |\n|---|---|\n");
    s.push_str(&format!(
        "| fit (K={}, {} samples, {} iterations, mean LL {:.4}) | {} |\n",
        v["fit"]["components"],
        v["fit"]["samples"],
        v["fit"]["iterations"],
        v["fit"]["mean_log_likelihood"].as_f64().unwrap_or(f64::NAN),
        fmt_s(&v["fit"]["median_s"])
    ));
    s.push_str(&format!(
        "| EM iteration ({:.2} ns per sample-component) | {} |\n",
        v["fit"]["em_ns_per_sample_component"]
            .as_f64()
            .unwrap_or(f64::NAN),
        fmt_s(&v["fit"]["em_iteration_s"])
    ));
    if v.get("sweep").is_some() {
        s.push_str(&format!(
            "| BIC sweep K=1..10 ({} samples, BIC chooses K={}) | {} |\n",
            v["sweep"]["samples"],
            v["sweep"]["best_k"],
            fmt_s(&v["sweep"]["median_s"])
        ));
    }
    s.push_str(&format!(
        "| GMR at {} points, K={} (nalgebra results / flat buffers) | {} / {} |\n",
        v["gmr"]["points"],
        v["gmr"]["components"],
        fmt_s(&v["gmr"]["median_s"]),
        fmt_s(&v["gmr"]["flat_median_s"])
    ));
    s.push_str(&format!(
        "| reproduce, {} obstacles, no RPC | {} |\n",
        v["reproduce"]["obstacles"],
        fmt_s(&v["reproduce"]["median_s"])
    ));
    if v.get("rpc").is_some() {
        s.push_str(&format!(
            "| Reproduce RPC p50 ({} clients) | {} |\n",
            v["rpc"]["clients"],
            fmt_s(&v["rpc"]["p50_s"])
        ));
        s.push_str(&format!(
            "| Reproduce RPC p99 | {} |\n",
            fmt_s(&v["rpc"]["p99_s"])
        ));
        s.push_str(&format!(
            "| Reproduce RPC throughput | {:.0} req/s |\n",
            v["rpc"]["throughput_per_s"].as_f64().unwrap_or(0.0)
        ));
        s.push_str(&format!(
            "| Reproduce RPC per request: server planning / process CPU | {} / {} |\n",
            fmt_s(&v["rpc"]["planning_per_request_s"]),
            fmt_s(&v["rpc"]["process_cpu_per_request_s"])
        ));
        let share = |k: &str| {
            v["rpc"][k]
                .as_f64()
                .map_or("-".to_string(), |c| format!("{:.2} cores", c))
        };
        s.push_str(&format!(
            "| Reproduce RPC CPU use: whole process / load generator | {} / {} |\n",
            share("process_cpu_share"),
            share("load_generator_cpu_share")
        ));
        s.push_str(&format!(
            "| empty RPC (health Check) p50 / p99 | {} / {} |\n",
            fmt_s(&v["empty_rpc"]["p50_s"]),
            fmt_s(&v["empty_rpc"]["p99_s"])
        ));
    }
    if v.get("moving").is_some() {
        let m = &v["moving"];
        s.push_str(&format!(
            "| closed loop of {}: {} updates at 100 Hz, replan p50 / p99 (server share) | {} / {} ({} / {}) |\n",
            m["scenario"].as_str().unwrap_or("?"),
            m["updates"],
            fmt_s(&m["p50_s"]),
            fmt_s(&m["p99_s"]),
            fmt_s(&m["server_p50_s"]),
            fmt_s(&m["server_p99_s"]),
        ));
        let b = &m["back_to_back"];
        if b.is_object() {
            s.push_str(&format!(
                "| the same, each update sent when the last is answered: replan p50 / p99 (server share) | {} / {} ({} / {}) |\n",
                fmt_s(&b["p50_s"]),
                fmt_s(&b["p99_s"]),
                fmt_s(&b["server_p50_s"]),
                fmt_s(&b["server_p99_s"]),
            ));
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_percentiles() {
        let mut v: Vec<f64> = (1..=100).map(|i| i as f64).collect();
        assert_eq!(percentile(&mut v, 0.5), 50.0);
        assert_eq!(percentile(&mut v, 0.99), 99.0);
        assert_eq!(percentile(&mut v, 1.0), 100.0);
        let mut one = vec![3.0];
        assert_eq!(median(&mut one), 3.0);
    }
}
