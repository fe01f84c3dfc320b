//! A small client over the generated stub, with the verbs of the Python and
//! C++ clients: create, get, list, delete, upload (and CSV files), train with
//! streamed progress, reproduce with obstacles.
//!
//! ```no_run
//! # async fn demo() -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
//! use lfd_proto::client::{Client, obstacle};
//! let mut c = Client::connect("http://127.0.0.1:50051").await?;
//! c.create("sweep", 2, "table sweep").await?;
//! c.upload_csv("sweep", &["demo-1.csv", "demo-2.csv", "demo-3.csv"]).await?;
//! let skill = c.train("sweep", Client::fixed_k(6), |p| eprintln!("{}", p.message)).await?;
//! let r = c
//!     .reproduce("sweep", |q| {
//!         q.obstacles = vec![obstacle::sphere("o1", [0.068, 0.082], 0.012)];
//!         q.tool_radius = Some(0.0); // a point tool; None = the server's 0.004 m
//!     })
//!     .await?;
//! let v = r.verification.unwrap_or_default();
//! println!("{} {} {}", skill.name, v.success, v.reason);
//! # Ok(()) }
//! ```
//!
//! Failed calls return the server's [`tonic::Status`] (code and a message that
//! says what to change). A plan that fails its own verification is an answer,
//! not an error: check `verification.success` and `verification.reason`.
use crate::v1 as pb;
use pb::skill_service_client::SkillServiceClient;
use std::path::Path;
use tonic::transport::{Channel, Endpoint};

/// Samples per upload message: far below the server's 4 MiB message limit.
pub const CHUNK_SAMPLES: usize = 2000;

/// A connected skill-service client.
#[derive(Debug, Clone)]
pub struct Client {
    stub: SkillServiceClient<Channel>,
}

/// One demonstration to upload: time-stamped task-space positions (metres)
/// or joint angles (radians, in `joint_names` order).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Demonstration {
    /// Label, unique per skill (1-128 characters).
    pub id: String,
    /// Task or joint space.
    pub space: pb::SampleSpace,
    /// Joint space only: the joint of each value.
    pub joint_names: Vec<String>,
    /// `(t, values)` with `t` in seconds from the start, strictly increasing.
    pub samples: Vec<(f64, Vec<f64>)>,
}

/// Why a demonstration CSV file could not be read (names the file and line).
#[derive(Debug, Clone, PartialEq)]
pub struct CsvError(pub String);

impl std::fmt::Display for CsvError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for CsvError {}

/// `skills/{name}` unless it already is a resource name.
pub fn resource_name(name: &str) -> String {
    if name.starts_with("skills/") {
        name.to_string()
    } else {
        format!("skills/{name}")
    }
}

impl Client {
    /// Connects to `addr` (`http://host:port`; a bare `host:port` gets `http://`).
    pub async fn connect(addr: &str) -> Result<Self, tonic::transport::Error> {
        let uri = if addr.contains("://") {
            addr.to_string()
        } else {
            format!("http://{addr}")
        };
        let channel = Endpoint::from_shared(uri)?
            .connect_timeout(std::time::Duration::from_secs(5))
            .tcp_nodelay(true)
            .connect()
            .await?;
        Ok(Self::from_channel(channel))
    }

    /// A client on an existing channel (TLS, interceptors, timeouts: configure the channel).
    pub fn from_channel(channel: Channel) -> Self {
        Self {
            stub: SkillServiceClient::new(channel)
                .max_decoding_message_size(64 << 20)
                .max_encoding_message_size(64 << 20),
        }
    }

    /// The generated stub, for every other RPC (revisions, aliases, ...).
    pub fn stub(&mut self) -> &mut SkillServiceClient<Channel> {
        &mut self.stub
    }

    /// Creates an empty skill of `dimension` 2 or 3 (`ALREADY_EXISTS` if taken).
    pub async fn create(
        &mut self,
        id: &str,
        dimension: i32,
        description: &str,
    ) -> Result<pb::Skill, tonic::Status> {
        let r = self
            .stub
            .create_skill(pb::CreateSkillRequest {
                skill_id: id.to_string(),
                skill: Some(pb::Skill {
                    dimension,
                    description: description.to_string(),
                    ..Default::default()
                }),
            })
            .await?;
        r.into_inner().skill.ok_or_else(missing)
    }

    /// Reads a skill with its model (`name@alias` follows an alias).
    pub async fn get(&mut self, name: &str) -> Result<pb::Skill, tonic::Status> {
        let r = self
            .stub
            .get_skill(pb::GetSkillRequest {
                name: resource_name(name),
                revision: 0,
            })
            .await?;
        r.into_inner().skill.ok_or_else(missing)
    }

    /// Every skill, in name order (follows the pages).
    pub async fn list(&mut self) -> Result<Vec<pb::Skill>, tonic::Status> {
        let mut out = Vec::new();
        let mut page_token = String::new();
        loop {
            let r = self
                .stub
                .list_skills(pb::ListSkillsRequest {
                    page_size: 200,
                    page_token,
                })
                .await?
                .into_inner();
            out.extend(r.skills);
            if r.next_page_token.is_empty() {
                return Ok(out);
            }
            page_token = r.next_page_token;
        }
    }

    /// Deletes a skill and all its revisions.
    pub async fn delete(&mut self, name: &str) -> Result<(), tonic::Status> {
        self.stub
            .delete_skill(pb::DeleteSkillRequest {
                name: resource_name(name),
                etag: String::new(),
            })
            .await?;
        Ok(())
    }

    /// Uploads demonstrations as one atomic client stream, chunked.
    pub async fn upload(
        &mut self,
        name: &str,
        demos: &[Demonstration],
    ) -> Result<pb::UploadDemonstrationsResponse, tonic::Status> {
        let msgs = upload_messages(name, demos);
        let r = self
            .stub
            .upload_demonstrations(tokio_stream::iter(msgs))
            .await?;
        Ok(r.into_inner())
    }

    /// Reads CSV files ([`read_csv`]) and uploads them, one demonstration each.
    pub async fn upload_csv(
        &mut self,
        name: &str,
        paths: &[impl AsRef<Path>],
    ) -> Result<pb::UploadDemonstrationsResponse, Box<dyn std::error::Error + Send + Sync>> {
        let demos = paths
            .iter()
            .map(|p| read_csv(p.as_ref()))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(self.upload(name, &demos).await?)
    }

    /// A training configuration with a fixed K.
    pub fn fixed_k(k: i32) -> pb::TrainingConfig {
        pb::TrainingConfig {
            components: Some(pb::training_config::Components::FixedComponents(k)),
            ..Default::default()
        }
    }

    /// Trains; `on_progress` sees every streamed progress event. Returns the
    /// trained skill (the stream's last message).
    pub async fn train(
        &mut self,
        name: &str,
        config: pb::TrainingConfig,
        mut on_progress: impl FnMut(&pb::TrainingProgress),
    ) -> Result<pb::Skill, tonic::Status> {
        let mut stream = self
            .stub
            .train_skill(pb::TrainSkillRequest {
                name: resource_name(name),
                etag: String::new(),
                config: Some(config),
            })
            .await?
            .into_inner();
        while let Some(msg) = stream.message().await? {
            match msg.event {
                Some(pb::train_skill_response::Event::Progress(p)) => on_progress(&p),
                Some(pb::train_skill_response::Event::Skill(s)) => return Ok(s),
                None => {}
            }
        }
        Err(tonic::Status::internal(
            "the training stream ended without the trained skill",
        ))
    }

    /// Plans a verified reproduction; `edit` fills in the request (start,
    /// goal, obstacles, steps, tool radius, margin, method). Fields left as
    /// they are take the server's defaults.
    pub async fn reproduce(
        &mut self,
        name: &str,
        edit: impl FnOnce(&mut pb::ReproduceRequest),
    ) -> Result<pb::ReproduceResponse, tonic::Status> {
        let mut req = pb::ReproduceRequest {
            name: resource_name(name),
            ..Default::default()
        };
        edit(&mut req);
        Ok(self.stub.reproduce(req).await?.into_inner())
    }
}

fn missing() -> tonic::Status {
    tonic::Status::internal("the server's answer has no skill")
}

/// The upload stream of `demos`: chunks of [`CHUNK_SAMPLES`]; the skill name
/// on the first message only.
pub fn upload_messages(
    name: &str,
    demos: &[Demonstration],
) -> Vec<pb::UploadDemonstrationsRequest> {
    let mut msgs = Vec::new();
    for d in demos {
        let chunks: Vec<&[(f64, Vec<f64>)]> = if d.samples.is_empty() {
            vec![&[]]
        } else {
            d.samples.chunks(CHUNK_SAMPLES).collect()
        };
        for (ci, part) in chunks.into_iter().enumerate() {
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
                    space: d.space as i32,
                    joint_names: if ci == 0 {
                        d.joint_names.clone()
                    } else {
                        vec![]
                    },
                    samples: part
                        .iter()
                        .map(|(t, v)| pb::Sample {
                            t: *t,
                            values: v.clone(),
                        })
                        .collect(),
                }),
            });
        }
    }
    msgs
}

/// Reads one demonstration CSV: a header `t,x,y`, `t,x,y,z` or
/// `t,right_j0,...,right_j6` (columns by name, any order), then one sample
/// per row; `#` lines and blank lines are skipped. The id is the file stem.
pub fn read_csv(path: &Path) -> Result<Demonstration, CsvError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| CsvError(format!("{}: cannot read: {e}", path.display())))?;
    let id = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    parse_csv(&path.display().to_string(), &id, &text)
}

/// [`read_csv`] on text already read; `file` names it in errors.
pub fn parse_csv(file: &str, id: &str, text: &str) -> Result<Demonstration, CsvError> {
    let err = |line: usize, m: String| CsvError(format!("{file}:{line}: {m}"));
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
    let (hl, header) = lines
        .next()
        .ok_or_else(|| err(1, "empty file; expected a header row like t,x,y".into()))?;
    let names: Vec<String> = header.split(',').map(|h| h.trim().to_lowercase()).collect();
    let col = |n: &str| names.iter().position(|h| h == n);
    let (space, wanted): (pb::SampleSpace, Vec<String>) = if col("right_j0").is_some() {
        let joints = (0..7).map(|j| format!("right_j{j}")).collect();
        (pb::SampleSpace::Joint, joints)
    } else if col("z").is_some() {
        (
            pb::SampleSpace::Task,
            vec!["x".into(), "y".into(), "z".into()],
        )
    } else {
        (pb::SampleSpace::Task, vec!["x".into(), "y".into()])
    };
    let t_col = col("t").ok_or_else(|| err(hl, "no 't' column in the header".into()))?;
    let cols = wanted
        .iter()
        .map(|n| col(n).ok_or_else(|| err(hl, format!("missing column '{n}'"))))
        .collect::<Result<Vec<_>, _>>()?;
    let mut samples = Vec::new();
    for (ln, line) in lines {
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        if f.len() != names.len() {
            return Err(err(
                ln,
                format!("{} fields, the header has {}", f.len(), names.len()),
            ));
        }
        let num = |c: usize| -> Result<f64, CsvError> {
            f[c].parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    err(
                        ln,
                        format!("'{}' in column '{}' is not a finite number", f[c], names[c]),
                    )
                })
        };
        let row = cols
            .iter()
            .map(|&c| num(c))
            .collect::<Result<Vec<_>, _>>()?;
        samples.push((num(t_col)?, row));
    }
    Ok(Demonstration {
        id: id.to_string(),
        space,
        joint_names: if space == pb::SampleSpace::Joint {
            wanted
        } else {
            vec![]
        },
        samples,
    })
}

/// Obstacle constructors (the shapes of the scenario format).
pub mod obstacle {
    use crate::v1 as pb;

    /// A sphere (a disc in 2-D).
    pub fn sphere<const D: usize>(id: &str, center: [f64; D], radius: f64) -> pb::Obstacle {
        shape(
            id,
            pb::obstacle::Shape::Sphere(pb::Sphere {
                center: center.to_vec(),
                radius,
            }),
        )
    }

    /// A 2-D box rotated by `yaw` about the plane normal.
    pub fn box2(id: &str, center: [f64; 2], half_extents: [f64; 2], yaw: f64) -> pb::Obstacle {
        shape(
            id,
            pb::obstacle::Shape::Box(pb::Box {
                center: center.to_vec(),
                half_extents: half_extents.to_vec(),
                yaw,
                orientation: vec![],
            }),
        )
    }

    /// A 3-D box with orientation quaternion `[x, y, z, w]` (body to world).
    pub fn box3(
        id: &str,
        center: [f64; 3],
        half_extents: [f64; 3],
        orientation: [f64; 4],
    ) -> pb::Obstacle {
        shape(
            id,
            pb::obstacle::Shape::Box(pb::Box {
                center: center.to_vec(),
                half_extents: half_extents.to_vec(),
                yaw: 0.0,
                orientation: orientation.to_vec(),
            }),
        )
    }

    /// The points within `radius` of the segment `a`-`b`.
    pub fn capsule<const D: usize>(
        id: &str,
        a: [f64; D],
        b: [f64; D],
        radius: f64,
    ) -> pb::Obstacle {
        shape(
            id,
            pb::obstacle::Shape::Capsule(pb::Capsule {
                a: a.to_vec(),
                b: b.to_vec(),
                radius,
            }),
        )
    }

    /// The convex hull of `points` (at least D + 1 of them).
    pub fn convex_hull<const D: usize>(id: &str, points: &[[f64; D]]) -> pb::Obstacle {
        shape(
            id,
            pb::obstacle::Shape::ConvexHull(pb::ConvexHull {
                points: points.iter().flatten().copied().collect(),
            }),
        )
    }

    // The struct update keeps these constructors valid as obstacle fields are added.
    #[allow(clippy::needless_update)]
    fn shape(id: &str, s: pb::obstacle::Shape) -> pb::Obstacle {
        pb::Obstacle {
            id: id.to_string(),
            height: None,
            shape: Some(s),
            ..Default::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_by_column_name_and_errors_name_file_and_line() {
        let d = parse_csv("d.csv", "d", "y,t,x\n# comment\n1,0,2\n\n3,0.1,4\n").unwrap();
        assert_eq!(
            d.samples,
            vec![(0.0, vec![2.0, 1.0]), (0.1, vec![4.0, 3.0])]
        );
        assert_eq!(d.space, pb::SampleSpace::Task);
        let e = parse_csv("d.csv", "d", "t,x,y\n0,0,0\n0.1,0.2,oops\n").unwrap_err();
        assert_eq!(e.0, "d.csv:3: 'oops' in column 'y' is not a finite number");
        let e = parse_csv("d.csv", "d", "t,x\n0,0\n").unwrap_err();
        assert_eq!(e.0, "d.csv:1: missing column 'y'");
        let j = parse_csv(
            "j.csv",
            "j",
            "t,right_j0,right_j1,right_j2,right_j3,right_j4,right_j5,right_j6\n0,0,1,2,3,4,5,6\n",
        )
        .unwrap();
        assert_eq!(j.space, pb::SampleSpace::Joint);
        assert_eq!(j.joint_names.len(), 7);
    }

    #[test]
    fn uploads_are_chunked_with_the_name_first() {
        let d = Demonstration {
            id: "a".into(),
            samples: (0..(CHUNK_SAMPLES + 5))
                .map(|i| (i as f64, vec![0.0, 0.0]))
                .collect(),
            ..Default::default()
        };
        let m = upload_messages(
            "x",
            &[
                d.clone(),
                Demonstration {
                    id: "b".into(),
                    ..d
                },
            ],
        );
        assert_eq!(m.len(), 4);
        assert_eq!(m[0].skill, "skills/x");
        assert!(m[1..].iter().all(|r| r.skill.is_empty()));
        let n: usize = m
            .iter()
            .map(|r| r.chunk.as_ref().unwrap().samples.len())
            .sum();
        assert_eq!(n, 2 * (CHUNK_SAMPLES + 5));
    }

    #[test]
    fn obstacle_constructors() {
        let o = obstacle::convex_hull("h", &[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]);
        match o.shape {
            Some(pb::obstacle::Shape::ConvexHull(h)) => assert_eq!(h.points.len(), 6),
            other => panic!("{other:?}"),
        }
        assert_eq!(resource_name("skills/a"), "skills/a");
        assert_eq!(resource_name("a@prod"), "skills/a@prod");
    }
}
