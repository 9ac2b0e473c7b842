//! [`Engine`]: the store, the job queue, the in-memory indexes and the descriptor pipeline.

use std::borrow::Cow;
use std::collections::{BTreeMap, BTreeSet, HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, RwLock};
use std::time::{Duration, Instant};

use tdsearch_descriptor::{compute_geometry, ComputeOptions, Descriptor, DescriptorSpec};
use tdsearch_index::{FlatIndex, IndexError, TagSet};
use tdsearch_mesh::{Geometry, Limits};
use tdsearch_nats::{Feed, NatsOptions, NatsQueue};
use tdsearch_queue::{
    run_once, Cancelled, Finish, JobFailure, JobId, JobQueue, JobRecord, JobState, Outcome,
    Retried, SledQueue, Submitted,
};
use tdsearch_store::{
    now_ms, CollectionRecord, DbSeal, ShapeEdit, ShapeId, ShapeRecord, ShapeStatus, Store,
    StoreError, StoredDescriptor, DEFAULT_COLLECTION,
};

use crate::coalesce::{Coalescer, Query};
use crate::error::EngineError;
use crate::gate::{Gate, Interest};
use crate::isolate::{abort_hook, compute_stored};
use crate::prepare::{read_canonical, PreparedMesh};
use crate::replica::FeedRole;
use crate::tier::{obtain_graph, AnnOptions, GraphFile, GraphSource, SearchPath, Tier};
use crate::wake::Wake;
use crate::warm;

/// What [`Engine::open`] needs: where the data lives, which descriptor is computed, and the
/// mesh limits.
#[derive(Debug, Clone)]
pub struct EngineOptions {
    /// The data directory (sled database and mesh files); created if missing.
    pub data_dir: PathBuf,
    /// The descriptor computed for every upload.
    pub spec: DescriptorSpec,
    /// Mesh size limits for uploads and stored meshes.
    pub limits: Limits,
    /// Which queue carries the jobs.
    pub queue: QueueBackend,
    /// The `tdsearch` binary: when given, this engine's workers compute every descriptor in a
    /// child process of it ([`crate::isolate`]), so a crash of the numerical code is counted
    /// against its job ([`JobQueue::crashed`]) and the death of this process never is.
    pub compute_exe: Option<PathBuf>,
    /// Crashes (with `compute_exe`; otherwise deaths of the process while it was the only job
    /// in flight) after which the embedded queue fails a job.
    pub max_attempts: u32,
    /// When the approximate index is built beside the exact one ([`crate::tier`]).
    pub ann: AnnOptions,
}

/// Which [`JobQueue`] an [`Engine`] runs on.
#[derive(Debug, Clone, Default, PartialEq)]
pub enum QueueBackend {
    /// Jobs in the same sled store as the shapes, computed by this process's workers.
    #[default]
    Embedded,
    /// Jobs through NATS JetStream ([`NatsQueue::primary`]): computed by `tdsearch worker`
    /// processes on any host (and by this process's workers, if it has any); results come
    /// back through [`Engine::apply_remote_results`].
    Nats(NatsOptions),
    /// A read replica of the primary whose NATS feed is at these options
    /// ([`crate::replica`]): shapes, descriptors and collections arrive from the feed; this
    /// engine takes no uploads and runs no jobs (its local queue stays empty).
    Follow(NatsOptions),
}

impl EngineOptions {
    /// The default descriptor and limits on `data_dir`.
    pub fn new(data_dir: impl Into<PathBuf>) -> Self {
        Self {
            data_dir: data_dir.into(),
            spec: DescriptorSpec::default(),
            limits: Limits::default(),
            queue: QueueBackend::Embedded,
            compute_exe: None,
            max_attempts: tdsearch_queue::DEFAULT_MAX_ATTEMPTS,
            ann: AnnOptions::default(),
        }
    }

    /// Selects the descriptor by name or id (empty: the default).
    ///
    /// # Errors
    /// [`EngineError::Config`] when `spec` does not parse.
    pub fn with_spec(mut self, spec: &str) -> Result<Self, EngineError> {
        let s = spec.trim();
        self.spec = if s.is_empty() {
            DescriptorSpec::default()
        } else {
            DescriptorSpec::parse(s)
                .map_err(|e| EngineError::Config(format!("descriptor spec `{s}`: {e}")))?
        };
        Ok(self)
    }
}

/// Name, label and metadata given with an upload.
#[derive(Debug, Clone, Default)]
pub struct UploadMeta {
    /// Display name.
    pub name: Option<String>,
    /// Class label.
    pub label: Option<String>,
    /// Free-form metadata.
    pub metadata: serde_json::Map<String, serde_json::Value>,
    /// The client's own id for the shape (unique in its collection; see [`Engine::ingest`]).
    pub external_id: Option<String>,
    /// The collection to store it in; `None` is the default collection.
    pub collection: Option<String>,
}

/// A collection as [`Engine::collections`] shows it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CollectionInfo {
    /// Its name.
    pub name: String,
    /// The descriptor id its shapes are described with (the configured one for the default
    /// collection; fixed at creation for any other).
    pub descriptor_id: String,
    /// Number of shapes in it.
    pub shapes: usize,
    /// Creation time, milliseconds since the Unix epoch (`None` for the default collection,
    /// which always exists).
    pub created_at_ms: Option<u64>,
}

/// What [`Engine::ingest`] did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Ingested {
    /// A new shape was stored and its job queued.
    Queued {
        /// The new shape.
        shape_id: ShapeId,
        /// Its job.
        job_id: JobId,
    },
    /// The same geometry is already stored.
    Duplicate {
        /// The existing shape.
        shape_id: ShapeId,
    },
}

impl Ingested {
    /// The shape concerned.
    pub fn shape_id(&self) -> ShapeId {
        match self {
            Self::Queued { shape_id, .. } | Self::Duplicate { shape_id } => *shape_id,
        }
    }
}

/// The result of one job run by [`Engine::process_next`].
#[derive(Debug, Clone)]
pub struct Processed {
    /// The shape.
    pub shape_id: ShapeId,
    /// `Ok(compute seconds)` or the failure reason.
    pub outcome: Result<f64, String>,
}

/// One search result.
#[derive(Debug, Clone, PartialEq)]
pub struct Hit {
    /// The shape.
    pub id: ShapeId,
    /// Its name.
    pub name: Option<String>,
    /// Its label.
    pub label: Option<String>,
    /// L2 distance to the query.
    pub distance: f32,
}

/// What a hit shows of a shape, kept in memory beside the indexes so a search reads nothing
/// from the store and a label filter runs inside the scan.
#[derive(Debug, Clone, Default)]
struct HitMeta {
    /// The shape's collection (one shared string per collection, see [`Indexes::set_meta`]).
    collection: Arc<str>,
    name: Option<String>,
    label: Option<String>,
    /// The shape's metadata when it has any (what `HitFilter::metadata` compares).
    metadata: Option<Box<tdsearch_store::Metadata>>,
    /// The label's tag in the exact indexes' rows ([`Indexes::set_meta`] sets it; 0: no
    /// label), so a label filter reads one `u32` a row ([`FlatIndex::search_tagged`]).
    tag: u32,
    /// The descriptor id of the shape's record (one shared string per id, see
    /// [`Indexes::set_meta`]): the index `/similar` reads the shape's vector from
    /// ([`Engine::indexed_query`]), which after a reindex under another id is not its
    /// collection's loaded one.
    descriptor: Arc<str>,
}

impl HitMeta {
    fn of(rec: &ShapeRecord) -> Self {
        HitMeta {
            collection: Arc::from(rec.collection.as_str()),
            name: rec.name.clone(),
            label: rec.label.clone(),
            metadata: (!rec.metadata.is_empty()).then(|| Box::new(rec.metadata.clone())),
            tag: 0,
            descriptor: Arc::from(rec.descriptor_id.as_str()),
        }
    }
}

/// Which shapes a search may return ([`Engine::search_where`], [`Engine::similar_where`]),
/// and how it runs.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct HitFilter {
    /// Only shapes with one of these labels; empty: any shape.
    pub labels: Vec<String>,
    /// Answer from the exact scan even when an approximate index exists.
    pub exact: bool,
    /// Only shapes whose metadata has every one of these keys at the given value (a string
    /// equal to it, or a number, boolean or `null` written so); empty: any shape.
    pub metadata: Vec<(String, String)>,
    /// Whether the caller still waits: a search found abandoned when its turn comes is not
    /// run ([`EngineError::Abandoned`]). Default: always.
    pub interest: Interest,
}

/// The answer of [`Engine::search_where`]: the hits and which index found them.
#[derive(Debug, Clone, PartialEq)]
pub struct Answer {
    /// Nearest first.
    pub hits: Vec<Hit>,
    /// The exact scan or the HNSW graph.
    pub path: SearchPath,
}

impl HitFilter {
    /// Neither labels nor metadata: every shape passes.
    fn admits_all(&self) -> bool {
        self.labels.is_empty() && self.metadata.is_empty()
    }

    /// Whether `meta` has every metadata value the filter asks for (true when it asks none;
    /// labels are matched by their tags, [`search_tier`]).
    fn metadata_admits(&self, meta: Option<&HitMeta>) -> bool {
        self.metadata.is_empty()
            || meta.and_then(|m| m.metadata.as_deref()).is_some_and(|md| {
                self.metadata.iter().all(|(k, v)| md.get(k).is_some_and(|x| value_is(x, v)))
            })
    }
}

/// Whether a metadata value equals a query parameter's text: a string exactly, a number,
/// boolean or null as JSON writes it (`2020`, `1.5`, `true`, `null`); arrays and objects never.
fn value_is(x: &serde_json::Value, v: &str) -> bool {
    match x {
        serde_json::Value::String(s) => s == v,
        serde_json::Value::Number(n) => n.to_string() == v,
        serde_json::Value::Bool(b) => v == if *b { "true" } else { "false" },
        serde_json::Value::Null => v == "null",
        _ => false,
    }
}

/// The in-memory indexes, one per descriptor id and collection, and the ids that may be
/// searched.
#[derive(Debug, Default)]
struct Indexes {
    /// Loaded indexes: for each loaded descriptor id, one tier per collection with shapes
    /// described under it (a search stays within its collection).
    loaded: HashMap<String, HashMap<Arc<str>, Tier>>,
    /// Every collection but the default (the store's records, kept in memory).
    collections: BTreeMap<String, CollectionRecord>,
    /// The number of shapes of each collection with any.
    counts: HashMap<Arc<str>, usize>,
    /// Name and label of every stored shape (loaded at open, kept by ingest and delete).
    meta: HashMap<ShapeId, HitMeta, foldhash::fast::RandomState>,
    /// The tag of each label ever seen ([`HitMeta::tag`]; from 1, never reused).
    label_tags: HashMap<String, u32>,
    /// One shared string per descriptor id of the shapes' records ([`HitMeta::descriptor`]).
    descriptor_ids: HashSet<Arc<str>>,
    /// Every descriptor id with stored descriptors or configured: the only ids a search may
    /// name (anything else is refused before any scan).
    known: BTreeSet<String>,
    /// Collections whose shapes a [`CollectionDeletion`] is deleting from the store.
    deleting: BTreeSet<String>,
}

impl Indexes {
    fn set_meta(&mut self, id: ShapeId, mut m: HitMeta) {
        // One string per collection, shared by its shapes.
        match self.counts.get_key_value(&*m.collection) {
            Some((shared, _)) => m.collection = Arc::clone(shared),
            None => {
                self.counts.insert(Arc::clone(&m.collection), 0);
            }
        }
        match self.descriptor_ids.get(&*m.descriptor) {
            Some(shared) => m.descriptor = Arc::clone(shared),
            None => {
                self.descriptor_ids.insert(Arc::clone(&m.descriptor));
            }
        }
        m.tag = match m.label.as_deref() {
            None => 0,
            Some(l) => match self.label_tags.get(l) {
                Some(&t) => t,
                None => {
                    let t = u32::try_from(self.label_tags.len() + 1).unwrap_or(u32::MAX);
                    self.label_tags.insert(l.to_owned(), t);
                    t
                }
            },
        };
        let tag = m.tag;
        let collection = Arc::clone(&m.collection);
        if let Some(old) = self.meta.insert(id, m) {
            self.uncount(&old.collection);
            if old.tag != tag {
                // A relabelled shape: its rows in the exact indexes take the new tag.
                for tiers in self.loaded.values_mut() {
                    if let Some(t) = tiers.get_mut(&*collection) {
                        t.exact.set_tag(id, tag);
                    }
                }
            }
        }
        *self.counts.entry(collection).or_default() += 1;
    }

    fn remove_meta(&mut self, id: &ShapeId) {
        if let Some(old) = self.meta.remove(id) {
            self.uncount(&old.collection);
        }
    }

    fn uncount(&mut self, collection: &str) {
        if let Some(n) = self.counts.get_mut(collection) {
            *n = n.saturating_sub(1);
            if *n == 0 {
                self.counts.remove(collection);
            }
        }
    }

    /// The loaded tier of a collection under a descriptor id.
    fn tier(&self, collection: &str, descriptor_id: &str) -> Option<&Tier> {
        self.loaded.get(descriptor_id).and_then(|t| t.get(collection))
    }

    /// The descriptor id of a collection: `default_id` for the default one.
    fn descriptor_of<'a>(&'a self, collection: &str, default_id: &'a str) -> Option<&'a str> {
        if collection == DEFAULT_COLLECTION {
            Some(default_id)
        } else {
            self.collections.get(collection).map(|c| c.descriptor_id.as_str())
        }
    }

    /// Every shape of `collection` is described under `descriptor_id` now
    /// ([`HitMeta::descriptor`]; a reindex).
    fn redescribe(&mut self, collection: &str, descriptor_id: &str) {
        let shared = match self.descriptor_ids.get(descriptor_id) {
            Some(d) => Arc::clone(d),
            None => {
                let d: Arc<str> = Arc::from(descriptor_id);
                self.descriptor_ids.insert(Arc::clone(&d));
                d
            }
        };
        for m in self.meta.values_mut().filter(|m| &*m.collection == collection) {
            m.descriptor = Arc::clone(&shared);
        }
    }
}

/// The service's core, cheap to clone.
#[derive(Clone)]
pub struct Engine {
    inner: Arc<EngineInner>,
}

struct EngineInner {
    store: Store,
    queue: Box<dyn JobQueue>,
    spec: DescriptorSpec,
    spec_id: String,
    limits: Limits,
    compute_exe: Option<PathBuf>,
    ann: AnnOptions,
    /// Where the HNSW graphs are saved (`DATA_DIR/graphs`, [`GraphFile`]).
    graph_dir: PathBuf,
    indexes: RwLock<Indexes>,
    /// Shares one exact scan among concurrent searches ([`crate::coalesce`]).
    coalescer: Coalescer,
    /// Bounds the searches running at once ([`crate::gate`], `AnnOptions::search_threads`).
    search_gate: Gate,
    /// Serialises [`Engine::edit`]s, so the in-memory names and labels follow the store's
    /// order of edits.
    edits: Mutex<()>,
    /// Held (shared) by every write a caller asks for ([`Engine::ingest`], [`Engine::edit`],
    /// [`Engine::delete`], ...: their store write and the in-memory change after it), and
    /// exclusively by [`Engine::save_warm_start`], so the copy of the in-memory state it
    /// writes is the store's (no write half done).
    mutations: RwLock<()>,
    /// Whether this open read the warm-start file instead of the store's records.
    warm_started: bool,
    running: Mutex<HashSet<ShapeId>>,
    wake: Wake,
    completions: tokio::sync::Notify,
    index_loaded: AtomicBool,
    stopping: AtomicBool,
    /// Whether this engine publishes a feed (the primary) or follows one (a replica).
    feed: FeedRole,
}

impl std::fmt::Debug for Engine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Engine").field("spec_id", &self.inner.spec_id).finish_non_exhaustive()
    }
}

/// What [`Engine::open`] loads from the store: every shape's name, label, collection and
/// metadata (one pass over the shape records, already in an [`Indexes`]), the stored vectors
/// of each `wanted` descriptor id, and every descriptor id stored (one pass over the
/// descriptors). Both passes are mostly decoding, so they run side by side on two threads
/// (at a million shapes each takes seconds; one after the other they were most of the time
/// to `/readyz`).
fn preload(store: &Store, wanted: &BTreeSet<String>) -> Result<Preloaded, EngineError> {
    let read_descriptors = || {
        let start = Instant::now();
        let mut rows: HashMap<String, FlatIndex<ShapeId>> = HashMap::new();
        let stored = store
            .scan_descriptors(
                |d| wanted.contains(d),
                |d, id, values| {
                    let index = match rows.get_mut(d) {
                        Some(r) => r,
                        None => rows
                            .entry(d.to_owned())
                            .or_insert_with(|| FlatIndex::new(tdsearch_descriptor::DIM)),
                    };
                    if let Err(e) = index.insert(id, values) {
                        tracing::warn!(shape = %id, error = %e, "stored descriptor skipped");
                    }
                },
            )
            .map_err(|e| EngineError::store("loading descriptors", e))?;
        tracing::info!(
            vectors = rows.values().map(FlatIndex::len).sum::<usize>(),
            secs = start.elapsed().as_secs_f64(),
            "stored descriptors read"
        );
        Ok::<_, EngineError>((rows, stored))
    };
    std::thread::scope(|s| {
        let descriptors = std::thread::Builder::new()
            .name("tdsearch-preload".into())
            .spawn_scoped(s, read_descriptors)
            .map_err(|e| EngineError::Index(format!("cannot start a loading thread: {e}")))?;
        let start = Instant::now();
        let mut ix = Indexes::default();
        // The collection of the previous shape: one string per collection (see `set_meta`).
        let mut last: Arc<str> = Arc::from(DEFAULT_COLLECTION);
        let mut last_descriptor: Option<Arc<str>> = None;
        let n = store
            .for_each_shape(|s| {
                if *last != *s.collection {
                    last = Arc::from(&*s.collection);
                }
                let meta = HitMeta {
                    collection: Arc::clone(&last),
                    name: s.name.map(Cow::into_owned),
                    label: s.label.map(Cow::into_owned),
                    metadata: (!s.metadata.is_empty()).then(|| Box::new(s.metadata)),
                    tag: 0,
                    descriptor: match &last_descriptor {
                        Some(d) if **d == *s.descriptor_id => Arc::clone(d),
                        _ => {
                            let d: Arc<str> = Arc::from(&*s.descriptor_id);
                            last_descriptor = Some(Arc::clone(&d));
                            d
                        }
                    },
                };
                ix.set_meta(s.id, meta);
            })
            .map_err(|e| EngineError::store("loading shape names and labels", e))?;
        tracing::info!(
            shapes = n,
            secs = start.elapsed().as_secs_f64(),
            "shape names and labels loaded"
        );
        let (rows, stored) = descriptors.join().map_err(|_| {
            EngineError::Index("the thread loading the descriptors panicked".to_owned())
        })??;
        Ok(Preloaded { indexes: ix, vectors: rows, stored })
    })
}

/// What [`preload`] would read, from the warm-start file of the last clean shutdown when
/// `seal` (the database's files before this open) is the one it was written with
/// ([`crate::warm`]); `None` (the reason logged) otherwise. The file is removed either way.
fn warm_preload(
    data_dir: &Path,
    seal: Option<&DbSeal>,
    wanted: &BTreeSet<String>,
) -> Option<Preloaded> {
    let start = Instant::now();
    let w = match warm::take(data_dir, seal, wanted) {
        Ok(Some(w)) => w,
        Ok(None) => return None,
        Err(why) => {
            tracing::info!(%why, "warm-start file not used: reading the store");
            return None;
        }
    };
    let strings: Vec<Arc<str>> = w.strings.iter().map(|s| Arc::from(s.as_str())).collect();
    let mut ix = Indexes::default();
    ix.meta.reserve(w.shapes.len());
    for s in w.shapes {
        let (Some(collection), Some(descriptor)) =
            (strings.get(s.collection as usize), strings.get(s.descriptor as usize))
        else {
            tracing::warn!("warm-start file not used: a string index out of range");
            return None;
        };
        let meta = HitMeta {
            collection: Arc::clone(collection),
            name: s.name,
            label: s.label,
            metadata: s.metadata.filter(|m| !m.is_empty()).map(Box::new),
            tag: 0,
            descriptor: Arc::clone(descriptor),
        };
        ix.set_meta(s.id, meta);
    }
    tracing::info!(
        shapes = ix.meta.len(),
        vectors = w.vectors.values().map(FlatIndex::len).sum::<usize>(),
        secs = start.elapsed().as_secs_f64(),
        "warm start: shapes and vectors read from the last shutdown's file"
    );
    Some(Preloaded { indexes: ix, vectors: w.vectors, stored: w.known })
}

/// What [`preload`] read.
struct Preloaded {
    /// Every shape's [`HitMeta`], set.
    indexes: Indexes,
    /// The stored vectors of each wanted descriptor id.
    vectors: HashMap<String, FlatIndex<ShapeId>>,
    /// Every descriptor id with a stored descriptor.
    stored: BTreeSet<String>,
}

fn open_store(dir: &Path) -> Result<Store, EngineError> {
    Store::open(dir).map_err(|e| {
        if e.is_locked() {
            EngineError::Config(format!(
                "the store in {} is in use by another process (a running `tdsearch serve`?): {e}",
                dir.display()
            ))
        } else {
            EngineError::store(format!("cannot open the store in {}", dir.display()), e)
        }
    })
}

impl Engine {
    /// Opens the store in `opts.data_dir` (creating it and running migrations), moves jobs
    /// that were running when the last process stopped back to pending, and loads the index of
    /// the configured descriptor.
    pub fn open(opts: &EngineOptions) -> Result<Self, EngineError> {
        let opening = Instant::now();
        // The database's files before it opens (opening may write): a warm-start file sealed
        // with the same is a copy of this store ([`crate::warm`]).
        let seal = DbSeal::current(&opts.data_dir).ok();
        let store = open_store(&opts.data_dir)?;
        tracing::info!(secs = opening.elapsed().as_secs_f64(), "store opened");
        let queue: Box<dyn JobQueue> = match &opts.queue {
            QueueBackend::Embedded => {
                let q = SledQueue::new(&store).with_max_attempts(opts.max_attempts);
                Box::new(q.with_isolation(opts.compute_exe.is_some()))
            }
            QueueBackend::Nats(nats) => Box::new(
                NatsQueue::primary(&store, nats.clone())
                    .map_err(|e| EngineError::queue("connecting the job queue", e))?,
            ),
            QueueBackend::Follow(_) => Box::new(SledQueue::new(&store)),
        };
        let feed = match &opts.queue {
            QueueBackend::Embedded => FeedRole::None,
            QueueBackend::Nats(nats) => {
                let feed = Feed::connect(nats.clone())
                    .map_err(|e| EngineError::queue("connecting the feed", e))?;
                let logged = store
                    .enable_change_log()
                    .map_err(|e| EngineError::store("enabling the change log", e))?;
                if logged > 0 {
                    tracing::info!(
                        entities = logged,
                        "change log on: every shape is published once"
                    );
                }
                FeedRole::Primary(feed)
            }
            QueueBackend::Follow(nats) => {
                let feed = Feed::connect(nats.clone())
                    .map_err(|e| EngineError::queue("connecting the feed", e))?;
                crate::replica::open_replica(&store, feed, &opts.spec.id())?
            }
        };
        let recovered = queue.recover().map_err(|e| EngineError::queue("queue recovery", e))?;
        if recovered.requeued > 0 || recovered.failed > 0 {
            tracing::info!(
                requeued = recovered.requeued,
                failed = recovered.failed,
                "jobs that were running at the last stop were recovered"
            );
        }
        let spec_id = opts.spec.id();
        // A collection deleted half-way (the process died in `delete_collection`) is finished.
        let orphans = store
            .orphaned_shapes()
            .map_err(|e| EngineError::store("finding orphaned shapes", e))?;
        let mut dirs = tdsearch_store::UnsyncedDirs::default();
        store
            .delete_shapes(&orphans, &mut dirs)
            .and_then(|_| dirs.sync())
            .map_err(|e| EngineError::store("deleting orphans", e))?;
        if !orphans.is_empty() {
            store.flush().map_err(|e| EngineError::store("flush", e))?;
            tracing::info!(shapes = orphans.len(), "shapes of a deleted collection removed");
        }
        let collections: BTreeMap<String, CollectionRecord> = store
            .collections()
            .map_err(|e| EngineError::store("listing collections", e))?
            .into_iter()
            .map(|c| (c.name.clone(), c))
            .collect();
        // The indexes loaded now: the configured descriptor's and every collection's.
        let wanted: BTreeSet<String> = collections
            .values()
            .map(|c| c.descriptor_id.clone())
            .chain([spec_id.clone()])
            .collect();
        let start = Instant::now();
        // A warm start is a copy of the store as the last clean shutdown left it: not when
        // this open has deleted shapes since (the orphans above).
        let warm = if orphans.is_empty() { seal.as_ref() } else { None };
        let (preloaded, warm_started) = match warm_preload(&opts.data_dir, warm, &wanted) {
            Some(p) => {
                store.assume_shape_count(p.indexes.meta.len());
                (p, true)
            }
            None => (preload(&store, &wanted)?, false),
        };
        let Preloaded { mut indexes, vectors: mut rows, stored: mut known } = preloaded;
        known.extend(wanted.iter().cloned());
        indexes.known = known;
        indexes.collections = collections;
        let engine = Self {
            inner: Arc::new(EngineInner {
                store,
                queue,
                spec: opts.spec.clone(),
                spec_id: spec_id.clone(),
                limits: opts.limits,
                compute_exe: opts.compute_exe.clone(),
                ann: opts.ann,
                graph_dir: opts.data_dir.join("graphs"),
                indexes: RwLock::new(indexes),
                coalescer: Coalescer::default(),
                search_gate: Gate::new(match opts.ann.search_threads {
                    0 => 2 * std::thread::available_parallelism().map_or(2, |n| n.get()),
                    n => n,
                }),
                edits: Mutex::new(()),
                mutations: RwLock::new(()),
                warm_started,
                running: Mutex::new(HashSet::new()),
                wake: Wake::default(),
                completions: tokio::sync::Notify::new(),
                index_loaded: AtomicBool::new(false),
                stopping: AtomicBool::new(false),
                feed,
            }),
        };
        let mut n = 0;
        for d in &wanted {
            n += engine.load_index(
                d,
                Some(rows.remove(d).unwrap_or_else(|| FlatIndex::new(tdsearch_descriptor::DIM))),
            )?;
        }
        engine.inner.index_loaded.store(true, Ordering::SeqCst);
        engine.publish_config()?;
        tracing::info!(
            vectors = n,
            descriptor = %spec_id,
            secs = start.elapsed().as_secs_f64(),
            open_secs = opening.elapsed().as_secs_f64(),
            "index loaded"
        );
        Ok(engine)
    }

    /// Whether this engine's open read the names, labels and vectors from the warm-start file
    /// of the last clean shutdown ([`Engine::save_warm_start`]) instead of the store's records.
    pub fn warm_started(&self) -> bool {
        self.inner.warm_started
    }

    /// The store.
    pub fn store(&self) -> &Store {
        &self.inner.store
    }

    /// The job queue.
    pub fn queue(&self) -> &dyn JobQueue {
        &*self.inner.queue
    }

    /// The configured descriptor.
    pub fn spec(&self) -> &DescriptorSpec {
        &self.inner.spec
    }

    /// The configured descriptor's parameter identifier.
    pub fn spec_id(&self) -> &str {
        &self.inner.spec_id
    }

    /// The mesh limits.
    pub fn limits(&self) -> &Limits {
        &self.inner.limits
    }

    /// True once the configured descriptor's index is loaded.
    pub fn index_loaded(&self) -> bool {
        self.inner.index_loaded.load(Ordering::SeqCst)
    }

    /// True when a worker is computing this shape's descriptor now.
    pub fn is_running(&self, id: ShapeId) -> bool {
        self.inner.running.lock().unwrap_or_else(|e| e.into_inner()).contains(&id)
    }

    /// Whether `descriptor_id` can be searched: it is configured or has stored descriptors.
    pub fn knows_descriptor(&self, descriptor_id: &str) -> bool {
        self.read_indexes().known.contains(descriptor_id)
    }

    /// Number of vectors in the indexes of `descriptor_id`, every collection's (0 if not
    /// loaded).
    pub fn indexed(&self, descriptor_id: &str) -> usize {
        self.read_indexes().loaded.get(descriptor_id).map_or(0, |t| t.values().map(Tier::len).sum())
    }

    fn read_indexes(&self) -> std::sync::RwLockReadGuard<'_, Indexes> {
        self.inner.indexes.read().unwrap_or_else(|e| e.into_inner())
    }

    fn write_indexes(&self) -> std::sync::RwLockWriteGuard<'_, Indexes> {
        self.inner.indexes.write().unwrap_or_else(|e| e.into_inner())
    }

    /// Loads the index of a known `descriptor_id` from the store if it is not in memory yet;
    /// returns its size. An unknown id is refused without touching the store.
    pub fn ensure_index(&self, descriptor_id: &str) -> Result<usize, EngineError> {
        self.load_index(descriptor_id, None)
    }

    /// [`Engine::ensure_index`], from `preloaded` (every stored vector of `descriptor_id`,
    /// read at open) if given, else from the store.
    fn load_index(
        &self,
        descriptor_id: &str,
        preloaded: Option<FlatIndex<ShapeId>>,
    ) -> Result<usize, EngineError> {
        {
            let g = self.read_indexes();
            if let Some(ix) = g.loaded.get(descriptor_id) {
                return Ok(ix.len());
            }
            if !g.known.contains(descriptor_id) {
                return Err(unknown_descriptor(descriptor_id));
            }
        }
        let mut g = self.write_indexes();
        if let Some(t) = g.loaded.get(descriptor_id) {
            return Ok(t.values().map(Tier::len).sum());
        }
        // Every collection described under this id has a tier, empty or not.
        let mut tiers: HashMap<Arc<str>, Tier> = g
            .collections
            .values()
            .filter(|c| c.descriptor_id == descriptor_id)
            .map(|c| c.name.as_str())
            .chain((descriptor_id == self.inner.spec_id).then_some(DEFAULT_COLLECTION))
            .map(|c| (Arc::from(c), empty_tier()))
            .collect();
        let meta = &g.meta;
        let insert = |tiers: &mut HashMap<Arc<str>, Tier>, id: ShapeId, values: &[f32]| {
            // A shape without meta was deleted meanwhile.
            let Some(m) = meta.get(&id) else { return };
            let tier = tiers.entry(Arc::clone(&m.collection)).or_insert_with(empty_tier);
            if let Err(e) = tier.insert(id, values, m.tag) {
                tracing::warn!(shape = %id, error = %e, "stored descriptor skipped");
            }
        };
        match preloaded {
            Some(mut index) => {
                // Usually every vector is of one collection's shapes: the index read at open
                // then becomes that collection's tier as it is, without a copy.
                let mut one: Option<&Arc<str>> = None;
                let mut mixed = false;
                let mut stray = Vec::new();
                // The rows' label tags, in row order (this pass looks every shape up anyway).
                let mut tags = Vec::with_capacity(index.len());
                for id in index.keys() {
                    let m = meta.get(id);
                    tags.push(m.map_or(0, |m| m.tag));
                    match (m, one) {
                        // No shape record: cannot be searched (the store's check reports it).
                        (None, _) => stray.push(*id),
                        (Some(m), None) => one = Some(&m.collection),
                        (Some(m), Some(c)) => mixed |= m.collection != *c,
                    }
                }
                match one {
                    Some(c) if !mixed => {
                        // Tagged and put in label order here, only when the index is kept.
                        let mut tags = tags.into_iter();
                        index.set_tags(|_| tags.next().unwrap_or(0));
                        for id in stray {
                            index.remove(id);
                        }
                        tiers.insert(Arc::clone(c), Tier::new(index));
                    }
                    // Copied into one tier per collection (`insert` skips the strays).
                    _ => {
                        for (id, values) in index.iter() {
                            insert(&mut tiers, id, values);
                        }
                    }
                }
            }
            None => self
                .inner
                .store
                .for_each_descriptor(descriptor_id, |id, values| insert(&mut tiers, id, values))
                .map_err(|e| {
                    EngineError::store(format!("loading descriptors `{descriptor_id}`"), e)
                })?,
        }
        // A label's rows in one run (a no-op check for the tier kept whole above: `set_tags`
        // did it).
        for t in tiers.values_mut() {
            t.exact.order_by_tag();
        }
        let n = tiers.values().map(Tier::len).sum();
        let collections: Vec<Arc<str>> = tiers.keys().cloned().collect();
        g.loaded.insert(descriptor_id.to_string(), tiers);
        drop(g);
        for c in collections {
            self.maybe_build_graph(&c, descriptor_id);
        }
        Ok(n)
    }

    /// Starts building the HNSW graph of a collection's tier under `descriptor_id` in the
    /// background if it has grown to [`AnnOptions::min_vectors`] and has none (see
    /// [`crate::tier`]).
    fn maybe_build_graph(&self, collection: &str, descriptor_id: &str) {
        let opts = self.inner.ann;
        {
            let mut g = self.write_indexes();
            match g.loaded.get_mut(descriptor_id).and_then(|t| t.get_mut(collection)) {
                Some(t) if t.wants_graph(&opts) => t.building = Some(Vec::new()),
                _ => return,
            }
        }
        let engine = self.clone();
        let id = descriptor_id.to_string();
        let coll = collection.to_string();
        let spawned = std::thread::Builder::new().name("tdsearch-hnsw".into()).spawn(move || {
            let start = Instant::now();
            // The log started above, so the snapshot may already hold changes it also logs:
            // replaying an insert or a remove twice is harmless.
            let snapshot = {
                let g = engine.read_indexes();
                let Some(t) = g.tier(&coll, &id) else { return };
                t.exact.clone()
            };
            // A saved graph, verified and reconciled with the snapshot, else a new one.
            let file = GraphFile::of(&engine.inner.graph_dir, &id, &coll);
            let built = obtain_graph(&snapshot, &opts, Some(&file));
            drop(snapshot);
            // Catch up with the changes logged meanwhile outside the lock, so the graph goes
            // in with a few left to replay ([`crate::tier::INSTALL_REPLAY_MAX`]).
            let mut caught_up = 0;
            let built = built.and_then(|mut o| {
                for _ in 0..crate::tier::CATCH_UP_ROUNDS {
                    let backlog = {
                        let mut g = engine.write_indexes();
                        let Some(t) = g.loaded.get_mut(&id).and_then(|t| t.get_mut(&*coll))
                        else {
                            break;
                        };
                        match t.take_backlog() {
                            Some(b) => b,
                            None => break,
                        }
                    };
                    let n = crate::tier::replay(&mut o.graph, backlog, opts.build_threads)?;
                    caught_up += n;
                    o.unsaved += n;
                }
                Ok(o)
            });
            let mut g = engine.write_indexes();
            let locked = Instant::now();
            let Some(t) = g.loaded.get_mut(&id).and_then(|t| t.get_mut(&*coll)) else { return };
            let outcome = built.and_then(|o| Ok((t.install(o.graph, o.unsaved, &opts)?, o.source)));
            let install_ms = locked.elapsed().as_secs_f64() * 1e3;
            match outcome {
                Ok((replayed, source)) => tracing::info!(
                    descriptor = %id,
                    collection = %coll,
                    vectors = t.len(),
                    caught_up,
                    replayed,
                    install_ms,
                    loaded = matches!(source, GraphSource::Loaded(_)),
                    secs = start.elapsed().as_secs_f64(),
                    "approximate index answering"
                ),
                Err(e) => {
                    t.building = None;
                    tracing::error!(descriptor = %id, error = %e, "approximate index not built; exact search only");
                }
            }
        });
        if let Err(e) = spawned {
            tracing::error!(error = %e, "cannot start the approximate index build");
            let mut g = self.write_indexes();
            if let Some(t) = g.loaded.get_mut(descriptor_id).and_then(|t| t.get_mut(collection)) {
                t.building = None;
            }
        }
    }

    /// Writes every HNSW graph that changed since it was last written to `DATA_DIR/graphs`
    /// (what the server does at shutdown, after the workers stopped: the next start then
    /// loads a graph that needs no reconciling instead of one missing every change since
    /// its build). Returns how many were written; a failure is logged and leaves the older
    /// file, which the next start reconciles. Blocking (seconds at a million vectors): call
    /// it from a blocking thread, when nothing writes (it holds the indexes' read lock, and a
    /// writer waiting behind it would stall searches too): the server's shutdown, after its
    /// HTTP server and workers stopped.
    pub fn save_graphs(&self) -> usize {
        let g = self.read_indexes();
        let mut saved = 0;
        for (did, tiers) in &g.loaded {
            for (coll, t) in tiers {
                if t.save_graph(&GraphFile::of(&self.inner.graph_dir, did, coll)) {
                    saved += 1;
                }
            }
        }
        saved
    }

    /// Writes the warm start ([`crate::warm`]): the in-memory names, labels, metadata and
    /// vectors, sealed with the store's files after a flush, so the next start reads them
    /// from one file instead of from every record, if nothing writes to the store before it.
    /// Call it last at shutdown, from a blocking thread, once the workers have stopped: it
    /// waits for the writes in progress and holds new ones until it is done. Returns the
    /// bytes written, or 0 (logged) when the in-memory state and the store disagree on the
    /// number of shapes, which would mean a write was half done.
    ///
    /// # Errors
    /// The store's flush, or the file (a failure leaves no file: the next start reads the
    /// store).
    pub fn save_warm_start(&self) -> Result<u64, EngineError> {
        let _exclusive = self.inner.mutations.write().unwrap_or_else(|p| p.into_inner());
        let g = self.read_indexes();
        let store = self.store();
        let count = store.shape_count().map_err(|e| EngineError::store("counting shapes", e))?;
        if count != g.meta.len() {
            tracing::warn!(
                store = count,
                memory = g.meta.len(),
                "the store and the in-memory shapes differ: no warm start written"
            );
            return Ok(0);
        }
        let seal = store.seal().map_err(|e| EngineError::store("sealing the store", e))?;
        let write = || -> std::io::Result<u64> {
            let mut w = warm::Writer::create(store.dir(), &seal, &g.known, g.meta.len())?;
            for (id, m) in &g.meta {
                w.shape(&warm::ShapeOut {
                    id: *id,
                    collection: &m.collection,
                    descriptor: &m.descriptor,
                    name: m.name.as_deref(),
                    label: m.label.as_deref(),
                    metadata: m.metadata.as_deref(),
                })?;
            }
            for (did, tiers) in &g.loaded {
                let rows = tiers.values().map(|t| t.exact.len()).sum();
                let dim = tiers.values().next().map_or(tdsearch_descriptor::DIM, |t| t.exact.dim());
                w.vectors(did, dim, rows, tiers.values().flat_map(|t| t.exact.iter()))?;
            }
            w.finish()
        };
        write().map_err(|e| {
            warm::remove_partial(store.dir());
            EngineError::Config(format!("cannot write the warm-start file: {e}"))
        })
    }

    /// Whether the default collection's index of `descriptor_id` has an approximate index
    /// answering queries now.
    pub fn has_approximate_index(&self, descriptor_id: &str) -> bool {
        self.has_approximate_index_in(DEFAULT_COLLECTION, descriptor_id)
    }

    /// [`Engine::has_approximate_index`] of a collection.
    pub fn has_approximate_index_in(&self, collection: &str, descriptor_id: &str) -> bool {
        self.read_indexes().tier(collection, descriptor_id).is_some_and(|t| t.ann.is_some())
    }

    /// Stores a prepared mesh and queues its job, or finds the same geometry already stored
    /// (whatever external id either has: geometry is the identity, and the new name, label,
    /// metadata and external id are then not applied). An external id that another shape
    /// (with other geometry) has is [`EngineError::Conflict`]. The caller must flush the store
    /// before acknowledging.
    pub fn ingest(
        &self,
        prepared: &PreparedMesh,
        meta: UploadMeta,
    ) -> Result<Ingested, EngineError> {
        let _writing = self.writable()?;
        let store = &self.inner.store;
        let collection = meta.collection.clone().unwrap_or_else(|| DEFAULT_COLLECTION.to_owned());
        let descriptor_id = self.collection_descriptor(&collection)?;
        if let Some(existing) = store
            .shape_by_hash(&collection, &prepared.hash)
            .map_err(|e| EngineError::store("lookup", e))?
        {
            return Ok(Ingested::Duplicate { shape_id: existing });
        }
        if let Some(x) = meta.external_id.as_deref() {
            // Refused before the mesh is stored (the store's transaction decides a race).
            if let Some(other) = store
                .shape_by_external_id(&collection, x)
                .map_err(|e| EngineError::store("lookup", e))?
            {
                let taken = tdsearch_store::StoreError::ExternalIdTaken {
                    external_id: x.to_owned(),
                    shape: other,
                };
                return Err(EngineError::Conflict(taken.to_string()));
            }
        }
        let queue = &self.inner.queue;
        queue
            .put_mesh(&prepared.hash, &prepared.canonical)
            .map_err(|e| EngineError::queue("storing the mesh", e))?;
        let record = ShapeRecord {
            id: ShapeId::random(),
            name: meta.name,
            label: meta.label,
            metadata: meta.metadata,
            external_id: meta.external_id,
            collection,
            mesh_hash: prepared.hash,
            format: prepared.format.as_str().to_string(),
            n_vertices: prepared.n_vertices() as u64,
            n_faces: prepared.n_faces() as u64,
            created_at_ms: now_ms(),
            status: ShapeStatus::Queued,
            job_id: None,
            descriptor_id,
        };
        let shape_id = record.id;
        // The meta goes in before the job exists, so a worker that finishes it at once
        // finds the shape's name and label; taken out again if the job is not queued.
        let meta = HitMeta::of(&record);
        self.write_indexes().set_meta(shape_id, meta);
        let submitted = queue.submit(record);
        if !matches!(submitted, Ok(Submitted::Enqueued { .. })) {
            self.write_indexes().remove_meta(&shape_id);
        }
        let submitted = submitted.map_err(|e| match e {
            tdsearch_queue::QueueError::Store(StoreError::UnknownCollection(c)) => {
                EngineError::NotFound(format!("no collection `{c}`"))
            }
            e => EngineError::queue("queueing the job", e),
        });
        match submitted? {
            Submitted::Enqueued { job_id, .. } => {
                self.inner.wake.notify();
                Ok(Ingested::Queued { shape_id, job_id })
            }
            Submitted::Duplicate { shape_id } => Ok(Ingested::Duplicate { shape_id }),
        }
    }

    /// Claims one pending job and runs it to completion or failure (through
    /// [`tdsearch_queue::run_once`]); `None` when the queue is empty. On a store error the job
    /// stays in flight and recovery requeues it at the next start.
    pub fn process_next(&self) -> Result<Option<Processed>, EngineError> {
        let mut ran: Option<Ran> = None;
        let outcome = run_once(&*self.inner.queue, |shape, bytes| {
            let shape_id = shape.id;
            let descriptor_id = shape.descriptor_id.clone();
            self.inner.running.lock().unwrap_or_else(|e| e.into_inner()).insert(shape_id);
            let exe = self.inner.compute_exe.as_deref();
            let abort = exe.is_some() && abort_hook(shape.name.as_deref());
            let (spec, limits) = (&self.inner.spec, &self.inner.limits);
            let result = compute_stored(exe, bytes, &descriptor_id, spec, limits, abort);
            let seen = match &result {
                Ok((d, secs)) => Ok((d.values.clone(), *secs)),
                Err(JobFailure::Failed(r) | JobFailure::Crashed(r)) => Err(r.clone()),
            };
            ran = Some((shape_id, descriptor_id, seen));
            result.map(|(d, _)| d)
        });
        if let Some((shape_id, ..)) = &ran {
            self.inner.running.lock().unwrap_or_else(|e| e.into_inner()).remove(shape_id);
        }
        self.inner.completions.notify_waiters();
        let outcome = outcome.map_err(|e| EngineError::queue("recording a job's result", e))?;
        let Some((shape_id, descriptor_id, result)) = ran else {
            return match outcome {
                Outcome::Empty => Ok(None),
                // A job whose mesh could not be read failed before computing.
                Outcome::Failed { shape, reason, .. } => {
                    Ok(Some(Processed { shape_id: shape, outcome: Err(reason) }))
                }
                Outcome::Completed { shape, .. }
                | Outcome::Dropped { shape, .. }
                | Outcome::Crashed { shape, .. } => {
                    Ok(Some(Processed { shape_id: shape, outcome: Err("dropped".into()) }))
                }
            };
        };
        Ok(Some(match (outcome, result) {
            (Outcome::Completed { .. }, Ok((values, secs))) => {
                self.index_insert(&descriptor_id, shape_id, &values);
                Processed { shape_id, outcome: Ok(secs) }
            }
            (Outcome::Failed { reason, .. }, _) => {
                tracing::warn!(shape = %shape_id, %reason, "descriptor job failed");
                Processed { shape_id, outcome: Err(reason) }
            }
            (Outcome::Crashed { reason, failed, .. }, _) => {
                tracing::warn!(shape = %shape_id, %reason, failed, "descriptor computation crashed");
                Processed { shape_id, outcome: Err(reason) }
            }
            (_, Ok((_, secs))) => Processed { shape_id, outcome: Ok(secs) },
            (_, Err(reason)) => Processed { shape_id, outcome: Err(reason) },
        }))
    }

    /// Records the results that workers of other processes computed (see
    /// [`JobQueue::apply_remote_results`]; waits up to `wait` for the first) and indexes them.
    /// Returns how many were taken. A queue without remote workers has none.
    ///
    /// # Errors
    /// [`EngineError::Queue`] when the transport or the store fails (nothing was consumed).
    pub fn apply_remote_results(&self, wait: Duration) -> Result<usize, EngineError> {
        let applied = self
            .inner
            .queue
            .apply_remote_results(wait)
            .map_err(|e| EngineError::queue("taking remote results", e))?;
        for a in &applied {
            match (&a.outcome, a.finish) {
                (Ok(values), Finish::Applied { .. }) => {
                    self.index_insert(&a.descriptor_id, a.shape, values);
                    metrics::counter!("tdsearch_jobs_completed_total").increment(1);
                }
                (Err(reason), Finish::Applied { .. }) => {
                    tracing::warn!(shape = %a.shape, %reason, "descriptor job failed on a remote worker");
                    metrics::counter!("tdsearch_jobs_failed_total").increment(1);
                }
                (_, Finish::Dropped) => {}
            }
        }
        if !applied.is_empty() {
            self.inner.completions.notify_waiters();
        }
        Ok(applied.len())
    }

    /// The configured descriptor of `geometry` (a mesh or a point cloud), computed on this
    /// thread (CPU work: call from a worker thread or `spawn_blocking`).
    ///
    /// # Errors
    /// [`EngineError::Undescribable`] with the descriptor's reason.
    pub fn describe(&self, geometry: &Geometry) -> Result<Descriptor, EngineError> {
        self.describe_with(&self.inner.spec, geometry)
    }

    /// The descriptor of `geometry` a collection's shapes have ([`Engine::describe`] for the
    /// default collection).
    ///
    /// # Errors
    /// [`EngineError::NotFound`] for an unknown collection, else as [`Engine::describe`].
    pub fn describe_in(
        &self,
        collection: &str,
        geometry: &Geometry,
    ) -> Result<Descriptor, EngineError> {
        let id = self.collection_descriptor(collection)?;
        if id == self.inner.spec_id {
            return self.describe(geometry);
        }
        let spec = DescriptorSpec::parse(&id)
            .map_err(|e| EngineError::Config(format!("collection `{collection}`: {e}")))?;
        self.describe_with(&spec, geometry)
    }

    fn describe_with(
        &self,
        spec: &DescriptorSpec,
        geometry: &Geometry,
    ) -> Result<Descriptor, EngineError> {
        let opts = ComputeOptions::default();
        let mut v = compute_geometry(geometry, std::slice::from_ref(spec), &opts)
            .map_err(|e| EngineError::Undescribable(format!("cannot compute a descriptor: {e}")))?;
        Ok(v.remove(0))
    }

    /// Adds a computed descriptor to the in-memory index, unless the shape was deleted meanwhile.
    /// The in-memory names and labels are the record of which shapes exist: ingest adds a
    /// shape's before its job is queued, [`Engine::delete`] removes it under this same lock, so
    /// the check needs no store read while every search waits on the lock.
    fn index_insert(&self, descriptor_id: &str, shape_id: ShapeId, values: &[f32]) {
        let mut g = self.write_indexes();
        g.known.insert(descriptor_id.to_owned());
        let Some((collection, tag)) =
            g.meta.get(&shape_id).map(|m| (Arc::clone(&m.collection), m.tag))
        else {
            return;
        };
        let mut grow = false;
        if let Some(tiers) = g.loaded.get_mut(descriptor_id) {
            let ix = tiers.entry(Arc::clone(&collection)).or_insert_with(empty_tier);
            if let Err(e) = ix.insert(shape_id, values, tag) {
                tracing::warn!(shape = %shape_id, error = %e, "descriptor not indexed");
            }
            grow = ix.wants_graph(&self.inner.ann);
        }
        drop(g);
        if grow {
            self.maybe_build_graph(&collection, descriptor_id);
        }
    }

    /// The `k` nearest shapes of the default collection in `descriptor_id`'s index of a query
    /// vector, nearest first, with names and labels (shapes deleted meanwhile are skipped).
    ///
    /// # Errors
    /// [`EngineError::InvalidParameter`] for an unknown descriptor id or a bad query vector.
    pub fn search(
        &self,
        descriptor_id: &str,
        query: &[f32],
        k: usize,
        exclude: Option<ShapeId>,
    ) -> Result<Vec<Hit>, EngineError> {
        let all = HitFilter::default();
        Ok(self.search_where(DEFAULT_COLLECTION, descriptor_id, query, k, exclude, &all)?.hits)
    }

    /// [`Engine::search`] among the shapes `filter` admits: the filter runs inside the search,
    /// so the answer has `k` hits whenever `k` shapes match. Names and labels come from memory.
    /// The HNSW graph answers when there is one, unless `filter.exact` or a filter admits few
    /// shapes ([`crate::tier`]). An unfiltered exact search shares its scan with the ones
    /// running beside it ([`crate::coalesce`]).
    ///
    /// # Errors
    /// As [`Engine::search`].
    pub fn search_where(
        &self,
        collection: &str,
        descriptor_id: &str,
        query: &[f32],
        k: usize,
        exclude: Option<ShapeId>,
        filter: &HitFilter,
    ) -> Result<Answer, EngineError> {
        self.ensure_index(descriptor_id)?;
        let g = self.read_indexes();
        let Some(ix) = g.tier(collection, descriptor_id) else {
            return Ok(Answer { hits: Vec::new(), path: SearchPath::Exact });
        };
        let batch_max = self.inner.ann.exact_batch_max;
        if batch_max > 1 && filter.admits_all() && (filter.exact || ix.ann.is_none()) {
            drop(g);
            // A shared scan costs one more query little; only a caller gone already is
            // left out.
            abandoned(filter)?;
            let q = Query { vector: query.to_vec(), k, exclude };
            // One lane per tier. A collection name has no `/` (names are `[a-z0-9_-]`), so
            // `collection/descriptor id` names exactly one pair.
            let lane = format!("{collection}/{descriptor_id}");
            let neighbors = self.inner.coalescer.search(&lane, q, batch_max, |batch| {
                self.scan_exact(collection, descriptor_id, batch)
            })?;
            let g = self.read_indexes();
            return Ok(Answer { hits: hits_of(&g, neighbors), path: SearchPath::Exact });
        }
        // A search alone: its turn first, then the lock (a writer never waits behind the
        // searches in line, only behind the few running).
        drop(g);
        let _turn = self.inner.search_gate.enter();
        abandoned(filter)?;
        let g = self.read_indexes();
        let Some(ix) = g.tier(collection, descriptor_id) else {
            return Ok(Answer { hits: Vec::new(), path: SearchPath::Exact });
        };
        search_tier(&g, ix, query, k, exclude, filter, self.inner.ann.exact_filter_fraction)
    }

    /// One exact scan for a batch of searches of `descriptor_id` (the coalescer's leader
    /// runs it): valid queries through [`FlatIndex::search_batch`] at the largest `k` (a
    /// top-k is a prefix of a larger top-k: the order is total), a bad one alone to its error.
    fn scan_exact(
        &self,
        collection: &str,
        descriptor_id: &str,
        batch: &[Query],
    ) -> Vec<Result<Vec<tdsearch_index::Neighbor<ShapeId>>, EngineError>> {
        let g = self.read_indexes();
        let Some(ix) = g.tier(collection, descriptor_id) else {
            return batch.iter().map(|_| Ok(Vec::new())).collect();
        };
        let one = |q: &Query| ix.exact.search(&q.vector, q.k, q.exclude).map_err(|e| bad_query(&e));
        let dim = ix.exact.dim();
        let valid = |q: &Query| q.vector.len() == dim && q.vector.iter().all(|x| x.is_finite());
        let good: Vec<&Query> = batch.iter().filter(|q| valid(q)).collect();
        if good.len() < 2 {
            return batch.iter().map(one).collect();
        }
        let k_max = good.iter().map(|q| q.k).max().unwrap_or(0);
        let flat: Vec<f32> = good.iter().flat_map(|q| q.vector.iter().copied()).collect();
        let excludes: Vec<Option<ShapeId>> = good.iter().map(|q| q.exclude).collect();
        let mut answers = match ix.exact.search_batch_stats(&flat, k_max, Some(&excludes)) {
            Ok((a, stats)) => {
                metrics::histogram!("tdsearch_exact_batch_queries").record(good.len() as f64);
                metrics::counter!("tdsearch_exact_batch_rescans_total")
                    .increment(stats.rescanned as u64);
                a.into_iter()
            }
            Err(_) => return batch.iter().map(one).collect(),
        };
        batch
            .iter()
            .map(|q| {
                if !valid(q) {
                    return one(q);
                }
                let mut n = answers.next().unwrap_or_default();
                n.truncate(q.k);
                Ok(n)
            })
            .collect()
    }

    /// [`Engine::search_where`] for many queries (`(vector, exclude)` each) of one descriptor
    /// id at once, answers in order. Without a label filter, when the exact scan answers
    /// (no graph, or `filter.exact`), the vectors are read once for the whole batch
    /// ([`FlatIndex::search_batch`]) instead of once per query: same answers, a fraction of
    /// the memory traffic.
    ///
    /// # Errors
    /// As [`Engine::search`] (one bad query vector fails the batch).
    pub fn search_many(
        &self,
        collection: &str,
        descriptor_id: &str,
        queries: &[(Vec<f32>, Option<ShapeId>)],
        k: usize,
        filter: &HitFilter,
    ) -> Result<Vec<Answer>, EngineError> {
        self.ensure_index(descriptor_id)?;
        let g = self.read_indexes();
        let Some(ix) = g.tier(collection, descriptor_id) else {
            return Ok(queries
                .iter()
                .map(|_| Answer { hits: Vec::new(), path: SearchPath::Exact })
                .collect());
        };
        if filter.admits_all() && (filter.exact || ix.ann.is_none()) && queries.len() > 1 {
            abandoned(filter)?;
            let flat: Vec<f32> = queries.iter().flat_map(|(v, _)| v.iter().copied()).collect();
            let excludes: Vec<Option<ShapeId>> = queries.iter().map(|(_, e)| *e).collect();
            let all = ix
                .exact
                .search_batch(&flat, k, Some(&excludes))
                .map_err(|e| EngineError::InvalidParameter(format!("bad query vector: {e}")))?;
            return Ok(all
                .into_iter()
                .map(|n| Answer { hits: hits_of(&g, n), path: SearchPath::Exact })
                .collect());
        }
        let fraction = self.inner.ann.exact_filter_fraction;
        // One turn per query, in line with the single searches, the lock held only meanwhile.
        drop(g);
        queries
            .iter()
            .map(|(q, ex)| {
                let _turn = self.inner.search_gate.enter();
                abandoned(filter)?;
                let g = self.read_indexes();
                match g.tier(collection, descriptor_id) {
                    Some(ix) => search_tier(&g, ix, q, k, *ex, filter, fraction),
                    None => Ok(Answer { hits: Vec::new(), path: SearchPath::Exact }),
                }
            })
            .collect()
    }

    /// A shape's record, `None` if there is none or its collection was deleted (its shapes
    /// leave the store after the collection: [`Engine::start_collection_delete`]).
    ///
    /// # Errors
    /// A store error.
    pub fn shape(&self, id: ShapeId) -> Result<Option<ShapeRecord>, EngineError> {
        let rec =
            self.inner.store.shape(id).map_err(|e| EngineError::store("reading the shape", e))?;
        Ok(rec.filter(|r| {
            r.collection == DEFAULT_COLLECTION
                || self.read_indexes().collections.contains_key(&r.collection)
        }))
    }

    /// The descriptor id and stored descriptor of a ready shape: what [`Engine::similar`]
    /// searches with.
    ///
    /// # Errors
    /// [`EngineError::NotFound`] if unknown, [`EngineError::NotReady`] without a descriptor.
    pub fn query_of(&self, id: ShapeId) -> Result<(String, Vec<f32>), EngineError> {
        let store = &self.inner.store;
        let rec = store
            .shape(id)
            .map_err(|e| EngineError::store("reading the shape", e))?
            .ok_or_else(|| EngineError::NotFound(format!("no shape `{id}`")))?;
        match &rec.status {
            ShapeStatus::Ready => {}
            ShapeStatus::Failed { reason } => {
                return Err(EngineError::NotReady(format!(
                    "shape `{id}` has no descriptor: its job failed: {reason}"
                )))
            }
            ShapeStatus::Queued => {
                let status = if self.is_running(id) { "running" } else { "queued" };
                return Err(EngineError::NotReady(format!(
                    "shape `{id}` is not ready yet (status {status})"
                )));
            }
        }
        let d = store
            .descriptor(id, &rec.descriptor_id)
            .map_err(|e| EngineError::store("reading the descriptor", e))?
            .ok_or_else(|| EngineError::NotReady(format!("shape `{id}` has no descriptor")))?;
        Ok((rec.descriptor_id, d.values))
    }

    /// The `k` nearest shapes of a stored, ready shape (itself excluded): its descriptor id and
    /// the hits.
    ///
    /// # Errors
    /// [`EngineError::NotFound`] if unknown, [`EngineError::NotReady`] without a descriptor.
    pub fn similar(&self, id: ShapeId, k: usize) -> Result<(String, Vec<Hit>), EngineError> {
        let (d, a) = self.similar_where(id, k, &HitFilter::default())?;
        Ok((d, a.hits))
    }

    /// [`Engine::similar`] among the shapes `filter` admits ([`Engine::search_where`]).
    ///
    /// # Errors
    /// As [`Engine::similar`].
    pub fn similar_where(
        &self,
        id: ShapeId,
        k: usize,
        filter: &HitFilter,
    ) -> Result<(String, Answer), EngineError> {
        let (collection, descriptor_id, query) = match self.indexed_query(id) {
            Some(q) => q,
            None => {
                let (descriptor_id, query) = self.query_of(id)?;
                (Arc::from(self.collection_of(id)?.as_str()), descriptor_id, query)
            }
        };
        let hits = self.search_where(&collection, &descriptor_id, &query, k, Some(id), filter)?;
        Ok((descriptor_id, hits))
    }

    /// The collection, descriptor id and vector of a shape whose vector is in its
    /// collection's loaded index: what [`Engine::similar_where`] searches with, read from
    /// memory (no store read; at 1M shapes the store's pages are not all in the page cache).
    /// `None` when it is not there (not ready, failed, unknown, or described under another
    /// id than its collection's): the store then answers, with the reason.
    fn indexed_query(&self, id: ShapeId) -> Option<(Arc<str>, String, Vec<f32>)> {
        let g = self.read_indexes();
        let m = g.meta.get(&id)?;
        let v = g.tier(&m.collection, &m.descriptor)?.exact.get(id)?.to_vec();
        Some((Arc::clone(&m.collection), m.descriptor.to_string(), v))
    }

    /// Changes a shape's name, label or metadata (no recompute: the geometry is the same),
    /// in the store and in what searches show and filter on. The caller flushes.
    ///
    /// # Errors
    /// [`EngineError::NotFound`] for an unknown shape; a store error (an over-long name or
    /// label is [`tdsearch_store::StoreError::Invalid`]).
    pub fn edit(&self, id: ShapeId, edit: &ShapeEdit) -> Result<ShapeRecord, EngineError> {
        let _writing = self.writable()?;
        let _serial = self.inner.edits.lock().unwrap_or_else(|e| e.into_inner());
        let rec = self
            .inner
            .store
            .edit_shape(id, edit)
            .map_err(|e| EngineError::store("editing the shape", e))?
            .ok_or_else(|| EngineError::NotFound(format!("no shape `{id}`")))?;
        let mut g = self.write_indexes();
        // A delete that ran meanwhile removed the meta: an edit must not bring it back.
        if g.meta.contains_key(&id) {
            g.set_meta(id, HitMeta::of(&rec));
        }
        Ok(rec)
    }

    /// Cancels a pending job ([`JobQueue::cancel`]): the job and its shape end `failed` with
    /// "cancelled", and the shape can be retried. Returns the job as it is now. The caller
    /// flushes.
    ///
    /// # Errors
    /// [`EngineError::NotFound`] for an unknown job, [`EngineError::Conflict`] for one a worker
    /// is computing or that has finished.
    pub fn cancel_job(&self, job: JobId) -> Result<JobRecord, EngineError> {
        let _writing = self.writable()?;
        let outcome = match self.inner.queue.cancel(job, "cancelled by a client") {
            Err(tdsearch_queue::QueueError::UnknownJob(_)) => {
                return Err(EngineError::NotFound(format!("no job `{job}`")))
            }
            r => r.map_err(|e| EngineError::queue("cancelling the job", e))?,
        };
        let record = |engine: &Engine| {
            engine
                .inner
                .queue
                .job(job)
                .map_err(|e| EngineError::queue("reading the job", e))?
                .ok_or_else(|| EngineError::NotFound(format!("no job `{job}`")))
        };
        match outcome {
            Cancelled::Cancelled => {
                self.inner.completions.notify_waiters();
                record(self)
            }
            Cancelled::Running => Err(EngineError::Conflict(format!(
                "job `{job}` is running: only a pending job can be cancelled"
            ))),
            Cancelled::Finished(state) => Err(EngineError::Conflict(format!(
                "job `{job}` has already finished ({})",
                match state {
                    JobState::Done => "done",
                    _ => "failed",
                }
            ))),
        }
    }

    /// Queues a failed shape again ([`JobQueue::retry`]): a new job under the shape's
    /// descriptor id. Returns it. The caller flushes.
    ///
    /// # Errors
    /// [`EngineError::NotFound`] for an unknown shape, [`EngineError::Conflict`] for one that
    /// has not failed.
    pub fn retry(&self, id: ShapeId) -> Result<JobId, EngineError> {
        let _writing = self.writable()?;
        match self.inner.queue.retry(id).map_err(|e| EngineError::queue("retrying the shape", e))? {
            None => Err(EngineError::NotFound(format!("no shape `{id}`"))),
            Some(Retried::Queued(job)) => {
                self.inner.wake.notify();
                Ok(job)
            }
            Some(Retried::NotFailed(status)) => Err(EngineError::Conflict(format!(
                "shape `{id}` has not failed (status {}): only a failed shape can be retried",
                match status {
                    ShapeStatus::Ready => "ready",
                    _ => "queued",
                }
            ))),
        }
    }

    /// Makes every stored shape be described under the configured descriptor
    /// ([`JobQueue::requeue_all`]): a shape with a descriptor under it already becomes ready
    /// under it, the others get a job; descriptors under other ids are kept. Returns the
    /// number of jobs queued. While a shape waits for its new descriptor it is `queued` (its
    /// `/similar` answers not-ready); searches see each shape as its job completes. The
    /// caller flushes.
    pub fn reindex(&self) -> Result<usize, EngineError> {
        let _writing = self.writable()?;
        let queued = self
            .inner
            .queue
            .requeue_all(&self.inner.spec_id)
            .map_err(|e| EngineError::queue("queueing every shape again", e))?;
        // The records of the default collection name the configured id now, so `/similar`
        // reads their vectors from its index (or, not there yet, answers not-ready).
        self.write_indexes().redescribe(DEFAULT_COLLECTION, &self.inner.spec_id);
        if queued > 0 {
            self.inner.wake.notify();
        }
        Ok(queued)
    }

    /// Deletes a shape from the store and every index; false when it did not exist.
    pub fn delete(&self, id: ShapeId) -> Result<bool, EngineError> {
        let _writing = self.writable()?;
        self.delete_here(id)
    }

    /// [`Engine::delete`] without the replica check (a replica applies the primary's deletes).
    pub(crate) fn delete_here(&self, id: ShapeId) -> Result<bool, EngineError> {
        let existed =
            self.inner.store.delete_shape(id).map_err(|e| EngineError::store("delete", e))?;
        let mut g = self.write_indexes();
        for tiers in g.loaded.values_mut() {
            for ix in tiers.values_mut() {
                ix.remove(id);
            }
        }
        g.remove_meta(&id);
        Ok(existed)
    }

    /// The collection of a stored shape (from memory).
    ///
    /// # Errors
    /// [`EngineError::NotFound`] for an unknown shape.
    pub fn collection_of(&self, id: ShapeId) -> Result<String, EngineError> {
        self.read_indexes()
            .meta
            .get(&id)
            .map(|m| m.collection.to_string())
            .ok_or_else(|| EngineError::NotFound(format!("no shape `{id}`")))
    }

    /// The descriptor id a collection's shapes are described with.
    ///
    /// # Errors
    /// [`EngineError::NotFound`] for an unknown collection.
    pub fn collection_descriptor(&self, collection: &str) -> Result<String, EngineError> {
        self.read_indexes()
            .descriptor_of(collection, &self.inner.spec_id)
            .map(str::to_owned)
            .ok_or_else(|| no_collection(collection))
    }

    /// Creates a collection whose shapes are described with `descriptor` (a descriptor name,
    /// such as `d2`, or a full id), fixed for the collection's life. The caller flushes.
    ///
    /// # Errors
    /// [`EngineError::InvalidParameter`] for a bad name or an unknown descriptor,
    /// [`EngineError::Conflict`] when the name is taken (`default` always is).
    pub fn create_collection(
        &self,
        name: &str,
        descriptor: &str,
    ) -> Result<CollectionInfo, EngineError> {
        let _writing = self.writable()?;
        if let Some(why) = tdsearch_store::invalid_collection_name(name) {
            return Err(EngineError::InvalidParameter(why));
        }
        let spec = DescriptorSpec::parse(descriptor).map_err(|e| {
            let shown: String = descriptor.chars().take(80).collect();
            EngineError::InvalidParameter(format!("unknown descriptor `{shown}`: {e}"))
        })?;
        let record = CollectionRecord {
            name: name.to_owned(),
            descriptor_id: spec.id(),
            created_at_ms: now_ms(),
        };
        let mut g = self.write_indexes();
        if g.deleting.contains(name) {
            return Err(EngineError::Conflict(format!(
                "collection `{name}` is being deleted: make it again once its shapes are gone"
            )));
        }
        match self.inner.store.create_collection(&record) {
            Ok(()) => {}
            Err(StoreError::CollectionExists(_)) => {
                return Err(EngineError::Conflict(format!("collection `{name}` exists already")))
            }
            Err(StoreError::Invalid(why)) => return Err(EngineError::InvalidParameter(why)),
            Err(e) => return Err(EngineError::store("creating the collection", e)),
        }
        g.known.insert(record.descriptor_id.clone());
        if let Some(tiers) = g.loaded.get_mut(&record.descriptor_id) {
            tiers.entry(Arc::from(name)).or_insert_with(empty_tier);
        }
        g.collections.insert(name.to_owned(), record.clone());
        Ok(CollectionInfo {
            name: record.name,
            descriptor_id: record.descriptor_id,
            shapes: 0,
            created_at_ms: Some(record.created_at_ms),
        })
    }

    /// Every collection, the default first, then by name.
    pub fn collections(&self) -> Vec<CollectionInfo> {
        let g = self.read_indexes();
        let count = |c: &str| g.counts.get(c).copied().unwrap_or(0);
        let default = CollectionInfo {
            name: DEFAULT_COLLECTION.to_owned(),
            descriptor_id: self.inner.spec_id.clone(),
            shapes: count(DEFAULT_COLLECTION),
            created_at_ms: None,
        };
        std::iter::once(default)
            .chain(g.collections.values().map(|c| CollectionInfo {
                name: c.name.clone(),
                descriptor_id: c.descriptor_id.clone(),
                shapes: count(&c.name),
                created_at_ms: Some(c.created_at_ms),
            }))
            .collect()
    }

    /// One collection.
    ///
    /// # Errors
    /// [`EngineError::NotFound`] for an unknown one.
    pub fn collection(&self, name: &str) -> Result<CollectionInfo, EngineError> {
        self.collections().into_iter().find(|c| c.name == name).ok_or_else(|| no_collection(name))
    }

    /// Deletes a collection and every shape in it; returns how many shapes went. Uploads
    /// into it are refused from the moment it starts. The caller flushes.
    ///
    /// # Errors
    /// [`EngineError::NotFound`] for an unknown collection, [`EngineError::Conflict`] for the
    /// default one (which always exists) or one being deleted.
    pub fn delete_collection(&self, name: &str) -> Result<usize, EngineError> {
        self.start_collection_delete(name)?.finish()
    }

    /// The part of [`Engine::delete_collection`] that makes the collection gone: its record
    /// (one store write: from then on it is `NotFound` and uploads into it are refused) and
    /// its shapes in memory (no search returns them). What is left, its shapes in the store,
    /// is [`CollectionDeletion::finish`], for the caller to run where it can take long (about
    /// 4,400 shapes a second here). Until that ends (or this process does) a collection of the
    /// same name cannot be made: a start after a crash would take the old shapes for its own.
    /// The caller flushes (the record's removal is durable then).
    ///
    /// # Errors
    /// As [`Engine::delete_collection`].
    pub fn start_collection_delete(&self, name: &str) -> Result<CollectionDeletion, EngineError> {
        let _writing = self.writable()?;
        self.start_collection_delete_here(name)
    }

    /// [`Engine::delete_collection`] without the replica check.
    pub(crate) fn delete_collection_here(&self, name: &str) -> Result<usize, EngineError> {
        self.start_collection_delete_here(name)?.finish()
    }

    fn start_collection_delete_here(&self, name: &str) -> Result<CollectionDeletion, EngineError> {
        if name == DEFAULT_COLLECTION {
            return Err(EngineError::Conflict(
                "the default collection always exists: delete its shapes instead".to_owned(),
            ));
        }
        let record = {
            let mut g = self.write_indexes();
            let Some(record) = g.collections.remove(name) else {
                return Err(no_collection(name));
            };
            g.deleting.insert(name.to_owned());
            record
        };
        // The store's part (the record, a scan of the members) outside the lock searches take.
        let ids = match self.inner.store.remove_collection(name) {
            Ok(ids) => ids.unwrap_or_default(),
            Err(e) => {
                let mut g = self.write_indexes();
                g.deleting.remove(name);
                g.collections.insert(name.to_owned(), record);
                return Err(EngineError::store("deleting the collection", e));
            }
        };
        let deletion = CollectionDeletion { engine: self.clone(), name: name.to_owned(), ids };
        let mut g = self.write_indexes();
        for (did, tiers) in g.loaded.iter_mut() {
            if tiers.remove(name).is_some() {
                GraphFile::of(&self.inner.graph_dir, did, name).remove();
            }
        }
        let gone: Vec<ShapeId> =
            g.meta.iter().filter(|(_, m)| &*m.collection == name).map(|(id, _)| *id).collect();
        for id in &gone {
            g.remove_meta(id);
        }
        // The collection's descriptor id is forgotten when nothing else names it and no shape
        // has one: what a start that reads the store knows (its stored descriptor ids and
        // those configured), so a search naming it is refused before and after a restart alike.
        let did = record.descriptor_id;
        let named =
            did == self.inner.spec_id || g.collections.values().any(|c| c.descriptor_id == did);
        if !named && g.loaded.get(&did).is_none_or(|t| t.values().all(|t| t.len() == 0)) {
            g.loaded.remove(&did);
            g.known.remove(&did);
        }
        Ok(deletion)
    }

    /// [`EngineError::ReadOnly`] on a read replica: its shapes are the primary's.
    /// Refuses a write on a read replica; otherwise the write's share of
    /// [`EngineInner::mutations`], held until the write (store and memory) is done.
    fn writable(&self) -> Result<std::sync::RwLockReadGuard<'_, ()>, EngineError> {
        if self.is_replica() {
            return Err(EngineError::ReadOnly(
                "this is a read replica: its shapes come from the primary, which takes every write"
                    .to_owned(),
            ));
        }
        Ok(self.inner.mutations.read().unwrap_or_else(|p| p.into_inner()))
    }

    /// Whether this engine publishes a feed or follows one.
    pub(crate) fn feed_role(&self) -> &FeedRole {
        &self.inner.feed
    }

    /// Wakes whoever waits for completions (a replica's import counts as one).
    pub(crate) fn notify_completions(&self) {
        self.inner.completions.notify_waiters();
    }

    /// The in-memory side of a shape a replica imported: its name, label and collection, and
    /// its vectors in every loaded index (removed from those of descriptor ids it no longer
    /// has).
    pub(crate) fn replicated_shape(&self, state: &tdsearch_store::ShapeState) {
        let id = state.record.id;
        {
            let mut g = self.write_indexes();
            for (did, tiers) in g.loaded.iter_mut() {
                if !state.descriptors.iter().any(|(d, _)| d == did) {
                    for t in tiers.values_mut() {
                        t.remove(id);
                    }
                }
            }
            g.set_meta(id, HitMeta::of(&state.record));
        }
        for (did, d) in &state.descriptors {
            self.index_insert(did, id, &d.values);
        }
    }

    /// The in-memory side of a collection a replica imported (as [`Engine::create_collection`]
    /// does after its store write).
    pub(crate) fn replicated_collection(&self, record: CollectionRecord) {
        let mut g = self.write_indexes();
        g.known.insert(record.descriptor_id.clone());
        if let Some(tiers) = g.loaded.get_mut(&record.descriptor_id) {
            tiers.entry(Arc::from(record.name.as_str())).or_insert_with(empty_tier);
        }
        g.collections.insert(record.name.clone(), record);
    }

    /// Waits (on a worker thread) for work or the polling interval.
    pub(crate) fn wait_for_work(&self, timeout: Duration) {
        self.inner.wake.wait(timeout);
    }

    /// Notified whenever a job finishes (for a request that waits for its descriptor).
    pub fn completions(&self) -> &tokio::sync::Notify {
        &self.inner.completions
    }

    /// Asks the workers to stop after their current job.
    pub fn request_stop(&self) {
        self.inner.stopping.store(true, Ordering::SeqCst);
        self.inner.wake.notify();
    }

    /// True once [`Engine::request_stop`] was called.
    pub fn stopping(&self) -> bool {
        self.inner.stopping.load(Ordering::SeqCst)
    }

    /// Runs pending jobs on this thread until the queue is empty; returns how many ran and how
    /// many of those failed. `progress` is called after each job.
    pub fn drain(
        &self,
        mut progress: impl FnMut(&Processed),
    ) -> Result<(usize, usize), EngineError> {
        let (mut done, mut failed) = (0, 0);
        while let Some(p) = self.process_next()? {
            done += 1;
            if p.outcome.is_err() {
                failed += 1;
            }
            progress(&p);
        }
        Ok((done, failed))
    }
}

/// Parses a stored mesh and computes the descriptor `descriptor_id` (`default` when it is that
/// one's id, else parsed from the id); returns it with the seconds it took. Never panics: a
/// panic in the numerical code becomes a failure reason. CPU work: call it from a worker thread.
///
/// # Errors
/// The failure reason, for the job's record.
pub fn compute_job(
    bytes: &[u8],
    descriptor_id: &str,
    default: &DescriptorSpec,
    limits: &Limits,
) -> Result<(StoredDescriptor, f64), String> {
    let spec = if descriptor_id == default.id() {
        default.clone()
    } else {
        DescriptorSpec::parse(descriptor_id)
            .map_err(|e| format!("unknown descriptor `{descriptor_id}`: {e}"))?
    };
    let limits = *limits;
    let outcome = std::panic::catch_unwind(move || {
        let geometry =
            read_canonical(bytes, &limits).map_err(|e| format!("stored mesh invalid: {e}"))?;
        let start = Instant::now();
        let opts = tdsearch_descriptor::ComputeOptions::default();
        let d =
            tdsearch_descriptor::compute_geometry(&geometry, std::slice::from_ref(&spec), &opts)
                .map_err(|e| e.to_string())?
                .remove(0);
        Ok::<_, String>((d, start.elapsed().as_secs_f64()))
    });
    let (d, secs) = match outcome {
        Ok(r) => r?,
        Err(panic) => {
            let msg = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".to_string());
            return Err(format!("descriptor computation panicked: {msg}"));
        }
    };
    metrics::histogram!("tdsearch_descriptor_seconds").record(secs);
    Ok((StoredDescriptor { values: d.values, field: d.field, compute_ms: secs * 1e3 }, secs))
}

/// What the compute step of one job did: the shape, the descriptor id, and the vector with
/// its seconds or the failure reason.
type Ran = (ShapeId, String, Result<(Vec<f32>, f64), String>);

/// [`EngineError::Abandoned`] when the caller of a search has stopped waiting (counted in
/// `tdsearch_searches_abandoned_total`).
fn abandoned(filter: &HitFilter) -> Result<(), EngineError> {
    if filter.interest.is_lost() {
        metrics::counter!("tdsearch_searches_abandoned_total").increment(1);
        return Err(EngineError::Abandoned(
            "the caller stopped waiting; the search was not run".into(),
        ));
    }
    Ok(())
}

/// One search of a loaded tier under the indexes' read lock ([`Engine::search_where`]).
///
/// A label filter is answered exactly, from the rows of the admitted labels
/// ([`FlatIndex::search_tagged`]: each label's rows are listed, a distance for each admitted
/// row), unless a graph answers and the labels hold at least `exact_filter_fraction` of the
/// collection's shapes (counted in its own exact index): usearch's filtered search asks the
/// predicate at every node it visits and visits about `ef / share` of them, which costs more
/// than the admitted rows' distances until the share is large (`scripts/bench/filter_cost.py`,
/// docs/INDEX.md).
fn search_tier(
    g: &Indexes,
    ix: &Tier,
    query: &[f32],
    k: usize,
    exclude: Option<ShapeId>,
    filter: &HitFilter,
    exact_filter_fraction: f64,
) -> Result<Answer, EngineError> {
    let result = if filter.labels.is_empty() {
        let admits = |id: ShapeId| filter.metadata_admits(g.meta.get(&id));
        let pred: Option<&dyn Fn(ShapeId) -> bool> =
            if filter.admits_all() { None } else { Some(&admits) };
        ix.search(query, k, exclude, pred, filter.exact)
    } else {
        // A label repeated in the filter is one tag, visited once; a label no shape ever had
        // admits nothing.
        let tags = TagSet::of(filter.labels.iter().filter_map(|l| g.label_tags.get(l).copied()));
        let admitted = ix.exact.count_tagged(&tags);
        let by_graph = ix.ann.is_some()
            && !filter.exact
            && admitted as f64 >= exact_filter_fraction * ix.len() as f64;
        if by_graph {
            let admits = |id: ShapeId| {
                g.meta
                    .get(&id)
                    .is_some_and(|m| tags.contains(m.tag) && filter.metadata_admits(Some(m)))
            };
            ix.search(query, k, exclude, Some(&admits), false)
        } else {
            let metadata = |id: ShapeId| filter.metadata_admits(g.meta.get(&id));
            let keep: Option<&dyn Fn(ShapeId) -> bool> =
                if filter.metadata.is_empty() { None } else { Some(&metadata) };
            ix.exact.search_tagged(query, k, exclude, &tags, keep).map(|n| (n, SearchPath::Exact))
        }
    };
    let (neighbors, path) = result.map_err(|e| match e {
        IndexError::Engine(m) => EngineError::Index(format!("approximate index: {m}")),
        e => EngineError::InvalidParameter(format!("bad query vector: {e}")),
    })?;
    Ok(Answer { hits: hits_of(g, neighbors), path })
}

/// Hits with names and labels from memory. Every indexed shape has its meta (ingest adds it
/// before the job can finish, delete removes both under the write lock); one without is
/// skipped, as deleted.
fn hits_of(g: &Indexes, neighbors: Vec<tdsearch_index::Neighbor<ShapeId>>) -> Vec<Hit> {
    neighbors
        .into_iter()
        .filter_map(|n| {
            g.meta.get(&n.key).map(|m| Hit {
                id: n.key,
                name: m.name.clone(),
                label: m.label.clone(),
                distance: n.distance,
            })
        })
        .collect()
}

fn bad_query(e: &IndexError) -> EngineError {
    EngineError::InvalidParameter(format!("bad query vector: {e}"))
}

fn empty_tier() -> Tier {
    Tier::new(FlatIndex::new(tdsearch_descriptor::DIM))
}

fn no_collection(name: &str) -> EngineError {
    let shown: String = name.chars().take(80).collect();
    EngineError::NotFound(format!("no collection `{shown}`"))
}

/// The shapes of a deleted collection still in the store ([`Engine::start_collection_delete`]).
#[must_use = "the collection's shapes stay in the store until `finish` (or the next start)"]
pub struct CollectionDeletion {
    engine: Engine,
    name: String,
    ids: Vec<ShapeId>,
}

/// Shapes [`CollectionDeletion::finish`] deletes between two looks at whether the engine
/// stops (and with the lock a warm-start save waits for): about a second here.
const DELETE_BATCH: usize = 4_096;

impl CollectionDeletion {
    /// The collection's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// How many shapes the collection had.
    pub fn shapes(&self) -> usize {
        self.ids.len()
    }

    /// Deletes the collection's shapes from the store ([`tdsearch_store::Store::delete_shapes`]);
    /// returns how many went. Stops early when the engine stops: the next start deletes the
    /// rest (they are shapes of a collection that does not exist). Not flushed.
    ///
    /// # Errors
    /// A store error; the shapes not deleted are left to the next start.
    pub fn finish(self) -> Result<usize, EngineError> {
        let store = &self.engine.inner.store;
        let failed = |e| EngineError::store("deleting a collection's shapes", e);
        let mut dirs = tdsearch_store::UnsyncedDirs::default();
        let mut deleted = 0;
        for batch in self.ids.chunks(DELETE_BATCH) {
            if self.engine.stopping() {
                break;
            }
            // A warm-start save waits for the batch (and then finds the store's count unequal
            // to the shapes in memory, so it does not save).
            let _writing = self.engine.inner.mutations.read().unwrap_or_else(|p| p.into_inner());
            deleted += store.delete_shapes(batch, &mut dirs).map_err(failed)?;
        }
        dirs.sync().map_err(failed)?;
        Ok(deleted)
    }

    /// [`CollectionDeletion::finish`] and a flush on a thread of its own, the outcome logged:
    /// what a caller that has answered already (the HTTP `DELETE`) runs.
    ///
    /// # Errors
    /// The thread could not be started (the deletion is then left to the next start).
    pub fn finish_in_background(self) -> std::io::Result<()> {
        std::thread::Builder::new().name("tdsearch-delete".into()).spawn(move || {
            let (engine, name) = (self.engine.clone(), self.name.clone());
            let started = Instant::now();
            let deleted = self.finish();
            let flushed = engine.store().flush();
            match (deleted, flushed) {
                (Ok(n), Ok(())) => tracing::info!(collection = %name, shapes = n,
                    secs = started.elapsed().as_secs_f64(), "deleted collection's shapes removed"),
                (Err(e), _) => tracing::error!(collection = %name, error = %e,
                    "removing a deleted collection's shapes (the next start finishes it)"),
                (Ok(_), Err(e)) => tracing::error!(collection = %name, error = %e,
                    "flushing after removing a deleted collection's shapes"),
            }
        })?;
        Ok(())
    }
}

impl Drop for CollectionDeletion {
    fn drop(&mut self) {
        self.engine.write_indexes().deleting.remove(&self.name);
    }
}

fn unknown_descriptor(descriptor_id: &str) -> EngineError {
    let shown: String = descriptor_id.chars().take(80).collect();
    EngineError::InvalidParameter(format!(
        "no descriptor `{shown}` is stored or configured here; use the id the shapes report"
    ))
}
