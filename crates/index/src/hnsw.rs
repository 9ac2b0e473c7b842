//! `HnswIndex`: an approximate index, usearch's HNSW graph (C++ core, f32 vectors, squared L2),
//! behind [`VectorIndex`](crate::VectorIndex).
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

use std::collections::HashMap;
use std::hash::Hash;
use std::sync::{Condvar, Mutex};

use usearch::{Index, IndexOptions, MetricKind, ScalarKind};

use crate::flat::{check, IndexError, Neighbor};

/// Parameters of the graph.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HnswParams {
    /// Neighbours per node (HNSW's `M`).
    pub connectivity: usize,
    /// Candidate list size while inserting (`ef_construction`).
    pub expansion_add: usize,
    /// Candidate list size while searching (`ef`); raised to `k` when smaller.
    pub expansion_search: usize,
}

impl Default for HnswParams {
    /// `M = 16`, `ef_construction = 128`, `ef = 96` (recall@10 >= 0.99 on TD-like vectors at
    /// 100K, docs/INDEX.md).
    fn default() -> Self {
        HnswParams { connectivity: 16, expansion_add: 128, expansion_search: 96 }
    }
}

/// Search contexts usearch reserves: each concurrent call needs one ("Reserve capacity ahead
/// of searches!" otherwise). More callers than this wait for one ([`Contexts`]).
pub(crate) const CONTEXTS: usize = 64;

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
    pub(crate) slot_of: HashMap<K, u64>,
    pub(crate) key_of: HashMap<u64, K>,
    pub(crate) next_slot: u64,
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

/// usearch's options for `dim`-dimensional f32 vectors under squared L2.
pub(crate) fn options(dim: usize, params: HnswParams) -> IndexOptions {
    IndexOptions {
        dimensions: dim,
        metric: MetricKind::L2sq,
        quantization: ScalarKind::F32,
        connectivity: params.connectivity,
        expansion_add: params.expansion_add,
        expansion_search: params.expansion_search,
        multi: false,
    }
}

impl<K: Copy + Eq + Hash + Ord> HnswIndex<K> {
    /// An empty graph.
    ///
    /// # Errors
    /// [`IndexError::Engine`] if usearch cannot create the index.
    pub fn new(dim: usize, params: HnswParams) -> Result<Self, IndexError> {
        let dim = dim.max(1);
        let index = Index::new(&options(dim, params)).map_err(usearch_error)?;
        index.reserve_capacity_and_threads(1024, CONTEXTS).map_err(usearch_error)?;
        Ok(HnswIndex {
            dim,
            params,
            index,
            contexts: Contexts::new(CONTEXTS),
            slot_of: HashMap::new(),
            key_of: HashMap::new(),
            next_slot: 0,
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
        let mut ix = Self::new(dim, params)?;
        let items: Vec<(K, &[f32])> = items.collect();
        ix.insert_many(&items, threads)?;
        Ok(ix)
    }

    /// Inserts or replaces many vectors on `threads` threads (a build, or the shapes a saved
    /// graph is missing).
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
        let threads = threads.clamp(1, CONTEXTS);
        let wanted = self.index.size() + items.len();
        if wanted > self.index.capacity() {
            self.index
                .reserve_capacity_and_threads(wanted.max(1024), CONTEXTS)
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
        let index = &self.index;
        let chunk = items.len().div_ceil(threads).max(1);
        std::thread::scope(|s| -> Result<(), IndexError> {
            let handles: Vec<_> = items
                .chunks(chunk)
                .enumerate()
                .map(|(c, part)| {
                    s.spawn(move || -> Result<(), IndexError> {
                        for (i, (_, v)) in part.iter().enumerate() {
                            index.add(first + (c * chunk + i) as u64, v).map_err(usearch_error)?;
                        }
                        Ok(())
                    })
                })
                .collect();
            for h in handles {
                h.join()
                    .map_err(|_| IndexError::Engine("an insertion thread panicked".into()))??;
            }
            Ok(())
        })?;
        for slot in repeated {
            if let Err(e) = self.index.remove(slot) {
                tracing_free_warn(&e.to_string());
            }
        }
        Ok(())
    }

    /// The vector the graph holds for `key` (as usearch stores it: f32, so equal to the one
    /// inserted).
    pub fn vector(&self, key: K) -> Option<Vec<f32>> {
        let slot = *self.slot_of.get(&key)?;
        let mut v = vec![0.0f32; self.dim];
        match self.index.get(slot, &mut v) {
            Ok(1) => Some(v),
            _ => None,
        }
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
        self.index.add(slot, v).map_err(usearch_error)?;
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
    /// `exclude`, only keys `filter` admits (the filter runs inside the graph search).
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
        let matches = self
            .contexts
            .with(|| match filter {
                // The common case without a callback per visited node: one extra hit for the
                // excluded key, dropped below.
                None => self.index.search(q, k + usize::from(exclude.is_some())),
                Some(f) => {
                    let admit = |slot: u64| -> bool {
                        self.key_of.get(&slot).is_some_and(|&key| Some(key) != exclude && f(key))
                    };
                    self.index.filtered_search(q, k, admit)
                }
            })
            .map_err(usearch_error)?;
        let mut out: Vec<Neighbor<K>> = matches
            .keys
            .iter()
            .zip(&matches.distances)
            .filter_map(|(slot, d)| {
                let key = *self.key_of.get(slot)?;
                (Some(key) != exclude).then(|| Neighbor { key, distance: d.max(0.0).sqrt() })
            })
            .collect();
        out.sort_by(|a, b| a.distance.total_cmp(&b.distance).then_with(|| a.key.cmp(&b.key)));
        out.truncate(k);
        Ok(out)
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

/// usearch's remove fails only on an internal error; the key is already forgotten, so this is
/// reported and otherwise harmless. (The index crate has no logger; stderr is its only voice.)
fn tracing_free_warn(msg: &str) {
    eprintln!("tdsearch-index: usearch remove failed (key already forgotten): {msg}");
}
