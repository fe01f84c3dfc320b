//! Track: re-planning a skill while the scene moves, over one stream of
//! scene updates (`lfd_plan::track`).
//!
//! - Opening resolves the skill (alias, revision), takes its model from the
//!   cache, validates the request like a Reproduce and plans from rest at
//!   t = 0 on the blocking pool.
//! - Updates are read as fast as they arrive into a latest-wins slot
//!   ([`Coalescer`]): at most one update waits while another is planned,
//!   whatever the client's rate; the answer counts those it superseded.
//! - Each stream has its own planning thread, which waits for the slot and
//!   plans under one of the engine's planning slots, so tracking shares the
//!   planner's capacity with Reproduce. An update thus costs two thread
//!   wake-ups in the server (reader → planner → sender) instead of the four
//!   of a hop through the async runtime and the blocking pool; on a loaded
//!   2-core machine each wake-up can wait for a scheduler time slice, which
//!   is what the latency's tail is made of.
//! - A malformed update ends the stream with its error; the client closing
//!   its side ends the stream after the last answer.
use std::panic::AssertUnwindSafe;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use futures::{Stream, StreamExt};
use lfd_plan::track::{Coalescer, SceneUpdate, TrackAnswer, TrackSetup, Tracker};
use tokio::sync::mpsc;
use tracing::Instrument;

use super::Engine;
use super::cancel::panic_message;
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

/// How often the planning thread looks whether the client still listens
/// while no update comes.
const IDLE_CHECK: Duration = Duration::from_millis(100);

/// What the planner does next.
enum Step {
    Plan((Pending, u32)),
    Fail(EngineError),
    End,
}

/// What the reader saw last: the stream went on, ended, or failed.
#[derive(Debug, Default)]
struct Inbound {
    slot: Coalescer<Pending>,
    ended: bool,
    error: Option<EngineError>,
}

/// The slot shared by the reader task and the planning thread.
#[derive(Debug, Default)]
struct Shared {
    inbound: Mutex<Inbound>,
    wake: Condvar,
}

impl Shared {
    fn lock(&self) -> std::sync::MutexGuard<'_, Inbound> {
        self.inbound.lock().unwrap_or_else(|p| p.into_inner())
    }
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
        let stream_slot = StreamSlot::take(
            &self.inner.track_streams,
            self.inner.limits.max_track_streams,
        )?;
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
        let shared = Arc::new(Shared::default());
        // Both tasks belong to the call's span (traces, log lines).
        let span = tracing::Span::current();
        let reader = tokio::spawn(
            read_updates(updates, shared.clone(), self.inner.limits.max_obstacles)
                .instrument(span.clone()),
        );
        let engine = self.clone();
        let runtime = tokio::runtime::Handle::current();
        let abort = reader.abort_handle();
        std::thread::Builder::new()
            .name("lfd-track".into())
            .spawn(move || {
                let _slot = stream_slot;
                let _entered = span.enter();
                engine.answer_updates(&runtime, tracker, dim, revision, &shared, &tx);
                abort.abort();
            })
            .map_err(|e| {
                reader.abort();
                EngineError::ResourceExhausted(format!("cannot start a planning thread: {e}"))
            })?;
        Ok(rx)
    }

    /// Plans the latest update whenever one is waiting, until the updates
    /// end, fail, or the client stops listening. Runs on the stream's own
    /// thread, outside the runtime.
    fn answer_updates(
        &self,
        runtime: &tokio::runtime::Handle,
        mut tracker: Tracker,
        dim: usize,
        revision: u64,
        shared: &Shared,
        tx: &mpsc::Sender<Result<TrackReply, EngineError>>,
    ) {
        loop {
            let step = {
                let mut st = shared.lock();
                loop {
                    if let Some(n) = st.slot.take() {
                        break Step::Plan(n);
                    } else if let Some(e) = st.error.take() {
                        break Step::Fail(e);
                    } else if st.ended || tx.is_closed() {
                        break Step::End;
                    }
                    st = shared
                        .wake
                        .wait_timeout(st, IDLE_CHECK)
                        .unwrap_or_else(|p| p.into_inner())
                        .0;
                }
            };
            let ((sequence, received, mut update), superseded) = match step {
                Step::Plan(n) => n,
                Step::Fail(e) => {
                    let _ = tx.blocking_send(Err(e));
                    return;
                }
                Step::End => return,
            };
            let update_t = update.t;
            let planned = split_flat_hulls(&mut update.obstacles, dim).and_then(|()| {
                let _permit = runtime
                    .block_on(self.inner.plan_slots.acquire())
                    .map_err(|e| EngineError::Internal(e.to_string()))?;
                match std::panic::catch_unwind(AssertUnwindSafe(|| tracker.update(&update))) {
                    Ok(r) => r.map_err(EngineError::from),
                    Err(p) => Err(EngineError::Internal(format!(
                        "tracking failed unexpectedly: {}",
                        panic_message(p.as_ref())
                    ))),
                }
            });
            let reply = planned.map(|answer| TrackReply {
                sequence,
                update_t,
                answer,
                superseded,
                latency_s: received.elapsed().as_secs_f64(),
                revision,
            });
            let failed = reply.is_err();
            if tx.blocking_send(reply).is_err() || failed {
                return;
            }
        }
    }
}

/// One of the bounded number of open Track streams, given back on drop.
struct StreamSlot(Arc<AtomicUsize>);

impl StreamSlot {
    fn take(open: &Arc<AtomicUsize>, max: usize) -> Result<Self, EngineError> {
        let taken = open.fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| {
            (n < max).then_some(n + 1)
        });
        match taken {
            Ok(_) => Ok(Self(open.clone())),
            Err(n) => Err(EngineError::ResourceExhausted(format!(
                "{n} Track streams are open, the most this server allows; retry when one ends"
            ))),
        }
    }
}

impl Drop for StreamSlot {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::AcqRel);
    }
}

/// Reads updates into the latest-wins slot, numbering them from 1.
async fn read_updates<S>(mut updates: S, shared: Arc<Shared>, max_obstacles: usize)
where
    S: Stream<Item = Result<SceneUpdate, EngineError>> + Unpin,
{
    let mut sequence = 0u64;
    loop {
        let item = updates.next().await;
        let more = {
            let mut st = shared.lock();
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
        shared.wake.notify_one();
        if !more {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use futures::stream;

    #[test]
    fn open_streams_are_bounded_and_given_back() {
        let open = Arc::new(AtomicUsize::new(0));
        let a = StreamSlot::take(&open, 2).unwrap();
        let b = StreamSlot::take(&open, 2).unwrap();
        match StreamSlot::take(&open, 2) {
            Err(EngineError::ResourceExhausted(m)) => assert!(m.contains("2 Track streams")),
            other => panic!("a third stream was not refused: {:?}", other.map(|_| ())),
        }
        drop(a);
        assert_eq!(open.load(Ordering::Acquire), 1);
        let _c = StreamSlot::take(&open, 2).unwrap();
        drop(b);
        assert_eq!(open.load(Ordering::Acquire), 1);
    }

    #[tokio::test]
    async fn a_failed_update_stream_ends_the_answers() {
        let shared = Arc::new(Shared::default());
        let updates = stream::iter(vec![
            Ok(SceneUpdate {
                t: 0.01,
                obstacles: vec![],
                velocities: vec![],
                position: None,
            }),
            Err(EngineError::InvalidArgument("bad".into())),
        ]);
        read_updates(updates, shared.clone(), 256).await;
        let mut st = shared.lock();
        assert!(st.slot.is_pending());
        assert_eq!(st.slot.received(), 1);
        assert_eq!(
            st.error.take(),
            Some(EngineError::InvalidArgument("bad".into()))
        );
    }
}
