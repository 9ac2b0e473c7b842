//! Top-k L2 nearest neighbours over fixed-length f32 vectors, in memory: an exact scan
//! ([`FlatIndex`]) and an approximate HNSW graph ([`HnswIndex`], usearch). The one piece of
//! file I/O is a graph's save and load ([`HnswIndex::save`], [`HnswIndex::load`], crash-safe
//! and verified, `persist.rs`), with [`HnswIndex::reconcile`] to bring a loaded graph up to date
//! with the exact index's vectors.
//!
//! [`VectorIndex`] is what a caller needs of an index (insert, remove, top-k search with an
//! exclusion and a filter predicate, length, memory); [`AnyIndex`] holds one implementation
//! chosen at run time. The exact implementation is [`FlatIndex`]: vectors in one contiguous
//! buffer, a key -> row map, [`FlatIndex::search`] returning [`Neighbor`]s nearest first (ties
//! by key), identical to a brute-force scan with [`l2_squared`]; [`FlatIndex::search_where`]
//! filters inside the scan; [`FlatIndex::search_batch`] answers many queries in one pass over
//! memory. Errors are [`IndexError`]: a query of the wrong length or with NaN is an error, not
//! an empty answer or a panic.
//!
//! # Example
//! ```
//! use tdsearch_index::FlatIndex;
//! let mut idx = FlatIndex::new(2);
//! idx.insert(1u32, &[0.0, 0.0]).unwrap();
//! idx.insert(2, &[3.0, 4.0]).unwrap();
//! idx.insert(3, &[1.0, 0.0]).unwrap();
//! let hits = idx.search(&[0.0, 0.0], 2, Some(1)).unwrap();
//! assert_eq!(hits.iter().map(|n| n.key).collect::<Vec<_>>(), [3, 2]);
//! assert_eq!(hits[1].distance, 5.0);
//! ```

mod distance;
mod flat;
mod gemm;
mod hnsw;
mod persist;
mod vector_index;

pub use crate::{
    distance::l2_squared,
    flat::{Answers, BatchStats, FlatIndex, IndexError, Neighbor, TagSet, TAG_LISTS_BELOW},
    hnsw::{rerank_count, GraphScalar, HnswIndex, HnswParams, Quantizer},
    persist::{remove_saved, stem_of, PersistError, Reconciled, Saved},
    vector_index::{AnyIndex, Reranked, VectorIndex},
};
