//! `HnswIndex`: an approximate index, usearch's HNSW graph (C++ core, squared L2, the vectors
//! held as f32 or quantised to i8), behind [`VectorIndex`](crate::VectorIndex).
//!
//! Chosen against `hnsw_rs` 0.3.5 on TD-like vectors (`bench/ann`, docs/INDEX.md): at 100K
//! vectors usearch reached recall@10 0.989-0.998 at `ef = 64` where hnsw_rs reached 0.95,
//! built 2-3x faster, answers 2-3x more queries a second, removes keys (hnsw_rs cannot), and
//! saves/loads in a fraction of a second. Built without usearch's optional `numkong` SIMD
//! library: that library alone takes 7.5 minutes to compile here, and the plain build measured
//! the same speed on these 128-d vectors.
//!
//! Keys: usearch keys are `u64` slots; this type maps its own keys to slots (a fresh slot per
//! insert, so a replaced vector never shares a slot with its old one). A removed key's slot is
//! removed from the graph and forgotten here, so a removed key is never returned. Results are
//! re-sorted by (distance, key) so ties order as in [`crate::FlatIndex`].
//!
//! Quantised graphs ([`GraphScalar::I8`]): every vector is stored as `round((x - mean) * scale)`
//! clamped to `[-127, 127]`, one mean vector and **one scale for all dimensions**
//! ([`Quantizer`]), so the graph's squared L2 is the true one times `scale^2` up to rounding
//! (a scale per dimension would weight the dimensions and change the neighbours). A vector is
//! 1 byte a dimension instead of 4, so a graph walk reads 2 cache lines per 128-d vector
//! instead of 8. Its distances are estimates: [`HnswIndex::search_reranked`] takes more
//! candidates from the graph ([`rerank_count`]) and orders them by their exact distances in a
//! [`FlatIndex`] that holds the f32 vectors (the engine's exact index), which is what a caller
//! wanting exact distances uses.

use std::collections::HashMap;
use std::hash::Hash;
use std::sync::{Condvar, Mutex};

use usearch::{Index, IndexOptions, MetricKind, ScalarKind};

use crate::flat::{check, FlatIndex, IndexError, Neighbor};

/// The hasher of the key maps (keys are shape ids and slots: keyed and fast, not SipHash).
type Fast = foldhash::fast::RandomState;

/// How the graph stores its vectors.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum GraphScalar {
    /// As given (4 bytes a dimension); the graph's distances are exact.
    F32,
    /// Quantised to one byte a dimension by one affine map ([`Quantizer`]); the graph's
    /// distances are estimates, re-ranked exactly by [`HnswIndex::search_reranked`].
    #[default]
    I8,
}

impl GraphScalar {
    /// `f32` or `i8` (configuration, logs).
    pub fn as_str(self) -> &'static str {
        match self {
            GraphScalar::F32 => "f32",
            GraphScalar::I8 => "i8",
        }
    }

    fn kind(self) -> ScalarKind {
        match self {
            GraphScalar::F32 => ScalarKind::F32,
            GraphScalar::I8 => ScalarKind::I8,
        }
    }
}

/// The affine map of an i8 graph: `q_i = clamp(round((x_i - mean_i) * scale), -127, 127)`.
/// One scale for every dimension, so `|q(a) - q(b)| ~ scale * |a - b|`: the neighbours of the
/// quantised vectors are (up to rounding and clamping) those of the originals.
#[derive(Debug, Clone, PartialEq)]
pub struct Quantizer {
    /// Subtracted from every vector (the data's mean, so the codes are centred).
    pub mean: Vec<f32>,
    /// Codes per unit of the vectors.
    pub scale: f32,
}

/// Vectors a [`Quantizer::fit`] samples for its scale, at most.
const FIT_SAMPLE: usize = 20_000;
/// The share of sampled coordinates whose deviation from the mean the scale keeps unclamped
/// (the rest, outliers, clamp to +-127).
const FIT_QUANTILE: f64 = 0.9999;

impl Quantizer {
    /// The map of a graph with no data yet: no shift, values in `[-1, 1]` unclamped.
    pub fn unit(dim: usize) -> Self {
        Quantizer { mean: vec![0.0; dim], scale: 127.0 }
    }

    /// Fitted to `vectors`: their mean, and the scale that maps the 99.99th percentile of the
    /// coordinates' absolute deviations from it (over up to 20,000 vectors, evenly spaced) to
    /// 127. Empty input gives [`Quantizer::unit`].
    pub fn fit(dim: usize, vectors: &[&[f32]]) -> Self {
        if vectors.is_empty() {
            return Self::unit(dim);
        }
        let mut sum = vec![0.0f64; dim];
        for v in vectors {
            for (s, x) in sum.iter_mut().zip(v.iter()) {
                *s += f64::from(*x);
            }
        }
        let mean: Vec<f32> = sum.iter().map(|s| (s / vectors.len() as f64) as f32).collect();
        let step = vectors.len().div_ceil(FIT_SAMPLE).max(1);
        let mut dev: Vec<f32> = vectors
            .iter()
            .step_by(step)
            .flat_map(|v| v.iter().zip(&mean).map(|(x, m)| (x - m).abs()))
            .collect();
        let at = ((dev.len() as f64 * FIT_QUANTILE) as usize).min(dev.len() - 1);
        let (_, p, _) = dev.select_nth_unstable_by(at, f32::total_cmp);
        let p = *p;
        let scale = if p > 0.0 && p.is_finite() { 127.0 / p } else { 127.0 };
        Quantizer { mean, scale }
    }

    /// The codes of `v` (of the map's dimension).
    pub fn encode(&self, v: &[f32]) -> Vec<i8> {
        v.iter()
            .zip(&self.mean)
            .map(|(x, m)| ((x - m) * self.scale).round().clamp(-127.0, 127.0) as i8)
            .collect()
    }
}

/// Candidates [`HnswIndex::search_reranked`] takes from a quantised graph for `k` hits: `4k +
/// 20` (60 for k = 10). At 1M seeded shapes (`ef` 192, 300 queries, docs/INDEX.md) recall@10
/// 0.9907 re-ranking 30, 0.9933 re-ranking 60 and also 100 (the f32 graph: 0.9950), at the
/// same throughput; a larger `ef` instead gains less (240: 0.9913, 288: 0.9917) and costs.
pub fn rerank_count(k: usize) -> usize {
    k.saturating_mul(4).saturating_add(20)
}

/// Parameters of the graph.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HnswParams {
    /// Neighbours per node (HNSW's `M`).
    pub connectivity: usize,
    /// Candidate list size while inserting (`ef_construction`).
    pub expansion_add: usize,
    /// Candidate list size while searching (`ef`); raised to `k` when smaller.
    pub expansion_search: usize,
    /// How the vectors are stored.
    pub scalar: GraphScalar,
}

impl Default for HnswParams {
    /// `M = 16`, `ef_construction = 128`, `ef = 96` (recall@10 >= 0.99 on TD-like vectors at
    /// 100K, docs/INDEX.md), i8 vectors.
    fn default() -> Self {
        HnswParams {
            connectivity: 16,
            expansion_add: 128,
            expansion_search: 96,
            scalar: GraphScalar::default(),
        }
    }
}

/// Search contexts usearch reserves: each concurrent call needs one ("Reserve capacity ahead
/// of searches!" otherwise). More callers than this wait for one ([`Contexts`]).
pub(crate) const CONTEXTS: usize = 64;

/// `ef` of the search by which [`HnswIndex::stranded_slots`] looks for every node (those it
/// misses are looked for again at the graph's own `ef`).
/// 8 cost the least here (100,000 TD-like nodes, 2 threads: `ef` 4 2.5-3.4 s with 8-11%
/// missed at first, 8 2.6-2.7 s with 4-7%, 16 4.1-4.3 s with 2-5%).
const STRANDED_FIRST_EF: usize = 8;

/// Rounds of [`HnswIndex::relink_stranded`] (the nodes added again and still not found go
/// round again).
/// (Measured: of 164 nodes added again, 69 were not found, 45 after a second round, 44
/// after a third: the rest stay unfindable however often they are added.)
const RELINK_ROUNDS: usize = 2;

/// Hits of those searches (a few, so exact duplicates listed first do not hide a node).
const STRANDED_HITS: usize = 4;

/// [`HnswIndex::insert_many`] uses its threads for a batch of at least 1/`PARALLEL_SHARE` of
/// the graph it makes, and one thread below.
const PARALLEL_SHARE: usize = 8;

/// A counting semaphore of usearch thread contexts: a server's blocking pool can run far more
/// searches at once than any fixed number of contexts.
#[derive(Debug)]
pub(crate) struct Contexts {
    free: Mutex<usize>,
    freed: Condvar,
}

impl Contexts {
    pub(crate) fn new(n: usize) -> Self {
        Contexts { free: Mutex::new(n), freed: Condvar::new() }
    }

    fn with<T>(&self, f: impl FnOnce() -> T) -> T {
        {
            let mut free = self.free.lock().unwrap_or_else(|e| e.into_inner());
            while *free == 0 {
                free = self.freed.wait(free).unwrap_or_else(|e| e.into_inner());
            }
            *free -= 1;
        }
        struct Release<'a>(&'a Contexts);
        impl Drop for Release<'_> {
            fn drop(&mut self) {
                *self.0.free.lock().unwrap_or_else(|e| e.into_inner()) += 1;
                self.0.freed.notify_one();
            }
        }
        let _release = Release(self);
        f()
    }
}

/// An HNSW graph over `dim`-dimensional `f32` vectors.
pub struct HnswIndex<K> {
    pub(crate) dim: usize,
    pub(crate) params: HnswParams,
    pub(crate) index: Index,
    pub(crate) contexts: Contexts,
    pub(crate) slot_of: HashMap<K, u64, Fast>,
    pub(crate) key_of: HashMap<u64, K, Fast>,
    pub(crate) next_slot: u64,
    /// Nodes [`HnswIndex::relink_stranded`] added again since this graph was built or loaded.
    pub(crate) relinked: usize,
    /// `Some` for an i8 graph.
    pub(crate) quantizer: Option<Quantizer>,
}

impl<K> std::fmt::Debug for HnswIndex<K> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HnswIndex")
            .field("dim", &self.dim)
            .field("len", &self.slot_of.len())
            .field("params", &self.params)
            .finish()
    }
}

pub(crate) fn usearch_error(e: impl std::fmt::Display) -> IndexError {
    IndexError::Engine(e.to_string())
}

/// usearch's options for `dim`-dimensional vectors under squared L2, stored as `params.scalar`.
pub(crate) fn options(dim: usize, params: HnswParams) -> IndexOptions {
    IndexOptions {
        dimensions: dim,
        metric: MetricKind::L2sq,
        quantization: params.scalar.kind(),
        connectivity: params.connectivity,
        expansion_add: params.expansion_add,
        expansion_search: params.expansion_search,
        multi: false,
    }
}

impl<K: Copy + Eq + Hash + Ord> HnswIndex<K> {
    /// An empty graph (an i8 one quantises with [`Quantizer::unit`]: [`HnswIndex::build`]
    /// fits the map to its data).
    ///
    /// # Errors
    /// [`IndexError::Engine`] if usearch cannot create the index.
    pub fn new(dim: usize, params: HnswParams) -> Result<Self, IndexError> {
        let dim = dim.max(1);
        Self::with_quantizer(dim, params, Quantizer::unit(dim))
    }

    fn with_quantizer(dim: usize, params: HnswParams, q: Quantizer) -> Result<Self, IndexError> {
        let index = Index::new(&options(dim, params)).map_err(usearch_error)?;
        index.reserve_capacity_and_threads(1024, CONTEXTS).map_err(usearch_error)?;
        Ok(HnswIndex {
            dim,
            params,
            index,
            contexts: Contexts::new(CONTEXTS),
            slot_of: HashMap::default(),
            key_of: HashMap::default(),
            next_slot: 0,
            relinked: 0,
            quantizer: (params.scalar == GraphScalar::I8).then_some(q),
        })
    }

    /// Builds a graph of `items` on `threads` threads (usearch's insertion is thread-safe).
    ///
    /// # Errors
    /// A vector of the wrong length or non-finite ([`check`]), or a usearch failure.
    pub fn build<'a>(
        dim: usize,
        params: HnswParams,
        items: impl ExactSizeIterator<Item = (K, &'a [f32])>,
        threads: usize,
    ) -> Result<Self, IndexError>
    where
        K: Send + Sync,
    {
        let dim = dim.max(1);
        // Inserted in key order, whatever order the caller's rows are in (the exact index
        // orders its rows by label): a graph built one label after another could link worse
        // where labels follow geometry, and the order is reproducible.
        let mut items: Vec<(K, &[f32])> = items.collect();
        items.sort_unstable_by_key(|&(k, _)| k);
        let q = match params.scalar {
            GraphScalar::F32 => Quantizer::unit(dim),
            GraphScalar::I8 => {
                for (_, v) in &items {
                    check(dim, v)?;
                }
                Quantizer::fit(dim, &items.iter().map(|(_, v)| *v).collect::<Vec<_>>())
            }
        };
        let mut ix = Self::with_quantizer(dim, params, q)?;
        ix.insert_many(&items, threads)?;
        Ok(ix)
    }

    /// Inserts or replaces many vectors on `threads` threads (a build, or the shapes a saved
    /// graph is missing), then adds again on one thread the nodes the concurrent inserts
    /// stranded ([`HnswIndex::relink_stranded`]). A batch under 1/8 of the graph goes on one
    /// thread.
    ///
    /// # Errors
    /// A vector of the wrong length or non-finite (nothing is inserted then), or a usearch
    /// failure (some of `items` may then be absent: the caller must not serve this graph).
    pub fn insert_many(&mut self, items: &[(K, &[f32])], threads: usize) -> Result<(), IndexError>
    where
        K: Send + Sync,
    {
        for (_, v) in items {
            check(self.dim, v)?;
        }
        for (key, _) in items {
            self.remove(*key);
        }
        // Several threads only for a batch that is a good part of the graph: inserting on
        // several is followed by a search for every node of the graph
        // ([`HnswIndex::relink_stranded`], about a third of a build's time), which a small
        // batch would pay for many times over what its threads save.
        let threads = if items.len() * PARALLEL_SHARE < self.len() + items.len() {
            1
        } else {
            threads.clamp(1, CONTEXTS)
        };
        let wanted = self.index.size() + items.len();
        let capacity = self.index.capacity();
        if wanted > capacity {
            // A build reserves exactly its size; later batches grow the capacity by an eighth
            // at least, so a run of small ones does not reallocate at each.
            let grown = if capacity == 0 { wanted } else { wanted.max(capacity + capacity / 8) };
            self.index
                .reserve_capacity_and_threads(grown.max(1024), CONTEXTS)
                .map_err(usearch_error)?;
        }
        let first = self.next_slot;
        // A key given twice keeps its last vector: the earlier slot is forgotten at once and
        // removed from the graph after the inserts.
        let mut repeated = Vec::new();
        for (i, (key, _)) in items.iter().enumerate() {
            let slot = first + i as u64;
            if let Some(earlier) = self.slot_of.insert(*key, slot) {
                self.key_of.remove(&earlier);
                repeated.push(earlier);
            }
            self.key_of.insert(slot, *key);
        }
        self.next_slot += items.len() as u64;
        let (index, quantizer) = (&self.index, self.quantizer.as_ref());
        on_threads(items, threads, |offset, part| {
            for (i, (_, v)) in part.iter().enumerate() {
                add(index, quantizer, first + (offset + i) as u64, v)?;
            }
            Ok(())
        })?;
        for slot in repeated {
            if let Err(e) = self.index.remove(slot) {
                tracing_free_warn(&e.to_string());
            }
        }
        if threads > 1 && items.len() > 1 {
            self.relink_stranded(threads)?;
        }
        Ok(())
    }

    /// The slots of the nodes a search for their own vector (the f32 vector or the codes the
    /// graph holds, [`STRANDED_HITS`] hits) does not return, at `ef` [`STRANDED_FIRST_EF`]
    /// and then at the graph's `ef` ([`HnswParams::expansion_search`]): the nodes its searches
    /// do not find, searched on `threads` threads. The second look is only for the nodes the
    /// narrow first one missed (4-7% of TD-like ones). 100,000 TD-like nodes in 2.6-2.7 s on
    /// 2 threads here, about a third of the time usearch takes to build their graph.
    ///
    /// # Errors
    /// A usearch failure.
    pub fn stranded_slots(&mut self, threads: usize) -> Result<Vec<u64>, IndexError>
    where
        K: Send + Sync,
    {
        let all: Vec<u64> = self.key_of.keys().copied().collect();
        self.stranded_among(all, threads)
    }

    fn stranded_among(&mut self, slots: Vec<u64>, threads: usize) -> Result<Vec<u64>, IndexError>
    where
        K: Send + Sync,
    {
        let mut suspects = Ok(slots);
        for ef in [STRANDED_FIRST_EF, self.params.expansion_search.max(STRANDED_FIRST_EF)] {
            if suspects.as_ref().is_ok_and(Vec::is_empty) {
                break;
            }
            self.index.change_expansion_search(ef);
            suspects = suspects.and_then(|s| self.not_found(&s, threads));
        }
        self.index.change_expansion_search(self.params.expansion_search);
        let mut stranded = suspects?;
        stranded.sort_unstable();
        Ok(stranded)
    }

    /// Those of `slots` a search for the vector the graph holds for them does not return, on
    /// `threads` threads at the graph's current `ef`.
    fn not_found(&self, slots: &[u64], threads: usize) -> Result<Vec<u64>, IndexError> {
        let (index, dim, i8_graph) = (&self.index, self.dim, self.quantizer.is_some());
        let missed = on_threads(slots, threads, |_, part| {
            let (mut codes, mut floats) = (vec![0i8; dim], vec![0.0f32; dim]);
            let mut missed = Vec::new();
            for &slot in part {
                let hits = if i8_graph {
                    index.get(slot, &mut codes).map_err(usearch_error)?;
                    index.search(&codes, STRANDED_HITS)
                } else {
                    index.get(slot, &mut floats).map_err(usearch_error)?;
                    index.search(&floats, STRANDED_HITS)
                }
                .map_err(usearch_error)?;
                if !hits.keys.contains(&slot) {
                    missed.push(slot);
                }
            }
            Ok(missed)
        })?;
        Ok(missed.into_iter().flatten().collect())
    }

    /// Adds again, on this thread, the nodes a search cannot find
    /// ([`HnswIndex::stranded_slots`], on `threads` threads), each under a fresh slot with the
    /// representation the graph holds (f32 or codes: nothing is quantised twice); how many it
    /// re-added.
    ///
    /// Why: usearch's concurrent `add` can strand a node, stored but never reached
    /// (unum-cloud/USearch#735, open as of 2.26: a node's lock is released between levels, and
    /// a concurrent insert descending onto a node still without level-0 links links to it
    /// alone, an edge the neighbour heuristic later drops). [`HnswIndex::insert_many`] calls
    /// this after inserting on several threads. Measured (`examples/stranded.rs`, docs/INDEX.md
    /// "Session 19"): usearch's 2-thread builds of 20,000 clustered 16-d vectors left 4-79
    /// nodes their own vector does not find, whole neighbourhoods at times (recall@10 of
    /// `tests/contract.rs` fell to 0.990 in 1 run of 12); after this 0-1 in 8 builds. A
    /// node added again can be unfindable too (a 1-thread graph has a few): those go round
    /// again, [`RELINK_ROUNDS`] times at most.
    ///
    /// # Errors
    /// A usearch failure (the node may then be absent: the caller must not serve the graph).
    pub fn relink_stranded(&mut self, threads: usize) -> Result<usize, IndexError>
    where
        K: Send + Sync,
    {
        let mut stranded = self.stranded_slots(threads)?;
        let mut relinked = 0;
        for _ in 0..RELINK_ROUNDS {
            if stranded.is_empty() {
                break;
            }
            relinked += stranded.len();
            self.relinked += stranded.len();
            let fresh = self.add_again(&stranded)?;
            stranded = self.stranded_among(fresh, threads)?;
        }
        Ok(relinked)
    }

    /// Adds each node of `slots` again under a fresh slot, on this thread, with what the graph
    /// holds for it; the fresh slots.
    fn add_again(&mut self, slots: &[u64]) -> Result<Vec<u64>, IndexError> {
        let wanted = self.index.size() + slots.len();
        if wanted > self.index.capacity() {
            self.index
                .reserve_capacity_and_threads(wanted.max(1024), CONTEXTS)
                .map_err(usearch_error)?;
        }
        let (mut codes, mut floats) = (vec![0i8; self.dim], vec![0.0f32; self.dim]);
        let mut fresh = Vec::with_capacity(slots.len());
        for &old in slots {
            let Some(&key) = self.key_of.get(&old) else { continue };
            let held = if self.quantizer.is_some() {
                self.index.get(old, &mut codes)
            } else {
                self.index.get(old, &mut floats)
            };
            if held.map_err(usearch_error)? != 1 {
                return Err(IndexError::Engine(format!("graph node {old} holds no vector")));
            }
            self.index.remove(old).map_err(usearch_error)?;
            self.key_of.remove(&old);
            let slot = self.next_slot;
            self.next_slot += 1;
            if self.quantizer.is_some() {
                self.index.add(slot, &codes)
            } else {
                self.index.add(slot, &floats)
            }
            .map_err(usearch_error)?;
            self.slot_of.insert(key, slot);
            self.key_of.insert(slot, key);
            fresh.push(slot);
        }
        Ok(fresh)
    }

    /// Nodes [`HnswIndex::relink_stranded`] added again since this graph was built or loaded
    /// (a node added again twice counts twice).
    #[must_use]
    pub fn relinked(&self) -> usize {
        self.relinked
    }

    /// The vector the graph holds for `key`, for an f32 graph (equal to the one inserted);
    /// `None` for an i8 graph (it holds codes: [`HnswIndex::codes`]).
    pub fn vector(&self, key: K) -> Option<Vec<f32>> {
        if self.quantizer.is_some() {
            return None;
        }
        let slot = *self.slot_of.get(&key)?;
        let mut v = vec![0.0f32; self.dim];
        match self.index.get(slot, &mut v) {
            Ok(1) => Some(v),
            _ => None,
        }
    }

    /// The codes an i8 graph holds for `key` (`None` for an f32 graph or an absent key).
    pub fn codes(&self, key: K) -> Option<Vec<i8>> {
        self.quantizer.as_ref()?;
        let slot = *self.slot_of.get(&key)?;
        let mut v = vec![0i8; self.dim];
        match self.index.get(slot, &mut v) {
            Ok(1) => Some(v),
            _ => None,
        }
    }

    /// The affine map of an i8 graph (`None` for an f32 one).
    pub fn quantizer(&self) -> Option<&Quantizer> {
        self.quantizer.as_ref()
    }

    /// Every key, in no order.
    pub fn keys(&self) -> impl Iterator<Item = K> + '_ {
        self.slot_of.keys().copied()
    }

    /// The parameters.
    pub fn params(&self) -> HnswParams {
        self.params
    }

    /// The vector length.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Number of vectors.
    pub fn len(&self) -> usize {
        self.slot_of.len()
    }

    /// Whether it holds no vector.
    pub fn is_empty(&self) -> bool {
        self.slot_of.is_empty()
    }

    /// Whether `key` is present.
    pub fn contains(&self, key: K) -> bool {
        self.slot_of.contains_key(&key)
    }

    /// Inserts or replaces the vector of `key`.
    ///
    /// # Errors
    /// Wrong length, non-finite values, or a usearch failure (the key is then absent).
    pub fn insert(&mut self, key: K, v: &[f32]) -> Result<(), IndexError> {
        check(self.dim, v)?;
        self.remove(key);
        let size = self.index.size();
        if size + 1 > self.index.capacity() {
            let grown = (self.index.capacity() * 2).max(1024);
            self.index.reserve_capacity_and_threads(grown, CONTEXTS).map_err(usearch_error)?;
        }
        let slot = self.next_slot;
        self.next_slot += 1;
        add(&self.index, self.quantizer.as_ref(), slot, v)?;
        self.slot_of.insert(key, slot);
        self.key_of.insert(slot, key);
        Ok(())
    }

    /// Removes `key`; whether it was present. It is never returned again.
    pub fn remove(&mut self, key: K) -> bool {
        let Some(slot) = self.slot_of.remove(&key) else { return false };
        self.key_of.remove(&slot);
        if let Err(e) = self.index.remove(slot) {
            // The slot is forgotten above, so the key cannot come back even if the graph
            // still holds the node.
            tracing_free_warn(&e.to_string());
        }
        true
    }

    /// The `k` (approximately) nearest vectors to `q`, nearest first (ties by key), never
    /// `exclude`, only keys `filter` admits (the filter runs inside the graph search). The
    /// distances are the graph's: exact for an f32 graph, estimates (the code distance over
    /// the scale) for an i8 one, whose callers use [`HnswIndex::search_reranked`].
    ///
    /// # Errors
    /// A query of the wrong length or non-finite, or a usearch failure.
    pub fn search(
        &self,
        q: &[f32],
        k: usize,
        exclude: Option<K>,
        filter: Option<&dyn Fn(K) -> bool>,
    ) -> Result<Vec<Neighbor<K>>, IndexError> {
        check(self.dim, q)?;
        if k == 0 || self.is_empty() {
            return Ok(Vec::new());
        }
        // usearch searches with max(ef, wanted) candidates, so k above ef needs no change of
        // the (shared) setting.
        let codes = self.quantizer.as_ref().map(|z| z.encode(q));
        let wanted = k + usize::from(exclude.is_some() && filter.is_none());
        let matches = self
            .contexts
            .with(|| match filter {
                // The common case without a callback per visited node: one extra hit for the
                // excluded key, dropped below.
                None => match &codes {
                    None => self.index.search(q, wanted),
                    Some(c) => self.index.search(c, wanted),
                },
                Some(f) => {
                    let admit = |slot: u64| -> bool {
                        self.key_of.get(&slot).is_some_and(|&key| Some(key) != exclude && f(key))
                    };
                    match &codes {
                        None => self.index.filtered_search(q, k, admit),
                        Some(c) => self.index.filtered_search(c, k, admit),
                    }
                }
            })
            .map_err(usearch_error)?;
        let unit = self.quantizer.as_ref().map_or(1.0, |z| 1.0 / z.scale);
        let mut out: Vec<Neighbor<K>> = matches
            .keys
            .iter()
            .zip(&matches.distances)
            .filter_map(|(slot, d)| {
                let key = *self.key_of.get(slot)?;
                (Some(key) != exclude).then(|| Neighbor { key, distance: d.max(0.0).sqrt() * unit })
            })
            .collect();
        out.sort_by(|a, b| a.distance.total_cmp(&b.distance).then_with(|| a.key.cmp(&b.key)));
        out.truncate(k);
        Ok(out)
    }

    /// The `k` nearest to `q` with exact distances (`exact` holds every key of the graph with
    /// its f32 vector, as the engine's exact index does): for an i8 graph, the graph's
    /// [`rerank_count`]`(k)` best candidates ordered by their distances in `exact`; for an f32
    /// graph, [`HnswIndex::search`] (its distances are exact already). Same rules as `search`.
    ///
    /// # Errors
    /// As [`HnswIndex::search`].
    pub fn search_reranked(
        &self,
        q: &[f32],
        k: usize,
        exclude: Option<K>,
        filter: Option<&dyn Fn(K) -> bool>,
        exact: &FlatIndex<K>,
    ) -> Result<Vec<Neighbor<K>>, IndexError> {
        if self.quantizer.is_none() {
            return self.search(q, k, exclude, filter);
        }
        let candidates = self.search(q, rerank_count(k), exclude, filter)?;
        exact.search_among(q, k, exclude, candidates.into_iter().map(|n| n.key))
    }

    /// Sets the candidate list size of later searches (`ef`, [`HnswParams::expansion_search`]).
    /// `&mut`: no search runs meanwhile.
    pub fn set_expansion_search(&mut self, ef: usize) {
        let ef = ef.max(1);
        if ef != self.params.expansion_search {
            self.params.expansion_search = ef;
            self.index.change_expansion_search(ef);
        }
    }

    /// Bytes usearch reports for the graph and its vectors, plus the key maps.
    pub fn memory_bytes(&self) -> usize {
        self.index.memory_usage()
            + (self.slot_of.capacity() + self.key_of.capacity())
                * (std::mem::size_of::<(K, u64)>() + 1)
    }
}

/// `f(offset, part)` for `items` cut into `threads` runs (`offset`: where `part` starts), each
/// on a scoped thread of its own; the results in order. A thread that panics is an
/// [`IndexError::Engine`].
fn on_threads<T: Sync, R: Send>(
    items: &[T],
    threads: usize,
    f: impl Fn(usize, &[T]) -> Result<R, IndexError> + Sync,
) -> Result<Vec<R>, IndexError> {
    let chunk = items.len().div_ceil(threads.clamp(1, CONTEXTS)).max(1);
    std::thread::scope(|s| {
        let f = &f;
        let handles: Vec<_> = items
            .chunks(chunk)
            .enumerate()
            .map(|(c, part)| s.spawn(move || f(c * chunk, part)))
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().map_err(|_| IndexError::Engine("an index thread panicked".into()))?)
            .collect()
    })
}

/// Adds `v` under `slot`, as f32 or as the codes of `quantizer`.
fn add(
    index: &Index,
    quantizer: Option<&Quantizer>,
    slot: u64,
    v: &[f32],
) -> Result<(), IndexError> {
    match quantizer {
        None => index.add(slot, v),
        Some(z) => index.add(slot, &z.encode(v)),
    }
    .map_err(usearch_error)
}

/// usearch's remove fails only on an internal error; the key is already forgotten, so this is
/// reported and otherwise harmless. (The index crate has no logger; stderr is its only voice.)
fn tracing_free_warn(msg: &str) {
    eprintln!("tdsearch-index: usearch remove failed (key already forgotten): {msg}");
}
