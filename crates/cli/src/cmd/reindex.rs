//! `tdsearch reindex`: recompute every stored shape's descriptor with the configured
//! parameters, from the stored meshes.

use std::path::PathBuf;
use std::time::Instant;

use tdsearch_engine::Engine;

use super::ingest::compute_pending;
use super::serve::{init_tracing, load_config};

/// Arguments of `tdsearch reindex`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// Data directory (overrides `store.data_dir`). The service must not be running on it.
    #[arg(long, value_name = "DIR")]
    data: Option<PathBuf>,
    /// Configuration file (as for `tdsearch serve`).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Descriptor parameter identifier (overrides `descriptor.spec`).
    #[arg(long, value_name = "SPEC")]
    descriptor: Option<String>,
    /// Threads (default: `workers.count`, 0 = all cores).
    #[arg(long, value_name = "N")]
    threads: Option<usize>,
}

pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    init_tracing("warn");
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
