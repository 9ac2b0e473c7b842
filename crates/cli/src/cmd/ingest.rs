//! `tdsearch ingest`: bulk-load meshes through the same store and queue as the service, then
//! compute their descriptors on this machine's cores with a progress bar; or, with
//! `--server URL`, upload them to a running service over its HTTP API (its workers compute).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context as _;
use indicatif::{ProgressBar, ProgressStyle};
use tdsearch_engine::{prepare_mesh, Engine, Ingested, UploadMeta};
use tdsearch_mesh::Format;

use super::serve::{init_tracing, load_config};

/// Arguments of `tdsearch ingest`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// Mesh files, or directories searched recursively for .ply, .off, .obj and .stl files.
    #[arg(required = true, value_name = "DIR_OR_FILES")]
    paths: Vec<PathBuf>,
    /// Data directory (overrides `store.data_dir`). The service must not be running on it.
    #[arg(long, value_name = "DIR", conflicts_with = "server")]
    data: Option<PathBuf>,
    /// Upload to the running service at this URL (`http://host:port`) instead of opening a
    /// data directory: nothing needs stopping; the service's workers compute.
    #[arg(long, value_name = "URL")]
    server: Option<String>,
    /// API key for `--server` (a write key); default: the `TDSEARCH_API_KEY` variable.
    #[arg(long, value_name = "KEY", env = "TDSEARCH_API_KEY", hide_env_values = true)]
    api_key: Option<String>,
    /// With `--server`: wait until every new shape is ready or failed (exit 3 if any failed).
    #[arg(long, requires = "server")]
    wait: bool,
    /// Configuration file (as for `tdsearch serve`).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Label each shape with the name of the directory that contains it.
    #[arg(long)]
    label_from_dir: bool,
    /// Label every shape with this label (overrides --label-from-dir).
    #[arg(long, value_name = "LABEL")]
    label: Option<String>,
    /// Store the shapes in this collection (it must exist: `POST /v1/collections`), described
    /// with its descriptor; default: the `default` collection.
    #[arg(long, value_name = "NAME")]
    collection: Option<String>,
    /// Only store and queue; leave the descriptors to the service's workers.
    #[arg(long, conflicts_with = "server")]
    no_compute: bool,
    /// Threads computing descriptors (default: `workers.count`, 0 = all cores).
    #[arg(long, value_name = "N", conflicts_with = "server")]
    threads: Option<usize>,
}

fn is_mesh(path: &Path) -> bool {
    path.extension().and_then(|e| e.to_str()).and_then(Format::from_extension).is_some()
}

fn collect(paths: &[PathBuf]) -> anyhow::Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for p in paths {
        if p.is_dir() {
            let mut stack = vec![p.clone()];
            while let Some(dir) = stack.pop() {
                let entries = std::fs::read_dir(&dir)
                    .with_context(|| format!("reading directory {}", dir.display()))?;
                for entry in entries {
                    let path = entry?.path();
                    if path.is_dir() {
                        stack.push(path);
                    } else if is_mesh(&path) {
                        out.push(path);
                    }
                }
            }
        } else if p.is_file() {
            out.push(p.clone());
        } else {
            anyhow::bail!("{} is neither a file nor a directory", p.display());
        }
    }
    out.sort();
    out.dedup();
    Ok(out)
}

fn bar(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    let style = ProgressStyle::with_template(
        "{prefix:>9} [{elapsed_precise}] {wide_bar} {pos}/{len} ({eta}) {msg}",
    )
    .unwrap_or_else(|_| ProgressStyle::default_bar());
    pb.set_style(style);
    pb.set_prefix(what.to_string());
    pb
}

/// The label a file gets: `--label`, else its directory's name with `--label-from-dir`.
fn label_of(args: &Args, path: &Path) -> Option<String> {
    args.label.clone().or_else(|| {
        args.label_from_dir
            .then(|| path.parent().and_then(|d| d.file_name()))
            .flatten()
            .map(|d| d.to_string_lossy().into_owned())
    })
}

fn source_metadata(path: &Path) -> serde_json::Map<String, serde_json::Value> {
    let mut metadata = serde_json::Map::new();
    metadata.insert("source".into(), serde_json::Value::String(path.display().to_string()));
    metadata
}

/// `ingest --server`: one upload per file (name, label and `source` metadata as for a data
/// directory), then with `--wait` until every new shape is ready or failed.
fn run_remote(args: &Args, url: &str, files: &[PathBuf]) -> anyhow::Result<()> {
    use super::remote::{Remote, Uploaded};
    let remote = Remote::connect(url, args.api_key.clone())?;
    if let Some(c) = &args.collection {
        // Refused before any upload: every file would be.
        remote.get(&format!("/v1/collections/{c}"))?;
    }
    let start = Instant::now();
    let (mut new, mut duplicates, mut rejected) = (Vec::new(), 0usize, 0usize);
    let pb = bar(files.len() as u64, "uploading");
    for path in files {
        pb.set_message(
            path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
        );
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        let name = path.file_stem().map(|s| s.to_string_lossy().into_owned());
        let label = label_of(args, path);
        let meta = source_metadata(path);
        let collection = args.collection.as_deref();
        match remote.upload(collection, path, &bytes, name.as_deref(), label.as_deref(), &meta)? {
            Uploaded::New(id) => new.push(id),
            Uploaded::Duplicate => duplicates += 1,
            Uploaded::Refused(why) => {
                pb.suspend(|| eprintln!("skipped {}: {why}", path.display()));
                rejected += 1;
            }
        }
        pb.inc(1);
    }
    pb.finish_and_clear();
    println!(
        "stored {} new shapes ({duplicates} duplicates, {rejected} rejected) on {url} in {:.1} s",
        new.len(),
        start.elapsed().as_secs_f64()
    );
    let mut failed = 0;
    if args.wait {
        let pb = bar(new.len() as u64, "computing");
        let (ready, f) =
            remote.wait_all(&new, std::time::Duration::from_secs(3600), |id, why| {
                if let Some(why) = why {
                    pb.suspend(|| eprintln!("failed {id}: {why}"));
                }
                pb.inc(1);
            })?;
        pb.finish_and_clear();
        failed = f;
        println!(
            "computed {ready} descriptors ({failed} failed); total {:.1} s",
            start.elapsed().as_secs_f64()
        );
    }
    if rejected == 0 && failed == 0 {
        return Ok(());
    }
    Err(super::Incomplete(format!(
        "{rejected} of {} files rejected, {failed} descriptors failed (exit code 3)",
        files.len()
    ))
    .into())
}

// By value: `main` dispatches every subcommand as `run(Args)`.
#[allow(clippy::needless_pass_by_value)]
pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    init_tracing("warn");
    let files = collect(&args.paths)?;
    if files.is_empty() {
        anyhow::bail!("no mesh files (.ply, .off, .obj, .stl) found");
    }
    if let Some(url) = &args.server {
        return run_remote(&args, url, &files);
    }
    let config = load_config(args.config.as_deref(), args.data.as_deref())?;
    // No queries here: no approximate index to build.
    let mut opts = config.engine_options()?;
    opts.ann.min_vectors = 0;
    let engine = Engine::open(&opts)?;
    if let Some(c) = &args.collection {
        // Refused before any file is read: every file would be.
        engine.collection_descriptor(c)?;
    }
    let start = Instant::now();
    let (mut queued, mut duplicates, mut rejected) = (0usize, 0usize, Vec::new());
    let pb = bar(files.len() as u64, "storing");
    for path in &files {
        pb.set_message(
            path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
        );
        let result = (|| -> anyhow::Result<Ingested> {
            let bytes =
                std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
            let hint = path.extension().and_then(|e| e.to_str()).and_then(Format::from_extension);
            let prepared = prepare_mesh(&bytes, hint, engine.limits())?;
            let label = label_of(&args, path);
            let name = path.file_stem().map(|s| s.to_string_lossy().into_owned());
            let metadata = source_metadata(path);
            let collection = args.collection.clone();
            let meta = UploadMeta { name, label, metadata, collection, ..UploadMeta::default() };
            Ok(engine.ingest(&prepared, meta)?)
        })();
        match result {
            Ok(Ingested::Queued { .. }) => queued += 1,
            Ok(Ingested::Duplicate { .. }) => duplicates += 1,
            Err(e) => {
                pb.suspend(|| eprintln!("skipped {}: {e:#}", path.display()));
                rejected.push(path.clone());
            }
        }
        pb.inc(1);
    }
    engine.store().flush().context("flushing the store")?;
    pb.finish_and_clear();
    println!(
        "stored {queued} new shapes ({duplicates} duplicates, {} rejected) in {:.1} s",
        rejected.len(),
        start.elapsed().as_secs_f64()
    );
    let incomplete = |failed: usize| -> anyhow::Result<()> {
        if rejected.is_empty() && failed == 0 {
            return Ok(());
        }
        Err(super::Incomplete(format!(
            "{} of {} files rejected, {failed} descriptors failed (exit code 3)",
            rejected.len(),
            files.len()
        ))
        .into())
    };
    if args.no_compute {
        return incomplete(0);
    }
    let pending = engine.queue().depth()?;
    let threads = match args.threads.unwrap_or(config.workers.count) {
        0 => config.worker_count(),
        n => n,
    };
    let (done, failed) = compute_pending(&engine, pending, threads)?;
    println!(
        "computed {done} descriptors ({failed} failed) with {threads} threads; total {:.1} s",
        start.elapsed().as_secs_f64()
    );
    incomplete(failed)
}

/// Runs every pending job on `threads` threads with a progress bar; returns (done, failed).
pub(crate) fn compute_pending(
    engine: &Engine,
    pending: usize,
    threads: usize,
) -> anyhow::Result<(usize, usize)> {
    let pb = bar(pending as u64, "computing");
    let results: Vec<anyhow::Result<(usize, usize)>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads.max(1))
            .map(|_| {
                let pb = pb.clone();
                s.spawn(move || {
                    engine
                        .drain(|p| {
                            if let Err(reason) = &p.outcome {
                                pb.suspend(|| eprintln!("failed {}: {reason}", p.shape_id));
                            }
                            pb.inc(1);
                        })
                        .map_err(anyhow::Error::from)
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|_| Err(anyhow::anyhow!("a compute thread panicked"))))
            .collect()
    });
    pb.finish_and_clear();
    engine.store().flush().context("flushing the store")?;
    let mut total = (0, 0);
    for r in results {
        let (d, f) = r?;
        total.0 += d;
        total.1 += f;
    }
    Ok(total)
}
