//! `FlatIndex`: every vector in one contiguous buffer, scanned exactly.

use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashMap};
use std::hash::Hash;

use crate::distance::l2_squared;
use crate::gemm;

/// Errors of the index.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum IndexError {
    /// A vector or query of the wrong length.
    #[error("vector has {got} values, the index holds {expected}-dimensional vectors")]
    DimensionMismatch {
        /// The index's dimension.
        expected: usize,
        /// The given length.
        got: usize,
    },
    /// A vector or query contains NaN or an infinity (distances would not be ordered).
    #[error("vector contains a non-finite value")]
    NonFinite,
    /// The approximate index's engine (usearch) failed: out of memory, an internal error.
    #[error("approximate index: {0}")]
    Engine(String),
    /// The exact index holds the most rows it can address (`u32::MAX`).
    #[error("the index holds {0} vectors, the most it can")]
    Full(usize),
}

/// One result of a search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbor<K> {
    /// The stored vector's key.
    pub key: K,
    /// Euclidean (L2, not squared) distance to the query.
    pub distance: f32,
}

/// A heap entry ordered by (squared distance, key): the max-heap's top is the current worst.
#[derive(Clone, Copy)]
pub(crate) struct Cand<K> {
    d: f32,
    key: K,
}

impl<K: Ord> PartialEq for Cand<K> {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == Ordering::Equal
    }
}
impl<K: Ord> Eq for Cand<K> {}
impl<K: Ord> PartialOrd for Cand<K> {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl<K: Ord> Ord for Cand<K> {
    fn cmp(&self, o: &Self) -> Ordering {
        self.d.total_cmp(&o.d).then_with(|| self.key.cmp(&o.key))
    }
}

/// Bounded top-k: keeps the k smallest (distance, key) pairs seen.
pub(crate) struct TopK<K> {
    k: usize,
    heap: BinaryHeap<Cand<K>>,
    /// Squared distance of the current worst kept entry (infinity until k are kept).
    worst: f32,
}

impl<K: Ord + Copy> TopK<K> {
    pub(crate) fn new(k: usize) -> Self {
        TopK {
            k,
            heap: BinaryHeap::with_capacity(k.saturating_add(1).min(4096)),
            worst: f32::INFINITY,
        }
    }

    /// Entries kept.
    pub(crate) fn len(&self) -> usize {
        self.heap.len()
    }

    /// The largest kept distance once `k` are kept (infinity before).
    pub(crate) fn worst_kept(&self) -> f32 {
        self.worst
    }

    /// The kept keys, in no order.
    pub(crate) fn into_keys(self) -> Vec<K> {
        self.heap.into_iter().map(|c| c.key).collect()
    }

    #[inline(always)]
    pub(crate) fn offer(&mut self, d: f32, key: K) {
        // Common case first: farther than the worst kept one, nothing to do.
        if d > self.worst {
            return;
        }
        let c = Cand { d, key };
        if self.heap.len() < self.k {
            self.heap.push(c);
            if self.heap.len() == self.k {
                self.worst = self.heap.peek().map_or(f32::INFINITY, |t| t.d);
            }
        } else {
            let replaced = match self.heap.peek_mut() {
                Some(mut top) if c < *top => {
                    *top = c;
                    true
                }
                _ => false,
            };
            if replaced {
                self.worst = self.heap.peek().map_or(f32::INFINITY, |t| t.d);
            }
        }
    }

    fn into_sorted(self) -> Vec<Neighbor<K>> {
        self.heap
            .into_sorted_vec()
            .into_iter()
            .map(|c| Neighbor { key: c.key, distance: c.d.sqrt() })
            .collect()
    }
}

/// An exact L2 index over `dim`-dimensional f32 vectors, keyed by `K`.
///
/// Vectors live row after row in one `Vec<f32>`, so a search is one sequential pass over memory
/// (bound by memory bandwidth at 100K+ vectors). A key -> row map makes [`FlatIndex::insert`]
/// (replacing), [`FlatIndex::remove`] (swap-remove) and [`FlatIndex::get`] O(1).
///
/// Results are exactly those of a brute-force scan: every row's squared distance is computed
/// with [`l2_squared`], and the k smallest (distance, key) pairs are returned, nearest first,
/// ties broken by the smaller key.
///
/// Each row also carries a `u32` tag, 0 unless the caller sets one ([`FlatIndex::set_tag`]):
/// the group a row belongs to (the engine's label of a shape), and the index keeps the rows of
/// each tag in a list, so that a search restricted to some groups
/// ([`FlatIndex::search_tagged`]) computes the distances of the admitted rows alone, reaching
/// them through their lists when they are few and through one pass over the tags in row order
/// when they are many.
#[derive(Debug, Clone)]
pub struct FlatIndex<K> {
    dim: usize,
    data: Vec<f32>,
    keys: Vec<K>,
    tags: Vec<u32>,
    rows: HashMap<K, usize, foldhash::fast::RandomState>,
    tag_rows: TagRows,
}

/// The rows of each tag, and where each row is in its tag's list: O(1) to add a row, retag
/// it, drop it or renumber it (the swap-remove of [`FlatIndex::remove`]). Rows are `u32`
/// ([`IndexError::Full`] beyond), 8 bytes a row in all.
#[derive(Debug, Clone, Default)]
struct TagRows {
    lists: HashMap<u32, Vec<u32>>,
    /// `pos[r]`: the index of row `r` in its tag's list.
    pos: Vec<u32>,
}

impl TagRows {
    /// Appends row `row` (`== pos.len()`) with `tag`.
    fn push(&mut self, row: usize, tag: u32) {
        debug_assert_eq!(row, self.pos.len());
        let list = self.lists.entry(tag).or_default();
        self.pos.push(list.len() as u32);
        list.push(row as u32);
    }

    /// Takes `row` (of `tag`) out of its list; its `pos` entry is left stale.
    fn take_out(&mut self, row: usize, tag: u32) {
        let at = self.pos[row] as usize;
        let Some(list) = self.lists.get_mut(&tag) else { return };
        list.swap_remove(at);
        if let Some(&moved) = list.get(at) {
            self.pos[moved as usize] = at as u32;
        }
        if list.is_empty() {
            self.lists.remove(&tag);
        }
    }

    /// Moves `row` from `from`'s list to the end of `to`'s.
    fn retag(&mut self, row: usize, from: u32, to: u32) {
        if from != to {
            self.take_out(row, from);
            let list = self.lists.entry(to).or_default();
            self.pos[row] = list.len() as u32;
            list.push(row as u32);
        }
    }

    /// Row `from` (of `tag`) is now row `to` (its vector moved there).
    fn renumber(&mut self, from: usize, to: usize, tag: u32) {
        let at = self.pos[from];
        if let Some(slot) = self.lists.get_mut(&tag).and_then(|l| l.get_mut(at as usize)) {
            *slot = to as u32;
        }
        self.pos[to] = at;
    }

    /// Every row's list rebuilt from `tags` (in row order).
    fn rebuild(&mut self, tags: &[u32]) {
        self.lists.clear();
        self.pos.clear();
        for (r, &t) in tags.iter().enumerate() {
            self.push(r, t);
        }
    }

    fn rows_of(&self, tag: u32) -> &[u32] {
        self.lists.get(&tag).map_or(&[], Vec::as_slice)
    }

    fn bytes(&self) -> usize {
        self.pos.capacity() * 4 + self.lists.values().map(|l| l.capacity() * 4 + 32).sum::<usize>()
    }
}

/// A set of row tags ([`FlatIndex::search_tagged`]): one bit per tag.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TagSet {
    bits: Vec<u64>,
}

impl TagSet {
    /// The set of `tags`.
    pub fn of(tags: impl IntoIterator<Item = u32>) -> Self {
        let mut set = TagSet::default();
        for t in tags {
            set.insert(t);
        }
        set
    }

    /// Adds `tag`.
    pub fn insert(&mut self, tag: u32) {
        let (word, bit) = (tag as usize / 64, tag % 64);
        if word >= self.bits.len() {
            self.bits.resize(word + 1, 0);
        }
        self.bits[word] |= 1 << bit;
    }

    /// Whether `tag` is in the set.
    #[inline]
    pub fn contains(&self, tag: u32) -> bool {
        self.bits.get(tag as usize / 64).is_some_and(|w| w & (1 << (tag % 64)) != 0)
    }

    /// Whether the set is empty.
    pub fn is_empty(&self) -> bool {
        self.bits.iter().all(|&w| w == 0)
    }

    /// The tags in the set, ascending.
    pub fn iter(&self) -> impl Iterator<Item = u32> + '_ {
        self.bits.iter().enumerate().flat_map(|(w, &bits)| {
            (0..64u32).filter(move |b| bits & (1 << b) != 0).map(move |b| w as u32 * 64 + b)
        })
    }
}

pub(crate) fn check(dim: usize, v: &[f32]) -> Result<(), IndexError> {
    if v.len() != dim {
        return Err(IndexError::DimensionMismatch { expected: dim, got: v.len() });
    }
    if !v.iter().all(|x| x.is_finite()) {
        return Err(IndexError::NonFinite);
    }
    Ok(())
}

/// [`FlatIndex::search_tagged`] reads the admitted rows from their tags' lists when they are
/// at most one in this many of the rows, else passes over the tag column: a pass costs about
/// 3.4 ns a row, a list 4 bytes and a scattered 512-byte read (220-300 ns) an admitted row,
/// which the pass pays too (`cargo bench -p tdsearch-index --bench search`, `tagged`).
pub const TAG_LISTS_BELOW: usize = 4;

/// Rows per block in [`FlatIndex::search_batch`]: 512 rows of 128 f32 = 256 KiB, which stays in
/// L2 cache while every query of the batch is compared with it.
const BATCH_BLOCK_ROWS: usize = 512;

impl<K: Copy + Eq + Hash + Ord> FlatIndex<K> {
    /// An empty index of `dim`-dimensional vectors (`dim` >= 1; 0 is treated as 1).
    pub fn new(dim: usize) -> Self {
        FlatIndex {
            dim: dim.max(1),
            data: Vec::new(),
            keys: Vec::new(),
            tags: Vec::new(),
            rows: HashMap::default(),
            tag_rows: TagRows::default(),
        }
    }

    /// An empty index with room for `n` vectors (the caller's own count, e.g. the store's).
    pub fn with_capacity(dim: usize, n: usize) -> Self {
        let dim = dim.max(1);
        FlatIndex {
            dim,
            data: Vec::with_capacity(n.saturating_mul(dim)),
            keys: Vec::with_capacity(n),
            tags: Vec::with_capacity(n),
            rows: HashMap::with_capacity_and_hasher(n, Default::default()),
            tag_rows: TagRows { lists: HashMap::new(), pos: Vec::with_capacity(n) },
        }
    }

    /// The dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Number of vectors.
    pub fn len(&self) -> usize {
        self.keys.len()
    }

    /// Whether it holds no vector.
    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }

    /// Whether `key` is present.
    pub fn contains(&self, key: K) -> bool {
        self.rows.contains_key(&key)
    }

    /// Inserts `v` under `key`, replacing any previous vector of that key (and keeping its
    /// tag; a new key has tag 0). Rejects vectors of the wrong length or with non-finite values.
    pub fn insert(&mut self, key: K, v: &[f32]) -> Result<(), IndexError> {
        self.put(key, v, None)
    }

    /// [`FlatIndex::insert`] with the row's tag.
    pub fn insert_tagged(&mut self, key: K, v: &[f32], tag: u32) -> Result<(), IndexError> {
        self.put(key, v, Some(tag))
    }

    fn put(&mut self, key: K, v: &[f32], tag: Option<u32>) -> Result<(), IndexError> {
        check(self.dim, v)?;
        if let Some(&r) = self.rows.get(&key) {
            self.data[r * self.dim..(r + 1) * self.dim].copy_from_slice(v);
            if let Some(t) = tag {
                self.tag_rows.retag(r, self.tags[r], t);
                self.tags[r] = t;
            }
        } else {
            let r = self.keys.len();
            if r >= u32::MAX as usize {
                return Err(IndexError::Full(r));
            }
            let t = tag.unwrap_or(0);
            self.rows.insert(key, r);
            self.keys.push(key);
            self.tags.push(t);
            self.tag_rows.push(r, t);
            self.data.extend_from_slice(v);
        }
        Ok(())
    }

    /// Sets the tag of `key`'s row; whether `key` is present.
    pub fn set_tag(&mut self, key: K, tag: u32) -> bool {
        match self.rows.get(&key) {
            Some(&r) => {
                self.tag_rows.retag(r, self.tags[r], tag);
                self.tags[r] = tag;
                true
            }
            None => false,
        }
    }

    /// Sets every row's tag to `tag_of(key)` (called in row order), then orders the rows by
    /// tag ([`FlatIndex::order_by_tag`]).
    pub fn set_tags(&mut self, mut tag_of: impl FnMut(K) -> u32) {
        for (t, &key) in self.tags.iter_mut().zip(&self.keys) {
            *t = tag_of(key);
        }
        if !self.order_by_tag() {
            self.tag_rows.rebuild(&self.tags);
        }
    }

    /// Puts the rows in tag order (stable: rows of one tag keep their order), so the rows of
    /// a tag are one run of the buffer and a search restricted to it
    /// ([`FlatIndex::search_tagged`] through the tag's list) reads them in sequence instead of
    /// at random. In place: a cycle-following permutation, one row of scratch. Rows inserted
    /// later are appended as usual. Returns whether rows moved (not when they are in tag
    /// order already).
    pub fn order_by_tag(&mut self) -> bool {
        if self.tags.windows(2).all(|w| w[0] <= w[1]) {
            return false;
        }
        // `from[i]`: the row whose contents go to position i.
        let mut from: Vec<u32> = (0..self.keys.len() as u32).collect();
        from.sort_by_key(|&r| self.tags[r as usize]);
        let dim = self.dim;
        let mut done = vec![false; from.len()];
        let mut scratch = vec![0.0f32; dim];
        for start in 0..from.len() {
            if done[start] || from[start] as usize == start {
                done[start] = true;
                continue;
            }
            // Position `start`'s contents wait in the scratch row while its cycle moves in.
            scratch.copy_from_slice(&self.data[start * dim..(start + 1) * dim]);
            let (key, tag) = (self.keys[start], self.tags[start]);
            let mut at = start;
            loop {
                done[at] = true;
                let src = from[at] as usize;
                if src == start {
                    self.data[at * dim..(at + 1) * dim].copy_from_slice(&scratch);
                    self.keys[at] = key;
                    self.tags[at] = tag;
                    break;
                }
                self.data.copy_within(src * dim..(src + 1) * dim, at * dim);
                self.keys[at] = self.keys[src];
                self.tags[at] = self.tags[src];
                at = src;
            }
        }
        for (r, key) in self.keys.iter().enumerate() {
            if let Some(row) = self.rows.get_mut(key) {
                *row = r;
            }
        }
        self.tag_rows.rebuild(&self.tags);
        true
    }

    /// Rows whose tag is in `tags` (from the tags' lists: O(tags)).
    pub fn count_tagged(&self, tags: &TagSet) -> usize {
        tags.iter().map(|t| self.tag_rows.rows_of(t).len()).sum()
    }

    /// The tag of `key`'s row.
    pub fn tag(&self, key: K) -> Option<u32> {
        self.rows.get(&key).map(|&r| self.tags[r])
    }

    /// Removes `key` (the last row moves into its place). Returns whether it was present.
    pub fn remove(&mut self, key: K) -> bool {
        let Some(r) = self.rows.remove(&key) else { return false };
        let last = self.keys.len() - 1;
        self.tag_rows.take_out(r, self.tags[r]);
        if r != last {
            let moved = self.keys[last];
            self.keys[r] = moved;
            self.tags[r] = self.tags[last];
            self.tag_rows.renumber(last, r, self.tags[last]);
            self.rows.insert(moved, r);
            self.data.copy_within(last * self.dim..(last + 1) * self.dim, r * self.dim);
        }
        self.keys.pop();
        self.tags.pop();
        self.tag_rows.pos.pop();
        self.data.truncate(last * self.dim);
        true
    }

    /// The vector stored under `key`.
    pub fn get(&self, key: K) -> Option<&[f32]> {
        self.rows.get(&key).map(|&r| &self.data[r * self.dim..(r + 1) * self.dim])
    }

    /// Every (key, vector), in row order (arbitrary after removals).
    pub fn iter(&self) -> impl ExactSizeIterator<Item = (K, &[f32])> + '_ {
        self.keys.iter().copied().zip(self.data.chunks_exact(self.dim))
    }

    /// Every key, in row order (arbitrary after removals).
    pub fn keys(&self) -> &[K] {
        &self.keys
    }

    /// The `k` nearest vectors to `q` by L2 distance, nearest first, ties by key, skipping
    /// `exclude` (a shape's own vector when asking for its neighbours). Fewer than `k` if the
    /// index holds fewer.
    pub fn search(
        &self,
        q: &[f32],
        k: usize,
        exclude: Option<K>,
    ) -> Result<Vec<Neighbor<K>>, IndexError> {
        self.search_where(q, k, exclude, |_| true)
    }

    /// [`FlatIndex::search`] among the keys for which `keep` is true: the filter is applied
    /// inside the scan, so `k` hits come back whenever `k` keys pass it.
    pub fn search_where(
        &self,
        q: &[f32],
        k: usize,
        exclude: Option<K>,
        keep: impl Fn(K) -> bool,
    ) -> Result<Vec<Neighbor<K>>, IndexError> {
        check(self.dim, q)?;
        if k == 0 {
            return Ok(Vec::new());
        }
        let skip = exclude.and_then(|e| self.rows.get(&e).copied()).unwrap_or(usize::MAX);
        let mut top = TopK::new(k);
        // Runs the scan in a function compiled for the best instruction set the CPU has
        // (AVX2+FMA when present): the baseline x86-64 target only gives 4-wide SSE. The
        // kernel does no fused multiply-adds, so results are bit-identical on every path.
        pulp::Arch::new().dispatch(|| {
            for (r, (row, &key)) in self.data.chunks_exact(self.dim).zip(&self.keys).enumerate() {
                let d = l2_squared(q, row);
                if r != skip && keep(key) {
                    top.offer(d, key);
                }
            }
        });
        Ok(top.into_sorted())
    }

    /// [`FlatIndex::search`] among the rows whose tag is in `tags` (and, when given, whose key
    /// `keep` admits), a distance for the admitted rows only: the exact answer of a label
    /// filter, where [`FlatIndex::search_where`] computes every distance and asks `keep` about
    /// every row. The admitted rows are read from their tags' lists when they are at most one
    /// in [`TAG_LISTS_BELOW`] of the rows (4 bytes an admitted row), else found by one pass over
    /// the tags in row order (4 bytes a row); the answer is the same either way.
    pub fn search_tagged(
        &self,
        q: &[f32],
        k: usize,
        exclude: Option<K>,
        tags: &TagSet,
        keep: Option<&dyn Fn(K) -> bool>,
    ) -> Result<Vec<Neighbor<K>>, IndexError> {
        check(self.dim, q)?;
        if k == 0 || tags.is_empty() {
            return Ok(Vec::new());
        }
        let skip = exclude.and_then(|e| self.rows.get(&e).copied()).unwrap_or(usize::MAX);
        let mut top = TopK::new(k);
        let dim = self.dim;
        let admitted = self.count_tagged(tags);
        let mut visit = |r: usize| {
            if r == skip {
                return;
            }
            let key = self.keys[r];
            if keep.is_some_and(|f| !f(key)) {
                return;
            }
            top.offer(l2_squared(q, &self.data[r * dim..(r + 1) * dim]), key);
        };
        pulp::Arch::new().dispatch(|| {
            if admitted.saturating_mul(TAG_LISTS_BELOW) <= self.len() {
                for t in tags.iter() {
                    for &r in self.tag_rows.rows_of(t) {
                        visit(r as usize);
                    }
                }
            } else {
                for (r, &t) in self.tags.iter().enumerate() {
                    if tags.contains(t) {
                        visit(r);
                    }
                }
            }
        });
        Ok(top.into_sorted())
    }

    /// [`FlatIndex::search`] among `candidates` only (keys not in the index are skipped): the
    /// exact answer of a filter that admits few keys, at the cost of those keys alone rather
    /// than of a full scan.
    pub fn search_among(
        &self,
        q: &[f32],
        k: usize,
        exclude: Option<K>,
        candidates: impl IntoIterator<Item = K>,
    ) -> Result<Vec<Neighbor<K>>, IndexError> {
        check(self.dim, q)?;
        if k == 0 {
            return Ok(Vec::new());
        }
        let mut top = TopK::new(k);
        pulp::Arch::new().dispatch(|| {
            for key in candidates {
                if Some(key) == exclude {
                    continue;
                }
                if let Some(v) = self.get(key) {
                    top.offer(l2_squared(q, v), key);
                }
            }
        });
        Ok(top.into_sorted())
    }

    /// Bytes held by the vectors, keys and the key -> row map (capacity, not length).
    pub fn memory_bytes(&self) -> usize {
        self.data.capacity() * std::mem::size_of::<f32>()
            + self.keys.capacity() * std::mem::size_of::<K>()
            + self.tags.capacity() * std::mem::size_of::<u32>()
            + self.tag_rows.bytes()
            + self.rows.capacity() * (std::mem::size_of::<(K, usize)>() + 1)
    }

    /// [`FlatIndex::search`] for many queries at once (`queries` holds them row after row; one
    /// `exclude` per query or none), reading the vectors once per batch instead of once per
    /// query. From 4 queries on, distances are selected with one matrix product per block of
    /// rows and re-ranked exactly (`crate::gemm`, which proves the result); below, each
    /// cache-sized block of rows is compared with every query. Results are identical to
    /// calling `search` for each query.
    pub fn search_batch(
        &self,
        queries: &[f32],
        k: usize,
        excludes: Option<&[Option<K>]>,
    ) -> Result<Vec<Vec<Neighbor<K>>>, IndexError> {
        self.search_batch_stats(queries, k, excludes).map(|(answers, _)| answers)
    }

    /// [`FlatIndex::search_batch`], also saying how it went ([`BatchStats`]: for a service's
    /// metrics, and for benchmarks that must say which path ran).
    pub fn search_batch_stats(
        &self,
        queries: &[f32],
        k: usize,
        excludes: Option<&[Option<K>]>,
    ) -> Result<(Answers<K>, BatchStats), IndexError> {
        if queries.len() % self.dim != 0 {
            return Err(IndexError::DimensionMismatch {
                expected: self.dim,
                got: queries.len() % self.dim,
            });
        }
        let nq = queries.len() / self.dim;
        if let Some(ex) = excludes {
            if ex.len() != nq {
                return Err(IndexError::DimensionMismatch { expected: nq, got: ex.len() });
            }
        }
        for q in queries.chunks_exact(self.dim) {
            check(self.dim, q)?;
        }
        if k == 0 {
            return Ok((vec![Vec::new(); nq], BatchStats::default()));
        }
        let skips: Vec<usize> = (0..nq)
            .map(|i| {
                excludes
                    .and_then(|ex| ex[i])
                    .and_then(|e| self.rows.get(&e).copied())
                    .unwrap_or(usize::MAX)
            })
            .collect();
        if nq >= gemm::MIN_QUERIES && self.keys.len() > k {
            let answers = gemm::search(self.dim, &self.data, &self.keys, queries, k, &skips);
            let mut stats = BatchStats { product: true, rescanned: 0 };
            let answers = answers
                .into_iter()
                .zip(queries.chunks_exact(self.dim))
                .enumerate()
                .map(|(i, (a, q))| {
                    a.unwrap_or_else(|| {
                        // The bound could not prove the candidates complete: scan for it.
                        stats.rescanned += 1;
                        let exclude = excludes.and_then(|ex| ex[i]);
                        self.search(q, k, exclude).expect("query checked above")
                    })
                })
                .collect();
            return Ok((answers, stats));
        }
        let mut tops: Vec<TopK<K>> = (0..nq).map(|_| TopK::new(k)).collect();
        let block = BATCH_BLOCK_ROWS * self.dim;
        pulp::Arch::new().dispatch(|| {
            for (b, chunk) in self.data.chunks(block).enumerate() {
                let base = b * BATCH_BLOCK_ROWS;
                let keys = &self.keys[base..base + chunk.len() / self.dim];
                for ((q, top), &skip) in queries.chunks_exact(self.dim).zip(&mut tops).zip(&skips) {
                    for (j, (row, &key)) in chunk.chunks_exact(self.dim).zip(keys).enumerate() {
                        let d = l2_squared(q, row);
                        if base + j != skip {
                            top.offer(d, key);
                        }
                    }
                }
            }
        });
        Ok((tops.into_iter().map(TopK::into_sorted).collect(), BatchStats::default()))
    }
}

/// One answer per query of a batch, in order.
pub type Answers<K> = Vec<Vec<Neighbor<K>>>;

/// How a [`FlatIndex::search_batch_stats`] went.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BatchStats {
    /// The matrix-product kernel selected the candidates (4 or more queries), rather than the
    /// row-by-row blocks.
    pub product: bool,
    /// Queries of the product kernel whose candidates the rounding bound could not prove
    /// complete, answered by a scan of their own (ties, or vectors far from the origin).
    pub rescanned: usize,
}
