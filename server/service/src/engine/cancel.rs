//! Cancellation of long operations (client gone, deadline passed) and the
//! unwinding used to stop the learner in the middle of EM.
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::EngineError;

/// Cancellation of a long operation: set by the caller (client gone) or by a
/// deadline. Cheap to clone; all clones share the flag.
#[derive(Debug, Clone, Default)]
pub struct CancelToken {
    flag: Arc<AtomicBool>,
    deadline: Option<Instant>,
}

impl CancelToken {
    /// A token that is never cancelled unless [`CancelToken::cancel`] is called.
    pub fn new() -> Self {
        Self::default()
    }
    /// A token that also expires after `timeout`.
    pub fn with_timeout(timeout: Option<Duration>) -> Self {
        Self {
            flag: Arc::default(),
            deadline: timeout.map(|t| Instant::now() + t),
        }
    }
    /// Cancels.
    pub fn cancel(&self) {
        self.flag.store(true, Ordering::SeqCst);
    }
    /// Why the operation must stop, if it must.
    pub fn check(&self) -> Result<(), EngineError> {
        if self.flag.load(Ordering::SeqCst) {
            return Err(EngineError::Cancelled(
                "the request was cancelled (client went away); nothing was stored".into(),
            ));
        }
        if self.deadline.is_some_and(|d| Instant::now() >= d) {
            return Err(EngineError::DeadlineExceeded(
                "the request's deadline passed before it finished; nothing was stored; retry with a longer deadline".into(),
            ));
        }
        Ok(())
    }
}

/// Marker payload used to unwind out of the learner when cancelled.
pub(super) struct CancelUnwind;

/// The message of a caught panic payload.
pub(super) fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "unknown panic".into()
    }
}
