//! Reproduce: the trained model from the cache (or the store), planning on
//! the blocking pool bounded by the planning slots, the optional whole-arm check.
use std::collections::HashMap;
use std::panic::AssertUnwindSafe;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use lfd_learn::TrainedModel;
use lfd_store::{RobotBinding, SkillHead};

use super::cancel::panic_message;
use super::validate::{split_flat_hulls, validate_reproduce};
use super::{Engine, ReproduceOutcome, ReproduceRequest};
use crate::EngineError;
use crate::names;

#[derive(Debug)]
pub(crate) struct CachedModel {
    model: Arc<TrainedModel>,
    train_seconds: f64,
    #[allow(dead_code)] // used by the whole-arm check (robot.rs)
    robot: Option<RobotBinding>,
}

/// Skill id, creation time (a re-created skill never hits an old entry), revision.
type CacheKey = (String, i64, u64);

/// Trained models by (skill, creation time, revision).
pub(crate) type ModelCache = Mutex<HashMap<CacheKey, Arc<CachedModel>>>;

impl Engine {
    /// Plans a reproduction of a trained skill.
    pub async fn reproduce(&self, req: ReproduceRequest) -> Result<ReproduceOutcome, EngineError> {
        let name = names::parse(&req.name, true)?;
        let (head, rev) = self.resolve(&name, req.revision).await?;
        let cached = self.cached_model(&head, rev).await?;
        let model = cached.model.clone();
        let mut params = req.params;
        split_flat_hulls(&mut params.obstacles, model.dim)?;
        validate_reproduce(&params, model.dim, &self.inner.limits)?;
        let model_dim = model.dim;
        if req.whole_arm && cached.robot.is_none() {
            return Err(EngineError::FailedPrecondition(format!(
                "skill {} has no robot binding; whole_arm checks need one (set `robot` at CreateSkill)",
                head.id
            )));
        }
        // Whole-arm check (crate::robot): the obstacles are kept for after planning.
        let arm_request = if req.whole_arm {
            cached.robot.clone().map(|r| (r, params.obstacles.clone()))
        } else {
            None
        };
        let permit = self
            .inner
            .plan_slots
            .clone()
            .acquire_owned()
            .await
            .map_err(|e| EngineError::Internal(e.to_string()))?;
        let started = Instant::now();
        let planning = tracing::info_span!(
            "planning",
            obstacles = params.obstacles.len(),
            steps = params.steps
        );
        let result = tokio::task::spawn_blocking(move || {
            let _permit = permit;
            let _entered = planning.enter();
            std::panic::catch_unwind(AssertUnwindSafe(|| lfd_plan::reproduce(&model, &params)))
        })
        .await
        .map_err(|e| EngineError::Internal(format!("planning task failed: {e}")))?;
        let reproduce_seconds = started.elapsed().as_secs_f64();
        let reproduction = match result {
            Ok(r) => r?,
            Err(p) => {
                return Err(EngineError::Internal(format!(
                    "planning failed unexpectedly: {}",
                    panic_message(p.as_ref())
                )));
            }
        };
        if let Some(m) = &self.inner.metrics {
            m.reproduction(&reproduction.verification, reproduce_seconds);
        }
        let arm = match arm_request {
            Some((robot, obstacles)) => Some(
                crate::robot::whole_arm_check(
                    &robot,
                    model_dim,
                    &reproduction.trajectory,
                    &obstacles,
                )
                .map_err(EngineError::FailedPrecondition)?,
            ),
            None => None,
        };
        Ok(ReproduceOutcome {
            reproduction,
            arm,
            revision: rev,
            train_seconds: cached.train_seconds,
            reproduce_seconds,
        })
    }

    /// The trained model of a skill revision (cached).
    pub async fn model(&self, name: &str, revision: u64) -> Result<Arc<TrainedModel>, EngineError> {
        let name = names::parse(name, true)?;
        let (head, rev) = self.resolve(&name, revision).await?;
        Ok(self.cached_model(&head, rev).await?.model.clone())
    }

    async fn cached_model(
        &self,
        head: &SkillHead,
        rev: u64,
    ) -> Result<Arc<CachedModel>, EngineError> {
        let key = (head.id.clone(), head.create_time_ms, rev);
        if let Some(c) = self
            .inner
            .cache
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .get(&key)
        {
            return Ok(c.clone());
        }
        let record = self.store_ref().get(&head.id, Some(rev)).await?;
        let Some(model) = record.model else {
            let what = if record.demonstrations.is_empty() {
                "has no demonstrations; upload demonstrations and train it first"
            } else {
                "is not trained on its current demonstrations; call TrainSkill first"
            };
            return Err(EngineError::FailedPrecondition(format!(
                "skill {} revision {} {what}",
                record.id, record.revision
            )));
        };
        let entry = Arc::new(CachedModel {
            model: Arc::new(model),
            train_seconds: record.train_seconds,
            robot: record.robot,
        });
        let mut cache = self.inner.cache.lock().unwrap_or_else(|p| p.into_inner());
        if cache.len() >= self.inner.limits.model_cache_entries.max(1)
            && let Some(k) = cache.keys().next().cloned()
        {
            cache.remove(&k);
        }
        cache.insert(key, entry.clone());
        Ok(entry)
    }
}
