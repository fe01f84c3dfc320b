//! Trains the paper's sweeping skill (examples/paper-sweep) on an lfd-server
//! and reproduces it around its three obstacles, with the `lfd_proto::Client`
//! helper:
//!
//! ```sh
//! cargo run -p lfd-proto --example sweep -- [--server http://127.0.0.1:50051] [--examples examples/paper-sweep]
//! ```
use lfd_proto::client::{Client, obstacle};
use std::path::PathBuf;

#[tokio::main]
async fn main() -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    let mut server =
        std::env::var("LFD_SERVER").unwrap_or_else(|_| "http://127.0.0.1:50051".into());
    let mut examples = PathBuf::from("examples/paper-sweep");
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match (a.as_str(), args.next()) {
            ("--server", Some(v)) => server = v,
            ("--examples", Some(v)) => examples = v.into(),
            _ => return Err("usage: sweep [--server URL] [--examples DIR]".into()),
        }
    }
    let name = format!("rust-sweep-{}", std::process::id());
    let mut c = Client::connect(&server).await?;
    c.create(&name, 2, "the paper's sweeping task (sec. 5), from Rust")
        .await?;
    let files: Vec<PathBuf> = (1..=3)
        .map(|i| examples.join(format!("demo-{i}.csv")))
        .collect();
    let up = c.upload_csv(&name, &files).await?;
    println!(
        "uploaded {} demonstrations, {} samples",
        up.demonstrations_received, up.samples_received
    );
    let skill = c
        .train(&name, Client::fixed_k(6), |p| {
            if !p.message.is_empty() {
                eprintln!("  [{:3.0}%] {}", p.fraction * 100.0, p.message);
            }
        })
        .await?;
    let rep = skill.training_report.unwrap_or_default();
    println!(
        "trained K={}, mean log-likelihood {:.3}",
        rep.components, rep.mean_log_likelihood
    );
    let r = c
        .reproduce(&name, |q| {
            q.obstacles = vec![
                obstacle::sphere("o1", [0.06822, 0.08248], 0.01181),
                obstacle::sphere("o2", [0.03334, 0.06309], 0.00889),
                obstacle::sphere("o3", [0.02049, 0.02900], 0.00781),
            ];
        })
        .await?;
    let v = r.verification.unwrap_or_default();
    println!(
        "{}: {} waypoints; min clearance {:.3} mm; rms deviation {:.3} mm; adjusted components {:?}",
        if v.success { "success" } else { "FAILED" },
        r.trajectory.len(),
        v.min_clearance * 1e3,
        v.rms_deviation * 1e3,
        v.adjusted_components
    );
    if !v.success {
        println!("  reason: {}", v.reason);
    }
    c.delete(&name).await?;
    std::process::exit(if v.success { 0 } else { 3 });
}
