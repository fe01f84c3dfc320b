//! Coalescing of scene updates that arrive faster than they can be
//! planned: one pending slot, the latest update wins. Memory stays bounded
//! whatever the client's rate; every superseded update is counted.

/// A latest-wins slot.
#[derive(Debug)]
pub struct Coalescer<T> {
    pending: Option<T>,
    superseded_since_take: u32,
    received: u64,
    superseded: u64,
}

impl<T> Default for Coalescer<T> {
    fn default() -> Self {
        Self {
            pending: None,
            superseded_since_take: 0,
            received: 0,
            superseded: 0,
        }
    }
}

impl<T> Coalescer<T> {
    /// Offers an update; returns the one it superseded, if any.
    pub fn offer(&mut self, update: T) -> Option<T> {
        self.received += 1;
        let old = self.pending.replace(update);
        if old.is_some() {
            self.superseded += 1;
            self.superseded_since_take += 1;
        }
        old
    }

    /// Takes the latest update and how many were superseded since the
    /// previous take.
    pub fn take(&mut self) -> Option<(T, u32)> {
        let u = self.pending.take()?;
        let n = std::mem::take(&mut self.superseded_since_take);
        Some((u, n))
    }

    /// Whether an update is waiting.
    pub fn is_pending(&self) -> bool {
        self.pending.is_some()
    }

    /// Updates offered so far.
    pub fn received(&self) -> u64 {
        self.received
    }

    /// Updates superseded before they were taken.
    pub fn superseded(&self) -> u64 {
        self.superseded
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn latest_wins() {
        let mut c = Coalescer::default();
        assert!(c.take().is_none());
        assert_eq!(c.offer(1), None);
        assert_eq!(c.offer(2), Some(1));
        assert_eq!(c.offer(3), Some(2));
        assert_eq!(c.take(), Some((3, 2)));
        assert!(!c.is_pending());
        c.offer(4);
        assert_eq!(c.take(), Some((4, 0)));
        assert_eq!((c.received(), c.superseded()), (4, 2));
    }

    proptest! {
        /// Whatever the interleaving: at most one update is held, every
        /// update is either taken or counted as superseded, and what is
        /// taken is always the newest offered so far.
        #[test]
        fn bounded_and_accounted(ops in proptest::collection::vec(any::<bool>(), 0..200)) {
            let mut c = Coalescer::default();
            let mut next = 0u64;
            let mut taken = 0u64;
            for offer in ops {
                if offer {
                    c.offer(next);
                    next += 1;
                } else if let Some((u, _)) = c.take() {
                    prop_assert_eq!(u, next - 1);
                    taken += 1;
                }
            }
            let held = u64::from(c.is_pending());
            prop_assert_eq!(taken + c.superseded() + held, c.received());
        }
    }
}
