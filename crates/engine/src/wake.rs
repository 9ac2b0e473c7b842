//! [`Wake`]: wakes idle workers when work arrives.

use std::sync::{Condvar, Mutex};
use std::time::Duration;

/// A generation counter and a condition variable: `notify` bumps the generation, `wait`
/// returns when it changed or the timeout passed.
#[derive(Debug, Default)]
pub(crate) struct Wake {
    generation: Mutex<u64>,
    cv: Condvar,
}

impl Wake {
    pub(crate) fn notify(&self) {
        let mut g = self.generation.lock().unwrap_or_else(|e| e.into_inner());
        *g = g.wrapping_add(1);
        self.cv.notify_all();
    }

    /// Waits until notified or `timeout` passes.
    pub(crate) fn wait(&self, timeout: Duration) {
        let g = self.generation.lock().unwrap_or_else(|e| e.into_inner());
        let start = *g;
        let _ = self
            .cv
            .wait_timeout_while(g, timeout, |g| *g == start)
            .unwrap_or_else(|e| e.into_inner());
    }
}
