//! [`Gate`]: a first-come, first-served bound on the searches that run at once.
//!
//! A search is CPU work on one blocking thread. Without a bound, 64 concurrent requests are 64
//! runnable threads on a 2-core machine: the kernel shares the cores among them (and the
//! HTTP threads, and any load generator on the same host), so every search takes 32 times its
//! CPU time and the unlucky ones far more (p99 1.7 s against a mean of 75 ms at 1M shapes,
//! docs/INDEX.md). Through the gate at most `permits` searches run; the rest wait, blocked,
//! in arrival order, so a search's latency is its wait in line plus its own CPU time.
//!
//! The hand-off is direct: a leaving search passes its permit to the longest waiter, which
//! is then the only thread woken (no thundering herd, no barging).
//!
//! A search whose caller has stopped waiting ([`Interest`]: the client closed the connection,
//! or the request timed out) still takes its place in line, but leaves as soon as its turn
//! comes, without doing its work: under overload the line holds searches whose clients gave
//! up, and running them would spend the cores on answers no one reads while the live ones
//! wait longer still.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};

/// Whether the caller of a search still waits for its answer. The default is always
/// interested (the command line, tests); the server gives each search one it loses when the
/// request's future is dropped ([`Interest::guarded`]).
#[derive(Debug, Clone, Default)]
pub struct Interest(Option<Arc<AtomicBool>>);

/// Loses its [`Interest`] when dropped.
#[derive(Debug)]
pub struct InterestGuard(Arc<AtomicBool>);

impl Interest {
    /// An interest that lasts as long as the returned guard: drop the guard where the caller
    /// stops waiting (the server keeps it in the request's future).
    pub fn guarded() -> (Interest, InterestGuard) {
        let lost = Arc::new(AtomicBool::new(false));
        (Interest(Some(Arc::clone(&lost))), InterestGuard(lost))
    }

    /// Whether the caller has stopped waiting.
    pub fn is_lost(&self) -> bool {
        self.0.as_ref().is_some_and(|l| l.load(Ordering::Relaxed))
    }
}

impl Drop for InterestGuard {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
    }
}

/// Two interests are equal when they are the same (or both the default).
impl PartialEq for Interest {
    fn eq(&self, o: &Self) -> bool {
        match (&self.0, &o.0) {
            (None, None) => true,
            (Some(a), Some(b)) => Arc::ptr_eq(a, b),
            _ => false,
        }
    }
}
impl Eq for Interest {}

/// The gate (cheap to share: the engine holds one).
#[derive(Debug)]
pub(crate) struct Gate {
    state: Mutex<State>,
}

#[derive(Debug)]
struct State {
    free: usize,
    waiting: VecDeque<Arc<Waiter>>,
}

#[derive(Debug, Default)]
struct Waiter {
    admitted: Mutex<bool>,
    woken: Condvar,
}

/// A permit: the search it admitted runs until this is dropped.
#[derive(Debug)]
pub(crate) struct Turn<'a>(&'a Gate);

impl Gate {
    /// A gate admitting `permits` at once (at least 1).
    pub(crate) fn new(permits: usize) -> Self {
        let permits = permits.max(1);
        Gate { state: Mutex::new(State { free: permits, waiting: VecDeque::new() }) }
    }

    fn state(&self) -> std::sync::MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Waits for a turn (blocking: call from a blocking thread), in arrival order.
    pub(crate) fn enter(&self) -> Turn<'_> {
        let waiter = {
            let mut s = self.state();
            if s.free > 0 && s.waiting.is_empty() {
                s.free -= 1;
                return Turn(self);
            }
            let w = Arc::new(Waiter::default());
            s.waiting.push_back(Arc::clone(&w));
            w
        };
        let mut admitted = waiter.admitted.lock().unwrap_or_else(|e| e.into_inner());
        while !*admitted {
            admitted = waiter.woken.wait(admitted).unwrap_or_else(|e| e.into_inner());
        }
        Turn(self)
    }

    fn leave(&self) {
        let next = {
            let mut s = self.state();
            match s.waiting.pop_front() {
                Some(w) => w,
                None => {
                    s.free += 1;
                    return;
                }
            }
        };
        // The permit passes to `next` without going back to `free`.
        *next.admitted.lock().unwrap_or_else(|e| e.into_inner()) = true;
        next.woken.notify_one();
    }
}

impl Drop for Turn<'_> {
    fn drop(&mut self) {
        self.0.leave();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::time::Duration;

    #[test]
    fn at_most_permits_run_at_once_and_all_get_through() {
        let gate = Gate::new(2);
        let running = AtomicUsize::new(0);
        let most = AtomicUsize::new(0);
        let done = AtomicUsize::new(0);
        std::thread::scope(|s| {
            for _ in 0..16 {
                s.spawn(|| {
                    for _ in 0..20 {
                        let _turn = gate.enter();
                        let now = running.fetch_add(1, Ordering::SeqCst) + 1;
                        most.fetch_max(now, Ordering::SeqCst);
                        std::thread::sleep(Duration::from_micros(200));
                        running.fetch_sub(1, Ordering::SeqCst);
                        done.fetch_add(1, Ordering::SeqCst);
                    }
                });
            }
        });
        assert_eq!(done.load(Ordering::SeqCst), 16 * 20);
        assert_eq!(most.load(Ordering::SeqCst), 2, "the bound is reached and never passed");
        assert_eq!(gate.state().free, 2, "every permit came back");
    }

    #[test]
    fn an_interest_is_lost_when_its_guard_is_dropped_and_the_default_never_is() {
        let (interest, guard) = Interest::guarded();
        let copy = interest.clone();
        assert!(!interest.is_lost());
        assert_eq!(interest, copy);
        assert_ne!(interest, Interest::default());
        drop(guard);
        assert!(interest.is_lost() && copy.is_lost());
        assert!(!Interest::default().is_lost());
    }

    #[test]
    fn waiters_are_admitted_in_arrival_order() {
        let gate = Gate::new(1);
        let order = Mutex::new(Vec::new());
        let first = gate.enter();
        std::thread::scope(|s| {
            for i in 0..6 {
                let (gate, order) = (&gate, &order);
                s.spawn(move || {
                    let _turn = gate.enter();
                    order.lock().unwrap().push(i);
                });
                // Wait until thread i is in line before starting the next one.
                while gate.state().waiting.len() < i + 1 {
                    std::thread::yield_now();
                }
            }
            drop(first);
        });
        assert_eq!(*order.lock().unwrap(), vec![0, 1, 2, 3, 4, 5]);
    }
}
