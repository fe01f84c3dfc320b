//! Training: EM on the blocking pool, bounded by the training slots,
//! cancellable between learner events, stored as a new revision.
use std::panic::AssertUnwindSafe;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use lfd_learn::{Demonstration, TrainConfig, TrainEvent, TrainedModel};
use lfd_store::SkillRecord;

use super::cancel::{CancelUnwind, panic_message};
use super::observe::TrainSpans;
use super::validate::validate_train_config;
use super::{CancelToken, Engine, TrainOptions, TrainOutcome, TrainProgress, stale};
use crate::EngineError;
use crate::metrics::GaugeGuard;
use crate::names;

impl Engine {
    /// Trains a skill on its demonstrations and stores the model as a new
    /// revision. `progress` is called from a blocking thread. Cancelled (and
    /// nothing stored) as soon as `cancel` says so.
    pub async fn train_skill(
        &self,
        name: &str,
        etag: Option<&str>,
        config: TrainConfig,
        progress: impl FnMut(TrainProgress) + Send + 'static,
        cancel: CancelToken,
    ) -> Result<TrainOutcome, EngineError> {
        self.train_skill_with(
            name,
            etag,
            config,
            TrainOptions::default(),
            progress,
            cancel,
        )
        .await
    }

    /// [`Engine::train_skill`] with [`TrainOptions`]: leave the outliers out
    /// (`exclude_outliers`), or continue EM from the newest model the skill
    /// has (`warm_start`; `FAILED_PRECONDITION` when it has none).
    pub async fn train_skill_with(
        &self,
        name: &str,
        etag: Option<&str>,
        config: TrainConfig,
        options: TrainOptions,
        progress: impl FnMut(TrainProgress) + Send + 'static,
        cancel: CancelToken,
    ) -> Result<TrainOutcome, EngineError> {
        let name = names::parse(name, false)?;
        let etag = etag.filter(|e| !e.is_empty());
        let record = self.store_ref().get(&name.id, None).await?;
        if let Some(e) = etag
            && e != record.etag
        {
            return Err(stale(&name.id, e, &record.etag));
        }
        if record.demonstrations.is_empty() {
            return Err(EngineError::FailedPrecondition(format!(
                "skill {} has no demonstrations; upload some with UploadDemonstrations before training",
                record.id
            )));
        }
        validate_train_config(&config, &record)?;
        let warm = if options.warm_start {
            Some(self.newest_model(&record).await?)
        } else {
            None
        };
        let metrics = self.inner.metrics.clone();
        // Wait for a training slot, watching the cancellation.
        let queued = GaugeGuard::raise(metrics.as_ref().map(|m| &m.trainings_queued));
        let permit = loop {
            cancel.check()?;
            tokio::select! {
                p = self.inner.train_slots.clone().acquire_owned() => {
                    break p.map_err(|e| EngineError::Internal(e.to_string()))?;
                }
                _ = tokio::time::sleep(Duration::from_millis(25)) => {}
            }
        };
        drop(queued);
        let running = GaugeGuard::raise(metrics.as_ref().map(|m| &m.trainings_running));
        let parent = tracing::Span::current();
        let demos: Vec<Demonstration> = record
            .demonstrations
            .iter()
            .map(|d| d.demo.clone())
            .collect();
        let exclude = options.exclude_outliers;
        let token = cancel.clone();
        let progress = Arc::new(Mutex::new(progress));
        let progress2 = progress.clone();
        let cfg = config.clone();
        let started = Instant::now();
        let fitted = tokio::task::spawn_blocking(move || {
            let _permit = permit;
            let _running = running;
            let mut spans = TrainSpans::start(parent);
            let r = std::panic::catch_unwind(AssertUnwindSafe(|| {
                let mut cb = |ev: TrainEvent| {
                    spans.on(&ev);
                    if token.check().is_err() {
                        std::panic::resume_unwind(Box::new(CancelUnwind));
                    }
                    if let Ok(mut p) = progress2.lock() {
                        (p)(TrainProgress::Learn(ev));
                    }
                };
                let (kept, excluded) = if exclude {
                    split_outliers(demos, &cfg)?
                } else {
                    (demos, vec![])
                };
                let mut model = match &warm {
                    Some((previous, revision)) => {
                        let mut m = lfd_learn::skill::retrain_from(previous, &kept, &cfg, &mut cb)?;
                        m.report.warm_start_revision = Some(*revision);
                        m
                    }
                    None => lfd_learn::train(&kept, &cfg, &mut cb)?,
                };
                model.report.excluded_demonstration_ids = excluded;
                Ok::<_, EngineError>(model)
            }));
            (r, spans.em_iterations)
        })
        .await
        .map_err(|e| EngineError::Internal(format!("training task failed: {e}")))?;
        let train_seconds = started.elapsed().as_secs_f64();
        let (result, em_iterations) = fitted;
        let out: Result<TrainOutcome, EngineError> = async {
        let model = match result {
            Ok(r) => r?,
            Err(p) if p.is::<CancelUnwind>() => {
                cancel.check()?;
                return Err(EngineError::Cancelled("training was cancelled".into()));
            }
            Err(p) => {
                return Err(EngineError::Internal(format!(
                    "training failed unexpectedly: {}",
                    panic_message(p.as_ref())
                )));
            }
        };
        cancel.check()?;
        if let Ok(mut p) = progress.lock() {
            (p)(TrainProgress::Storing);
        }
        let base = record.revision;
        let mut next = record;
        next.model = Some(model);
        next.train_seconds = train_seconds;
        let stored = self.store_ref().put(next, etag).await.map_err(|e| match e {
            lfd_store::StoreError::Aborted { id, current, .. } => EngineError::Aborted(format!(
                "skill {id} changed while it was being trained (trained revision {base}, now {current}); nothing was stored; train again"
            )),
            e => e.into(),
        })?;
        tracing::info!(
            skill = %stored.id,
            revision = stored.revision,
            components = stored.model.as_ref().map(|m| m.report.components),
            seconds = train_seconds,
            em_iterations,
            "skill trained"
        );
        Ok(TrainOutcome {
            record: stored,
            train_seconds,
        })
        }
        .await;
        if let Some(m) = &metrics {
            m.training(out.as_ref().map(|o| (o.train_seconds, em_iterations)));
        }
        out
    }
}

/// Splits `demos` into the ones to train on and the ids of the outliers
/// (under the training's own alignment options). With fewer than three
/// demonstrations nothing is an outlier.
fn split_outliers(
    demos: Vec<Demonstration>,
    cfg: &TrainConfig,
) -> Result<(Vec<Demonstration>, Vec<String>), EngineError> {
    let figures = super::demos::assess(&demos, &cfg.align)?;
    let mut kept = Vec::with_capacity(demos.len());
    let mut excluded = vec![];
    for (d, f) in demos.into_iter().zip(figures) {
        if f.outlier {
            excluded.push(f.id);
        } else {
            kept.push(d);
        }
    }
    Ok((kept, excluded))
}

/// Revisions read per page while looking for the newest model.
const MODEL_SEARCH_PAGE: usize = 16;

impl Engine {
    /// The newest model of the skill of `record` (the latest revision), with
    /// the revision that holds it: `record`'s own, else the newest earlier
    /// revision that has one (uploads and deletions leave the new revision
    /// untrained). `FAILED_PRECONDITION` when no revision has a model.
    async fn newest_model(&self, record: &SkillRecord) -> Result<(TrainedModel, u64), EngineError> {
        if let Some(m) = &record.model {
            return Ok((m.clone(), record.revision));
        }
        let mut token: Option<String> = None;
        loop {
            let page = self
                .store_ref()
                .revisions(&record.id, MODEL_SEARCH_PAGE, token.as_deref())
                .await?;
            for r in page.items {
                if r.create_time_ms == record.create_time_ms
                    && r.dimension == record.dimension
                    && r.trained()
                    && let Some(m) = self
                        .store_ref()
                        .get(&record.id, Some(r.revision))
                        .await?
                        .model
                {
                    return Ok((m, r.revision));
                }
            }
            match page.next_page_token {
                Some(t) => token = Some(t),
                None => break,
            }
        }
        Err(EngineError::FailedPrecondition(format!(
            "skill {} has no model to warm-start from (no revision was ever trained); train it once without warm_start",
            record.id
        )))
    }
}
