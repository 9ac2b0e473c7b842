//! `tdsearch reindex`: recompute every stored shape's descriptor with the configured
//! parameters, from the stored meshes; or, with `--server URL`, have a running service do it
//! (`POST /v1/reindex`, an admin key) with its own workers and configured descriptor.

use std::path::PathBuf;
use std::time::Instant;

use tdsearch_engine::Engine;

use super::ingest::compute_pending;
use super::serve::{init_tracing, load_config};

/// Arguments of `tdsearch reindex`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// Data directory (overrides `store.data_dir`). The service must not be running on it.
    #[arg(long, value_name = "DIR", conflicts_with = "server")]
    data: Option<PathBuf>,
    /// Reindex the running service at this URL (`http://host:port`) with its configured
    /// descriptor instead of opening a data directory: nothing needs stopping.
    #[arg(long, value_name = "URL")]
    server: Option<String>,
    /// API key for `--server` (an admin key); default: the `TDSEARCH_API_KEY` variable.
    #[arg(long, value_name = "KEY", env = "TDSEARCH_API_KEY", hide_env_values = true)]
    api_key: Option<String>,
    /// With `--server`: wait until the service's job queue is empty.
    #[arg(long, requires = "server")]
    wait: bool,
    /// Configuration file (as for `tdsearch serve`).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Descriptor parameter identifier (overrides `descriptor.spec`). Not with `--server`:
    /// a service reindexes to the descriptor it is configured with.
    #[arg(long, value_name = "SPEC", conflicts_with = "server")]
    descriptor: Option<String>,
    /// Threads (default: `workers.count`, 0 = all cores).
    #[arg(long, value_name = "N", conflicts_with = "server")]
    threads: Option<usize>,
}

pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    init_tracing("warn");
    if let Some(url) = &args.server {
        return run_remote(&args, url);
    }
    let mut config = load_config(args.config.as_deref(), args.data.as_deref())?;
    if let Some(d) = args.descriptor {
        config.descriptor.spec = d;
    }
    let start = Instant::now();
    // No queries here: no approximate index to build.
    let mut opts = config.engine_options()?;
    opts.ann.min_vectors = 0;
    let engine = Engine::open(&opts)?;
    let spec_id = engine.spec_id().to_string();
    let queued = engine.queue().requeue_all(&spec_id)?;
    engine.store().flush()?;
    println!("queued {queued} shapes for descriptor {spec_id}");
    let threads = match args.threads.unwrap_or(config.workers.count) {
        0 => config.worker_count(),
        n => n,
    };
    let pending = engine.queue().depth()?;
    let (done, failed) = compute_pending(&engine, pending, threads)?;
    println!(
        "recomputed {done} descriptors ({failed} failed) in {:.1} s",
        start.elapsed().as_secs_f64()
    );
    Ok(())
}

/// `reindex --server`: `POST /v1/reindex`, then with `--wait` until the queue is empty.
fn run_remote(args: &Args, url: &str) -> anyhow::Result<()> {
    let start = Instant::now();
    let remote = super::remote::Remote::connect(url, args.api_key.clone())?;
    let v = remote.post("/v1/reindex", 202)?;
    let descriptor = v["descriptor_id"].as_str().unwrap_or("?");
    let queued = v["queued"].as_u64().unwrap_or(0);
    let shapes = v["shapes"].as_u64().unwrap_or(0);
    println!("queued {queued} of {shapes} shapes for descriptor {descriptor}");
    if args.wait {
        let timeout = std::time::Duration::from_secs(24 * 3600);
        loop {
            let depth = remote.queue_depth()?;
            if depth == 0 {
                break;
            }
            if start.elapsed() > timeout {
                anyhow::bail!("{depth} jobs were still queued after {} s", timeout.as_secs());
            }
            std::thread::sleep(std::time::Duration::from_millis(500));
        }
        println!("the service's queue is empty after {:.1} s", start.elapsed().as_secs_f64());
    }
    Ok(())
}
