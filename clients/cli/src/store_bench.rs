//! `lfd bench --store-scale N`: the skill store at fleet scale.
//!
//! Fills a store (a temporary embedded file, or the empty PostgreSQL database
//! of `--store`) with N skills × R revisions × 3 demonstrations × 1000
//! samples (2-D), written through the store API as the service writes them:
//! revision 1 uploads the demonstrations, revision 2 adds a model trained on
//! them (K = 6, every skill its own), revisions 3..R set an alias or edit the
//! description. Then it serves the store from an in-process server and times,
//! over gRPC, a walk through every `ListSkills` page of 50, `GetSkill` of
//! random skills, and `Reproduce` around one obstacle on one skill before and
//! after the store is filled. It reports the store's size on disk against the
//! raw size of the demonstrations (8 bytes per number).
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use lfd_learn::{ComponentChoice, Demonstration, TrainConfig};
use lfd_proto::v1 as pb;
use lfd_store::{SkillRecord, SkillStore, StoredDemonstration};
use serde_json::{Value, json};

use crate::bench::{BenchArgs, percentile};
use crate::inproc::InProcServer;
use crate::rpc;
use crate::ui::Ui;

/// Samples per demonstration and demonstrations per skill.
const SAMPLES: usize = 1000;
const DEMOS: usize = 3;

/// The demonstrations of skill `i`: three noisy passes of a sweep over an
/// obstacle-free table, shifted per skill so that no two skills share them.
fn demonstrations(i: usize) -> Result<Vec<StoredDemonstration>> {
    let mut rng = (i as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    let mut noise = move || {
        // xorshift64*: seeded per skill, reproducible.
        rng ^= rng >> 12;
        rng ^= rng << 25;
        rng ^= rng >> 27;
        (rng.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let shift = (i % 1000) as f64 * 1e-5;
    (0..DEMOS)
        .map(|d| {
            let amp = 0.05 + 0.002 * d as f64 + shift;
            let rows: Vec<Vec<f64>> = (0..SAMPLES)
                .map(|k| {
                    let s = k as f64 / (SAMPLES - 1) as f64;
                    vec![
                        3.0 * s,
                        0.2 * s + 1e-4 * noise(),
                        amp * (std::f64::consts::PI * s).sin() + 1e-4 * noise(),
                    ]
                })
                .collect();
            Ok(StoredDemonstration {
                demo: Demonstration::from_rows(format!("demo-{d}"), &rows)?,
                joint_space: false,
            })
        })
        .collect()
}

fn skill_id(i: usize) -> String {
    format!("skill-{i:06}")
}

/// Writes the R revisions of skill `i`.
async fn fill_one(store: &dyn SkillStore, i: usize, revisions: usize) -> Result<()> {
    let demos = demonstrations(i)?;
    let mut rec = SkillRecord {
        id: skill_id(i),
        revision: 0,
        etag: String::new(),
        create_time_ms: 0,
        update_time_ms: 0,
        description: format!("bench skill {i}"),
        dimension: 2,
        robot: None,
        demonstrations: demos,
        model: None,
        train_seconds: 0.0,
        aliases: Default::default(),
    };
    rec = store.create(rec).await?;
    if revisions >= 2 {
        let samples: Vec<_> = rec.demonstrations.iter().map(|d| d.demo.clone()).collect();
        let config = TrainConfig {
            components: ComponentChoice::Fixed(6),
            ..TrainConfig::default()
        };
        let t0 = Instant::now();
        let model =
            tokio::task::spawn_blocking(move || lfd_learn::train(&samples, &config, &mut |_| {}))
                .await??;
        rec.model = Some(model);
        rec.train_seconds = t0.elapsed().as_secs_f64();
        let etag = rec.etag.clone();
        rec = store.put(rec, Some(&etag)).await?;
    }
    for r in 3..=revisions {
        if r % 2 == 1 {
            rec.aliases.insert("production".into(), rec.revision);
        } else {
            rec.description = format!("bench skill {i}, edit {r}");
        }
        let etag = rec.etag.clone();
        rec = store.put(rec, Some(&etag)).await?;
    }
    Ok(())
}

fn reproduce_request(i: usize) -> pb::ReproduceRequest {
    pb::ReproduceRequest {
        name: format!("skills/{}", skill_id(i)),
        obstacles: vec![pb::Obstacle {
            id: "o1".into(),
            shape: Some(pb::obstacle::Shape::Sphere(pb::Sphere {
                center: vec![0.1, 0.05],
                radius: 0.01,
            })),
            ..Default::default()
        }],
        ..Default::default()
    }
}

/// p50, p99 and max of latencies, seconds.
fn latency(mut v: Vec<f64>) -> Value {
    let max = v.iter().copied().fold(0.0, f64::max);
    json!({
        "p50_s": percentile(&mut v, 0.5),
        "p99_s": percentile(&mut v, 0.99),
        "max_s": max,
        "requests": v.len(),
    })
}

async fn time_reproduce(c: &mut rpc::Client, i: usize, n: usize) -> Result<Value> {
    let req = reproduce_request(i);
    for _ in 0..10 {
        c.reproduce(req.clone()).await?;
    }
    let mut lat = Vec::with_capacity(n);
    for _ in 0..n {
        let t0 = Instant::now();
        let r = c.reproduce(req.clone()).await?.into_inner();
        lat.push(t0.elapsed().as_secs_f64());
        anyhow::ensure!(
            r.verification.is_some_and(|v| v.success),
            "the bench reproduction of {} failed its verification",
            skill_id(i)
        );
    }
    Ok(latency(lat))
}

/// Runs the store-scale benchmark with `skills` skills.
pub async fn run(a: &BenchArgs, skills: usize, ui: &Ui) -> Result<Value> {
    let skills = skills.max(1);
    let revisions = a.store_revisions.max(1);
    let dir = tempfile::tempdir().context("cannot create a temporary directory")?;
    let spec = match &a.store {
        Some(s) => s.clone(),
        None => dir.path().join("skills.redb").display().to_string(),
    };
    let store = lfd_service::open_store(&spec)
        .await
        .with_context(|| format!("cannot open the store {spec}"))?;
    let before = store.stats().await?;
    anyhow::ensure!(
        before.skills == 0,
        "the store {spec} already holds {} skills; the store bench needs an empty one",
        before.skills
    );
    let srv = InProcServer::start_on(store.clone()).await?;
    let result = measure(&srv, store, skills, revisions, ui).await;
    srv.shutdown().await;
    let mut v = result?;
    if !spec.starts_with("postgres") {
        // What `lfd-server --compact-store` gives back once the server is gone.
        let path = spec.clone();
        let (_, after) =
            tokio::task::spawn_blocking(move || lfd_store::embedded::EmbeddedStore::compact(path))
                .await??;
        let raw = v["raw_demonstration_bytes"].as_f64().unwrap_or(1.0);
        v["compacted_disk_bytes"] = json!(after);
        v["compacted_disk_over_raw"] = json!(after as f64 / raw);
    }
    v["store"] = json!(if spec.starts_with("postgres") {
        "postgres"
    } else {
        "embedded"
    });
    Ok(v)
}

async fn measure(
    srv: &InProcServer,
    store: Arc<dyn SkillStore>,
    skills: usize,
    revisions: usize,
    ui: &Ui,
) -> Result<Value> {
    let mut c = rpc::connect(&srv.url).await?;
    // Reproduce with one skill in the store: the baseline.
    fill_one(&*store, 0, revisions).await?;
    let reproduce_small = time_reproduce(&mut c, 0, 200).await?;

    ui.line(format!(
        "bench: filling the store with {skills} skills × {revisions} revisions × {DEMOS} × {SAMPLES} samples"
    ));
    let bar = ui.bar(skills as u64, "skills");
    bar.inc(1);
    let t0 = Instant::now();
    let writers = 4;
    let next = Arc::new(std::sync::atomic::AtomicUsize::new(1));
    let mut tasks = Vec::new();
    for _ in 0..writers {
        let (store, next, bar) = (store.clone(), next.clone(), bar.clone());
        tasks.push(tokio::spawn(async move {
            loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                if i >= skills {
                    return Ok::<_, anyhow::Error>(());
                }
                fill_one(&*store, i, revisions).await?;
                bar.inc(1);
            }
        }));
    }
    for t in tasks {
        t.await??;
    }
    bar.finish_and_clear();
    let fill_s = t0.elapsed().as_secs_f64();
    let stats = store.stats().await?;

    ui.line("bench: ListSkills pages of 50, GetSkill, Reproduce");
    let mut pages = Vec::new();
    let mut token = String::new();
    let mut listed = 0;
    loop {
        let t0 = Instant::now();
        let page = c
            .list_skills(pb::ListSkillsRequest {
                page_size: 50,
                page_token: token.clone(),
            })
            .await?
            .into_inner();
        pages.push(t0.elapsed().as_secs_f64());
        listed += page.skills.len();
        token = page.next_page_token;
        if token.is_empty() {
            break;
        }
    }
    anyhow::ensure!(
        listed == skills,
        "ListSkills walked {listed} skills of {skills}"
    );
    let mut rng = 0x5eed_u64;
    let mut pick = move || {
        rng = rng
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (rng >> 33) as usize % skills
    };
    let mut gets = Vec::new();
    for _ in 0..500 {
        let name = format!("skills/{}", skill_id(pick()));
        let t0 = Instant::now();
        let s = c
            .get_skill(pb::GetSkillRequest {
                name,
                ..Default::default()
            })
            .await?
            .into_inner();
        gets.push(t0.elapsed().as_secs_f64());
        anyhow::ensure!(
            s.skill.is_some_and(|s| s.demonstrations.len() == DEMOS),
            "GetSkill returned a skill without its demonstrations"
        );
    }
    let reproduce_large = time_reproduce(&mut c, 0, 200).await?;
    // Reproduce of skills not yet in the model cache (store read + model preparation).
    let mut cold = Vec::new();
    for _ in 0..100 {
        let req = reproduce_request(pick());
        let t0 = Instant::now();
        c.reproduce(req).await?;
        cold.push(t0.elapsed().as_secs_f64());
    }
    let raw = (skills * DEMOS * SAMPLES * 3 * 8) as u64;
    Ok(json!({
        "skills": skills,
        "revisions_per_skill": revisions,
        "demonstrations_per_skill": DEMOS,
        "samples_per_demonstration": SAMPLES,
        "fill_s": fill_s,
        "stats": {
            "skills": stats.skills,
            "revisions": stats.revisions,
            "blobs": stats.blobs,
            "blob_bytes": stats.blob_bytes,
            "disk_bytes": stats.disk_bytes,
            "file_bytes": stats.file_bytes,
        },
        "raw_demonstration_bytes": raw,
        "disk_over_raw": stats.disk_bytes as f64 / raw as f64,
        "file_over_raw": stats.file_bytes as f64 / raw as f64,
        "list_page_50": latency(pages),
        "get_skill": latency(gets),
        "reproduce_one_skill_stored": reproduce_small,
        "reproduce_full_store": reproduce_large,
        "reproduce_uncached_skill": latency(cold),
    }))
}

fn ms(v: &Value) -> String {
    v.as_f64()
        .map(|s| format!("{:.3} ms", s * 1e3))
        .unwrap_or_else(|| "-".into())
}

/// Human-readable table of the figures.
pub fn table(v: &Value) -> String {
    let mut s = format!(
        "{} store: {} skills × {} revisions × {} demonstrations × {} samples, filled in {:.1} s\n\n",
        v["store"].as_str().unwrap_or("?"),
        v["skills"],
        v["revisions_per_skill"],
        v["demonstrations_per_skill"],
        v["samples_per_demonstration"],
        v["fill_s"].as_f64().unwrap_or(0.0)
    );
    s.push_str("| figure | p50 | p99 | max |\n|---|---|---|---|\n");
    for (label, key) in [
        ("ListSkills, page of 50", "list_page_50"),
        ("GetSkill, random skill", "get_skill"),
        (
            "Reproduce, store of one skill",
            "reproduce_one_skill_stored",
        ),
        ("Reproduce, same skill, full store", "reproduce_full_store"),
        (
            "Reproduce, uncached random skill",
            "reproduce_uncached_skill",
        ),
    ] {
        let f = &v[key];
        s.push_str(&format!(
            "| {label} | {} | {} | {} |\n",
            ms(&f["p50_s"]),
            ms(&f["p99_s"]),
            ms(&f["max_s"])
        ));
    }
    let st = &v["stats"];
    s.push_str(&format!(
        "\nstore on disk {:.1} MB (file length {:.1} MB) for {:.1} MB of raw demonstrations: {:.2}× ({} revisions, {} blobs)\n",
        st["disk_bytes"].as_f64().unwrap_or(0.0) / 1e6,
        st["file_bytes"].as_f64().unwrap_or(0.0) / 1e6,
        v["raw_demonstration_bytes"].as_f64().unwrap_or(0.0) / 1e6,
        v["disk_over_raw"].as_f64().unwrap_or(0.0),
        st["revisions"],
        st["blobs"],
    ));
    if let Some(c) = v["compacted_disk_over_raw"].as_f64() {
        s.push_str(&format!(
            "after `lfd-server --compact-store`: {:.1} MB, {c:.2}× the raw demonstrations\n",
            v["compacted_disk_bytes"].as_f64().unwrap_or(0.0) / 1e6
        ));
    }
    s
}
