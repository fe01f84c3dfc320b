//! Track: re-planning a skill while the scene moves, over one stream of
//! scene updates (`lfd_plan::track`).
//!
//! - Opening resolves the skill (alias, revision), takes its model from the
//!   cache, validates the request like a Reproduce and plans from rest at
//!   t = 0 on the blocking pool.
//! - Updates are read as fast as they arrive into a latest-wins slot
//!   ([`Coalescer`]): at most one update waits while another is planned,
//!   whatever the client's rate; the answer counts those it superseded.
//! - Each plan runs on the blocking pool under one of the engine's
//!   planning slots, so tracking shares the planner's capacity with
//!   Reproduce.
//! - A malformed update ends the stream with its error; the client closing
//!   its side ends the stream after the last answer.
use std::sync::{Arc, Mutex};
use std::time::Instant;

use futures::{Stream, StreamExt};
use lfd_plan::track::{Coalescer, SceneUpdate, TrackAnswer, TrackSetup, Tracker};
use tokio::sync::{Notify, mpsc};
use tracing::Instrument;

use super::Engine;
use super::validate::{split_flat_hulls, validate_reproduce};
use crate::EngineError;
use crate::names;

/// How a Track stream is opened, on domain types.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackOpen {
    /// `skills/{id}`, `{id}` or `skills/{id}@{alias}`.
    pub name: String,
    /// Revision (0 = latest or the alias target).
    pub revision: u64,
    /// The tracker's request (defaults already applied).
    pub setup: TrackSetup,
}

/// One answer of a Track stream.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackReply {
    /// 0 = the opening, n = the n-th update.
    pub sequence: u64,
    /// Time of the update answered (0 for the opening), seconds.
    pub update_t: f64,
    /// The plan.
    pub answer: TrackAnswer,
    /// Updates superseded since the previous answer.
    pub superseded: u32,
    /// From receiving the message to the answer, seconds.
    pub latency_s: f64,
    /// Revision of the skill used.
    pub revision: u64,
}

/// Largest number of answers queued for a client that reads slowly; the
/// planner then waits, and updates keep coalescing meanwhile.
const ANSWER_QUEUE: usize = 8;

/// An update as it waits in the slot: its number, when it arrived, what it says.
type Pending = (u64, Instant, SceneUpdate);

/// What the planner does next.
enum Step {
    Plan((Pending, u32)),
    Fail(EngineError),
    End,
    Wait,
}

/// What the reader saw last: the stream went on, ended, or failed.
#[derive(Debug, Default)]
struct Inbound {
    slot: Coalescer<Pending>,
    ended: bool,
    error: Option<EngineError>,
}

impl Engine {
    /// Opens a Track stream: the first answer (the plan at t = 0), and the
    /// stream of answers to `updates`.
    ///
    /// Errors before the first answer (unknown skill, untrained skill, bad
    /// parameters) are returned here; later ones end the returned stream.
    pub async fn track<S>(
        &self,
        open: TrackOpen,
        received: Instant,
        updates: S,
    ) -> Result<mpsc::Receiver<Result<TrackReply, EngineError>>, EngineError>
    where
        S: Stream<Item = Result<SceneUpdate, EngineError>> + Send + Unpin + 'static,
    {
        let name = names::parse(&open.name, true)?;
        let (head, revision) = self.resolve(&name, open.revision).await?;
        let model = self.cached_model(&head, revision).await?.model.clone();
        let dim = model.dim;
        let mut setup = open.setup;
        split_flat_hulls(&mut setup.params.obstacles, dim)?;
        validate_reproduce(&setup.params, dim, &self.inner.limits)?;
        let (tracker, answer) = self
            .plan_blocking("tracking", move || Tracker::start(model, &setup))
            .await?;
        let first = TrackReply {
            sequence: 0,
            update_t: 0.0,
            answer,
            superseded: 0,
            latency_s: received.elapsed().as_secs_f64(),
            revision,
        };
        let (tx, rx) = mpsc::channel(ANSWER_QUEUE);
        // The first answer always fits: the queue is empty.
        let _ = tx.try_send(Ok(first));
        let inbound = Arc::new(Mutex::new(Inbound::default()));
        let wake = Arc::new(Notify::new());
        // Both tasks belong to the call's span (traces, log lines).
        let span = tracing::Span::current();
        let reader = tokio::spawn(
            read_updates(
                updates,
                inbound.clone(),
                wake.clone(),
                self.inner.limits.max_obstacles,
            )
            .instrument(span.clone()),
        );
        let engine = self.clone();
        tokio::spawn(
            async move {
                engine
                    .answer_updates(tracker, dim, revision, inbound, wake, tx)
                    .await;
                reader.abort();
            }
            .instrument(span),
        );
        Ok(rx)
    }

    /// Plans the latest update whenever one is waiting, until the updates
    /// end, fail, or the client stops listening.
    async fn answer_updates(
        &self,
        tracker: Tracker,
        dim: usize,
        revision: u64,
        inbound: Arc<Mutex<Inbound>>,
        wake: Arc<Notify>,
        tx: mpsc::Sender<Result<TrackReply, EngineError>>,
    ) {
        let mut tracker = Some(tracker);
        loop {
            let step = {
                let mut st = inbound.lock().unwrap_or_else(|p| p.into_inner());
                if let Some(n) = st.slot.take() {
                    Step::Plan(n)
                } else if let Some(e) = st.error.take() {
                    Step::Fail(e)
                } else if st.ended {
                    Step::End
                } else {
                    Step::Wait
                }
            };
            let ((sequence, received, mut update), superseded) = match step {
                Step::Plan(n) => n,
                Step::Fail(e) => {
                    let _ = tx.send(Err(e)).await;
                    return;
                }
                Step::End => return,
                Step::Wait => {
                    tokio::select! {
                        _ = wake.notified() => {}
                        _ = tx.closed() => return,
                    }
                    continue;
                }
            };
            let update_t = update.t;
            let planned = match split_flat_hulls(&mut update.obstacles, dim) {
                Err(e) => Err(e),
                Ok(()) => match tracker.take() {
                    // it is put back after every plan; a stream whose plan
                    // failed has ended before it gets here
                    None => Err(EngineError::Internal(
                        "the stream's tracker was lost after a failed plan".into(),
                    )),
                    Some(mut tr) => {
                        self.plan_blocking("tracking", move || {
                            let r = tr.update(&update);
                            r.map(|a| (tr, a))
                        })
                        .await
                    }
                },
            };
            let reply = planned.map(|(tr, answer)| {
                tracker = Some(tr);
                TrackReply {
                    sequence,
                    update_t,
                    answer,
                    superseded,
                    latency_s: received.elapsed().as_secs_f64(),
                    revision,
                }
            });
            let failed = reply.is_err();
            if tx.send(reply).await.is_err() || failed {
                return;
            }
        }
    }
}

/// Reads updates into the latest-wins slot, numbering them from 1.
async fn read_updates<S>(
    mut updates: S,
    inbound: Arc<Mutex<Inbound>>,
    wake: Arc<Notify>,
    max_obstacles: usize,
) where
    S: Stream<Item = Result<SceneUpdate, EngineError>> + Unpin,
{
    let mut sequence = 0u64;
    loop {
        let item = updates.next().await;
        let more = {
            let mut st = inbound.lock().unwrap_or_else(|p| p.into_inner());
            match item {
                Some(Ok(u)) if u.obstacles.len() > max_obstacles => {
                    st.error = Some(EngineError::InvalidArgument(format!(
                        "update {}: at most {max_obstacles} obstacles per update, got {}",
                        sequence + 1,
                        u.obstacles.len()
                    )));
                    false
                }
                Some(Ok(u)) => {
                    sequence += 1;
                    st.slot.offer((sequence, Instant::now(), u));
                    true
                }
                Some(Err(e)) => {
                    st.error = Some(e);
                    false
                }
                None => {
                    st.ended = true;
                    false
                }
            }
        };
        wake.notify_one();
        if !more {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use futures::stream;

    #[tokio::test]
    async fn a_failed_update_stream_ends_the_answers() {
        let inbound = Arc::new(Mutex::new(Inbound::default()));
        let wake = Arc::new(Notify::new());
        let updates = stream::iter(vec![
            Ok(SceneUpdate {
                t: 0.01,
                obstacles: vec![],
                velocities: vec![],
                position: None,
            }),
            Err(EngineError::InvalidArgument("bad".into())),
        ]);
        read_updates(updates, inbound.clone(), wake, 256).await;
        let mut st = inbound.lock().unwrap();
        assert!(st.slot.is_pending());
        assert_eq!(st.slot.received(), 1);
        assert_eq!(
            st.error.take(),
            Some(EngineError::InvalidArgument("bad".into()))
        );
    }
}
