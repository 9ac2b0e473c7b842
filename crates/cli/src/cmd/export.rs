//! `tdsearch export` and `tdsearch import`: every shape of a data directory as one JSON line
//! (its record, its descriptors with their fields, and its stored mesh), and back.
//!
//! The line format (one object per line, UTF-8, `\n`-terminated):
//!
//! ```json
//! {"id": "32 hex", "name": "chair-1", "label": "chair", "metadata": {},
//!  "created_at_ms": 1765900000000, "status": "ready" | "queued" | "failed", "reason": "...",
//!  "descriptor_id": "hybrid/v1/...", "mesh_hash": "64 hex (blake3 of the mesh bytes)",
//!  "format": "off", "n_vertices": 5000, "n_faces": 9996,
//!  "descriptors": [{"id": "hybrid/v1/...", "values": [128 numbers], "compute_ms": 310.5,
//!                   "field": [one number per vertex]}],
//!  "mesh": "base64 of the stored mesh bytes"}
//! ```
//!
//! `import` stores each shape under its own id, with its current descriptor (the one under its
//! `descriptor_id`), so a service on the new directory answers as the old one did; a shape
//! exported `queued` (or without that descriptor) is queued again, a `failed` one stays failed.
//! Descriptors under other ids (kept from before a `reindex`) are not imported. A line whose
//! mesh does not hash to its `mesh_hash` is refused. Both open the data directory directly:
//! stop the service first (sled allows one process); `POST /v1/snapshots` is the backup of a
//! running service.

use std::io::{BufRead as _, BufWriter, Write as _};
use std::path::PathBuf;

use anyhow::Context as _;
use base64::Engine as _;
use serde::{Deserialize, Serialize};
use tdsearch_store::{
    ContentHash, Metadata, ShapeId, ShapeRecord, ShapeStatus, Store, StoredDescriptor, Submitted,
    DEFAULT_COLLECTION,
};

use super::serve::{init_tracing, load_config};

/// One descriptor of a line.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct DescriptorLine {
    id: String,
    values: Vec<f32>,
    compute_ms: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    field: Option<Vec<f32>>,
}

/// One shape.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Line {
    id: String,
    name: Option<String>,
    label: Option<String>,
    #[serde(default)]
    metadata: Metadata,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    external_id: Option<String>,
    /// Absent for the default collection.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    collection: Option<String>,
    created_at_ms: u64,
    status: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    reason: Option<String>,
    descriptor_id: String,
    mesh_hash: String,
    format: String,
    n_vertices: u64,
    n_faces: u64,
    #[serde(default)]
    descriptors: Vec<DescriptorLine>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    mesh: Option<String>,
}

/// Arguments of `tdsearch export`.
#[derive(Debug, clap::Args)]
pub(crate) struct ExportArgs {
    /// Data directory (overrides `store.data_dir`). The service must not be running on it.
    #[arg(long, value_name = "DIR")]
    data: Option<PathBuf>,
    /// Configuration file (as for `tdsearch serve`).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Write here instead of standard output.
    #[arg(long, short, value_name = "FILE")]
    out: Option<PathBuf>,
    /// Leave the meshes out (records and descriptors only: smaller, but `import` needs them).
    #[arg(long)]
    no_meshes: bool,
}

/// Arguments of `tdsearch import`.
#[derive(Debug, clap::Args)]
pub(crate) struct ImportArgs {
    /// A file written by `tdsearch export` (`-`: standard input).
    #[arg(value_name = "FILE")]
    file: PathBuf,
    /// Data directory to import into (created if missing; overrides `store.data_dir`). The
    /// service must not be running on it.
    #[arg(long, value_name = "DIR")]
    data: Option<PathBuf>,
    /// Configuration file (as for `tdsearch serve`).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
}

fn line_of(store: &Store, rec: ShapeRecord, meshes: bool) -> anyhow::Result<Line> {
    let mut descriptors = Vec::new();
    for did in store.descriptor_ids(rec.id)? {
        if let Some(d) = store.descriptor(rec.id, &did)? {
            descriptors.push(DescriptorLine {
                id: did,
                values: d.values,
                compute_ms: d.compute_ms,
                field: d.field,
            });
        }
    }
    let mesh = if meshes {
        let bytes = store
            .mesh_blob(&rec.mesh_hash)
            .with_context(|| format!("reading the mesh of shape {}", rec.id))?;
        Some(base64::engine::general_purpose::STANDARD.encode(bytes))
    } else {
        None
    };
    let (status, reason) = match rec.status {
        ShapeStatus::Queued => ("queued", None),
        ShapeStatus::Ready => ("ready", None),
        ShapeStatus::Failed { reason } => ("failed", Some(reason)),
    };
    Ok(Line {
        id: rec.id.to_string(),
        name: rec.name,
        label: rec.label,
        metadata: rec.metadata,
        external_id: rec.external_id,
        collection: (rec.collection != DEFAULT_COLLECTION).then_some(rec.collection),
        created_at_ms: rec.created_at_ms,
        status: status.to_string(),
        reason,
        descriptor_id: rec.descriptor_id,
        mesh_hash: rec.mesh_hash.to_string(),
        format: rec.format,
        n_vertices: rec.n_vertices,
        n_faces: rec.n_faces,
        descriptors,
        mesh,
    })
}

// By value: `main` dispatches every subcommand as `run(Args)`.
#[allow(clippy::needless_pass_by_value)]
pub(crate) fn export(args: ExportArgs) -> anyhow::Result<()> {
    init_tracing("warn");
    let config = load_config(args.config.as_deref(), args.data.as_deref())?;
    let store = Store::open(&config.store.data_dir)
        .with_context(|| format!("opening {}", config.store.data_dir.display()))?;
    let sink: Box<dyn std::io::Write> = match &args.out {
        Some(p) => {
            Box::new(std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?)
        }
        None => Box::new(std::io::stdout().lock()),
    };
    let mut out = BufWriter::new(sink);
    let (mut n, mut after) = (0usize, None);
    loop {
        let page = store.list_shapes(None, after, 256, None)?;
        let Some(last) = page.last() else { break };
        after = Some(last.id);
        for rec in page {
            serde_json::to_writer(&mut out, &line_of(&store, rec, !args.no_meshes)?)?;
            out.write_all(b"\n")?;
            n += 1;
        }
    }
    out.flush().context("writing the export")?;
    eprintln!("exported {n} shapes");
    Ok(())
}

/// What one line did.
enum Imported {
    New,
    Duplicate,
}

fn import_line(store: &Store, line: Line) -> anyhow::Result<Imported> {
    let id: ShapeId =
        line.id.parse().map_err(|_| anyhow::anyhow!("`{}` is not a shape id", line.id))?;
    let hash: ContentHash = line
        .mesh_hash
        .parse()
        .map_err(|_| anyhow::anyhow!("`{}` is not a mesh hash", line.mesh_hash))?;
    let mesh = line
        .mesh
        .as_deref()
        .context("no mesh (exported with --no-meshes): nothing to describe the shape from")?;
    let bytes =
        base64::engine::general_purpose::STANDARD.decode(mesh).context("the mesh is not base64")?;
    if ContentHash::of(&bytes) != hash {
        anyhow::bail!("the mesh does not hash to its mesh_hash (changed or truncated)");
    }
    let status = match line.status.as_str() {
        "queued" | "ready" | "failed" => line.status.as_str(),
        other => anyhow::bail!("unknown status `{other}`"),
    };
    let collection = line.collection.unwrap_or_else(|| DEFAULT_COLLECTION.to_owned());
    if collection != DEFAULT_COLLECTION && store.collection(&collection)?.is_none() {
        // A collection's descriptor is its shapes' (fixed at creation): the line says it.
        let c = tdsearch_store::CollectionRecord {
            name: collection.clone(),
            descriptor_id: line.descriptor_id.clone(),
            created_at_ms: tdsearch_store::now_ms(),
        };
        match store.create_collection(&c) {
            Ok(()) | Err(tdsearch_store::StoreError::CollectionExists(_)) => {}
            Err(e) => return Err(e.into()),
        }
    }
    store.put_mesh_blob(&hash, &bytes)?;
    let rec = ShapeRecord {
        id,
        name: line.name,
        label: line.label,
        metadata: line.metadata,
        external_id: line.external_id,
        collection,
        mesh_hash: hash,
        format: line.format,
        n_vertices: line.n_vertices,
        n_faces: line.n_faces,
        created_at_ms: line.created_at_ms,
        status: ShapeStatus::Queued,
        job_id: None,
        descriptor_id: line.descriptor_id.clone(),
    };
    let (shape_id, job_id) = match store.submit(rec)? {
        Submitted::Enqueued { shape_id, job_id } => (shape_id, job_id),
        Submitted::Duplicate { .. } => return Ok(Imported::Duplicate),
    };
    let current = line.descriptors.into_iter().find(|d| d.id == line.descriptor_id);
    match (status, current) {
        ("ready", Some(d)) => {
            let d = StoredDescriptor { values: d.values, field: d.field, compute_ms: d.compute_ms };
            store.complete_job(job_id, shape_id, &d)?;
        }
        ("failed", _) => {
            let reason = line.reason.as_deref().unwrap_or("failed before the export");
            store.fail_job(job_id, shape_id, reason)?;
        }
        // Queued, or ready without its descriptor in the file: the service computes it.
        _ => {}
    }
    Ok(Imported::New)
}

// By value: `main` dispatches every subcommand as `run(Args)`.
#[allow(clippy::needless_pass_by_value)]
pub(crate) fn import(args: ImportArgs) -> anyhow::Result<()> {
    init_tracing("warn");
    let config = load_config(args.config.as_deref(), args.data.as_deref())?;
    let store = Store::open(&config.store.data_dir)
        .with_context(|| format!("opening {}", config.store.data_dir.display()))?;
    let reader: Box<dyn std::io::BufRead> = if args.file.as_os_str() == "-" {
        Box::new(std::io::stdin().lock())
    } else {
        let f = std::fs::File::open(&args.file)
            .with_context(|| format!("opening {}", args.file.display()))?;
        Box::new(std::io::BufReader::new(f))
    };
    let (mut new, mut duplicates, mut refused) = (0usize, 0usize, 0usize);
    for (i, line) in reader.lines().enumerate() {
        let line = line.context("reading the import file")?;
        if line.trim().is_empty() {
            continue;
        }
        let result = serde_json::from_str::<Line>(&line)
            .map_err(anyhow::Error::from)
            .and_then(|l| import_line(&store, l));
        match result {
            Ok(Imported::New) => new += 1,
            Ok(Imported::Duplicate) => duplicates += 1,
            Err(e) => {
                eprintln!("line {}: {e:#}", i + 1);
                refused += 1;
            }
        }
    }
    store.flush().context("flushing the store")?;
    println!("imported {new} shapes ({duplicates} already there, {refused} refused)");
    if refused > 0 {
        return Err(super::Incomplete(format!("{refused} lines refused (exit code 3)")).into());
    }
    Ok(())
}
