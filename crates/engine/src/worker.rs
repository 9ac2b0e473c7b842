//! [`WorkerPool`]: dedicated threads that claim jobs and compute descriptors off any async
//! runtime.

use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::engine::Engine;

/// How long an idle worker sleeps before polling the queue again (it is also woken on submit).
const POLL_INTERVAL: Duration = Duration::from_millis(500);
/// How long a worker waits after a store error before trying again.
const ERROR_BACKOFF: Duration = Duration::from_millis(500);

/// A fixed number of worker threads looping claim -> compute -> complete/fail.
#[derive(Debug)]
pub struct WorkerPool {
    engine: Engine,
    threads: Vec<JoinHandle<()>>,
}

impl WorkerPool {
    /// Starts `n` worker threads (none when `n` is 0: jobs then stay queued).
    pub fn start(engine: Engine, n: usize) -> std::io::Result<Self> {
        let mut threads = Vec::with_capacity(n);
        for i in 0..n {
            let engine = engine.clone();
            let handle = std::thread::Builder::new()
                .name(format!("tdsearch-worker-{i}"))
                .spawn(move || work(&engine))?;
            threads.push(handle);
        }
        tracing::info!(workers = threads.len(), "worker pool started");
        Ok(Self { engine, threads })
    }

    /// Number of threads.
    pub fn len(&self) -> usize {
        self.threads.len()
    }

    /// True when the pool has no threads.
    pub fn is_empty(&self) -> bool {
        self.threads.is_empty()
    }

    /// Asks every worker to stop after its current job and waits up to `grace` for them.
    /// Returns false if some worker was still computing then (its job stays in flight in the
    /// store and is requeued by recovery at the next start).
    pub fn stop(self, grace: Duration) -> bool {
        self.engine.request_stop();
        let deadline = Instant::now() + grace;
        let mut all = true;
        for t in self.threads {
            while !t.is_finished() && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(20));
            }
            if t.is_finished() {
                let _ = t.join();
            } else {
                all = false;
            }
        }
        all
    }
}

fn work(engine: &Engine) {
    while !engine.stopping() {
        match engine.process_next() {
            Ok(Some(p)) => match &p.outcome {
                Ok(secs) => {
                    metrics::counter!("tdsearch_jobs_completed_total").increment(1);
                    tracing::debug!(shape = %p.shape_id, secs, "descriptor computed");
                }
                Err(_) => metrics::counter!("tdsearch_jobs_failed_total").increment(1),
            },
            Ok(None) => engine.wait_for_work(POLL_INTERVAL),
            Err(e) => {
                tracing::error!(error = %e, "worker: store error");
                std::thread::sleep(ERROR_BACKOFF);
            }
        }
    }
}
