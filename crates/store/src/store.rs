//! The `Store`: opening, flushing, shapes, descriptors, blobs.

use std::collections::HashMap;
use std::ops::Bound;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicI64, Ordering};
use std::sync::{Arc, RwLock};

use sled::transaction::{ConflictableTransactionError, TransactionError};
use sled::Transactional;

use crate::blobs::Blobs;
use crate::codec::{self, tree};
use crate::error::StoreError;
use crate::ids::{ContentHash, JobId, ShapeId};
use crate::records::{
    invalid_collection_name, CollectionRecord, JobState, ShapeRecord, ShapeStatus, ShapeSummary,
    StoredDescriptor, DEFAULT_COLLECTION,
};
use crate::upgrade;

/// The durable store: a sled database in `DIR/db` and mesh blobs in `DIR/meshes`.
///
/// Cheap to clone (an `Arc` inside) and safe to share between threads. Every method blocks on
/// disk I/O: call it from a worker thread or `spawn_blocking`, never on an async executor
/// (except [`Store::flush_async`]).
#[derive(Clone, Debug)]
pub struct Store {
    pub(crate) inner: Arc<Inner>,
}

#[derive(Debug)]
pub(crate) struct Inner {
    pub(crate) dir: PathBuf,
    pub(crate) db: sled::Db,
    pub(crate) shapes: sled::Tree,
    pub(crate) by_hash: sled::Tree,
    pub(crate) by_label: sled::Tree,
    pub(crate) by_external: sled::Tree,
    pub(crate) collections: sled::Tree,
    pub(crate) by_collection: sled::Tree,
    pub(crate) descriptors: sled::Tree,
    pub(crate) fields: sled::Tree,
    pub(crate) jobs: sled::Tree,
    pub(crate) pending: sled::Tree,
    pub(crate) inflight: sled::Tree,
    pub(crate) replication: sled::Tree,
    /// Whether writers log their changes (`crate::replication`).
    pub(crate) change_log: AtomicBool,
    /// Bumped (and waiters woken) whenever a change-log entry is written.
    pub(crate) logged: crate::replication::LogSignal,
    pub(crate) blobs: Blobs,
    /// Number of entries in `pending`, kept in memory (sled's `Tree::len` is O(n)): counted once at
    /// open, then moved by the delta each committed transaction reports.
    pub(crate) pending_count: AtomicI64,
    /// Number of shapes, kept the same way once counted. `Store::open` does not count them (a
    /// pass over every record: seconds at a million shapes); the first [`Store::shape_count`]
    /// or [`Store::for_each_shape`] does, with writers held off, and sets `shapes_counted`.
    /// Before that the deltas accumulate here and are overwritten by the count.
    pub(crate) shape_count: AtomicI64,
    pub(crate) shapes_counted: AtomicBool,
    /// Serialises deleting a blob file against submitting a shape that needs it: `submit` holds
    /// it shared, `delete_shape` exclusively (and a snapshot shared while it copies blobs).
    pub(crate) blob_lock: RwLock<()>,
    /// Held shared by every write to the database, exclusively by [`Store::snapshot`] while it
    /// copies the trees. Always taken before `blob_lock`.
    pub(crate) write_gate: RwLock<()>,
    pub(crate) schema_version: u32,
}

pub(crate) type TxResult<T> = Result<T, ConflictableTransactionError<StoreError>>;

/// Mesh directories [`Store::delete_shapes`] removed files from, not synced yet.
#[derive(Debug, Default)]
#[must_use = "the removals are durable once the directories are synced"]
pub struct UnsyncedDirs(std::collections::BTreeSet<std::path::PathBuf>);

impl UnsyncedDirs {
    /// Syncs each directory once.
    ///
    /// # Errors
    /// An I/O error syncing one.
    pub fn sync(self) -> Result<(), StoreError> {
        Blobs::sync_dirs(&self.0)
    }
}

/// Shapes [`Store::delete_shapes`] removes per transaction.
const DELETE_CHUNK: usize = 256;

pub(crate) fn abort<T>(e: StoreError) -> TxResult<T> {
    Err(ConflictableTransactionError::Abort(e))
}

pub(crate) fn tx_err(e: TransactionError<StoreError>) -> StoreError {
    match e {
        TransactionError::Abort(e) => e,
        TransactionError::Storage(e) => StoreError::from(e),
    }
}

/// Milliseconds since the Unix epoch: the clock of every timestamp in the records
/// (`created_ms`, `updated_ms`, ...). A clock before 1970 reads 0.
pub fn now_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(0)
}

/// How long [`Store::open`] retries a held directory lock before it reports it.
pub const LOCK_PATIENCE: std::time::Duration = std::time::Duration::from_secs(2);

fn open_db(path: &Path) -> Result<sled::Db, StoreError> {
    let start = std::time::Instant::now();
    loop {
        match sled::Config::new().path(path).open().map_err(StoreError::from) {
            Err(e) if e.is_locked() && start.elapsed() < LOCK_PATIENCE => {
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
            r => return r,
        }
    }
}

impl Store {
    /// Opens (creating if needed) the store in `dir`: the sled database in `dir/db`, mesh blobs in
    /// `dir/meshes`. Runs the schema upgrade steps if the database is older than this binary;
    /// fails with [`StoreError::SchemaTooNew`] if it is newer, and with an error for which
    /// [`StoreError::is_locked`] is true if another process has it open.
    ///
    /// The directory lock is retried for [`LOCK_PATIENCE`]: sled's background threads of a
    /// store dropped a moment ago in this process can hold it a little longer than the `Store`
    /// (seen as a rare failure of an in-process reopen), and a process that has just exited
    /// needs its lock released.
    pub fn open(dir: &Path) -> Result<Store, StoreError> {
        std::fs::create_dir_all(dir).map_err(|e| StoreError::io("create directory", dir, e))?;
        let db = open_db(&dir.join("db"))?;
        let schema_version = upgrade::run(&db)?;
        let t = |name: &str| db.open_tree(name);
        let inner = Inner {
            dir: dir.to_path_buf(),
            shapes: t(tree::SHAPES)?,
            by_hash: t(tree::BY_HASH)?,
            by_label: t(tree::BY_LABEL)?,
            by_external: t(tree::BY_EXTERNAL)?,
            collections: t(tree::COLLECTIONS)?,
            by_collection: t(tree::BY_COLLECTION)?,
            descriptors: t(tree::DESCRIPTORS)?,
            fields: t(tree::FIELDS)?,
            jobs: t(tree::JOBS)?,
            pending: t(tree::PENDING)?,
            inflight: t(tree::INFLIGHT)?,
            replication: t(tree::REPLICATION)?,
            change_log: AtomicBool::new(false),
            logged: Default::default(),
            blobs: Blobs::open(dir.join("meshes"))?,
            pending_count: AtomicI64::new(0),
            shape_count: AtomicI64::new(0),
            shapes_counted: AtomicBool::new(false),
            blob_lock: RwLock::new(()),
            write_gate: RwLock::new(()),
            schema_version,
            db,
        };
        inner.pending_count.store(inner.pending.len() as i64, Ordering::Relaxed);
        let logged = inner.replication.contains_key(crate::replication::LOG_ENABLED)?;
        inner.change_log.store(logged, Ordering::SeqCst);
        Ok(Store { inner: Arc::new(inner) })
    }

    /// The write gate, shared: every write to the database holds it (see
    /// [`Store::snapshot`]).
    pub(crate) fn writing(&self) -> std::sync::RwLockReadGuard<'_, ()> {
        self.inner.write_gate.read().unwrap_or_else(|p| p.into_inner())
    }

    /// The data directory.
    pub fn dir(&self) -> &Path {
        &self.inner.dir
    }

    /// The schema version of the open database (always [`SCHEMA_VERSION`](crate::SCHEMA_VERSION)
    /// after a successful open).
    pub fn schema_version(&self) -> u32 {
        self.inner.schema_version
    }

    /// Blocks until everything written so far is on disk (fsync). Call it from a blocking thread.
    pub fn flush(&self) -> Result<(), StoreError> {
        self.inner.db.flush()?;
        Ok(())
    }

    /// Like [`Store::flush`], as a future (sled runs the fsync on its own thread pool; any
    /// runtime can await it). Await it before acknowledging a write.
    pub async fn flush_async(&self) -> Result<(), StoreError> {
        self.inner.db.flush_async().await?;
        Ok(())
    }

    /// Durably stores a mesh file under its content hash (temp file, fsync, rename, fsync the
    /// directory). Idempotent. Fails with [`StoreError::HashMismatch`] if `bytes` do not hash to
    /// `hash`. Call it before [`Store::submit`].
    pub fn put_mesh_blob(&self, hash: &ContentHash, bytes: &[u8]) -> Result<(), StoreError> {
        self.inner.blobs.put(hash, bytes)
    }

    /// Reads a mesh file back, checking its hash ([`StoreError::BlobCorrupt`] if it changed,
    /// [`StoreError::BlobMissing`] if absent).
    pub fn mesh_blob(&self, hash: &ContentHash) -> Result<Vec<u8>, StoreError> {
        self.inner.blobs.get(hash)
    }

    /// Whether the mesh blob exists.
    pub fn has_mesh_blob(&self, hash: &ContentHash) -> Result<bool, StoreError> {
        self.inner.blobs.exists(hash)
    }

    /// The shape with this id.
    pub fn shape(&self, id: ShapeId) -> Result<Option<ShapeRecord>, StoreError> {
        match self.inner.shapes.get(id.to_key())? {
            Some(v) => Ok(Some(codec::decode_shape(id, &v)?)),
            None => Ok(None),
        }
    }

    /// The shape of `collection` with this external id (the client's own id), if any.
    pub fn shape_by_external_id(
        &self,
        collection: &str,
        external_id: &str,
    ) -> Result<Option<ShapeId>, StoreError> {
        match self.inner.by_external.get(codec::external_key(collection, external_id))? {
            Some(v) => Ok(Some(codec::decode_shape_id(tree::BY_EXTERNAL, &v)?)),
            None => Ok(None),
        }
    }

    /// The shape of `collection` with this mesh hash, if any.
    pub fn shape_by_hash(
        &self,
        collection: &str,
        hash: &ContentHash,
    ) -> Result<Option<ShapeId>, StoreError> {
        match self.inner.by_hash.get(codec::hash_key(collection, hash))? {
            Some(v) => Ok(Some(codec::decode_shape_id(tree::BY_HASH, &v)?)),
            None => Ok(None),
        }
    }

    /// Creates a collection (any name but [`DEFAULT_COLLECTION`], which always exists). Fails
    /// with [`StoreError::CollectionExists`] when the name is taken, [`StoreError::Invalid`]
    /// for a bad name or descriptor id. Not flushed.
    pub fn create_collection(&self, c: &CollectionRecord) -> Result<(), StoreError> {
        let _writing = self.writing();
        if let Some(why) = invalid_collection_name(&c.name) {
            return Err(StoreError::Invalid(why));
        }
        if c.name == DEFAULT_COLLECTION {
            return Err(StoreError::CollectionExists(c.name.clone()));
        }
        if c.descriptor_id.is_empty() || c.descriptor_id.len() > codec::MAX_DESCRIPTOR_ID_BYTES {
            return Err(StoreError::Invalid("bad descriptor id".to_owned()));
        }
        let bytes = codec::encode_collection(c);
        let _noted = self.noting(crate::replication::Changed::Collection(c.name.clone()))?;
        let swapped = self.inner.collections.compare_and_swap(
            c.name.as_bytes(),
            None as Option<&[u8]>,
            Some(bytes),
        )?;
        swapped.map_err(|_| StoreError::CollectionExists(c.name.clone()))
    }

    /// Every collection but the default, in name order.
    pub fn collections(&self) -> Result<Vec<CollectionRecord>, StoreError> {
        let mut out = Vec::new();
        for kv in self.inner.collections.iter() {
            let (k, v) = kv?;
            out.push(codec::decode_collection(&k, &v)?);
        }
        Ok(out)
    }

    /// The collection with this name (`None` for the default, which has no record, and for
    /// an unknown name).
    pub fn collection(&self, name: &str) -> Result<Option<CollectionRecord>, StoreError> {
        match self.inner.collections.get(name.as_bytes())? {
            Some(v) => Ok(Some(codec::decode_collection(name.as_bytes(), &v)?)),
            None => Ok(None),
        }
    }

    /// Deletes a collection and every shape in it: [`Store::remove_collection`], then
    /// [`Store::delete_shapes`] of its shapes. Returns the number of shapes deleted, `None`
    /// for an unknown collection. Not flushed.
    pub fn delete_collection(&self, name: &str) -> Result<Option<usize>, StoreError> {
        let Some(ids) = self.remove_collection(name)? else { return Ok(None) };
        let mut dirs = UnsyncedDirs::default();
        let deleted = self.delete_shapes(&ids, &mut dirs)?;
        dirs.sync()?;
        Ok(Some(deleted))
    }

    /// The first step of deleting a collection: its record goes, in one write, so no upload
    /// can enter it from now on; returns the ids of its shapes, which the caller deletes
    /// ([`Store::delete_shapes`]), `None` for an unknown collection (neither a record nor
    /// shapes). A crash before its shapes are all gone leaves shapes of a collection that does
    /// not exist, which [`Store::orphaned_shapes`] finds (the engine deletes them at open).
    /// Not flushed.
    pub fn remove_collection(&self, name: &str) -> Result<Option<Vec<ShapeId>>, StoreError> {
        if name == DEFAULT_COLLECTION {
            return Err(StoreError::Invalid("the default collection cannot be deleted".to_owned()));
        }
        let existed = {
            let _writing = self.writing();
            let _noted = self.noting(crate::replication::Changed::Collection(name.to_owned()))?;
            self.inner.collections.remove(name.as_bytes())?.is_some()
        };
        let ids = self.collection_members(name)?;
        Ok((existed || !ids.is_empty()).then_some(ids))
    }

    /// [`Store::delete_shape`] for each of `ids`, [`DELETE_CHUNK`] to a transaction (a
    /// transaction per shape was most of a large collection's delete), the mesh files'
    /// directories left for the caller to sync once each with [`UnsyncedDirs::sync`] instead
    /// of once per file (that sync was most of the rest: 100K shapes took 44 s, now 23 s; a
    /// crash before it may leave files of deleted shapes on disk, unreferenced, as a crash
    /// before the sync did before). Returns how many existed. Not flushed.
    pub fn delete_shapes(
        &self,
        ids: &[ShapeId],
        dirs: &mut UnsyncedDirs,
    ) -> Result<usize, StoreError> {
        let mut deleted = 0;
        for chunk in ids.chunks(DELETE_CHUNK) {
            deleted += self.delete_chunk(chunk, Some(&mut dirs.0))?;
        }
        Ok(deleted)
    }

    /// The ids of the shapes of a collection other than the default (one prefix scan).
    fn collection_members(&self, name: &str) -> Result<Vec<ShapeId>, StoreError> {
        let prefix = codec::member_prefix(name);
        let mut out = Vec::new();
        for k in self.inner.by_collection.scan_prefix(&prefix).keys() {
            let k = k?;
            out.push(codec::decode_shape_id(tree::BY_COLLECTION, &k[prefix.len()..])?);
        }
        Ok(out)
    }

    /// Shapes whose collection has no record (what an interrupted
    /// [`Store::delete_collection`] leaves): one pass over `by_collection`'s keys.
    pub fn orphaned_shapes(&self) -> Result<Vec<ShapeId>, StoreError> {
        let mut out = Vec::new();
        for k in self.inner.by_collection.iter().keys() {
            let k = k?;
            let n = usize::from(k.first().copied().unwrap_or(0));
            let (Some(name), Some(id)) = (k.get(1..1 + n), k.get(1 + n..)) else {
                return Err(StoreError::corrupt(tree::BY_COLLECTION, "short key"));
            };
            if !self.inner.collections.contains_key(name)? {
                out.push(codec::decode_shape_id(tree::BY_COLLECTION, id)?);
            }
        }
        Ok(out)
    }

    /// Up to `limit` shapes in id order, starting after `after` (a cursor: pass the last id of
    /// the previous page): of one collection, or of every collection with `None`; only those
    /// with this label if `label` is given. A label uses the `by_label` index and a collection
    /// other than the default `by_collection`, so those read O(limit) records (plus the label's
    /// shapes in other collections); the default collection's unlabelled listing skips the
    /// shapes of other collections on its way through `shapes`.
    pub fn list_shapes(
        &self,
        collection: Option<&str>,
        after: Option<ShapeId>,
        limit: usize,
        label: Option<&str>,
    ) -> Result<Vec<ShapeRecord>, StoreError> {
        let mut out = Vec::new();
        if limit == 0 {
            return Ok(out);
        }
        let wanted = |s: &ShapeRecord| collection.is_none_or(|c| s.collection == c);
        match (label, collection) {
            (None, Some(collection)) if collection != DEFAULT_COLLECTION => {
                if invalid_collection_name(collection).is_some() {
                    return Ok(out);
                }
                let prefix = codec::member_prefix(collection);
                let after = after.map(|a| codec::member_key(collection, a));
                let index = &self.inner.by_collection;
                out =
                    self.page_of_index(index, tree::BY_COLLECTION, &prefix, after, limit, &|_| {
                        true
                    })?;
            }
            (None, _) => {
                let start = match after {
                    Some(a) => Bound::Excluded(a.to_key().to_vec()),
                    None => Bound::Unbounded,
                };
                for kv in self.inner.shapes.range::<Vec<u8>, _>((start, Bound::Unbounded)) {
                    let (k, v) = kv?;
                    let id = codec::decode_shape_id(tree::SHAPES, &k)?;
                    let s = codec::decode_shape(id, &v)?;
                    if !wanted(&s) {
                        continue;
                    }
                    out.push(s);
                    if out.len() >= limit {
                        break;
                    }
                }
            }
            (Some(label), _) => {
                if label.len() > codec::MAX_NAME_BYTES {
                    return Ok(out);
                }
                let prefix = codec::label_prefix(label);
                let after = after.map(|a| codec::label_key(label, a));
                out = self.page_of_index(
                    &self.inner.by_label,
                    tree::BY_LABEL,
                    &prefix,
                    after,
                    limit,
                    &wanted,
                )?;
            }
        }
        Ok(out)
    }

    /// Up to `limit` records of the shapes an index tree names under `prefix` (keys `prefix ++
    /// shape id`), in key order after the key `after`, those `wanted` accepts.
    fn page_of_index(
        &self,
        index: &sled::Tree,
        name: &'static str,
        prefix: &[u8],
        after: Option<Vec<u8>>,
        limit: usize,
        wanted: &dyn Fn(&ShapeRecord) -> bool,
    ) -> Result<Vec<ShapeRecord>, StoreError> {
        let mut out = Vec::new();
        let start = match after {
            Some(a) => Bound::Excluded(a),
            None => Bound::Included(prefix.to_vec()),
        };
        for kv in index.range::<Vec<u8>, _>((start, Bound::Unbounded)) {
            let (k, _) = kv?;
            let Some(rest) = k.strip_prefix(prefix) else { break };
            let id = codec::decode_shape_id(name, rest)?;
            if let Some(s) = self.shape(id)?.filter(|s| wanted(s)) {
                out.push(s);
                if out.len() >= limit {
                    break;
                }
            }
        }
        Ok(out)
    }

    /// Number of shapes: O(1), a counter kept beside the tree, except the first call after
    /// [`Store::open`] if no [`Store::for_each_shape`] ran before it, which counts the records
    /// (O(n), writers held off meanwhile). Must not be called while holding the write gate.
    pub fn shape_count(&self) -> Result<usize, StoreError> {
        let i = &*self.inner;
        if !i.shapes_counted.load(Ordering::Acquire) {
            let _exclusive = i.write_gate.write().unwrap_or_else(|p| p.into_inner());
            if !i.shapes_counted.load(Ordering::Acquire) {
                let mut n = 0i64;
                for k in i.shapes.iter().keys() {
                    k?;
                    n += 1;
                }
                i.shape_count.store(n, Ordering::Relaxed);
                i.shapes_counted.store(true, Ordering::Release);
            }
        }
        Ok(i.shape_count.load(Ordering::Relaxed).max(0) as usize)
    }

    /// Calls `f` with the [`ShapeSummary`] (name, label, collection, metadata) of every
    /// shape, in id order, in one pass over the `shapes` tree, and returns how many there
    /// were: what the engine's in-memory names, labels and metadata are loaded from at
    /// start-up (the other fields are not decoded). Writers are held off for the pass (it is
    /// meant for start-up, before anything writes), so the records are one consistent state
    /// and the pass also sets the count [`Store::shape_count`] keeps. `f` must not write to
    /// the store.
    pub fn for_each_shape(&self, mut f: impl FnMut(ShapeSummary<'_>)) -> Result<usize, StoreError> {
        let i = &*self.inner;
        let _exclusive = i.write_gate.write().unwrap_or_else(|p| p.into_inner());
        let mut n = 0usize;
        for kv in i.shapes.iter() {
            let (k, v) = kv?;
            f(codec::decode_shape_summary(codec::decode_shape_id(tree::SHAPES, &k)?, &v)?);
            n += 1;
        }
        i.shape_count.store(n as i64, Ordering::Relaxed);
        i.shapes_counted.store(true, Ordering::Release);
        Ok(n)
    }

    /// Deletes a shape: its record, hash and label entries, all its descriptors and fields, its
    /// queued job (marked failed, "shape deleted"; a worker holding it will find it dropped), and
    /// its mesh blob unless a shape of another collection has the same geometry. Returns
    /// whether it existed. Not flushed: flush before acknowledging.
    pub fn delete_shape(&self, id: ShapeId) -> Result<bool, StoreError> {
        Ok(self.delete_chunk(&[id], None)? == 1)
    }

    /// [`Store::delete_shape`] for each of `ids`, in one transaction; the blobs' directories
    /// are left for the caller to sync when `dirs` collects them ([`Blobs::remove`]). Returns
    /// how many existed.
    fn delete_chunk(
        &self,
        ids: &[ShapeId],
        mut dirs: Option<&mut std::collections::BTreeSet<std::path::PathBuf>>,
    ) -> Result<usize, StoreError> {
        let i = &*self.inner;
        let _writing = self.writing();
        let _guard = i.blob_lock.write().unwrap_or_else(|p| p.into_inner());
        let _noted = ids.iter().map(|&id| self.noting_shape(id)).collect::<Result<Vec<_>, _>>()?;
        let keys: Vec<_> = ids.iter().map(|id| id.to_key()).collect();
        let desc_keys: Vec<Vec<sled::IVec>> = keys
            .iter()
            .map(|key| i.descriptors.scan_prefix(key).keys().collect::<Result<_, _>>())
            .collect::<Result<_, _>>()?;
        let now = now_ms();
        let res = (
            &i.shapes,
            &i.by_hash,
            &i.by_label,
            &i.descriptors,
            &i.fields,
            &i.jobs,
            &i.pending,
            &i.inflight,
            &i.by_external,
            &i.by_collection,
        )
            .transaction(
                |(
                    shapes,
                    by_hash,
                    by_label,
                    descs,
                    fields,
                    jobs,
                    pending,
                    inflight,
                    by_ext,
                    members,
                )| {
                    let mut gone = Vec::with_capacity(ids.len());
                    for ((&id, key), desc_keys) in ids.iter().zip(&keys).zip(&desc_keys) {
                        let Some(v) = shapes.remove(key)? else { continue };
                        let rec = match codec::decode_shape(id, &v) {
                            Ok(r) => r,
                            Err(e) => return abort(e),
                        };
                        let hk = codec::hash_key(&rec.collection, &rec.mesh_hash);
                        if by_hash.get(hk.as_slice())?.as_deref() == Some(&key[..]) {
                            by_hash.remove(hk)?;
                        }
                        if let Some(l) = &rec.label {
                            by_label.remove(codec::label_key(l, id))?;
                        }
                        if let Some(x) = &rec.external_id {
                            let xk = codec::external_key(&rec.collection, x);
                            if by_ext.get(xk.as_slice())?.as_deref() == Some(&key[..]) {
                                by_ext.remove(xk)?;
                            }
                        }
                        if rec.collection != DEFAULT_COLLECTION {
                            members.remove(codec::member_key(&rec.collection, id))?;
                        }
                        for k in desc_keys {
                            descs.remove(k)?;
                            fields.remove(k)?;
                        }
                        let mut pending_delta = 0i64;
                        if let Some(job) = rec.job_id {
                            let jk = job.to_key();
                            if pending.remove(&jk)?.is_some() {
                                pending_delta -= 1;
                            }
                            inflight.remove(&jk)?;
                            crate::jobs::fail_if_pending(jobs, job, "shape deleted", now)?;
                        }
                        gone.push((*key, rec.mesh_hash, pending_delta));
                    }
                    Ok(gone)
                },
            )
            .map_err(tx_err)?;
        for (key, hash, pending_delta) in &res {
            i.shape_count.fetch_sub(1, Ordering::Relaxed);
            i.pending_count.fetch_add(*pending_delta, Ordering::Relaxed);
            // A completion that committed between the scan and the transaction may have added
            // a descriptor; none can be added now that the record is gone (completion reads it).
            for k in i.descriptors.scan_prefix(key).keys() {
                let k = k?;
                i.descriptors.remove(&k)?;
                i.fields.remove(&k)?;
            }
            // The same geometry can be a shape in several collections, each with its own
            // `by_hash` key (the hash, then the collection): the file goes with the last of them.
            if i.by_hash.scan_prefix(hash.as_bytes()).next().is_none() {
                i.blobs.remove(hash, dirs.as_deref_mut())?;
            }
        }
        Ok(res.len())
    }

    /// The descriptor of `id` under `descriptor_id`, with its per-vertex field if one was stored.
    pub fn descriptor(
        &self,
        id: ShapeId,
        descriptor_id: &str,
    ) -> Result<Option<StoredDescriptor>, StoreError> {
        let key = codec::descriptor_key(id, descriptor_id);
        let Some(v) = self.inner.descriptors.get(&key)? else { return Ok(None) };
        let (values, compute_ms) = codec::decode_descriptor(&v)?;
        let field = match self.inner.fields.get(&key)? {
            Some(f) => Some(codec::decode_field(&f)?),
            None => None,
        };
        Ok(Some(StoredDescriptor { values, field, compute_ms }))
    }

    /// Only the per-vertex field of `id` under `descriptor_id`.
    pub fn field(&self, id: ShapeId, descriptor_id: &str) -> Result<Option<Vec<f32>>, StoreError> {
        let key = codec::descriptor_key(id, descriptor_id);
        match self.inner.fields.get(&key)? {
            Some(f) => Ok(Some(codec::decode_field(&f)?)),
            None => Ok(None),
        }
    }

    /// The descriptor ids stored for a shape (several after a reindex), in byte order.
    pub fn descriptor_ids(&self, id: ShapeId) -> Result<Vec<String>, StoreError> {
        let mut out = Vec::new();
        for k in self.inner.descriptors.scan_prefix(id.to_key()).keys() {
            let k = k?;
            let s = std::str::from_utf8(k.get(16..).unwrap_or_default())
                .map_err(|_| StoreError::corrupt(tree::DESCRIPTORS, "descriptor id not UTF-8"))?;
            out.push(s.to_owned());
        }
        Ok(out)
    }

    /// Every descriptor id under which at least one descriptor is stored (one pass over the
    /// keys of the `descriptors` tree, no values read).
    pub fn stored_descriptor_ids(&self) -> Result<std::collections::BTreeSet<String>, StoreError> {
        self.scan_descriptors(|_| false, |_, _, _| {})
    }

    /// One pass over every stored descriptor (every descriptor id): calls `f` with the
    /// descriptor id, the shape and the values of each whose descriptor id `wanted` accepts
    /// (the values of the others are not decoded), and returns every descriptor id seen
    /// (what [`Store::stored_descriptor_ids`] returns). What the engine loads its indexes
    /// from at start-up: one pass instead of one per descriptor id plus one for the ids.
    pub fn scan_descriptors(
        &self,
        mut wanted: impl FnMut(&str) -> bool,
        mut f: impl FnMut(&str, ShapeId, &[f32]),
    ) -> Result<std::collections::BTreeSet<String>, StoreError> {
        let mut ids = std::collections::BTreeSet::new();
        // The last id seen and whether it is wanted: the keys are in shape order, so ids
        // alternate, but most stores hold one.
        let mut last: Option<(String, bool)> = None;
        let mut values = Vec::new();
        for kv in self.inner.descriptors.iter() {
            let (k, v) = kv?;
            let (shape, did) = k
                .split_at_checked(16)
                .ok_or_else(|| StoreError::corrupt(tree::DESCRIPTORS, "short key"))?;
            let shape = codec::decode_shape_id(tree::DESCRIPTORS, shape)?;
            let did = std::str::from_utf8(did)
                .map_err(|_| StoreError::corrupt(tree::DESCRIPTORS, "descriptor id not UTF-8"))?;
            let keep = match &last {
                Some((l, keep)) if l == did => *keep,
                _ => {
                    if !ids.contains(did) {
                        ids.insert(did.to_owned());
                    }
                    let keep = wanted(did);
                    last = Some((did.to_owned(), keep));
                    keep
                }
            };
            if keep {
                codec::decode_descriptor_into(&v, &mut values)?;
                f(did, shape, &values);
            }
        }
        Ok(ids)
    }

    /// Every stored descriptor under `descriptor_id`, in shape id order, without fields. One
    /// pass over the `descriptors` tree (every descriptor id), so its cost is the total number
    /// of stored descriptors; the engine's start-up reads all the ids it needs in one
    /// [`Store::scan_descriptors`] instead.
    pub fn descriptors(&self, descriptor_id: &str) -> Result<Vec<(ShapeId, Vec<f32>)>, StoreError> {
        let mut out = Vec::new();
        self.for_each_descriptor(descriptor_id, |id, v| out.push((id, v.to_vec())))?;
        Ok(out)
    }

    /// Like [`Store::descriptors`], calling `f` for each instead of collecting.
    pub fn for_each_descriptor(
        &self,
        descriptor_id: &str,
        mut f: impl FnMut(ShapeId, &[f32]),
    ) -> Result<(), StoreError> {
        self.scan_descriptors(|d| d == descriptor_id, |_, id, values| f(id, values))?;
        Ok(())
    }

    /// Checks the store's invariants with a full scan (tests and operators; O(everything)).
    /// Returns one line per violation; empty means consistent:
    /// - a `Queued` shape has exactly one job in `pending` or `inflight`, its `job_id`, in state
    ///   `Pending` and for its `descriptor_id`;
    /// - a `Ready` shape has a descriptor under its `descriptor_id`;
    /// - every pending or in-flight job is `Pending` and belongs to an existing `Queued` shape;
    /// - `by_hash`, `by_label`, `by_external`, `by_collection` and the shape records agree;
    ///   every shape's collection exists; every shape's mesh blob exists;
    /// - every descriptor belongs to an existing shape; the in-memory counters match the trees.
    pub fn check_consistency(&self) -> Result<Vec<String>, StoreError> {
        let i = &*self.inner;
        let mut bad = Vec::new();
        let follower = self.is_follower()?;
        let mut queued_jobs = HashMap::new();
        for kv in i.pending.iter().chain(i.inflight.iter()) {
            let (k, v) = kv?;
            let job = codec::decode_job_id(tree::PENDING, &k)?;
            let shape = codec::decode_shape_id(tree::PENDING, &v)?;
            if queued_jobs.insert(job, shape).is_some() {
                bad.push(format!("job {job} is both pending and in flight"));
            }
            match i.jobs.get(job.to_key())? {
                None => bad.push(format!("queued job {job} has no record")),
                Some(jv) => {
                    let j = codec::decode_job(job, &jv)?;
                    if j.state != JobState::Pending {
                        bad.push(format!("queued job {job} is {:?}", j.state));
                    }
                    if j.shape_id != shape {
                        bad.push(format!("queued job {job}: shape mismatch"));
                    }
                }
            }
        }
        let mut jobs_of: HashMap<ShapeId, Vec<JobId>> = HashMap::new();
        for (job, shape) in &queued_jobs {
            jobs_of.entry(*shape).or_default().push(*job);
        }
        let mut n_shapes = 0i64;
        for kv in i.shapes.iter() {
            let (k, v) = kv?;
            n_shapes += 1;
            let id = codec::decode_shape_id(tree::SHAPES, &k)?;
            let s = codec::decode_shape(id, &v)?;
            let mine: &[JobId] = jobs_of.get(&id).map_or(&[], Vec::as_slice);
            match &s.status {
                // A replica's queued shapes have their jobs on the primary.
                ShapeStatus::Queued if follower => {}
                ShapeStatus::Queued => {
                    if mine.len() != 1 || Some(mine[0]) != s.job_id {
                        bad.push(format!(
                            "queued shape {id} has queued jobs {mine:?}, job_id {:?}",
                            s.job_id
                        ));
                    } else if let Some(jv) = i.jobs.get(mine[0].to_key())? {
                        let j = codec::decode_job(mine[0], &jv)?;
                        if j.descriptor_id != s.descriptor_id {
                            bad.push(format!("queued shape {id}: job for another descriptor id"));
                        }
                    }
                }
                ShapeStatus::Ready | ShapeStatus::Failed { .. } => {
                    if !mine.is_empty() {
                        bad.push(format!("{:?} shape {id} has queued jobs {mine:?}", s.status));
                    }
                }
            }
            if s.status == ShapeStatus::Ready && self.descriptor(id, &s.descriptor_id)?.is_none() {
                bad.push(format!("ready shape {id} has no descriptor {:?}", s.descriptor_id));
            }
            if self.shape_by_hash(&s.collection, &s.mesh_hash)? != Some(id) {
                bad.push(format!("shape {id}: by_hash entry missing or wrong"));
            }
            if let Some(l) = &s.label {
                if !i.by_label.contains_key(codec::label_key(l, id))? {
                    bad.push(format!("shape {id}: by_label entry missing"));
                }
            }
            if let Some(x) = &s.external_id {
                if self.shape_by_external_id(&s.collection, x)? != Some(id) {
                    bad.push(format!("shape {id}: by_external entry missing or wrong"));
                }
            }
            if s.collection != DEFAULT_COLLECTION {
                if !i.collections.contains_key(s.collection.as_bytes())? {
                    bad.push(format!("shape {id}: collection {:?} does not exist", s.collection));
                }
                if !i.by_collection.contains_key(codec::member_key(&s.collection, id))? {
                    bad.push(format!("shape {id}: by_collection entry missing"));
                }
            }
            if !i.blobs.exists(&s.mesh_hash)? {
                bad.push(format!("shape {id}: mesh blob {} missing", s.mesh_hash));
            }
        }
        for (job, shape) in &queued_jobs {
            if !i.shapes.contains_key(shape.to_key())? {
                bad.push(format!("queued job {job} for missing shape {shape}"));
            }
        }
        for kv in i.by_hash.iter() {
            let (_, v) = kv?;
            let id = codec::decode_shape_id(tree::BY_HASH, &v)?;
            if !i.shapes.contains_key(id.to_key())? {
                bad.push(format!("by_hash names missing shape {id}"));
            }
        }
        for kv in i.by_external.iter() {
            let (x, v) = kv?;
            let id = codec::decode_shape_id(tree::BY_EXTERNAL, &v)?;
            let has = self
                .shape(id)?
                .and_then(|s| s.external_id.map(|e| codec::external_key(&s.collection, &e)));
            if has.as_deref() != Some(&x[..]) {
                bad.push(format!("by_external names shape {id}, which does not have that id"));
            }
        }
        for k in i.by_collection.iter().keys() {
            let k = k?;
            let id = codec::decode_shape_id(tree::BY_COLLECTION, &k[k.len().saturating_sub(16)..])?;
            if !i.shapes.contains_key(id.to_key())? {
                bad.push(format!("by_collection names missing shape {id}"));
            }
        }
        for k in i.by_label.iter().keys() {
            let k = k?;
            let id = codec::decode_shape_id(tree::BY_LABEL, &k[k.len().saturating_sub(16)..])?;
            if !i.shapes.contains_key(id.to_key())? {
                bad.push(format!("by_label names missing shape {id}"));
            }
        }
        for k in i.descriptors.iter().keys() {
            let k = k?;
            let id = codec::decode_shape_id(tree::DESCRIPTORS, &k[..16.min(k.len())])?;
            if !i.shapes.contains_key(id.to_key())? {
                bad.push(format!("descriptor of missing shape {id}"));
            }
        }
        let counted = self.shape_count()? as i64;
        if n_shapes != counted {
            bad.push(format!(
                "shape counter {} but {n_shapes} shapes",
                i.shape_count.load(Ordering::Relaxed)
            ));
        }
        let np = i.pending.len() as i64;
        if np != i.pending_count.load(Ordering::Relaxed) {
            bad.push(format!(
                "pending counter {} but {np} pending",
                i.pending_count.load(Ordering::Relaxed)
            ));
        }
        Ok(bad)
    }
}
