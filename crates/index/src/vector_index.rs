//! [`VectorIndex`]: what the engine needs of a nearest-neighbour index, so that an exact and
//! an approximate index are interchangeable; [`AnyIndex`] holds one of the implementations.

use std::hash::Hash;

use crate::flat::{FlatIndex, IndexError, Neighbor};
use crate::hnsw::HnswIndex;

/// A keyed set of fixed-length `f32` vectors answering top-k L2 queries. Implementations are
/// in-memory and do no I/O. `search` returns at most `k` [`Neighbor`]s, nearest first (ties by
/// key), never the `exclude` key, and only keys for which `filter` (when given) is true.
pub trait VectorIndex<K>: Send + Sync + std::fmt::Debug {
    /// The vector length.
    fn dim(&self) -> usize;
    /// Number of vectors.
    fn len(&self) -> usize;
    /// Whether it holds no vector.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Whether `key` is present.
    fn contains(&self, key: K) -> bool;
    /// Inserts or replaces the vector of `key`; rejects wrong lengths and non-finite values.
    fn insert(&mut self, key: K, v: &[f32]) -> Result<(), IndexError>;
    /// Removes `key`; returns whether it was present. A removed key is never returned again.
    fn remove(&mut self, key: K) -> bool;
    /// The `k` nearest vectors to `q` (see the trait's docs for `exclude` and `filter`).
    fn search(
        &self,
        q: &[f32],
        k: usize,
        exclude: Option<K>,
        filter: Option<&dyn Fn(K) -> bool>,
    ) -> Result<Vec<Neighbor<K>>, IndexError>;
    /// Bytes of memory the index holds.
    fn memory_bytes(&self) -> usize;
}

impl<K> VectorIndex<K> for FlatIndex<K>
where
    K: Copy + Eq + Hash + Ord + Send + Sync + std::fmt::Debug,
{
    fn dim(&self) -> usize {
        FlatIndex::dim(self)
    }

    fn len(&self) -> usize {
        FlatIndex::len(self)
    }

    fn contains(&self, key: K) -> bool {
        FlatIndex::contains(self, key)
    }

    fn insert(&mut self, key: K, v: &[f32]) -> Result<(), IndexError> {
        FlatIndex::insert(self, key, v)
    }

    fn remove(&mut self, key: K) -> bool {
        FlatIndex::remove(self, key)
    }

    fn search(
        &self,
        q: &[f32],
        k: usize,
        exclude: Option<K>,
        filter: Option<&dyn Fn(K) -> bool>,
    ) -> Result<Vec<Neighbor<K>>, IndexError> {
        match filter {
            None => FlatIndex::search(self, q, k, exclude),
            Some(f) => self.search_where(q, k, exclude, f),
        }
    }

    fn memory_bytes(&self) -> usize {
        FlatIndex::memory_bytes(self)
    }
}

impl<K> VectorIndex<K> for HnswIndex<K>
where
    K: Copy + Eq + Hash + Ord + Send + Sync + std::fmt::Debug,
{
    fn dim(&self) -> usize {
        HnswIndex::dim(self)
    }

    fn len(&self) -> usize {
        HnswIndex::len(self)
    }

    fn contains(&self, key: K) -> bool {
        HnswIndex::contains(self, key)
    }

    fn insert(&mut self, key: K, v: &[f32]) -> Result<(), IndexError> {
        HnswIndex::insert(self, key, v)
    }

    fn remove(&mut self, key: K) -> bool {
        HnswIndex::remove(self, key)
    }

    fn search(
        &self,
        q: &[f32],
        k: usize,
        exclude: Option<K>,
        filter: Option<&dyn Fn(K) -> bool>,
    ) -> Result<Vec<Neighbor<K>>, IndexError> {
        HnswIndex::search(self, q, k, exclude, filter)
    }

    fn memory_bytes(&self) -> usize {
        HnswIndex::memory_bytes(self)
    }
}

/// An HNSW graph beside an exact copy of its vectors: candidates from the graph, distances and
/// order from the copy ([`HnswIndex::search_reranked`]). What the engine's index of a
/// collection is (its exact index and its graph), in one value, so the contract suite runs
/// against a quantised graph with exact distances.
#[derive(Debug)]
pub struct Reranked<K> {
    exact: FlatIndex<K>,
    graph: HnswIndex<K>,
}

impl<K> Reranked<K>
where
    K: Copy + Eq + Hash + Ord,
{
    /// An empty pair; the graph has `params`.
    ///
    /// # Errors
    /// As [`HnswIndex::new`].
    pub fn new(dim: usize, params: crate::HnswParams) -> Result<Self, IndexError> {
        Ok(Reranked { exact: FlatIndex::new(dim), graph: HnswIndex::new(dim, params)? })
    }

    /// The pair of an exact index and a graph of the same keys and vectors (the graph built
    /// from the exact index's vectors).
    ///
    /// # Errors
    /// [`IndexError::Engine`] if the two do not hold the same number of keys.
    pub fn of(exact: FlatIndex<K>, graph: HnswIndex<K>) -> Result<Self, IndexError> {
        if exact.len() != graph.len() || exact.dim() != graph.dim() {
            return Err(IndexError::Engine("the graph is not of the exact index's vectors".into()));
        }
        Ok(Reranked { exact, graph })
    }
}

impl<K> VectorIndex<K> for Reranked<K>
where
    K: Copy + Eq + Hash + Ord + Send + Sync + std::fmt::Debug,
{
    fn dim(&self) -> usize {
        self.exact.dim()
    }

    fn len(&self) -> usize {
        self.exact.len()
    }

    fn contains(&self, key: K) -> bool {
        self.exact.contains(key)
    }

    fn insert(&mut self, key: K, v: &[f32]) -> Result<(), IndexError> {
        self.exact.insert(key, v)?;
        if let Err(e) = self.graph.insert(key, v) {
            self.exact.remove(key);
            return Err(e);
        }
        Ok(())
    }

    fn remove(&mut self, key: K) -> bool {
        self.graph.remove(key);
        self.exact.remove(key)
    }

    fn search(
        &self,
        q: &[f32],
        k: usize,
        exclude: Option<K>,
        filter: Option<&dyn Fn(K) -> bool>,
    ) -> Result<Vec<Neighbor<K>>, IndexError> {
        self.graph.search_reranked(q, k, exclude, filter, &self.exact)
    }

    fn memory_bytes(&self) -> usize {
        self.exact.memory_bytes() + self.graph.memory_bytes()
    }
}

/// One of the index implementations, chosen at run time (qdrant's `VectorIndexEnum` pattern:
/// static dispatch inside, one type for the engine to hold).
#[derive(Debug, Clone)]
#[non_exhaustive]
pub enum AnyIndex<K> {
    /// The exact scan.
    Flat(FlatIndex<K>),
}

impl<K> AnyIndex<K>
where
    K: Copy + Eq + Hash + Ord + Send + Sync + std::fmt::Debug,
{
    /// An empty exact index of `dim`-dimensional vectors.
    pub fn flat(dim: usize) -> Self {
        Self::Flat(FlatIndex::new(dim))
    }

    fn inner(&self) -> &dyn VectorIndex<K> {
        match self {
            Self::Flat(f) => f,
        }
    }

    fn inner_mut(&mut self) -> &mut dyn VectorIndex<K> {
        match self {
            Self::Flat(f) => f,
        }
    }
}

impl<K> VectorIndex<K> for AnyIndex<K>
where
    K: Copy + Eq + Hash + Ord + Send + Sync + std::fmt::Debug,
{
    fn dim(&self) -> usize {
        self.inner().dim()
    }

    fn len(&self) -> usize {
        self.inner().len()
    }

    fn contains(&self, key: K) -> bool {
        self.inner().contains(key)
    }

    fn insert(&mut self, key: K, v: &[f32]) -> Result<(), IndexError> {
        self.inner_mut().insert(key, v)
    }

    fn remove(&mut self, key: K) -> bool {
        self.inner_mut().remove(key)
    }

    fn search(
        &self,
        q: &[f32],
        k: usize,
        exclude: Option<K>,
        filter: Option<&dyn Fn(K) -> bool>,
    ) -> Result<Vec<Neighbor<K>>, IndexError> {
        self.inner().search(q, k, exclude, filter)
    }

    fn memory_bytes(&self) -> usize {
        self.inner().memory_bytes()
    }
}
