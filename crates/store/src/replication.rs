//! What read replicas need from the store: a durable **change log** on the primary (which shapes
//! and collections changed since they were last published) and, on a replica, **state
//! imports** that write a shape or a collection exactly as the primary has it, with the
//! replica's position in the primary's feed.
//!
//! The log is state-based: an entry names an entity ([`Changed`]), never a delta. Whoever
//! drains it reads the entity's *current* state ([`Store::export_shape`]) and publishes that,
//! so publishing twice, out of order across entities, or after a crash is harmless, and the
//! feed can keep only the latest message per entity.
//!
//! Durability: an entry is written before the transaction that changes its entity and again
//! after it (one sled insert each, not flushed by themselves). sled recovers a prefix of its
//! log, so whenever the change is durable its first entry is too; the second one is there for
//! a publisher that took the first while the transaction was running (it would have read the
//! old state and forgotten the entry). An entry whose change was lost in a crash only makes
//! the entity be published once more as it is. The log is off until [`Store::enable_change_log`] (the
//! primary of a NATS deployment calls it); once on it stays on for the data directory, so
//! a later start without NATS cannot make a replica miss changes. Everything lives in the
//! `replication` tree, which snapshots do not copy: a restored store starts without a log and
//! publishes everything once when its log is enabled.

use std::sync::atomic::Ordering;

use crate::codec::{self, tree};
use crate::error::StoreError;
use crate::ids::ShapeId;
use crate::records::{CollectionRecord, ShapeRecord, StoredDescriptor};
use crate::store::{abort, tx_err, Store};
use sled::Transactional;

/// Key of the flag that the change log is on (value empty).
pub(crate) const LOG_ENABLED: &[u8] = b"meta/log_enabled";
/// Key of a replica's position in the primary's feed (value u64 BE).
const FEED_POSITION: &[u8] = b"meta/feed_position";
/// Key of the flag that this store is a replica (value: the primary's default descriptor id).
const FOLLOWER: &[u8] = b"meta/follower";
/// Prefix of the log entries: `L ++ u64 BE sequence` -> entity key.
const LOG: &[u8] = b"L";

/// A descriptor's key, value and field as the store writes them.
type EncodedDescriptor = (Vec<u8>, Vec<u8>, Option<Vec<u8>>);

/// Magic and version of [`Store::export_shape`]'s bytes.
const SHAPE_STATE_V1: &[u8; 5] = b"TDSS\x01";
/// Magic and version of [`encode_collection_state`]'s bytes.
const COLLECTION_STATE_V1: &[u8; 5] = b"TDSC\x01";

/// An entity whose state changed: what a change-log entry names.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Changed {
    /// A shape: its record, descriptors or fields (or it was deleted).
    Shape(ShapeId),
    /// A collection other than the default (created or deleted).
    Collection(String),
}

impl Changed {
    fn key(&self) -> Vec<u8> {
        match self {
            Changed::Shape(id) => [b"S".as_slice(), &id.to_key()].concat(),
            Changed::Collection(name) => [b"C".as_slice(), name.as_bytes()].concat(),
        }
    }

    fn from_key(k: &[u8]) -> Result<Changed, StoreError> {
        const T: &str = tree::REPLICATION;
        match k.split_first() {
            Some((b'S', id)) => Ok(Changed::Shape(codec::decode_shape_id(T, id)?)),
            Some((b'C', name)) => Ok(Changed::Collection(
                std::str::from_utf8(name)
                    .map_err(|_| StoreError::corrupt(T, "collection name not UTF-8"))?
                    .to_owned(),
            )),
            _ => Err(StoreError::corrupt(T, "unknown change entry")),
        }
    }
}

/// The second change-log entry of a change, written when dropped ([`Store::noting`]).
pub(crate) struct Noted<'a> {
    store: &'a Store,
    what: Option<Changed>,
}

/// The change log's doorbell: a count of entries written and a condition variable.
#[derive(Debug, Default)]
pub(crate) struct LogSignal {
    count: std::sync::Mutex<u64>,
    changed: std::sync::Condvar,
}

impl LogSignal {
    fn bump(&self) {
        *self.count.lock().unwrap_or_else(|e| e.into_inner()) += 1;
        self.changed.notify_all();
    }
}

impl Drop for Noted<'_> {
    fn drop(&mut self) {
        if let Some(w) = self.what.take() {
            let _ = self.store.note(&w);
        }
    }
}

/// A shape as a replica receives it: the record and every descriptor stored for it (with its
/// field), in the store's own encodings.
#[derive(Debug, Clone, PartialEq)]
pub struct ShapeState {
    /// The record (status, collection, names, metadata, ...).
    pub record: ShapeRecord,
    /// `(descriptor id, descriptor)` for every descriptor stored for the shape.
    pub descriptors: Vec<(String, StoredDescriptor)>,
}

impl ShapeState {
    /// `TDSS 1 ++ id (16) ++ u32 len ++ record ++ u16 n ++ n x (u16 len ++ descriptor id ++
    /// u32 len ++ descriptor ++ u32 len or u32::MAX ++ field)`, all lengths LE.
    pub fn encode(&self) -> Vec<u8> {
        let rec = codec::encode_shape(&self.record);
        let mut out = Vec::with_capacity(64 + rec.len() + 600 * self.descriptors.len());
        out.extend_from_slice(SHAPE_STATE_V1);
        out.extend_from_slice(&self.record.id.to_key());
        push_bytes(&mut out, &rec);
        out.extend_from_slice(&(self.descriptors.len() as u16).to_le_bytes());
        for (id, d) in &self.descriptors {
            out.extend_from_slice(&(id.len() as u16).to_le_bytes());
            out.extend_from_slice(id.as_bytes());
            push_bytes(&mut out, &codec::encode_descriptor(&d.values, d.compute_ms));
            match &d.field {
                Some(f) => push_bytes(&mut out, &codec::encode_field(f)),
                None => out.extend_from_slice(&u32::MAX.to_le_bytes()),
            }
        }
        out
    }

    /// Reads [`ShapeState::encode`]'s bytes (every record decoded and checked as the store
    /// checks its own).
    ///
    /// # Errors
    /// [`StoreError::Invalid`] for bytes that are not a shape state of this version.
    pub fn decode(b: &[u8]) -> Result<ShapeState, StoreError> {
        let bad = |what: &str| StoreError::Invalid(format!("shape state: {what}"));
        let mut r = Reader(b.strip_prefix(SHAPE_STATE_V1).ok_or_else(|| bad("unknown format"))?);
        let id = ShapeId::from_key(r.take(16).ok_or_else(|| bad("truncated"))?)
            .ok_or_else(|| bad("bad shape id"))?;
        let rec = r.bytes().ok_or_else(|| bad("truncated record"))?;
        let record = codec::decode_shape(id, rec).map_err(|e| bad(&e.to_string()))?;
        crate::jobs::validate(&record)?;
        let n = r.u16().ok_or_else(|| bad("truncated"))?;
        let mut descriptors = Vec::with_capacity(usize::from(n));
        for _ in 0..n {
            let len = usize::from(r.u16().ok_or_else(|| bad("truncated"))?);
            let did = std::str::from_utf8(r.take(len).ok_or_else(|| bad("truncated"))?)
                .map_err(|_| bad("descriptor id not UTF-8"))?
                .to_owned();
            if did.is_empty() || did.len() > codec::MAX_DESCRIPTOR_ID_BYTES {
                return Err(bad("bad descriptor id"));
            }
            let d = r.bytes().ok_or_else(|| bad("truncated descriptor"))?;
            let (values, compute_ms) =
                codec::decode_descriptor(d).map_err(|e| bad(&e.to_string()))?;
            let field = match r.opt_bytes().ok_or_else(|| bad("truncated field"))? {
                Some(f) => Some(codec::decode_field(f).map_err(|e| bad(&e.to_string()))?),
                None => None,
            };
            descriptors.push((did, StoredDescriptor { values, field, compute_ms }));
        }
        if !r.0.is_empty() {
            return Err(bad("trailing bytes"));
        }
        Ok(ShapeState { record, descriptors })
    }
}

/// A collection's record as a replica receives it: `TDSC 1 ++ u8 len ++ name ++ record`.
pub fn encode_collection_state(c: &CollectionRecord) -> Vec<u8> {
    let rec = codec::encode_collection(c);
    let mut out = Vec::with_capacity(6 + c.name.len() + rec.len());
    out.extend_from_slice(COLLECTION_STATE_V1);
    // Names are at most MAX_COLLECTION_NAME_BYTES (64).
    out.push(c.name.len() as u8);
    out.extend_from_slice(c.name.as_bytes());
    out.extend_from_slice(&rec);
    out
}

/// Reads [`encode_collection_state`]'s bytes.
///
/// # Errors
/// [`StoreError::Invalid`] for anything else.
pub fn decode_collection_state(b: &[u8]) -> Result<CollectionRecord, StoreError> {
    let bad = |what: &str| StoreError::Invalid(format!("collection state: {what}"));
    let rest = b.strip_prefix(COLLECTION_STATE_V1).ok_or_else(|| bad("unknown format"))?;
    let (&n, rest) = rest.split_first().ok_or_else(|| bad("truncated"))?;
    let (name, rec) = rest.split_at_checked(usize::from(n)).ok_or_else(|| bad("truncated"))?;
    let c = codec::decode_collection(name, rec).map_err(|e| bad(&e.to_string()))?;
    if let Some(why) = crate::records::invalid_collection_name(&c.name) {
        return Err(bad(&why));
    }
    Ok(c)
}

fn push_bytes(out: &mut Vec<u8>, b: &[u8]) {
    // Records, descriptors and fields are far below 4 GiB (the mesh limits bound a field).
    out.extend_from_slice(&(b.len() as u32).to_le_bytes());
    out.extend_from_slice(b);
}

struct Reader<'a>(&'a [u8]);

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let (a, b) = self.0.split_at_checked(n)?;
        self.0 = b;
        Some(a)
    }
    fn u16(&mut self) -> Option<u16> {
        self.take(2).map(|b| u16::from_le_bytes([b[0], b[1]]))
    }
    fn u32(&mut self) -> Option<u32> {
        self.take(4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn bytes(&mut self) -> Option<&'a [u8]> {
        let n = self.u32()?;
        self.take(usize::try_from(n).ok()?)
    }
    fn opt_bytes(&mut self) -> Option<Option<&'a [u8]>> {
        let n = self.u32()?;
        if n == u32::MAX {
            return Some(None);
        }
        self.take(usize::try_from(n).ok()?).map(Some)
    }
}

impl Store {
    /// Turns the change log on (for good, in this data directory). The first time, every
    /// collection and every shape is logged, so a feed started late publishes everything
    /// once. Returns the number of entries that first pass logged (0 when it was on already).
    /// Flushed.
    ///
    /// # Errors
    /// A database error.
    pub fn enable_change_log(&self) -> Result<usize, StoreError> {
        let i = &*self.inner;
        if i.replication.contains_key(LOG_ENABLED)? {
            i.change_log.store(true, Ordering::SeqCst);
            return Ok(0);
        }
        // On before the pass: a change made during it is logged by its writer as well.
        i.change_log.store(true, Ordering::SeqCst);
        let mut n = 0;
        for c in self.collections()? {
            self.note(&Changed::Collection(c.name))?;
            n += 1;
        }
        for k in i.shapes.iter().keys() {
            self.note(&Changed::Shape(codec::decode_shape_id(tree::SHAPES, &k?)?))?;
            n += 1;
        }
        i.replication.insert(LOG_ENABLED, &[])?;
        self.flush()?;
        Ok(n)
    }

    /// Whether the change log is on.
    pub fn change_log_enabled(&self) -> bool {
        self.inner.change_log.load(Ordering::SeqCst)
    }

    /// Logs that `what` changed, when the log is on (call it before the change's transaction).
    pub(crate) fn note(&self, what: &Changed) -> Result<(), StoreError> {
        let i = &*self.inner;
        if !i.change_log.load(Ordering::Relaxed) {
            return Ok(());
        }
        let seq = i.db.generate_id()?;
        i.replication.insert([LOG, &seq.to_be_bytes()[..]].concat(), what.key())?;
        i.logged.bump();
        Ok(())
    }

    /// A counter of the change-log entries written by this process: read it before draining
    /// the log, then [`Store::wait_for_logged_change`] after that value.
    pub fn log_generation(&self) -> u64 {
        *self.inner.logged.count.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Waits until an entry is logged after `generation` (as [`Store::log_generation`] read
    /// it), or `timeout`: how the feed publisher wakes for a change at once instead of
    /// polling. Returns at once if one was logged since.
    pub fn wait_for_logged_change(&self, generation: u64, timeout: std::time::Duration) {
        let s = &self.inner.logged;
        let g = s.count.lock().unwrap_or_else(|e| e.into_inner());
        let _ = s.changed.wait_timeout_while(g, timeout, |now| *now == generation);
    }

    /// Logs `what` now and again when the returned guard is dropped (after the change's
    /// transaction): the first entry makes a durable change always have one, the second makes
    /// sure the publisher, which reads entries before it reads states, never forgets an entry
    /// whose change it did not see (it may have taken the first one while the transaction was
    /// still running). A failure of the second write is not reported (the guard runs in
    /// `drop`); the first entry, or the next change, then publishes the state.
    pub(crate) fn noting(&self, what: Changed) -> Result<Noted<'_>, StoreError> {
        if !self.change_log_enabled() {
            return Ok(Noted { store: self, what: None });
        }
        self.note(&what)?;
        Ok(Noted { store: self, what: Some(what) })
    }

    /// [`Store::noting`] for a shape.
    pub(crate) fn noting_shape(&self, id: ShapeId) -> Result<Noted<'_>, StoreError> {
        self.noting(Changed::Shape(id))
    }

    /// [`Store::noting`] for the shape whose job sits under `job_key` in `tree_` (`pending` or
    /// `inflight`, whose values are shape ids); nothing when the job is not there.
    pub(crate) fn noting_queued_shape(
        &self,
        tree_: &sled::Tree,
        job_key: &[u8],
    ) -> Result<Noted<'_>, StoreError> {
        if !self.change_log_enabled() {
            return Ok(Noted { store: self, what: None });
        }
        match tree_.get(job_key)? {
            Some(v) => self.noting(Changed::Shape(codec::decode_shape_id(tree::PENDING, &v)?)),
            None => Ok(Noted { store: self, what: None }),
        }
    }

    /// The oldest `limit` change-log entries: `(sequence, entity)`, in the order they were
    /// logged (an entity can appear several times).
    ///
    /// # Errors
    /// A database error, or a corrupt entry.
    pub fn changes(&self, limit: usize) -> Result<Vec<(u64, Changed)>, StoreError> {
        let mut out = Vec::new();
        for kv in self.inner.replication.scan_prefix(LOG).take(limit) {
            let (k, v) = kv?;
            let seq = k
                .get(1..9)
                .and_then(|b| b.try_into().ok())
                .map(u64::from_be_bytes)
                .ok_or_else(|| StoreError::corrupt(tree::REPLICATION, "short log key"))?;
            out.push((seq, Changed::from_key(&v)?));
        }
        Ok(out)
    }

    /// Removes change-log entries (their entities' states were published). Not flushed: a
    /// lost removal only republishes.
    ///
    /// # Errors
    /// A database error.
    pub fn forget_changes(&self, seqs: &[u64]) -> Result<(), StoreError> {
        let mut batch = sled::Batch::default();
        for s in seqs {
            batch.remove([LOG, &s.to_be_bytes()[..]].concat());
        }
        self.inner.replication.apply_batch(batch)?;
        Ok(())
    }

    /// Entries in the change log (a scan: for status and tests).
    pub fn change_log_len(&self) -> usize {
        self.inner.replication.scan_prefix(LOG).count()
    }

    /// A shape's current state for a replica, `None` once it is deleted.
    ///
    /// # Errors
    /// A database error, or a corrupt record.
    pub fn export_shape(&self, id: ShapeId) -> Result<Option<ShapeState>, StoreError> {
        let Some(record) = self.shape(id)? else { return Ok(None) };
        let mut descriptors = Vec::new();
        for did in self.descriptor_ids(id)? {
            if let Some(d) = self.descriptor(id, &did)? {
                descriptors.push((did, d));
            }
        }
        Ok(Some(ShapeState { record, descriptors }))
    }

    /// Writes a shape exactly as the primary has it (a replica's import), in one transaction:
    /// the record, its hash, label, external-id and collection entries (the previous
    /// record's moved or removed), and its descriptors and fields (those not in `state`
    /// removed). Its mesh blob must be stored first ([`StoreError::BlobMissing`]). Job records
    /// are not replicated: a queued shape's job lives on the primary. Not flushed.
    ///
    /// # Errors
    /// [`StoreError::Invalid`] for a record the store would refuse, [`StoreError::BlobMissing`],
    /// a database error.
    pub fn import_shape(&self, state: &ShapeState) -> Result<(), StoreError> {
        let _writing = self.writing();
        let i = &*self.inner;
        let rec = &state.record;
        crate::jobs::validate(rec)?;
        if !i.blobs.exists(&rec.mesh_hash)? {
            return Err(StoreError::BlobMissing(rec.mesh_hash));
        }
        let id = rec.id;
        let key = id.to_key();
        let rec_bytes = codec::encode_shape(rec);
        let old_descs: Vec<sled::IVec> =
            i.descriptors.scan_prefix(key).keys().collect::<Result<_, _>>()?;
        let new_descs: Vec<EncodedDescriptor> = state
            .descriptors
            .iter()
            .map(|(did, d)| {
                (
                    codec::descriptor_key(id, did),
                    codec::encode_descriptor(&d.values, d.compute_ms),
                    d.field.as_deref().map(codec::encode_field),
                )
            })
            .collect();
        let created = (
            &i.shapes,
            &i.by_hash,
            &i.by_label,
            &i.by_external,
            &i.by_collection,
            &i.descriptors,
            &i.fields,
        )
            .transaction(|(shapes, by_hash, by_label, by_ext, members, descs, fields)| {
                let old = match shapes.get(key)? {
                    Some(v) => match codec::decode_shape(id, &v) {
                        Ok(r) => Some(r),
                        Err(e) => return abort(e),
                    },
                    None => None,
                };
                if let Some(o) = &old {
                    let hk = codec::hash_key(&o.collection, &o.mesh_hash);
                    if by_hash.get(hk.as_slice())?.as_deref() == Some(&key[..]) {
                        by_hash.remove(hk)?;
                    }
                    if let Some(l) = &o.label {
                        by_label.remove(codec::label_key(l, id))?;
                    }
                    if let Some(x) = &o.external_id {
                        let xk = codec::external_key(&o.collection, x);
                        if by_ext.get(xk.as_slice())?.as_deref() == Some(&key[..]) {
                            by_ext.remove(xk)?;
                        }
                    }
                    if o.collection != crate::records::DEFAULT_COLLECTION {
                        members.remove(codec::member_key(&o.collection, id))?;
                    }
                }
                shapes.insert(&key, rec_bytes.as_slice())?;
                by_hash.insert(codec::hash_key(&rec.collection, &rec.mesh_hash), &key)?;
                if let Some(l) = &rec.label {
                    by_label.insert(codec::label_key(l, id), &[])?;
                }
                if let Some(x) = &rec.external_id {
                    by_ext.insert(codec::external_key(&rec.collection, x), &key)?;
                }
                if rec.collection != crate::records::DEFAULT_COLLECTION {
                    members.insert(codec::member_key(&rec.collection, id), &[])?;
                }
                for k in &old_descs {
                    if !new_descs.iter().any(|(nk, _, _)| nk.as_slice() == &k[..]) {
                        descs.remove(k)?;
                        fields.remove(k)?;
                    }
                }
                for (k, d, f) in &new_descs {
                    descs.insert(k.as_slice(), d.as_slice())?;
                    match f {
                        Some(f) => fields.insert(k.as_slice(), f.as_slice())?,
                        None => fields.remove(k.as_slice())?,
                    };
                }
                Ok(old.is_none())
            })
            .map_err(tx_err)?;
        if created {
            i.shape_count.fetch_add(1, Ordering::Relaxed);
        }
        Ok(())
    }

    /// Writes a collection record as the primary has it (a replica's import; an existing
    /// record of that name is replaced). Not flushed.
    ///
    /// # Errors
    /// [`StoreError::Invalid`] for a bad name, a database error.
    pub fn import_collection(&self, c: &CollectionRecord) -> Result<(), StoreError> {
        let _writing = self.writing();
        if let Some(why) = crate::records::invalid_collection_name(&c.name) {
            return Err(StoreError::Invalid(why));
        }
        if c.name == crate::records::DEFAULT_COLLECTION {
            return Err(StoreError::Invalid("the default collection has no record".to_owned()));
        }
        self.inner.collections.insert(c.name.as_bytes(), codec::encode_collection(c))?;
        Ok(())
    }

    /// Marks this store as a replica of a primary whose default descriptor id is
    /// `default_descriptor` (then [`Store::check_consistency`] does not expect job records
    /// for queued shapes: they live on the primary). Not flushed.
    ///
    /// # Errors
    /// A database error.
    pub fn mark_follower(&self, default_descriptor: &str) -> Result<(), StoreError> {
        self.inner.replication.insert(FOLLOWER, default_descriptor.as_bytes())?;
        Ok(())
    }

    /// Whether [`Store::mark_follower`] was called on this data directory.
    ///
    /// # Errors
    /// A database error.
    pub fn is_follower(&self) -> Result<bool, StoreError> {
        Ok(self.inner.replication.contains_key(FOLLOWER)?)
    }

    /// A replica's position in the primary's feed: the last sequence whose state is imported
    /// (0 before any).
    ///
    /// # Errors
    /// A database error.
    pub fn feed_position(&self) -> Result<u64, StoreError> {
        Ok(self
            .inner
            .replication
            .get(FEED_POSITION)?
            .and_then(|v| <[u8; 8]>::try_from(&v[..]).ok())
            .map_or(0, u64::from_be_bytes))
    }

    /// Records the feed position (after the states up to it are imported; flush after).
    ///
    /// # Errors
    /// A database error.
    pub fn set_feed_position(&self, seq: u64) -> Result<(), StoreError> {
        self.inner.replication.insert(FEED_POSITION, &seq.to_be_bytes())?;
        Ok(())
    }
}
