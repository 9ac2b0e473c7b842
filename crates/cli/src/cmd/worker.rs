//! `tdsearch worker`: a descriptor worker process for a service whose jobs go through NATS
//! JetStream (`serve --queue`). It needs no data directory: jobs, meshes and results travel
//! through NATS, and the primary records the results.

use std::io::Write as _;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context as _;
use tdsearch_engine::RemoteWorkers;

use crate::cmd::serve::{init_tracing, load_config};

/// How long a stopping worker waits for the jobs it is computing before giving them back.
const STOP_GRACE: Duration = Duration::from_secs(10);

/// Arguments of `tdsearch worker`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// NATS server URL(s), comma-separated `nats://HOST:4222` (overrides `queue.url`).
    #[arg(long, value_name = "URL")]
    queue: Option<String>,
    /// Threads computing descriptors (overrides `workers.count`; 0 = all cores).
    #[arg(long, value_name = "N")]
    threads: Option<usize>,
    /// Configuration file (TOML) layered over the embedded defaults, as for `serve`; the
    /// worker reads `[queue]`, `[workers]` and `[limits]`.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
}

// By value: `main` dispatches every subcommand as `run(Args)`.
#[allow(clippy::needless_pass_by_value)]
pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    let mut config = load_config(args.config.as_deref(), None)?;
    if let Some(q) = &args.queue {
        config.queue.url.clone_from(q);
    }
    if let Some(t) = args.threads {
        config.workers.count = t;
    }
    config.validate()?;
    let nats = config
        .nats_options()
        .context("no queue to work for: give --queue nats://HOST:4222 or set queue.url")?;
    let limits = config.engine_options()?.limits;
    init_tracing("info");
    let urls = nats.urls.join(",");
    // Each descriptor is computed in a child process of this binary (`__compute-job`), so a
    // crash is the job's and killing this process never fails one.
    let exe = std::env::current_exe().context("locating the tdsearch binary")?;
    let workers = RemoteWorkers::start(nats, config.worker_count(), limits, Some(&exe))?;
    println!("tdsearch worker: {} threads on {urls}", workers.len());
    let _ = std::io::stdout().flush();
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the signal runtime")?;
    runtime.block_on(tdsearch_server::wait_for_signal());
    tracing::info!("stopping: finishing the jobs being computed");
    if !workers.stop(STOP_GRACE) {
        tracing::warn!("jobs still computing were given back to the queue");
    }
    Ok(())
}
