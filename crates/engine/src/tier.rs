//! The index of one descriptor id: the exact scan, always, and beside it an HNSW graph once the
//! collection is large enough ([`AnnOptions::min_vectors`]), built in the background.
//!
//! Invariants:
//! - The exact index holds every indexed shape; it answers whenever the graph is absent, a
//!   request asks for `exact`, or a label filter admits so few shapes (below
//!   [`AnnOptions::exact_filter_fraction`]) that computing their distances alone beats a graph
//!   search that would skip the rest (each exact row carries its label's tag for that,
//!   `FlatIndex::search_tagged`).
//! - While a graph is being built, every insert and remove is applied to the exact index and
//!   logged; the finished graph catches up with the log before it answers, so it never misses
//!   a new shape nor returns a deleted one. It catches up outside the lock while the log is
//!   long ([`Tier::take_backlog`]: the changes so far are taken out, replayed onto the graph,
//!   which no search sees yet, while new ones go on being logged) and replays the last few,
//!   at most [`INSTALL_REPLAY_MAX`], under the write lock as it goes in: the pause of the
//!   searches is those few graph inserts, never the build nor a long log.
//! - A graph is saved to the data directory after it is built ([`GraphFile`]), and at the next
//!   start the background thread loads it instead of building ([`obtain_graph`]): the saved
//!   graph is verified (hashes, descriptor id and collection, dimension, parameters, count;
//!   `tdsearch_index::HnswIndex::load`), then reconciled with the snapshot of the exact index,
//!   which the store filled: keys the store no longer has are removed, vectors that differ are
//!   replaced, missing shapes inserted. Only then does it answer, after the same replay of the
//!   changes logged meanwhile as a build. A file that cannot be trusted, or one so stale that
//!   more than half the graph would change, is rebuilt, never served.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use tdsearch_index::{
    FlatIndex, HnswIndex, HnswParams, IndexError, Neighbor, PersistError, Reconciled,
};
use tdsearch_store::ShapeId;

/// When and how the approximate index is built.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnnOptions {
    /// Vectors from which a descriptor id gets an HNSW graph beside its exact index (0: never).
    pub min_vectors: usize,
    /// The graph's parameters.
    pub params: HnswParams,
    /// Threads building a graph (in the background; searches use the exact index meanwhile).
    pub build_threads: usize,
    /// A label-filtered query whose labels hold less than this fraction of the shapes is
    /// answered exactly from those labels' rows, even when a graph exists (default 0.25:
    /// measured at 100K and 1M, the rows are faster up to 16% and the graph from 32%).
    pub exact_filter_fraction: f64,
    /// Concurrent unfiltered exact searches of one descriptor id that share one scan, at most
    /// ([`crate::coalesce`]; 1: every search scans alone).
    pub exact_batch_max: usize,
    /// Whether the search `ef` grows with the graph ([`search_ef`]): `params.expansion_search`
    /// up to 100K vectors, that much more per tenfold above. False: always
    /// `params.expansion_search`.
    pub ef_grows: bool,
    /// Searches that run at once, at most ([`crate::gate`]); the others wait their turn in
    /// arrival order. 0: twice the CPUs (with exactly the CPUs a core idles about 10% of the
    /// time at each hand-off; twice keeps them busy, docs/INDEX.md). The shared exact scans
    /// are not counted.
    pub search_threads: usize,
}

/// Vectors up to which a growing `ef` ([`AnnOptions::ef_grows`]) stays at its base.
pub const EF_BASE_VECTORS: usize = 100_000;

/// The search `ef` of a graph of `n` vectors: `base` up to [`EF_BASE_VECTORS`], then
/// `base * (1 + log10(n / EF_BASE_VECTORS))` when `grows` (twice the base at 1M, three times
/// at 10M). A greedy HNSW search's path lengthens with `log n`, so a fixed `ef` loses recall
/// as the graph grows: on TD-like vectors at `ef = 96`, recall@10 0.9999 at 100K but 0.985
/// at 1M, where `ef = 192` gives 0.993 (docs/INDEX.md).
pub fn search_ef(base: usize, n: usize, grows: bool) -> usize {
    if !grows || n <= EF_BASE_VECTORS {
        return base;
    }
    let decades = (n as f64 / EF_BASE_VECTORS as f64).log10();
    (base as f64 * (1.0 + decades)).round() as usize
}

impl Default for AnnOptions {
    fn default() -> Self {
        AnnOptions {
            min_vectors: 20_000,
            params: HnswParams::default(),
            build_threads: 2,
            exact_filter_fraction: 0.25,
            exact_batch_max: 64,
            ef_grows: true,
            search_threads: 0,
        }
    }
}

/// Which index answered a search.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SearchPath {
    /// The exact scan.
    Exact,
    /// The HNSW graph.
    Approximate,
}

impl SearchPath {
    /// `exact` or `approximate` (the `search` field of the HTTP answers).
    pub fn as_str(self) -> &'static str {
        match self {
            SearchPath::Exact => "exact",
            SearchPath::Approximate => "approximate",
        }
    }
}

/// One change made while a graph was being built.
#[derive(Debug)]
pub(crate) enum Change {
    Insert(ShapeId, Vec<f32>),
    Remove(ShapeId),
}

/// Changes replayed under the write lock when a graph goes in, at most (more are replayed
/// outside it first, [`Tier::take_backlog`]): a graph insert takes tens of microseconds at
/// 100K vectors and up to about a millisecond at 1M, so searches pause a few milliseconds at
/// most.
pub(crate) const INSTALL_REPLAY_MAX: usize = 8;

/// Rounds of catching up outside the lock before a graph goes in with whatever is logged
/// (when changes arrive faster than they are replayed, the log would never get short).
pub(crate) const CATCH_UP_ROUNDS: usize = 16;

/// Consecutive inserts from which [`replay`] spreads them over its threads.
const PARALLEL_REPLAY_MIN: usize = 64;

/// Applies `log` to `ann` in order: consecutive inserts together on `threads` threads
/// ([`HnswIndex::insert_many`]: a key given twice keeps its last vector), removes one by one.
/// Returns the changes applied.
pub(crate) fn replay(
    ann: &mut HnswIndex<ShapeId>,
    log: Vec<Change>,
    threads: usize,
) -> Result<usize, IndexError> {
    let n = log.len();
    let mut inserts: Vec<(ShapeId, Vec<f32>)> = Vec::new();
    let flush = |ann: &mut HnswIndex<ShapeId>, inserts: &mut Vec<(ShapeId, Vec<f32>)>| {
        // A few (what is left for the write lock) one by one on this thread: no threads to
        // start, and the graph's capacity grows geometrically.
        let r = if threads <= 1 || inserts.len() < PARALLEL_REPLAY_MIN {
            inserts.iter().try_for_each(|(id, v)| ann.insert(*id, v))
        } else {
            let items: Vec<(ShapeId, &[f32])> =
                inserts.iter().map(|(id, v)| (*id, v.as_slice())).collect();
            ann.insert_many(&items, threads)
        };
        inserts.clear();
        r
    };
    for change in log {
        match change {
            Change::Insert(id, v) => inserts.push((id, v)),
            Change::Remove(id) => {
                if !inserts.is_empty() {
                    flush(ann, &mut inserts)?;
                }
                ann.remove(id);
            }
        }
    }
    if !inserts.is_empty() {
        flush(ann, &mut inserts)?;
    }
    Ok(n)
}

/// The indexes of one descriptor id.
#[derive(Debug)]
pub(crate) struct Tier {
    pub(crate) exact: FlatIndex<ShapeId>,
    pub(crate) ann: Option<HnswIndex<ShapeId>>,
    /// `Some` while a graph is being built: the changes since its snapshot.
    pub(crate) building: Option<Vec<Change>>,
    /// Changes made to `ann` since its file was last written (all of it if it never was):
    /// [`Tier::save_graph`] writes it again only then. Atomic so a save under the read lock
    /// (the graph cannot change meanwhile) can take off what it saved.
    pub(crate) unsaved: AtomicUsize,
    /// The base `ef` and whether it grows with the graph (set at [`Tier::install`]).
    ef: (usize, bool),
}

impl Tier {
    pub(crate) fn new(exact: FlatIndex<ShapeId>) -> Self {
        Tier { exact, ann: None, building: None, unsaved: AtomicUsize::new(0), ef: (0, false) }
    }

    pub(crate) fn len(&self) -> usize {
        self.exact.len()
    }

    /// Whether a graph should be built now.
    pub(crate) fn wants_graph(&self, opts: &AnnOptions) -> bool {
        opts.min_vectors > 0
            && self.ann.is_none()
            && self.building.is_none()
            && self.exact.len() >= opts.min_vectors
    }

    /// Inserts or replaces `id`'s vector; `tag` is its label's ([`FlatIndex::search_tagged`]).
    pub(crate) fn insert(&mut self, id: ShapeId, v: &[f32], tag: u32) -> Result<(), IndexError> {
        self.exact.insert_tagged(id, v, tag)?;
        if let Some(ann) = &mut self.ann {
            *self.unsaved.get_mut() += 1;
            match ann.insert(id, v) {
                Ok(()) => {
                    let (base, grows) = self.ef;
                    ann.set_expansion_search(search_ef(base, ann.len(), grows));
                }
                Err(e) => {
                    // The graph cannot hold it: answer exactly from now on rather than miss it.
                    tracing::error!(shape = %id, error = %e, "graph insert failed; exact search only");
                    self.ann = None;
                }
            }
        }
        if let Some(log) = &mut self.building {
            log.push(Change::Insert(id, v.to_vec()));
        }
        Ok(())
    }

    pub(crate) fn remove(&mut self, id: ShapeId) -> bool {
        let was = self.exact.remove(id);
        if let Some(ann) = &mut self.ann {
            *self.unsaved.get_mut() += 1;
            ann.remove(id);
        }
        if let Some(log) = &mut self.building {
            log.push(Change::Remove(id));
        }
        was
    }

    /// The changes logged so far while a graph is built, taken out of the log (which goes on
    /// logging the later ones), when there are more than [`INSTALL_REPLAY_MAX`]: the build
    /// thread replays them onto its graph outside the lock ([`replay`]), then comes back for
    /// the rest. `None` when the log is short enough to replay at [`Tier::install`].
    pub(crate) fn take_backlog(&mut self) -> Option<Vec<Change>> {
        let log = self.building.as_mut()?;
        (log.len() > INSTALL_REPLAY_MAX).then(|| std::mem::take(log))
    }

    /// Installs a graph built from a snapshot: replays the changes logged since (or since the
    /// last [`Tier::take_backlog`]), then answers. `unsaved`: the changes in `ann` that its
    /// file does not have (0 if it was just saved; the backlog replayed counts). Its search
    /// `ef` follows `opts` ([`search_ef`]) from now on. Returns the changes replayed here.
    pub(crate) fn install(
        &mut self,
        mut ann: HnswIndex<ShapeId>,
        unsaved: usize,
        opts: &AnnOptions,
    ) -> Result<usize, IndexError> {
        let log = self.building.take().unwrap_or_default();
        let n = replay(&mut ann, log, 1)?;
        *self.unsaved.get_mut() = unsaved + n;
        debug_assert_eq!(ann.len(), self.exact.len());
        self.ef = (opts.params.expansion_search, opts.ef_grows);
        ann.set_expansion_search(search_ef(self.ef.0, ann.len(), self.ef.1));
        self.ann = Some(ann);
        Ok(n)
    }

    /// Writes the graph to `file` if it has changed since it was last written (at shutdown,
    /// so the next start reconciles nothing it did not have to). Returns whether it wrote.
    /// Under the engine's read lock: the graph cannot change meanwhile, searches go on.
    pub(crate) fn save_graph(&self, file: &GraphFile) -> bool {
        let Some(ann) = &self.ann else { return false };
        let unsaved = self.unsaved.load(Ordering::Acquire);
        if unsaved == 0 || !file.save(ann) {
            return false;
        }
        self.unsaved.fetch_sub(unsaved, Ordering::AcqRel);
        true
    }

    /// The `k` nearest: the graph when there is one and `exact` is false, else the exact
    /// scan. (A filter that admits few shapes does not come here: the engine answers it with
    /// [`FlatIndex::search_among`] over those shapes.)
    pub(crate) fn search(
        &self,
        q: &[f32],
        k: usize,
        exclude: Option<ShapeId>,
        filter: Option<&dyn Fn(ShapeId) -> bool>,
        exact: bool,
    ) -> Result<(Vec<Neighbor<ShapeId>>, SearchPath), IndexError> {
        match &self.ann {
            // An i8 graph's candidates are re-ranked with the exact vectors, so every answer's
            // distances are exact.
            Some(ann) if !exact => Ok((
                ann.search_reranked(q, k, exclude, filter, &self.exact)?,
                SearchPath::Approximate,
            )),
            _ => {
                let hits = match filter {
                    None => self.exact.search(q, k, exclude)?,
                    Some(f) => self.exact.search_where(q, k, exclude, f)?,
                };
                Ok((hits, SearchPath::Exact))
            }
        }
    }
}

/// Where the graph of one descriptor id and collection is saved: `DIR/STEM.meta` and
/// `DIR/STEM.GEN.usearch` (`tdsearch_index::HnswIndex::save`), the stem a hash of the tag, the
/// tag the descriptor id and the collection (checked on load).
#[derive(Debug, Clone)]
pub(crate) struct GraphFile {
    dir: PathBuf,
    stem: String,
    tag: Vec<u8>,
}

impl GraphFile {
    /// The files of `collection`'s graph under `descriptor_id` in `dir`.
    pub(crate) fn of(dir: &Path, descriptor_id: &str, collection: &str) -> Self {
        let mut tag = Vec::with_capacity(descriptor_id.len() + collection.len() + 16);
        tag.extend_from_slice(&(descriptor_id.len() as u64).to_le_bytes());
        tag.extend_from_slice(descriptor_id.as_bytes());
        tag.extend_from_slice(&(collection.len() as u64).to_le_bytes());
        tag.extend_from_slice(collection.as_bytes());
        GraphFile { dir: dir.to_path_buf(), stem: tdsearch_index::stem_of(&tag), tag }
    }

    /// Removes the saved graph (its collection was deleted).
    pub(crate) fn remove(&self) {
        tdsearch_index::remove_saved(&self.dir, &self.stem);
    }

    /// Writes `graph`; returns whether it was written (a failure is logged, not fatal: the
    /// next start reconciles the older file or builds the graph again).
    fn save(&self, graph: &HnswIndex<ShapeId>) -> bool {
        let start = Instant::now();
        match graph.save(&self.dir, &self.stem, &self.tag, ShapeId::as_u128) {
            Ok(s) => {
                tracing::info!(
                    file = %self.dir.join(&self.stem).display(),
                    vectors = graph.len(),
                    mb = s.bytes as f64 / 1e6,
                    secs = start.elapsed().as_secs_f64(),
                    "approximate index saved"
                );
                true
            }
            Err(e) => {
                tracing::warn!(error = %e, "approximate index not saved");
                false
            }
        }
    }
}

/// How [`obtain_graph`] got its graph.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum GraphSource {
    /// Built from the snapshot (no saved graph, or one that could not be used).
    Built,
    /// Loaded from the data directory and reconciled with the snapshot.
    Loaded(Reconciled),
}

/// A reconciled graph is saved again when it changed by this many keys or more (1% of it, at
/// least 1,000), so the next start reconciles little; below, the next start repeats the same
/// small reconciliation rather than rewrite the whole file at every start.
fn resave_after(len: usize) -> usize {
    (len / 100).max(1000)
}

/// The graph of `snapshot` (a copy of the exact index): the saved one of `file`, verified and
/// reconciled with the snapshot, when there is one that can be trusted and needs fewer
/// changes than half the snapshot's size; else built on `opts.build_threads` threads and saved.
/// Runs on the build thread with no lock held.
///
/// # Errors
/// The build failed (a usearch error); a saved graph that fails is logged and rebuilt.
pub(crate) fn obtain_graph(
    snapshot: &FlatIndex<ShapeId>,
    opts: &AnnOptions,
    file: Option<&GraphFile>,
) -> Result<Obtained, IndexError> {
    if let Some(f) = file {
        let start = Instant::now();
        match HnswIndex::load(&f.dir, &f.stem, &f.tag, snapshot.dim(), opts.params, |v| {
            ShapeId::from_u128(v)
        }) {
            Ok(mut graph) => {
                let loaded = start.elapsed().as_secs_f64();
                match graph.reconcile(snapshot, opts.build_threads, snapshot.len() / 2) {
                    Ok(Some(r)) => {
                        tracing::info!(
                            vectors = graph.len(),
                            removed = r.removed,
                            inserted = r.inserted,
                            replaced = r.replaced,
                            load_secs = loaded,
                            secs = start.elapsed().as_secs_f64(),
                            "saved approximate index loaded and reconciled with the store"
                        );
                        let saved = r.changes() >= resave_after(graph.len()) && f.save(&graph);
                        let unsaved = if saved { 0 } else { r.changes() };
                        return Ok(Obtained { graph, source: GraphSource::Loaded(r), unsaved });
                    }
                    Ok(None) => tracing::info!(
                        saved = graph.len(),
                        vectors = snapshot.len(),
                        "saved approximate index too far behind the store; building a new one"
                    ),
                    Err(e) => tracing::warn!(
                        error = %e,
                        "reconciling the saved approximate index failed; building a new one"
                    ),
                }
            }
            Err(PersistError::Missing) => {}
            Err(e) => {
                tracing::warn!(error = %e, "saved approximate index not used; building a new one")
            }
        }
    }
    let start = Instant::now();
    let graph = HnswIndex::build(snapshot.dim(), opts.params, snapshot.iter(), opts.build_threads)?;
    tracing::info!(
        vectors = graph.len(),
        threads = opts.build_threads,
        relinked = graph.relinked(),
        secs = start.elapsed().as_secs_f64(),
        "approximate index built (relinked: nodes concurrent inserts had stranded, added again)"
    );
    let saved = file.is_some_and(|f| f.save(&graph));
    let unsaved = if saved { 0 } else { graph.len() };
    Ok(Obtained { graph, source: GraphSource::Built, unsaved })
}

/// What [`obtain_graph`] returns.
#[derive(Debug)]
pub(crate) struct Obtained {
    pub(crate) graph: HnswIndex<ShapeId>,
    pub(crate) source: GraphSource,
    /// Changes in `graph` that its file does not have (0 when the file is the graph).
    pub(crate) unsaved: usize,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A vector of its own for each `i`.
    fn vector(i: usize) -> Vec<f32> {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(i as u64);
        (0..16).map(|_| rng.random_range(0.0..1.0)).collect()
    }

    /// A graph built while the tier changed catches up outside the lock with a long log, in
    /// rounds, then goes in with the last few changes, and holds exactly the exact index.
    #[test]
    fn a_graph_catches_up_with_a_long_log_before_it_goes_in() {
        let mut exact = FlatIndex::new(16);
        let ids: Vec<ShapeId> = (0..600).map(|_| ShapeId::random()).collect();
        for (i, id) in ids.iter().enumerate().take(400) {
            exact.insert(*id, &vector(i)).unwrap();
        }
        let mut tier = Tier::new(exact);
        tier.building = Some(Vec::new());
        let opts = AnnOptions { min_vectors: 1, ..AnnOptions::default() };
        let snapshot = tier.exact.clone();
        let mut graph = obtain_graph(&snapshot, &opts, None).unwrap().graph;
        // While it was built: 200 new shapes, 50 removed, 20 replaced, one removed and back.
        for (i, id) in ids.iter().enumerate().skip(400) {
            tier.insert(*id, &vector(i), 0).unwrap();
        }
        for id in ids.iter().step_by(8) {
            tier.remove(*id);
        }
        for (i, id) in ids.iter().enumerate().skip(1).step_by(20) {
            tier.insert(*id, &vector(i + 1000), 0).unwrap();
        }
        tier.remove(ids[3]);
        tier.insert(ids[3], &vector(3), 0).unwrap();
        let backlog = tier.take_backlog().expect("a long log is taken out");
        assert!(backlog.len() > INSTALL_REPLAY_MAX);
        assert_eq!(tier.building.as_ref().map(Vec::len), Some(0), "logging goes on");
        replay(&mut graph, backlog, 2).unwrap();
        // Meanwhile, a few more: short enough to replay as it goes in.
        tier.remove(ids[401]);
        tier.insert(ids[8], &vector(8), 0).unwrap();
        assert!(tier.take_backlog().is_none());
        assert_eq!(tier.install(graph, 0, &opts).unwrap(), 2);
        let ann = tier.ann.as_ref().unwrap();
        assert_eq!(ann.len(), tier.exact.len());
        for id in &ids {
            assert_eq!(ann.contains(*id), tier.exact.contains(*id), "{id}");
        }
        // The graph holds each shape's last vector (its codes: the graph is i8).
        let z = ann.quantizer().expect("an i8 graph");
        for (id, v) in tier.exact.iter() {
            assert_eq!(ann.codes(id), Some(z.encode(v)), "{id}");
        }
    }

    #[test]
    fn the_search_ef_grows_by_its_base_per_tenfold_above_100k_vectors() {
        assert_eq!(search_ef(96, 0, true), 96);
        assert_eq!(search_ef(96, EF_BASE_VECTORS, true), 96);
        assert_eq!(search_ef(96, 1_000_000, true), 192);
        assert_eq!(search_ef(96, 10_000_000, true), 288);
        let at_300k = search_ef(96, 300_000, true);
        assert!((140..=143).contains(&at_300k), "{at_300k}");
        assert_eq!(search_ef(96, 1_000_000, false), 96);
        // Monotone in n.
        let efs: Vec<usize> = (0..50).map(|i| search_ef(64, 100_000 + i * 40_000, true)).collect();
        assert!(efs.windows(2).all(|w| w[0] <= w[1]));
    }
}
