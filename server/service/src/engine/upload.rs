//! Uploads: chunks of demonstrations gathered, validated (FK for joint space)
//! and stored as one new revision, all or nothing.
use lfd_learn::Demonstration;
use lfd_store::{RobotBinding, StoredDemonstration};

use super::{DemoChunk, Engine, SampleSpace, UploadOutcome, stale};
use crate::EngineError;
use crate::names;

impl Engine {
    /// Starts an upload into skill `name`. Push chunks with [`Upload::push`],
    /// then [`Upload::commit`]: all or nothing.
    pub async fn begin_upload(
        &self,
        name: &str,
        etag: Option<String>,
        replace: bool,
    ) -> Result<Upload, EngineError> {
        let name = names::parse(name, false)?;
        let head = self.store_ref().head(&name.id).await?;
        if let Some(e) = etag.as_deref().filter(|e| !e.is_empty())
            && e != head.etag
        {
            return Err(stale(&name.id, e, &head.etag));
        }
        Ok(Upload {
            engine: self.clone(),
            id: name.id,
            etag: etag.filter(|e| !e.is_empty()),
            replace,
            demos: vec![],
            samples: 0,
        })
    }

    /// Uploads whole demonstrations in one atomic write.
    pub async fn upload_demonstrations(
        &self,
        name: &str,
        etag: Option<String>,
        replace: bool,
        demos: Vec<DemoChunk>,
    ) -> Result<UploadOutcome, EngineError> {
        let mut up = self.begin_upload(name, etag, replace).await?;
        for d in demos {
            up.push(d)?;
        }
        up.commit().await
    }

    fn demonstration_from_chunk(
        &self,
        robot: Option<&RobotBinding>,
        dimension: usize,
        chunk: DemoChunk,
    ) -> Result<StoredDemonstration, EngineError> {
        let id = chunk.demonstration_id;
        lfd_learn::demo::validate_samples(&id, &chunk.samples)?;
        match chunk.space {
            SampleSpace::Task => {
                if !chunk.joint_names.is_empty() {
                    return Err(EngineError::InvalidArgument(format!(
                        "demonstration {id}: joint_names are given but the space is task; set space to joint or drop joint_names"
                    )));
                }
                for (i, (_, values)) in chunk.samples.iter().enumerate() {
                    if values.len() != dimension {
                        return Err(EngineError::InvalidArgument(format!(
                            "demonstration {id} sample {i}: has {} values but the skill is {dimension}-D; send exactly {dimension} coordinates per sample",
                            values.len()
                        )));
                    }
                }
                let times = chunk.samples.iter().map(|s| s.0).collect();
                let positions = chunk.samples.into_iter().map(|s| s.1).collect();
                let demo = Demonstration::new(id, times, positions)?;
                Ok(StoredDemonstration {
                    demo,
                    joint_space: false,
                })
            }
            SampleSpace::Joint => {
                let Some(robot) = robot else {
                    return Err(EngineError::FailedPrecondition(format!(
                        "demonstration {id} is in joint space but the skill has no robot binding; create the skill with `robot` set, or upload task-space samples"
                    )));
                };
                if chunk.joint_names.is_empty() {
                    return Err(EngineError::InvalidArgument(format!(
                        "demonstration {id}: joint-space samples need joint_names (e.g. right_j0..right_j6)"
                    )));
                }
                for (i, (_, values)) in chunk.samples.iter().enumerate() {
                    if values.len() != chunk.joint_names.len() {
                        return Err(EngineError::InvalidArgument(format!(
                            "demonstration {id} sample {i}: has {} values for {} joint_names",
                            values.len(),
                            chunk.joint_names.len()
                        )));
                    }
                }
                let demo = crate::robot::joint_samples_to_task(
                    robot,
                    dimension,
                    &id,
                    &chunk.joint_names,
                    &chunk.samples,
                )
                .map_err(|e| EngineError::InvalidArgument(format!("demonstration {id}: {e}")))?;
                Ok(StoredDemonstration {
                    demo,
                    joint_space: true,
                })
            }
        }
    }
}

/// An upload in progress (see [`Engine::begin_upload`]). Nothing is stored
/// until [`Upload::commit`]; dropping it discards everything.
pub struct Upload {
    engine: Engine,
    id: String,
    etag: Option<String>,
    replace: bool,
    demos: Vec<DemoChunk>,
    samples: usize,
}

impl std::fmt::Debug for Upload {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Upload")
            .field("id", &self.id)
            .field("samples", &self.samples)
            .finish()
    }
}

impl Upload {
    /// Adds a chunk. A chunk with the same demonstration id as the previous
    /// one continues it; a new id starts a new demonstration; an id that was
    /// used earlier in the stream (not just before) is an error.
    pub fn push(&mut self, chunk: DemoChunk) -> Result<(), EngineError> {
        let limits = &self.engine.inner.limits;
        self.samples += chunk.samples.len();
        if self.samples > limits.max_upload_samples {
            return Err(EngineError::ResourceExhausted(format!(
                "upload exceeds the limit of {} samples per upload (max_upload_samples); split it into several uploads",
                limits.max_upload_samples
            )));
        }
        if let Some(last) = self.demos.last_mut() {
            let continues = !chunk.demonstration_id.is_empty()
                && chunk.demonstration_id == last.demonstration_id;
            if continues {
                if chunk.space != last.space
                    || (!chunk.joint_names.is_empty() && chunk.joint_names != last.joint_names)
                {
                    return Err(EngineError::InvalidArgument(format!(
                        "demonstration {}: a later chunk changes the sample space or joint names",
                        chunk.demonstration_id
                    )));
                }
                last.samples.extend(chunk.samples);
                return Ok(());
            }
        }
        if !chunk.demonstration_id.is_empty() {
            if chunk.demonstration_id.len() > 128 {
                return Err(EngineError::InvalidArgument(format!(
                    "demonstration id {} is longer than 128 bytes",
                    crate::names::quote(&chunk.demonstration_id)
                )));
            }
            if self
                .demos
                .iter()
                .any(|d| d.demonstration_id == chunk.demonstration_id)
            {
                return Err(EngineError::InvalidArgument(format!(
                    "demonstration id {} appears twice in the upload (its chunks must be consecutive); use a distinct id per demonstration",
                    crate::names::quote(&chunk.demonstration_id)
                )));
            }
        }
        if self.demos.len() >= limits.max_demonstrations {
            return Err(EngineError::ResourceExhausted(format!(
                "upload has more than {} demonstrations (max_demonstrations)",
                limits.max_demonstrations
            )));
        }
        self.demos.push(chunk);
        Ok(())
    }

    /// Validates everything and stores it as one new revision, or changes nothing.
    pub async fn commit(self) -> Result<UploadOutcome, EngineError> {
        let Upload {
            engine,
            id,
            etag,
            replace,
            demos,
            samples,
        } = self;
        if demos.is_empty() {
            return Err(EngineError::InvalidArgument(
                "the upload holds no demonstrations; send at least one chunk with samples".into(),
            ));
        }
        let record = engine.store_ref().get(&id, None).await?;
        if let Some(e) = &etag
            && *e != record.etag
        {
            return Err(stale(&id, e, &record.etag));
        }
        let limits = engine.inner.limits.clone();
        let kept: Vec<StoredDemonstration> = if replace {
            vec![]
        } else {
            record.demonstrations.clone()
        };
        let total: usize = kept.iter().map(|d| d.demo.len()).sum::<usize>() + samples;
        if total > limits.max_skill_samples {
            return Err(EngineError::ResourceExhausted(format!(
                "skill {id} would hold {total} samples, over the limit of {} per skill (max_skill_samples); replace old demonstrations instead of appending",
                limits.max_skill_samples
            )));
        }
        if kept.len() + demos.len() > limits.max_demonstrations {
            return Err(EngineError::ResourceExhausted(format!(
                "skill {id} would hold {} demonstrations, over the limit of {} (max_demonstrations)",
                kept.len() + demos.len(),
                limits.max_demonstrations
            )));
        }
        let mut used: std::collections::HashSet<String> =
            kept.iter().map(|d| d.demo.id().to_string()).collect();
        let received = demos.len();
        let robot = record.robot.clone();
        let dimension = record.dimension;
        // Validation (and FK for joint space) is CPU work: off the runtime.
        let eng = engine.clone();
        let converted = tokio::task::spawn_blocking(move || {
            let mut out = Vec::with_capacity(demos.len());
            let mut n = used.len();
            for mut d in demos {
                if d.demonstration_id.is_empty() {
                    loop {
                        n += 1;
                        let cand = format!("demo-{n}");
                        if !used.contains(&cand) {
                            d.demonstration_id = cand;
                            break;
                        }
                    }
                } else if used.contains(&d.demonstration_id) {
                    return Err(EngineError::InvalidArgument(format!(
                        "demonstration id {} is already stored in skill {}; use a new id or upload with replace",
                        crate::names::quote(&d.demonstration_id),
                        record.id
                    )));
                }
                used.insert(d.demonstration_id.clone());
                out.push(eng.demonstration_from_chunk(robot.as_ref(), dimension, d)?);
            }
            Ok::<_, EngineError>((out, record))
        })
        .await
        .map_err(|e| EngineError::Internal(format!("validation task failed: {e}")))?;
        let (new_demos, record) = converted?;
        let mut next = record;
        next.demonstrations = kept;
        next.demonstrations.extend(new_demos);
        next.model = None;
        next.train_seconds = 0.0;
        let stored = engine.store_ref().put(next, etag.as_deref()).await?;
        Ok(UploadOutcome {
            record: stored,
            demonstrations_received: received,
            samples_received: samples,
        })
    }
}
