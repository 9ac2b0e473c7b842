//! Saving an [`HnswIndex`] to a directory and loading it back, and reconciling a loaded graph
//! with the vectors that are the truth (the exact index, filled from the store).
//!
//! This module is the crate's only file I/O. Two files per graph, named by the caller's
//! `stem`:
//!
//! - `STEM.GEN.usearch`: usearch's own serialisation (vectors, then the graph), written by
//!   usearch straight to the file (no copy of the graph in memory); `GEN` is a fresh number
//!   per save, so a save never overwrites the file the current manifest names;
//! - `STEM.meta`, the manifest and the commit point: a magic and format version, the caller's
//!   `tag` (which descriptor id and collection the graph is of), the dimension and the
//!   parameters it was built with, the scalar type (and an i8 graph's mean vector and scale),
//!   `GEN`, the usearch file's length and BLAKE3 hash, the key
//!   of every slot, and a BLAKE3 hash of all of it. Written to `STEM.meta.tmp`, fsynced,
//!   renamed over `STEM.meta`, then the directory is fsynced; only then are older `.usearch`
//!   files removed.
//!
//! So a crash at any point leaves the previous manifest and the file it names, or the new
//! ones. [`HnswIndex::load`] verifies both hashes before usearch reads a byte (a damaged
//! usearch file could otherwise send its graph walk out of bounds), then that the tag,
//! dimension, metric, scalar type, parameters and count are the ones expected, and that every
//! slot of the manifest is in the graph: anything else is a [`PersistError`], never a panic and
//! never a graph that answers wrongly. A graph that loads can still be stale: the caller
//! reconciles it ([`HnswIndex::reconcile`]) with the current vectors before it answers.

use std::collections::{HashMap, HashSet};
use std::fs::File;
use std::hash::Hash;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use usearch::{Index, MetricKind};

use crate::flat::{FlatIndex, IndexError};
use crate::hnsw::{
    options, usearch_error, Contexts, GraphScalar, HnswIndex, HnswParams, Quantizer, CONTEXTS,
};

const MAGIC: &[u8; 8] = b"TDSHNSW\0";
/// 2: the scalar type and an i8 graph's map after the parameters (1 had f32 graphs only).
/// 3: the same layout, from builds that add again the nodes concurrent inserts strand
/// ([`HnswIndex::relink_stranded`]); a graph of format 2 may hold such nodes. An older file is
/// a [`PersistError::Mismatch`]: rebuilt once.
const FORMAT: u32 = 3;

/// Why a saved graph was not saved or cannot be used. Every variant of a load means "build
/// the graph again"; none is a panic.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PersistError {
    /// No saved graph under this name.
    #[error("no saved graph")]
    Missing,
    /// Reading or writing the files failed.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// The files are damaged (a hash, the length or the layout is wrong).
    #[error("saved graph is damaged: {0}")]
    Corrupt(String),
    /// The files are intact but of another graph: another tag, dimension, metric, scalar
    /// type or parameters, or a usearch file whose count disagrees with the manifest.
    #[error("saved graph does not match: {0}")]
    Mismatch(String),
    /// usearch failed to save or load.
    #[error("usearch: {0}")]
    Engine(String),
}

fn io(path: &Path, e: impl std::fmt::Display) -> PersistError {
    PersistError::Io { path: path.to_path_buf(), message: e.to_string() }
}

fn path_str(p: &Path) -> Result<&str, PersistError> {
    p.to_str().ok_or_else(|| io(p, "the path is not UTF-8 (usearch takes UTF-8 paths)"))
}

/// What [`HnswIndex::save`] wrote.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Saved {
    /// Bytes of the usearch file plus the manifest.
    pub bytes: u64,
}

/// What [`HnswIndex::reconcile`] changed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Reconciled {
    /// Keys the graph held that the truth does not: removed.
    pub removed: usize,
    /// Keys the truth holds that the graph did not: inserted.
    pub inserted: usize,
    /// Keys whose vector differed: replaced.
    pub replaced: usize,
}

impl Reconciled {
    /// Graph changes made (a replacement counts once).
    pub fn changes(&self) -> usize {
        self.removed + self.inserted + self.replaced
    }
}

/// BLAKE3 and length of a file, read in 1 MiB pieces.
fn hash_file(path: &Path) -> Result<(u64, [u8; 32]), PersistError> {
    let mut f = File::open(path).map_err(|e| io(path, e))?;
    let mut h = blake3::Hasher::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut len = 0u64;
    loop {
        let n = f.read(&mut buf).map_err(|e| io(path, e))?;
        if n == 0 {
            return Ok((len, *h.finalize().as_bytes()));
        }
        len += n as u64;
        h.update(&buf[..n]);
    }
}

fn sync_dir(dir: &Path) -> Result<(), PersistError> {
    File::open(dir).and_then(|d| d.sync_all()).map_err(|e| io(dir, e))
}

fn meta_path(dir: &Path, stem: &str) -> PathBuf {
    dir.join(format!("{stem}.meta"))
}

fn graph_path(dir: &Path, stem: &str, generation: u64) -> PathBuf {
    dir.join(format!("{stem}.{generation:016x}.usearch"))
}

/// Reads a manifest's fields in order, every read bounds-checked.
struct Reader<'a> {
    b: &'a [u8],
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], PersistError> {
        if self.b.len() < n {
            return Err(PersistError::Corrupt("manifest is truncated".into()));
        }
        let (head, rest) = self.b.split_at(n);
        self.b = rest;
        Ok(head)
    }

    fn u32(&mut self) -> Result<u32, PersistError> {
        let a: [u8; 4] = self.take(4)?.try_into().expect("4 bytes");
        Ok(u32::from_le_bytes(a))
    }

    fn u64(&mut self) -> Result<u64, PersistError> {
        let a: [u8; 8] = self.take(8)?.try_into().expect("8 bytes");
        Ok(u64::from_le_bytes(a))
    }

    fn u128(&mut self) -> Result<u128, PersistError> {
        let a: [u8; 16] = self.take(16)?.try_into().expect("16 bytes");
        Ok(u128::from_le_bytes(a))
    }
}

fn usize_of(v: u64, what: &str) -> Result<usize, PersistError> {
    usize::try_from(v).map_err(|_| PersistError::Corrupt(format!("{what} {v} is out of range")))
}

impl<K: Copy + Eq + Hash + Ord> HnswIndex<K> {
    /// Saves the graph as `dir/STEM.meta` and `dir/STEM.GEN.usearch` (module docs), crash-safe:
    /// the previous save stays loadable until the new manifest is renamed into place. `tag`
    /// identifies what the graph is of (checked by [`HnswIndex::load`]); `encode` turns a key
    /// into the 128 bits stored for it.
    ///
    /// Needs the graph unchanged while it runs (`&self`; the caller holds no writer).
    ///
    /// # Errors
    /// I/O or usearch failures; the previous save is then untouched.
    pub fn save(
        &self,
        dir: &Path,
        stem: &str,
        tag: &[u8],
        encode: impl Fn(K) -> u128,
    ) -> Result<Saved, PersistError> {
        std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
        let previous = read_generation(dir, stem);
        let mut generation = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(1, |d| d.as_nanos() as u64);
        while Some(generation) == previous || graph_path(dir, stem, generation).exists() {
            generation = generation.wrapping_add(1);
        }
        let graph = graph_path(dir, stem, generation);
        self.index.save(path_str(&graph)?).map_err(|e| PersistError::Engine(e.to_string()))?;
        File::open(&graph).and_then(|f| f.sync_all()).map_err(|e| io(&graph, e))?;
        let (graph_len, graph_hash) = hash_file(&graph)?;

        let mut m = Vec::with_capacity(128 + tag.len() + self.slot_of.len() * 24);
        m.extend_from_slice(MAGIC);
        m.extend_from_slice(&FORMAT.to_le_bytes());
        m.extend_from_slice(&(tag.len() as u32).to_le_bytes());
        m.extend_from_slice(tag);
        for v in [self.dim, self.params.connectivity, self.params.expansion_add] {
            m.extend_from_slice(&(v as u32).to_le_bytes());
        }
        match &self.quantizer {
            None => m.push(0),
            Some(z) => {
                m.push(1);
                m.extend_from_slice(&z.scale.to_le_bytes());
                for x in &z.mean {
                    m.extend_from_slice(&x.to_le_bytes());
                }
            }
        }
        m.extend_from_slice(&generation.to_le_bytes());
        m.extend_from_slice(&graph_len.to_le_bytes());
        m.extend_from_slice(&graph_hash);
        m.extend_from_slice(&(self.slot_of.len() as u64).to_le_bytes());
        m.extend_from_slice(&self.next_slot.to_le_bytes());
        let mut slots: Vec<(u64, K)> = self.key_of.iter().map(|(&s, &k)| (s, k)).collect();
        slots.sort_unstable_by_key(|&(s, _)| s);
        for (slot, key) in slots {
            m.extend_from_slice(&slot.to_le_bytes());
            m.extend_from_slice(&encode(key).to_le_bytes());
        }
        let sum = *blake3::hash(&m).as_bytes();
        m.extend_from_slice(&sum);

        let meta = meta_path(dir, stem);
        let tmp = dir.join(format!("{stem}.meta.tmp"));
        {
            let mut f = File::create(&tmp).map_err(|e| io(&tmp, e))?;
            f.write_all(&m).and_then(|()| f.sync_all()).map_err(|e| io(&tmp, e))?;
        }
        std::fs::rename(&tmp, &meta).map_err(|e| io(&meta, e))?;
        sync_dir(dir)?;
        // Committed: older usearch files of this stem are garbage now.
        remove_other_generations(dir, stem, generation);
        Ok(Saved { bytes: graph_len + m.len() as u64 })
    }

    /// Loads the graph saved under `dir/STEM` (module docs), checking that it is intact and of
    /// `tag`, `dim` and `params` (`params.expansion_search` is applied, not checked: it does
    /// not shape the graph). `decode` maps the stored 128 bits back to a key.
    ///
    /// # Errors
    /// [`PersistError::Missing`] without a manifest; [`PersistError::Corrupt`] or
    /// [`PersistError::Mismatch`] for files that must not be served; I/O and usearch errors.
    pub fn load(
        dir: &Path,
        stem: &str,
        tag: &[u8],
        dim: usize,
        params: HnswParams,
        decode: impl Fn(u128) -> K,
    ) -> Result<Self, PersistError> {
        let meta = meta_path(dir, stem);
        let bytes = match std::fs::read(&meta) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(PersistError::Missing)
            }
            Err(e) => return Err(io(&meta, e)),
        };
        if bytes.len() < 32 {
            return Err(PersistError::Corrupt("manifest is truncated".into()));
        }
        let (body, sum) = bytes.split_at(bytes.len() - 32);
        if blake3::hash(body).as_bytes() != sum {
            return Err(PersistError::Corrupt("manifest hash differs".into()));
        }
        let mut r = Reader { b: body };
        if r.take(8)? != MAGIC {
            return Err(PersistError::Corrupt("not a tdsearch graph manifest".into()));
        }
        let format = r.u32()?;
        if format != FORMAT {
            return Err(PersistError::Mismatch(format!(
                "format {format}, this build reads {FORMAT}"
            )));
        }
        let tag_len = r.u32()? as usize;
        if r.take(tag_len)? != tag {
            return Err(PersistError::Mismatch(
                "saved for another descriptor id or collection".into(),
            ));
        }
        let (saved_dim, connectivity, expansion_add) =
            (r.u32()? as usize, r.u32()? as usize, r.u32()? as usize);
        if saved_dim != dim {
            return Err(PersistError::Mismatch(format!("dimension {saved_dim}, expected {dim}")));
        }
        if connectivity != params.connectivity || expansion_add != params.expansion_add {
            return Err(PersistError::Mismatch(format!(
                "built with M = {connectivity}, ef_construction = {expansion_add}; configured {}, {}",
                params.connectivity, params.expansion_add
            )));
        }
        let quantizer = match r.take(1)?[0] {
            0 => None,
            1 => {
                let scale = f32::from_bits(r.u32()?);
                let mean: Vec<f32> =
                    (0..dim).map(|_| r.u32().map(f32::from_bits)).collect::<Result<_, _>>()?;
                if !(scale > 0.0 && scale.is_finite()) || mean.iter().any(|x| !x.is_finite()) {
                    return Err(PersistError::Corrupt("the i8 map is not finite".into()));
                }
                Some(Quantizer { mean, scale })
            }
            s => return Err(PersistError::Corrupt(format!("scalar type {s}"))),
        };
        let saved_scalar = if quantizer.is_some() { GraphScalar::I8 } else { GraphScalar::F32 };
        if saved_scalar != params.scalar {
            return Err(PersistError::Mismatch(format!(
                "{} vectors, configured {}",
                saved_scalar.as_str(),
                params.scalar.as_str()
            )));
        }
        let generation = r.u64()?;
        let graph_len = r.u64()?;
        let graph_hash: [u8; 32] = r.take(32)?.try_into().expect("32 bytes");
        let count = usize_of(r.u64()?, "count")?;
        let next_slot = r.u64()?;
        if r.b.len() != count.saturating_mul(24) {
            return Err(PersistError::Corrupt("manifest length disagrees with its count".into()));
        }
        let mut slot_of = HashMap::with_capacity_and_hasher(count, Default::default());
        let mut key_of = HashMap::with_capacity_and_hasher(count, Default::default());
        for _ in 0..count {
            let slot = r.u64()?;
            let key = decode(r.u128()?);
            if slot >= next_slot
                || key_of.insert(slot, key).is_some()
                || slot_of.insert(key, slot).is_some()
            {
                return Err(PersistError::Corrupt("a slot or key appears twice".into()));
            }
        }

        let graph = graph_path(dir, stem, generation);
        let (len, hash) = match hash_file(&graph) {
            Err(PersistError::Io { .. }) if !graph.exists() => {
                return Err(PersistError::Corrupt("the manifest names a missing graph file".into()))
            }
            other => other?,
        };
        if len != graph_len || hash != graph_hash {
            return Err(PersistError::Corrupt("graph file hash differs".into()));
        }
        let path = path_str(&graph)?;
        let head = Index::metadata(path).map_err(|e| PersistError::Corrupt(e.to_string()))?;
        if head.dimensions != dim as u64
            || head.metric != MetricKind::L2sq
            || head.quantization != options(dim, params).quantization
            || head.multi
        {
            return Err(PersistError::Mismatch(
                "graph file of another dimension, metric or scalar type".into(),
            ));
        }
        if head.count_present != count as u64 {
            return Err(PersistError::Mismatch(format!(
                "graph file holds {} vectors, the manifest {count}",
                head.count_present
            )));
        }
        let engine = |e: IndexError| PersistError::Engine(e.to_string());
        let index = Index::new(&options(dim, params)).map_err(usearch_error).map_err(engine)?;
        index
            .reserve_capacity_and_threads(1024, CONTEXTS)
            .map_err(usearch_error)
            .map_err(engine)?;
        index.load(path).map_err(|e| PersistError::Engine(e.to_string()))?;
        if index.dimensions() != dim
            || index.connectivity() != params.connectivity
            || index.size() != count
        {
            return Err(PersistError::Mismatch(format!(
                "loaded graph: {} dimensions, M = {}, {} vectors",
                index.dimensions(),
                index.connectivity(),
                index.size()
            )));
        }
        if let Some(slot) = key_of.keys().find(|&&s| !index.contains(s)) {
            return Err(PersistError::Mismatch(format!("slot {slot} is not in the graph file")));
        }
        index.change_expansion_add(params.expansion_add);
        index.change_expansion_search(params.expansion_search);
        index
            .reserve_capacity_and_threads(count.max(1024), CONTEXTS)
            .map_err(usearch_error)
            .map_err(engine)?;
        Ok(HnswIndex {
            dim,
            params,
            index,
            contexts: Contexts::new(CONTEXTS),
            slot_of,
            key_of,
            next_slot,
            relinked: 0,
            quantizer,
        })
    }

    /// Makes the graph hold exactly `truth`'s keys and vectors: removes keys `truth` lacks,
    /// replaces vectors that differ (bit for bit; for an i8 graph, whose codes differ from the
    /// codes of `truth`'s vector under the saved map), inserts the missing keys (on `threads`
    /// threads). When more than `max_changes` changes are needed nothing is changed and `None`
    /// is returned: building afresh is then the better graph (removals leave usearch tombstones
    /// that searches still walk).
    ///
    /// # Errors
    /// A usearch failure while inserting; the graph must then not be served.
    pub fn reconcile(
        &mut self,
        truth: &FlatIndex<K>,
        threads: usize,
        max_changes: usize,
    ) -> Result<Option<Reconciled>, IndexError>
    where
        K: Send + Sync,
    {
        let mut stale = Vec::new();
        let mut replaced = HashSet::new();
        let mut buf = vec![0.0f32; self.dim];
        let mut codes = vec![0i8; self.dim];
        for (&key, &slot) in &self.slot_of {
            match truth.get(key) {
                None => stale.push(key),
                Some(v) => {
                    let same = match &self.quantizer {
                        None => {
                            matches!(self.index.get(slot, &mut buf), Ok(1))
                                && buf.iter().zip(v).all(|(a, b)| a.to_bits() == b.to_bits())
                        }
                        Some(z) => {
                            matches!(self.index.get(slot, &mut codes), Ok(1))
                                && z.encode(v) == codes
                        }
                    };
                    if !same {
                        replaced.insert(key);
                    }
                }
            }
        }
        let missing: Vec<(K, &[f32])> = truth
            .iter()
            .filter(|(k, _)| replaced.contains(k) || !self.slot_of.contains_key(k))
            .collect();
        let out = Reconciled {
            removed: stale.len(),
            inserted: missing.len() - replaced.len(),
            replaced: replaced.len(),
        };
        if out.changes() > max_changes {
            return Ok(None);
        }
        for key in stale {
            self.remove(key);
        }
        self.insert_many(&missing, threads)?;
        Ok(Some(out))
    }
}

/// The generation the current manifest of `stem` names, if it can be read.
fn read_generation(dir: &Path, stem: &str) -> Option<u64> {
    let b = std::fs::read(meta_path(dir, stem)).ok()?;
    let mut r = Reader { b: &b };
    r.take(8 + 4).ok()?;
    let tag_len = r.u32().ok()? as usize;
    r.take(tag_len + 12).ok()?;
    r.u64().ok()
}

/// Removes `STEM.*.usearch` files but the one of `keep` (best effort: a leftover file is only
/// disk space, removed by the next save).
fn remove_other_generations(dir: &Path, stem: &str, keep: u64) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    let keep = graph_path(dir, stem, keep);
    let prefix = format!("{stem}.");
    for e in entries.flatten() {
        let name = e.file_name();
        let Some(name) = name.to_str() else { continue };
        if name.starts_with(&prefix) && name.ends_with(".usearch") && e.path() != keep {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// Removes every file of the graph saved under `dir/STEM` (a collection that is deleted).
pub fn remove_saved(dir: &Path, stem: &str) {
    let _ = std::fs::remove_file(meta_path(dir, stem));
    remove_other_generations(dir, stem, u64::MAX);
}

/// A file-name stem for a graph identified by `tag`: 32 hex digits of its BLAKE3 hash (the tag
/// itself, checked on load, may hold any bytes).
pub fn stem_of(tag: &[u8]) -> String {
    blake3::hash(tag).to_hex()[..32].to_string()
}
