//! `tdsearch seed` (hidden): fills a data directory with synthetic READY shapes, through the
//! store API, so that `/similar` can be load-tested at 100K stored descriptors without computing
//! 100K real descriptors.
//!
//! Each shape gets a tiny unique mesh blob (a randomly jittered tetrahedron in OFF, so content
//! hashes differ and `tdsearch reindex` still has a real mesh to read), a record labelled with
//! its synthetic class, a job, and a descriptor that looks like a TD histogram: 128 non-negative
//! bins summing to 1, drawn around one of `--classes` prototypes (mixtures of one to three
//! Gaussian bumps), so nearest neighbours are structured like real retrieval data rather than
//! uniform noise. The job is completed directly (`Store::complete_job`), so the shape is `ready`
//! and its job `done` exactly as if a worker had computed it. Run it with the server stopped
//! (sled holds a lock on the directory).

use std::io::Write as _;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::Context as _;
use tdsearch_descriptor::{DescriptorSpec, DIM};
use tdsearch_store::{
    now_ms, CollectionRecord, ContentHash, ShapeId, ShapeRecord, ShapeStatus, Store,
    StoredDescriptor, Submitted, DEFAULT_COLLECTION,
};

/// Arguments of `tdsearch seed`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// Data directory (created if missing); the server must not be running on it.
    #[arg(long)]
    data: PathBuf,
    /// Number of shapes to add.
    #[arg(long, default_value_t = 100_000)]
    count: usize,
    /// Descriptor identifier stored with every descriptor (default: the service default,
    /// `DescriptorSpec::default()`), so the server's index loads them.
    #[arg(long)]
    descriptor_id: Option<String>,
    /// Seed of the descriptor and mesh generator (shape ids are always random).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Number of synthetic classes (prototypes) the descriptors cluster around.
    #[arg(long, default_value_t = 100)]
    classes: usize,
    /// Writer threads (the work is fsync-bound: one blob fsync per shape).
    #[arg(long, default_value_t = 4)]
    threads: usize,
    /// Also write the ids of the new shapes, one per line, to this file (for wrk scripts).
    #[arg(long)]
    ids_out: Option<PathBuf>,
    /// Add the shapes to this collection (created with the descriptor id if missing; an
    /// existing one must have that descriptor id) instead of the default one.
    #[arg(long)]
    collection: Option<String>,
}

/// SplitMix64: small, fast, deterministic; enough for synthetic data.
struct Rng(u64);

impl Rng {
    fn new(seed: u64) -> Self {
        Rng(seed ^ 0x9e37_79b9_7f4a_7c15)
    }

    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    /// Standard normal (Box-Muller).
    fn normal(&mut self) -> f64 {
        let u = self.unit().max(f64::MIN_POSITIVE);
        let v = self.unit();
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
}

/// A prototype histogram: one to three Gaussian bumps over the bins, summing to 1.
fn prototype(rng: &mut Rng) -> Vec<f64> {
    let bumps = 1 + rng.below(3);
    let mut h = vec![1e-4; DIM];
    for _ in 0..bumps {
        let centre = rng.range(8.0, DIM as f64 - 8.0);
        let width = rng.range(2.0, 18.0);
        let weight = rng.range(0.2, 1.0);
        for (i, v) in h.iter_mut().enumerate() {
            let z = (i as f64 - centre) / width;
            *v += weight * (-0.5 * z * z).exp();
        }
    }
    normalise(&mut h);
    h
}

fn normalise(h: &mut [f64]) {
    let s: f64 = h.iter().sum();
    h.iter_mut().for_each(|v| *v /= s);
}

/// A descriptor near `proto`: multiplicative noise per bin, a small shift of mass, normalised.
fn descriptor_near(proto: &[f64], rng: &mut Rng) -> Vec<f32> {
    let shift = rng.normal() * 1.5;
    let mut h: Vec<f64> = (0..DIM)
        .map(|i| {
            let x = (i as f64 - shift).clamp(0.0, (DIM - 1) as f64);
            let (lo, t) = (x.floor() as usize, x.fract());
            let hi = (lo + 1).min(DIM - 1);
            let base = proto[lo] * (1.0 - t) + proto[hi] * t;
            (base * (1.0 + 0.25 * rng.normal())).max(0.0)
        })
        .collect();
    normalise(&mut h);
    h.into_iter().map(|v| v as f32).collect()
}

/// A unique small mesh: a tetrahedron with jittered vertices.
fn mesh_bytes(rng: &mut Rng) -> Vec<u8> {
    let base = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let mut s = String::from("OFF\n4 4 0\n");
    for p in base {
        let q = p.map(|c| c + rng.range(-0.2, 0.2));
        s.push_str(&format!("{:.17} {:.17} {:.17}\n", q[0], q[1], q[2]));
    }
    s.push_str("3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n");
    s.into_bytes()
}

/// Outcome of adding one shape.
enum Added {
    New(ShapeId),
    Duplicate,
}

fn add_one(
    store: &Store,
    rng: &mut Rng,
    protos: &[Vec<f64>],
    descriptor_id: &str,
    collection: &str,
    seed: u64,
    index: usize,
) -> anyhow::Result<Added> {
    let class = rng.below(protos.len());
    let values = descriptor_near(&protos[class], rng);
    let bytes = mesh_bytes(rng);
    let hash = ContentHash::of(&bytes);
    store.put_mesh_blob(&hash, &bytes).context("storing a mesh blob")?;
    let mut metadata = serde_json::Map::new();
    metadata.insert("synthetic".into(), serde_json::Value::Bool(true));
    metadata.insert("class".into(), serde_json::Value::from(class));
    let record = ShapeRecord {
        id: ShapeId::random(),
        name: Some(format!("seed{seed}-{index}")),
        label: Some(format!("class-{class}")),
        metadata,
        external_id: None,
        collection: collection.to_owned(),
        mesh_hash: hash,
        format: "off".into(),
        n_vertices: 4,
        n_faces: 4,
        created_at_ms: now_ms(),
        status: ShapeStatus::Queued,
        job_id: None,
        descriptor_id: descriptor_id.to_owned(),
    };
    let (shape_id, job_id) = match store.submit(record).context("submitting a shape")? {
        Submitted::Enqueued { shape_id, job_id } => (shape_id, job_id),
        Submitted::Duplicate { .. } => return Ok(Added::Duplicate),
    };
    let descriptor = StoredDescriptor { values, field: None, compute_ms: rng.range(20.0, 400.0) };
    store.complete_job(job_id, shape_id, &descriptor).context("completing the job")?;
    Ok(Added::New(shape_id))
}

pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(args.classes > 0, "--classes must be positive");
    anyhow::ensure!(args.threads > 0, "--threads must be positive");
    let descriptor_id = match args.descriptor_id {
        Some(id) => id,
        None => DescriptorSpec::default().id(),
    };
    let store = Store::open(&args.data)
        .with_context(|| format!("opening the store in {}", args.data.display()))?;
    let collection = args.collection.unwrap_or_else(|| DEFAULT_COLLECTION.to_owned());
    if collection != DEFAULT_COLLECTION {
        match store.collection(&collection)? {
            Some(c) => anyhow::ensure!(
                c.descriptor_id == descriptor_id,
                "collection `{collection}` has descriptor id {}, not {descriptor_id}",
                c.descriptor_id
            ),
            None => store
                .create_collection(&CollectionRecord {
                    name: collection.clone(),
                    descriptor_id: descriptor_id.clone(),
                    created_at_ms: now_ms(),
                })
                .with_context(|| format!("creating collection `{collection}`"))?,
        }
    }
    let mut proto_rng = Rng::new(args.seed);
    let protos: Vec<Vec<f64>> = (0..args.classes).map(|_| prototype(&mut proto_rng)).collect();

    let started = Instant::now();
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let dups = AtomicUsize::new(0);
    let ids = Mutex::new(Vec::with_capacity(if args.ids_out.is_some() { args.count } else { 0 }));
    let first_error: Mutex<Option<anyhow::Error>> = Mutex::new(None);
    std::thread::scope(|scope| {
        for _ in 0..args.threads {
            let (store, protos, descriptor_id, collection) =
                (&store, &protos, &descriptor_id, &collection);
            let (next, done, dups, ids, first_error) = (&next, &done, &dups, &ids, &first_error);
            let keep_ids = args.ids_out.is_some();
            let (seed, count) = (args.seed, args.count);
            scope.spawn(move || {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= count || first_error.lock().map(|e| e.is_some()).unwrap_or(true) {
                        break;
                    }
                    // One generator per shape: the data depend on (seed, index), not on threads.
                    let mut rng = Rng::new(seed ^ (i as u64).wrapping_mul(0xd134_2543_de82_ef95));
                    match add_one(store, &mut rng, protos, descriptor_id, collection, seed, i) {
                        Ok(Added::New(id)) => {
                            if keep_ids {
                                if let Ok(mut v) = ids.lock() {
                                    v.push(id);
                                }
                            }
                        }
                        Ok(Added::Duplicate) => {
                            dups.fetch_add(1, Ordering::Relaxed);
                        }
                        Err(e) => {
                            if let Ok(mut slot) = first_error.lock() {
                                slot.get_or_insert(e);
                            }
                            break;
                        }
                    }
                    let n = done.fetch_add(1, Ordering::Relaxed) + 1;
                    if n % 10_000 == 0 {
                        if let Err(e) = store.flush() {
                            if let Ok(mut slot) = first_error.lock() {
                                slot.get_or_insert(e.into());
                            }
                            break;
                        }
                        eprintln!(
                            "seed: {n}/{count} shapes, {:.0} shapes/s",
                            n as f64 / started.elapsed().as_secs_f64()
                        );
                    }
                }
            });
        }
    });
    if let Some(e) = first_error.into_inner().unwrap_or(None) {
        let _ = store.flush();
        return Err(e);
    }
    store.flush().context("flushing the store")?;
    let secs = started.elapsed().as_secs_f64();
    let added = done.load(Ordering::Relaxed) - dups.load(Ordering::Relaxed);
    eprintln!(
        "seed: added {added} ready shapes ({} duplicates skipped) with descriptor id {descriptor_id} in {secs:.1} s ({:.0} shapes/s); the store now holds {} shapes",
        dups.load(Ordering::Relaxed),
        added as f64 / secs,
        store.shape_count()?,
    );
    if let Some(path) = args.ids_out {
        let ids = ids.into_inner().unwrap_or_default();
        let mut out = std::io::BufWriter::new(
            std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?,
        );
        for id in &ids {
            writeln!(out, "{id}")?;
        }
        out.flush()?;
        eprintln!("seed: wrote {} ids to {}", ids.len(), path.display());
    }
    Ok(())
}
