//! Reproduce: the trained model from the cache (or the store), planning on
//! the blocking pool bounded by the planning slots, the optional whole-arm plan.
use std::collections::HashMap;
use std::panic::AssertUnwindSafe;
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Instant;

use lfd_learn::TrainedModel;
use lfd_plan::whole_arm::{ArmError, WholeArm, WholeArmError, reproduce_whole_arm};
use lfd_store::{RobotBinding, SkillHead};

use super::cancel::panic_message;
use super::validate::{split_flat_hulls, validate_reproduce};
use super::{Engine, ReproduceOutcome, ReproduceRequest};
use crate::EngineError;
use crate::names;

#[derive(Debug)]
pub(crate) struct CachedModel {
    pub(super) model: Arc<TrainedModel>,
    train_seconds: f64,
    robot: Option<RobotBinding>,
    /// The binding's whole-arm planner, built on first use.
    arm: OnceLock<Result<Arc<WholeArm>, crate::robot::RobotError>>,
}

impl CachedModel {
    fn whole_arm(
        &self,
        dimension: usize,
    ) -> Option<Result<Arc<WholeArm>, crate::robot::RobotError>> {
        let robot = self.robot.as_ref()?;
        Some(
            self.arm
                .get_or_init(|| crate::robot::whole_arm_for(robot, dimension).map(Arc::new))
                .clone(),
        )
    }
}

/// Skill id, creation time (a re-created skill never hits an old entry), revision.
type CacheKey = (String, i64, u64);

/// Trained models by (skill, creation time, revision).
pub(crate) type ModelCache = Mutex<HashMap<CacheKey, Arc<CachedModel>>>;

impl Engine {
    /// Runs planning work on the blocking pool under one of the planning
    /// slots (Reproduce and Track share them); a panic becomes INTERNAL,
    /// named by `what`.
    pub(super) async fn plan_blocking<T, E, F>(
        &self,
        what: &'static str,
        work: F,
    ) -> Result<T, EngineError>
    where
        T: Send + 'static,
        E: Into<EngineError> + Send + 'static,
        F: FnOnce() -> Result<T, E> + Send + 'static,
    {
        let permit = self
            .inner
            .plan_slots
            .clone()
            .acquire_owned()
            .await
            .map_err(|e| EngineError::Internal(e.to_string()))?;
        let out = tokio::task::spawn_blocking(move || {
            let _permit = permit;
            std::panic::catch_unwind(AssertUnwindSafe(work))
        })
        .await
        .map_err(|e| EngineError::Internal(format!("{what} task failed: {e}")))?;
        match out {
            Ok(r) => r.map_err(Into::into),
            Err(p) => Err(EngineError::Internal(format!(
                "{what} failed unexpectedly: {}",
                panic_message(p.as_ref())
            ))),
        }
    }

    /// Plans a reproduction of a trained skill.
    pub async fn reproduce(&self, req: ReproduceRequest) -> Result<ReproduceOutcome, EngineError> {
        let name = names::parse(&req.name, true)?;
        let (head, rev) = self.resolve(&name, req.revision).await?;
        let cached = self.cached_model(&head, rev).await?;
        let model = cached.model.clone();
        let mut params = req.params;
        split_flat_hulls(&mut params.obstacles, model.dim)?;
        validate_reproduce(&params, model.dim, &self.inner.limits)?;
        if req.heights.iter().any(Option::is_some) && !req.whole_arm {
            return Err(EngineError::InvalidArgument(
                "obstacle height is for whole-arm requests (set whole_arm)".into(),
            ));
        }
        // Whole-arm planning (lfd_plan::whole_arm): the joints along the task
        // path, bending the path where a link cannot be kept clear otherwise.
        let arm = if req.whole_arm {
            match cached.whole_arm(model.dim) {
                None => {
                    return Err(EngineError::FailedPrecondition(format!(
                        "skill {} has no robot binding; whole_arm requests need one (set `robot` at CreateSkill)",
                        head.id
                    )));
                }
                Some(Err(e)) => return Err(EngineError::FailedPrecondition(e.to_string())),
                Some(Ok(a)) => {
                    // Bad obstacles for the arm are refused before planning.
                    a.obstacles(&params.obstacles, &req.heights)
                        .map_err(arm_error)?;
                    Some((a, req.heights.clone()))
                }
            }
        } else {
            None
        };
        let planning = tracing::info_span!(
            "planning",
            obstacles = params.obstacles.len(),
            steps = params.steps
        );
        let (reproduction, arm, reproduce_seconds) = self
            .plan_blocking("planning", move || {
                let _entered = planning.enter();
                let started = Instant::now();
                let (r, plan) = match &arm {
                    Some((a, heights)) => {
                        let (r, p) = reproduce_whole_arm(&model, &params, a, heights).map_err(
                            |e| match e {
                                WholeArmError::Plan(e) => EngineError::from(e),
                                WholeArmError::Arm(e) => arm_error(e),
                            },
                        )?;
                        (r, Some(p))
                    }
                    None => (lfd_plan::reproduce(&model, &params)?, None),
                };
                Ok::<_, EngineError>((r, plan, started.elapsed().as_secs_f64()))
            })
            .await?;
        if let Some(m) = &self.inner.metrics {
            m.reproduction(&reproduction.verification, reproduce_seconds);
        }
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

    pub(super) async fn cached_model(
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
            arm: OnceLock::new(),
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

/// Whole-arm errors: a bad obstacle is the caller's input, an unreachable path
/// a precondition of the skill's binding.
fn arm_error(e: ArmError) -> EngineError {
    match e {
        ArmError::InvalidObstacle { .. } => EngineError::InvalidArgument(e.to_string()),
        ArmError::Unreachable(_) => EngineError::FailedPrecondition(e.to_string()),
    }
}
