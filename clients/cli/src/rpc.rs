//! The gRPC side of the CLI: connecting, and the skill operations with their
//! progress display. Every command that talks to a server goes through here,
//! including `scenario run` in-process (which starts a server on 127.0.0.1:0).
use crate::convert::{criterion_name, resource_name};
use crate::ui::Ui;
use anyhow::{Context, Result};
use lfd_demo_csv::{DemoFile, Space};
use lfd_proto::v1 as pb;
use pb::skill_service_client::SkillServiceClient;
use tonic::transport::{Channel, Endpoint};

/// A reply that lacks what the protocol promises: the server's fault (exit 2).
fn no_reply(what: &str) -> anyhow::Error {
    crate::exit::ServerFault(what.to_string()).into()
}

/// A connected client.
pub type Client = SkillServiceClient<Channel>;

/// Samples per upload message (keeps every message far below the 4 MiB limit).
pub const CHUNK_SAMPLES: usize = 2000;

/// Normalises a server address: `host:port` gets `http://`.
pub fn endpoint_uri(url: &str) -> String {
    if url.contains("://") {
        url.to_string()
    } else {
        format!("http://{url}")
    }
}

/// Opens a channel to `url`.
pub async fn channel(url: &str) -> Result<Channel> {
    let uri = endpoint_uri(url);
    let ep = Endpoint::from_shared(uri.clone())
        .with_context(|| format!("invalid server URL '{url}'"))?
        .connect_timeout(std::time::Duration::from_secs(5))
        .tcp_nodelay(true);
    ep.connect().await.with_context(|| {
        format!("cannot connect to the lfd server at {uri}; is lfd-server running? (set --server or LFD_SERVER)")
    })
}

/// Connects a skill-service client.
pub async fn connect(url: &str) -> Result<Client> {
    Ok(SkillServiceClient::new(channel(url).await?)
        .max_decoding_message_size(64 << 20)
        .max_encoding_message_size(64 << 20))
}

/// Creates a skill.
pub async fn create(
    c: &mut Client,
    id: &str,
    dimension: i32,
    description: &str,
) -> Result<pb::Skill> {
    create_skill(c, id, dimension, description, None).await
}

/// Creates an empty skill bound to a robot.
pub async fn create_bound(
    c: &mut Client,
    id: &str,
    dimension: i32,
    description: &str,
    robot: pb::RobotBinding,
) -> Result<pb::Skill> {
    create_skill(c, id, dimension, description, Some(robot)).await
}

/// CreateSkill with an optional robot binding.
async fn create_skill(
    c: &mut Client,
    id: &str,
    dimension: i32,
    description: &str,
    robot: Option<pb::RobotBinding>,
) -> Result<pb::Skill> {
    let r = c
        .create_skill(pb::CreateSkillRequest {
            skill_id: id.to_string(),
            skill: Some(pb::Skill {
                dimension,
                description: description.to_string(),
                robot,
                ..Default::default()
            }),
        })
        .await?;
    r.into_inner()
        .skill
        .ok_or_else(|| no_reply("server returned no skill"))
}

/// Reads a skill.
pub async fn get(c: &mut Client, name: &str) -> Result<pb::Skill> {
    let r = c
        .get_skill(pb::GetSkillRequest {
            name: resource_name(name),
            revision: 0,
        })
        .await?;
    r.into_inner()
        .skill
        .ok_or_else(|| no_reply("server returned no skill"))
}

/// Lists every skill (follows the pages).
pub async fn list(c: &mut Client) -> Result<Vec<pb::Skill>> {
    let mut out = Vec::new();
    let mut token = String::new();
    loop {
        let r = c
            .list_skills(pb::ListSkillsRequest {
                page_size: 200,
                page_token: token.clone(),
            })
            .await?
            .into_inner();
        out.extend(r.skills);
        if r.next_page_token.is_empty() {
            return Ok(out);
        }
        token = r.next_page_token;
    }
}

/// Deletes a skill.
pub async fn delete(c: &mut Client, name: &str) -> Result<()> {
    c.delete_skill(pb::DeleteSkillRequest {
        name: resource_name(name),
        etag: String::new(),
    })
    .await?;
    Ok(())
}

/// Builds the upload stream: demonstrations in chunks of [`CHUNK_SAMPLES`].
pub fn upload_messages(name: &str, demos: &[DemoFile]) -> Vec<pb::UploadDemonstrationsRequest> {
    let mut msgs = Vec::new();
    for d in demos {
        let (space, joint_names) = match d.space {
            Space::Task => (pb::SampleSpace::Task, vec![]),
            Space::Joint => (pb::SampleSpace::Joint, d.columns.clone()),
        };
        for (ci, idx) in (0..d.times.len())
            .collect::<Vec<_>>()
            .chunks(CHUNK_SAMPLES)
            .enumerate()
        {
            msgs.push(pb::UploadDemonstrationsRequest {
                skill: if msgs.is_empty() {
                    resource_name(name)
                } else {
                    String::new()
                },
                etag: String::new(),
                replace: false,
                chunk: Some(pb::DemonstrationChunk {
                    demonstration_id: d.id.clone(),
                    space: space as i32,
                    joint_names: if ci == 0 { joint_names.clone() } else { vec![] },
                    samples: idx
                        .iter()
                        .map(|&i| pb::Sample {
                            t: d.times[i],
                            values: d.values[i].clone(),
                        })
                        .collect(),
                }),
            });
        }
    }
    msgs
}

/// Uploads demonstrations as one client stream, with a progress bar over samples.
pub async fn upload(
    c: &mut Client,
    ui: &Ui,
    name: &str,
    demos: &[DemoFile],
) -> Result<pb::UploadDemonstrationsResponse> {
    let msgs = upload_messages(name, demos);
    let total: u64 = demos.iter().map(|d| d.times.len() as u64).sum();
    let bar = ui.bar(total, "uploading samples");
    let b2 = bar.clone();
    let stream = futures::StreamExt::inspect(
        futures::stream::iter(msgs),
        move |m: &pb::UploadDemonstrationsRequest| {
            if let Some(ch) = &m.chunk {
                b2.inc(ch.samples.len() as u64);
            }
        },
    );
    let r = c.upload_demonstrations(stream).await;
    bar.finish_and_clear();
    let r = r?.into_inner();
    ui.line(format!(
        "uploaded {} demonstration(s), {} samples to {}",
        r.demonstrations_received,
        r.samples_received,
        resource_name(name)
    ));
    Ok(r)
}

/// Lists the demonstrations of the latest revision with their outlier flags.
pub async fn list_demonstrations(
    c: &mut Client,
    name: &str,
) -> Result<pb::ListDemonstrationsResponse> {
    Ok(c.list_demonstrations(pb::ListDemonstrationsRequest {
        name: resource_name(name),
        revision: 0,
    })
    .await?
    .into_inner())
}

/// Removes demonstrations by id (one new revision, untrained).
pub async fn delete_demonstrations(
    c: &mut Client,
    name: &str,
    ids: &[String],
) -> Result<pb::DeleteDemonstrationsResponse> {
    Ok(c.delete_demonstrations(pb::DeleteDemonstrationsRequest {
        name: resource_name(name),
        ids: ids.to_vec(),
        etag: String::new(),
    })
    .await?
    .into_inner())
}

/// Training options beyond K and the seed.
#[derive(Debug, Clone, Copy, Default)]
pub struct TrainFlags {
    /// Continue EM from the skill's newest model.
    pub warm_start: bool,
    /// Leave the outlier demonstrations out.
    pub exclude_outliers: bool,
}

/// How `train` chooses K.
#[derive(Debug, Clone)]
pub enum KChoice {
    /// Fixed K.
    Fixed(i32),
    /// Criterion over 1..=max.
    Select {
        /// `bic` / `aic`.
        criterion: pb::Criterion,
        /// Largest K (0 = server default 10).
        max: i32,
    },
    /// Server default (BIC over 1..10).
    Default,
}

/// Trains, showing the server's progress; returns the trained skill.
pub async fn train(
    c: &mut Client,
    ui: &Ui,
    name: &str,
    k: &KChoice,
    seed: u64,
) -> Result<pb::Skill> {
    train_with(c, ui, name, k, seed, TrainFlags::default()).await
}

/// [`train`] with [`TrainFlags`].
pub async fn train_with(
    c: &mut Client,
    ui: &Ui,
    name: &str,
    k: &KChoice,
    seed: u64,
    flags: TrainFlags,
) -> Result<pb::Skill> {
    let components = match k {
        KChoice::Fixed(k) => Some(pb::training_config::Components::FixedComponents(*k)),
        KChoice::Select { criterion, max } => Some(pb::training_config::Components::Selection(
            pb::ModelSelection {
                criterion: *criterion as i32,
                min_components: 1,
                max_components: *max,
            },
        )),
        KChoice::Default => None,
    };
    let mut stream = c
        .train_skill(pb::TrainSkillRequest {
            name: resource_name(name),
            etag: String::new(),
            config: Some(pb::TrainingConfig {
                components,
                seed,
                warm_start: flags.warm_start,
                exclude_outliers: flags.exclude_outliers,
                ..Default::default()
            }),
        })
        .await?
        .into_inner();
    let bar = ui.bar(1000, "training");
    let mut skill = None;
    while let Some(msg) = stream.message().await? {
        match msg.event {
            Some(pb::train_skill_response::Event::Progress(p)) => {
                bar.set_position((p.fraction.clamp(0.0, 1.0) * 1000.0) as u64);
                let stage =
                    pb::TrainingStage::try_from(p.stage).unwrap_or(pb::TrainingStage::Unspecified);
                let line = if !p.message.is_empty() {
                    p.message.clone()
                } else {
                    match stage {
                        pb::TrainingStage::Alignment => "aligning demonstrations (DTW)".into(),
                        pb::TrainingStage::Em => format!(
                            "K={} EM iteration {} mean LL {:.4}",
                            p.components, p.iteration, p.mean_log_likelihood
                        ),
                        pb::TrainingStage::CandidateDone => format!("K={} done", p.components),
                        pb::TrainingStage::Storing => "storing the model".into(),
                        pb::TrainingStage::Unspecified => String::new(),
                    }
                };
                bar.set_message(line.clone());
                // Without a TTY, print the milestones (not every EM step).
                if stage != pb::TrainingStage::Em {
                    ui.progress_line(&bar, line);
                }
            }
            Some(pb::train_skill_response::Event::Skill(s)) => {
                // The trained skill is the last message; do not wait for the
                // server to close the stream.
                skill = Some(s);
                break;
            }
            None => {}
        }
    }
    bar.finish_and_clear();
    skill.ok_or_else(|| no_reply("training stream ended without the trained skill"))
}

/// A human-readable training report table.
pub fn report_table(r: &pb::TrainingReport) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "chosen K = {}{}; mean log-likelihood {:.4}; {} EM iterations{}; {} samples (effective {:.1}); {:.3} s\n",
        r.components,
        criterion_name(r.criterion).map(|c| format!(" by {}", c.to_uppercase())).unwrap_or_default(),
        r.mean_log_likelihood,
        r.iterations,
        if r.converged { " (converged)" } else { " (NOT converged)" },
        r.samples,
        r.effective_samples,
        r.train_seconds,
    ));
    if r.warm_started {
        s.push_str(&format!(
            "warm-started from the model of revision {}\n",
            r.warm_start_revision
        ));
    }
    if !r.excluded_demonstration_ids.is_empty() {
        s.push_str(&format!(
            "left out as outliers: {}\n",
            r.excluded_demonstration_ids.join(", ")
        ));
    }
    if !r.scores.is_empty() {
        s.push_str(&format!(
            "{:>3} {:>14} {:>14} {:>14} {:>6} {:>9}\n",
            "K", "log-lik", "BIC", "AIC", "iters", "converged"
        ));
        for sc in &r.scores {
            s.push_str(&format!(
                "{:>3} {:>14.3} {:>14.3} {:>14.3} {:>6} {:>9}{}\n",
                sc.components,
                sc.log_likelihood,
                sc.bic,
                sc.aic,
                sc.iterations,
                sc.converged,
                if sc.components == r.components {
                    "  <- chosen"
                } else {
                    ""
                }
            ));
        }
    }
    s
}
