//! `tdsearch restore`: a new data directory from a snapshot (`POST /v1/snapshots`), so a
//! service started on it answers exactly as the one snapshotted did at that moment.

use std::path::PathBuf;

use anyhow::Context;

/// Arguments of `tdsearch restore`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// The snapshot file (`GET /v1/snapshots/{name}`).
    #[arg(value_name = "SNAPSHOT")]
    snapshot: PathBuf,
    /// The new data directory: must not exist or be empty.
    #[arg(long, value_name = "DIR")]
    data: PathBuf,
}

#[allow(clippy::needless_pass_by_value)] // every subcommand's run takes its Args
pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    let file = std::fs::File::open(&args.snapshot)
        .with_context(|| format!("cannot open {}", args.snapshot.display()))?;
    let (store, info) = tdsearch_store::Store::restore(file, &args.data).with_context(|| {
        format!("restoring {} into {}", args.snapshot.display(), args.data.display())
    })?;
    store.flush()?;
    println!(
        "restored {} shapes ({} mesh files, schema {}, taken at {} ms since the epoch) into {}",
        info.shapes,
        info.blobs,
        info.schema_version,
        info.created_at_ms,
        args.data.display()
    );
    Ok(())
}
