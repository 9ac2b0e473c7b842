//! The job primitives the queue crate builds on: each is one multi-tree sled transaction.

use std::sync::atomic::Ordering;

use sled::Transactional;

use crate::codec::{self, tree};
use crate::error::StoreError;
use crate::ids::{JobId, ShapeId};
use crate::records::{
    Cancelled, Claimed, Finish, JobRecord, JobState, Recovered, Retried, ShapeEdit, ShapeRecord,
    ShapeStatus, StoredDescriptor, Submitted, DEFAULT_COLLECTION,
};
use crate::store::{abort, now_ms, tx_err, Store};

/// Longest failure reason kept (longer ones are cut at a character boundary).
const MAX_REASON_BYTES: usize = 4096;

/// The range start of a listing that resumes after `after` (job ids are the keys, FIFO).
fn after_key(after: Option<JobId>) -> std::ops::Bound<Vec<u8>> {
    match after {
        Some(a) => std::ops::Bound::Excluded(a.to_key().to_vec()),
        None => std::ops::Bound::Unbounded,
    }
}

fn cap_reason(reason: &str) -> String {
    if reason.len() <= MAX_REASON_BYTES {
        return reason.to_owned();
    }
    let mut end = MAX_REASON_BYTES;
    while !reason.is_char_boundary(end) {
        end -= 1;
    }
    reason[..end].to_owned()
}

/// Marks `job` failed with `reason` at `now` and writes it: the one way a pending job ends
/// without a result (its shape deleted, the job superseded).
fn write_failed(
    jobs: &sled::transaction::TransactionalTree,
    key: &[u8],
    mut job: JobRecord,
    reason: &str,
    now: u64,
) -> crate::store::TxResult<()> {
    job.state = JobState::Failed { reason: reason.to_owned() };
    job.finished_at_ms = Some(now);
    jobs.insert(key, codec::encode_job(&job))?;
    Ok(())
}

/// Fails `job` (stored under `key`) and, when it is its shape's current job, the shape too, with
/// `reason`: the end of a job that keeps killing the process computing it.
fn write_failed_with_shape(
    jobs: &sled::transaction::TransactionalTree,
    shapes: &sled::transaction::TransactionalTree,
    key: &[u8],
    job: JobRecord,
    reason: &str,
    now: u64,
) -> crate::store::TxResult<()> {
    if let Some(sv) = shapes.get(job.shape_id.to_key())? {
        let mut s = match codec::decode_shape(job.shape_id, &sv) {
            Ok(s) => s,
            Err(e) => return abort(e),
        };
        if s.job_id == Some(job.id) {
            s.status = ShapeStatus::Failed { reason: reason.to_owned() };
            shapes.insert(&job.shape_id.to_key(), codec::encode_shape(&s))?;
        }
    }
    write_failed(jobs, key, job, reason, now)
}

/// Fails the job stored under `job_id` if it is still pending (see [`write_failed`]).
pub(crate) fn fail_if_pending(
    jobs: &sled::transaction::TransactionalTree,
    job_id: JobId,
    reason: &str,
    now: u64,
) -> crate::store::TxResult<()> {
    let key = job_id.to_key();
    let Some(jv) = jobs.get(key)? else { return Ok(()) };
    let job = match codec::decode_job(job_id, &jv) {
        Ok(j) => j,
        Err(e) => return abort(e),
    };
    if job.state == JobState::Pending {
        write_failed(jobs, &key, job, reason, now)?;
    }
    Ok(())
}

pub(crate) fn validate(shape: &ShapeRecord) -> Result<(), StoreError> {
    let too_long = |what: &str, s: &str, max: usize| {
        (s.len() > max).then(|| StoreError::Invalid(format!("{what} longer than {max} bytes")))
    };
    let checks = [
        shape.name.as_deref().and_then(|n| too_long("name", n, codec::MAX_NAME_BYTES)),
        shape.label.as_deref().and_then(|n| too_long("label", n, codec::MAX_NAME_BYTES)),
        too_long("format", &shape.format, codec::MAX_FORMAT_BYTES),
        shape.external_id.as_deref().and_then(invalid_external_id),
        crate::records::invalid_collection_name(&shape.collection).map(StoreError::Invalid),
        too_long("descriptor id", &shape.descriptor_id, codec::MAX_DESCRIPTOR_ID_BYTES),
        (!shape.metadata.is_empty()
            && serde_json::to_vec(&shape.metadata)
                .map_or(true, |b| b.len() > codec::MAX_METADATA_BYTES))
        .then(|| {
            StoreError::Invalid(format!(
                "metadata larger than {} bytes as JSON",
                codec::MAX_METADATA_BYTES
            ))
        }),
    ];
    match checks.into_iter().flatten().next() {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// Why `external_id` cannot be one, if it cannot: empty, longer than
/// [`codec::MAX_EXTERNAL_ID_BYTES`], or with a control character.
pub fn invalid_external_id(external_id: &str) -> Option<StoreError> {
    let why = if external_id.is_empty() {
        "is empty"
    } else if external_id.len() > codec::MAX_EXTERNAL_ID_BYTES {
        "is longer than 256 bytes"
    } else if external_id.chars().any(char::is_control) {
        "has a control character"
    } else {
        return None;
    };
    Some(StoreError::Invalid(format!("external id {why}")))
}

enum ClaimStep {
    Taken,
    Dropped,
    Got(Box<Claimed>),
}

impl Store {
    fn new_job_id(&self) -> Result<JobId, StoreError> {
        Ok(JobId::new(self.inner.db.generate_id()?))
    }

    /// Registers a shape and its job in ONE transaction (shape record, hash and label entries,
    /// job record, pending entry). The mesh blob must already be stored
    /// ([`StoreError::BlobMissing`] otherwise). `shape.status` and `shape.job_id` are overwritten
    /// (`Queued`, the new job). Returns [`Submitted::Duplicate`] without writing anything when a
    /// shape with the same mesh hash exists (whatever its external id: geometry is the
    /// identity); fails with [`StoreError::ExternalIdTaken`] when `shape.external_id` is another
    /// shape's (which then has other geometry). Not flushed: the caller flushes before
    /// acknowledging.
    pub fn submit(&self, mut shape: ShapeRecord) -> Result<Submitted, StoreError> {
        let _writing = self.writing();
        validate(&shape)?;
        let i = &*self.inner;
        let _guard = i.blob_lock.read().unwrap_or_else(|p| p.into_inner());
        if let Some(existing) = self.shape_by_hash(&shape.collection, &shape.mesh_hash)? {
            return Ok(Submitted::Duplicate { shape_id: existing });
        }
        if !i.blobs.exists(&shape.mesh_hash)? {
            return Err(StoreError::BlobMissing(shape.mesh_hash));
        }
        let job_id = self.new_job_id()?;
        let _noted = self.noting_shape(shape.id)?;
        shape.status = ShapeStatus::Queued;
        shape.job_id = Some(job_id);
        let job = JobRecord::pending(job_id, shape.id, &shape.descriptor_id, now_ms());
        let shape_key = shape.id.to_key();
        let shape_bytes = codec::encode_shape(&shape);
        let job_key = job_id.to_key();
        let job_bytes = codec::encode_job(&job);
        let label_key = shape.label.as_deref().map(|l| codec::label_key(l, shape.id));
        let external = shape.external_id.as_deref();
        let collection = shape.collection.as_str();
        let named = collection != DEFAULT_COLLECTION;
        let hash_key = codec::hash_key(collection, &shape.mesh_hash);
        let member_key = codec::member_key(collection, shape.id);
        let trees = (
            &i.shapes,
            &i.by_hash,
            &i.by_label,
            &i.jobs,
            &i.pending,
            &i.by_external,
            &i.collections,
            &i.by_collection,
        );
        let res = trees
            .transaction(|(shapes, by_hash, by_label, jobs, pending, by_ext, colls, members)| {
                if named {
                    // Checked in the transaction: a collection deleted meanwhile takes no shape.
                    let Some(cv) = colls.get(collection.as_bytes())? else {
                        return abort(StoreError::UnknownCollection(collection.to_owned()));
                    };
                    match codec::decode_collection(collection.as_bytes(), &cv) {
                        Ok(c) if c.descriptor_id == shape.descriptor_id => {}
                        Ok(c) => {
                            return abort(StoreError::Invalid(format!(
                                "collection `{collection}` is described with `{}`, not `{}`",
                                c.descriptor_id, shape.descriptor_id
                            )))
                        }
                        Err(e) => return abort(e),
                    }
                }
                if let Some(v) = by_hash.get(hash_key.as_slice())? {
                    return match codec::decode_shape_id(tree::BY_HASH, &v) {
                        Ok(id) => Ok(Submitted::Duplicate { shape_id: id }),
                        Err(e) => abort(e),
                    };
                }
                if let Some(x) = external {
                    let xk = codec::external_key(collection, x);
                    if let Some(v) = by_ext.get(xk.as_slice())? {
                        return match codec::decode_shape_id(tree::BY_EXTERNAL, &v) {
                            Ok(id) => abort(StoreError::ExternalIdTaken {
                                external_id: x.to_owned(),
                                shape: id,
                            }),
                            Err(e) => abort(e),
                        };
                    }
                    by_ext.insert(xk, &shape_key)?;
                }
                if shapes.get(shape_key)?.is_some() {
                    return abort(StoreError::ShapeExists(shape.id));
                }
                shapes.insert(&shape_key, shape_bytes.as_slice())?;
                by_hash.insert(hash_key.as_slice(), &shape_key)?;
                if named {
                    members.insert(member_key.as_slice(), &[])?;
                }
                if let Some(lk) = &label_key {
                    by_label.insert(lk.as_slice(), &[])?;
                }
                jobs.insert(&job_key, job_bytes.as_slice())?;
                pending.insert(&job_key, &shape_key)?;
                Ok(Submitted::Enqueued { shape_id: shape.id, job_id })
            })
            .map_err(tx_err)?;
        if let Submitted::Enqueued { .. } = res {
            i.shape_count.fetch_add(1, Ordering::Relaxed);
            i.pending_count.fetch_add(1, Ordering::Relaxed);
        }
        Ok(res)
    }

    /// Takes the oldest pending job: moves it from `pending` to `inflight` and counts the attempt,
    /// in one transaction. Safe with many concurrent claimers (each job goes to one). Jobs whose
    /// shape vanished are dropped on the way. `None` when nothing is pending.
    pub fn claim_job(&self) -> Result<Option<Claimed>, StoreError> {
        let _writing = self.writing();
        let i = &*self.inner;
        loop {
            let Some((k, _)) = i.pending.first()? else { return Ok(None) };
            let job_id = codec::decode_job_id(tree::PENDING, &k)?;
            let step = (&i.pending, &i.inflight, &i.jobs, &i.shapes)
                .transaction(|(pending, inflight, jobs, shapes)| {
                    let Some(v) = pending.remove(&k)? else { return Ok(ClaimStep::Taken) };
                    let Some(jv) = jobs.get(&k)? else { return Ok(ClaimStep::Dropped) };
                    let mut job = match codec::decode_job(job_id, &jv) {
                        Ok(j) => j,
                        Err(e) => return abort(e),
                    };
                    if job.state != JobState::Pending {
                        return Ok(ClaimStep::Dropped);
                    }
                    let shape = match shapes.get(job.shape_id.to_key())? {
                        Some(sv) => match codec::decode_shape(job.shape_id, &sv) {
                            Ok(s) => s,
                            Err(e) => return abort(e),
                        },
                        None => {
                            write_failed(jobs, &k, job, "shape deleted", now_ms())?;
                            return Ok(ClaimStep::Dropped);
                        }
                    };
                    job.attempts = job.attempts.saturating_add(1);
                    jobs.insert(&k, codec::encode_job(&job))?;
                    inflight.insert(&k, v)?;
                    Ok(ClaimStep::Got(Box::new(Claimed { job, shape })))
                })
                .map_err(tx_err)?;
            match step {
                ClaimStep::Taken => continue,
                ClaimStep::Dropped => {
                    i.pending_count.fetch_sub(1, Ordering::Relaxed);
                }
                ClaimStep::Got(c) => {
                    i.pending_count.fetch_sub(1, Ordering::Relaxed);
                    return Ok(Some(*c));
                }
            }
        }
    }

    /// Records a job's result in one transaction: the descriptor (and field) under the job's
    /// descriptor id, the shape `Ready` (if this is still its current job), the job `Done`, its
    /// `inflight`/`pending` entries removed. Idempotent: a job that already finished, was
    /// superseded, or whose shape was deleted gives [`Finish::Dropped`] and writes nothing but
    /// the cleanup. Not flushed.
    pub fn complete_job(
        &self,
        job: JobId,
        shape: ShapeId,
        descriptor: &StoredDescriptor,
    ) -> Result<Finish, StoreError> {
        let desc_bytes = codec::encode_descriptor(&descriptor.values, descriptor.compute_ms);
        let field_bytes = descriptor.field.as_deref().map(codec::encode_field);
        self.finish(job, shape, |descs, fields, key| {
            descs.insert(key, desc_bytes.as_slice())?;
            match &field_bytes {
                Some(f) => fields.insert(key, f.as_slice())?,
                None => fields.remove(key)?,
            };
            Ok((ShapeStatus::Ready, JobState::Done))
        })
    }

    /// Records a job's failure in one transaction: the shape `Failed { reason }` (if this is still
    /// its current job), the job `Failed`, its queue entries removed. Idempotent like
    /// [`Store::complete_job`].
    pub fn fail_job(&self, job: JobId, shape: ShapeId, reason: &str) -> Result<Finish, StoreError> {
        let reason = cap_reason(reason);
        self.finish(job, shape, |_, _, _| {
            Ok((
                ShapeStatus::Failed { reason: reason.clone() },
                JobState::Failed { reason: reason.clone() },
            ))
        })
    }

    fn finish(
        &self,
        job_id: JobId,
        shape_id: ShapeId,
        write: impl Fn(
            &sled::transaction::TransactionalTree,
            &sled::transaction::TransactionalTree,
            &[u8],
        ) -> crate::store::TxResult<(ShapeStatus, JobState)>,
    ) -> Result<Finish, StoreError> {
        let _writing = self.writing();
        let i = &*self.inner;
        let jk = job_id.to_key();
        let now = now_ms();
        let _noted = self.noting_shape(shape_id)?;
        let (finish, removed_pending) =
            (&i.jobs, &i.shapes, &i.descriptors, &i.fields, &i.pending, &i.inflight)
                .transaction(|(jobs, shapes, descs, fields, pending, inflight)| {
                    let Some(jv) = jobs.get(jk)? else {
                        return abort(StoreError::UnknownJob(job_id));
                    };
                    let mut job = match codec::decode_job(job_id, &jv) {
                        Ok(j) => j,
                        Err(e) => return abort(e),
                    };
                    if job.shape_id != shape_id {
                        return abort(StoreError::JobShapeMismatch {
                            job: job_id,
                            given: shape_id,
                            actual: job.shape_id,
                        });
                    }
                    let removed_pending = pending.remove(&jk)?.is_some();
                    inflight.remove(&jk)?;
                    if job.state != JobState::Pending {
                        return Ok((Finish::Dropped, removed_pending));
                    }
                    let Some(sv) = shapes.get(shape_id.to_key())? else {
                        write_failed(jobs, &jk, job, "shape deleted", now)?;
                        return Ok((Finish::Dropped, removed_pending));
                    };
                    let mut shape = match codec::decode_shape(shape_id, &sv) {
                        Ok(s) => s,
                        Err(e) => return abort(e),
                    };
                    let key = codec::descriptor_key(shape_id, &job.descriptor_id);
                    let (status, state) = write(descs, fields, &key)?;
                    let shape_updated = shape.job_id == Some(job_id);
                    if shape_updated {
                        shape.status = status;
                        shape.descriptor_id = job.descriptor_id.clone();
                        shapes.insert(&shape_id.to_key(), codec::encode_shape(&shape))?;
                    }
                    job.state = state;
                    job.finished_at_ms = Some(now);
                    jobs.insert(&jk, codec::encode_job(&job))?;
                    Ok((Finish::Applied { shape_updated }, removed_pending))
                })
                .map_err(tx_err)?;
        if removed_pending {
            i.pending_count.fetch_sub(1, Ordering::Relaxed);
        }
        Ok(finish)
    }

    /// Start-up recovery: every job left in `inflight` by a previous process goes back to
    /// `pending` (at the front: keys are FIFO). A job is blamed for the death of the process
    /// only when it was the *only* job in flight: then its claim counts as an attempt, and after
    /// `max_attempts` such deaths it is failed (with its shape), so a job that kills the process
    /// cannot loop forever. When several jobs were in flight the death cannot be attributed (an
    /// operator's SIGKILL, a deploy, the OOM killer): their claims are refunded, so external
    /// kills never turn acknowledged uploads into failures. Call it once after [`Store::open`],
    /// before any worker claims.
    pub fn recover_jobs(&self, max_attempts: u32) -> Result<Recovered, StoreError> {
        self.recover_jobs_with(max_attempts, false)
    }

    /// Start-up recovery when every computation ran in a child process of the one that died
    /// (a crash of the numerical code ends the child, which [`Store::crash_job`] records): the
    /// death of the process is never a job's fault, so every claim found in flight is refunded
    /// and every job is pending again.
    pub fn recover_jobs_isolated(&self) -> Result<Recovered, StoreError> {
        self.recover_jobs_with(u32::MAX, true)
    }

    fn recover_jobs_with(
        &self,
        max_attempts: u32,
        isolated: bool,
    ) -> Result<Recovered, StoreError> {
        let _writing = self.writing();
        let i = &*self.inner;
        let mut out = Recovered::default();
        let keys: Vec<sled::IVec> = i.inflight.iter().keys().collect::<Result<_, _>>()?;
        let attributable = keys.len() == 1 && !isolated;
        let now = now_ms();
        for k in keys {
            let job_id = codec::decode_job_id(tree::INFLIGHT, &k)?;
            let _noted = self.noting_queued_shape(&i.inflight, &k)?;
            let step = (&i.inflight, &i.pending, &i.jobs, &i.shapes)
                .transaction(|(inflight, pending, jobs, shapes)| {
                    let Some(v) = inflight.remove(&k)? else { return Ok(0) };
                    let Some(jv) = jobs.get(&k)? else { return Ok(0) };
                    let mut job = match codec::decode_job(job_id, &jv) {
                        Ok(j) => j,
                        Err(e) => return abort(e),
                    };
                    if job.state != JobState::Pending {
                        return Ok(0);
                    }
                    if !attributable {
                        job.attempts = job.attempts.saturating_sub(1);
                        jobs.insert(&k, codec::encode_job(&job))?;
                        pending.insert(&k, v)?;
                        return Ok(1);
                    }
                    if job.attempts < max_attempts {
                        pending.insert(&k, v)?;
                        return Ok(1);
                    }
                    let reason = format!(
                        "the worker process died {} times while computing this descriptor",
                        job.attempts
                    );
                    write_failed_with_shape(jobs, shapes, &k, job, &reason, now)?;
                    Ok(2)
                })
                .map_err(tx_err)?;
            match step {
                1 => {
                    out.requeued += 1;
                    i.pending_count.fetch_add(1, Ordering::Relaxed);
                }
                2 => out.failed += 1,
                _ => {}
            }
        }
        Ok(out)
    }

    /// Gives a claimed job back without counting the attempt (graceful shutdown): `inflight` ->
    /// `pending`. Returns whether it was in flight.
    pub fn release_job(&self, job_id: JobId) -> Result<bool, StoreError> {
        let _writing = self.writing();
        let i = &*self.inner;
        let k = job_id.to_key();
        let released = (&i.inflight, &i.pending, &i.jobs)
            .transaction(|(inflight, pending, jobs)| {
                let Some(v) = inflight.remove(&k)? else { return Ok(false) };
                if let Some(jv) = jobs.get(k)? {
                    let mut job = match codec::decode_job(job_id, &jv) {
                        Ok(j) => j,
                        Err(e) => return abort(e),
                    };
                    if job.state != JobState::Pending {
                        return Ok(false);
                    }
                    job.attempts = job.attempts.saturating_sub(1);
                    jobs.insert(&k, codec::encode_job(&job))?;
                }
                pending.insert(&k, v)?;
                Ok(true)
            })
            .map_err(tx_err)?;
        if released {
            i.pending_count.fetch_add(1, Ordering::Relaxed);
        }
        Ok(released)
    }

    /// Makes every shape of the default collection be described under `descriptor_id` (reindex
    /// after a parameter change; the other collections keep the descriptor they were created
    /// with). For each shape: if a descriptor under that id is already stored, the shape becomes `Ready`
    /// under it; if the shape is already queued for it, nothing changes; otherwise a new job is
    /// queued, the shape becomes `Queued` under `descriptor_id`, and a previous queued job is
    /// failed as "superseded". Old descriptors are kept. Returns the number of jobs queued.
    /// One transaction per shape; not flushed.
    pub fn requeue_all(&self, descriptor_id: &str) -> Result<usize, StoreError> {
        let _writing = self.writing();
        if descriptor_id.len() > codec::MAX_DESCRIPTOR_ID_BYTES {
            return Err(StoreError::Invalid("descriptor id too long".to_owned()));
        }
        let i = &*self.inner;
        let ids: Vec<sled::IVec> = i.shapes.iter().keys().collect::<Result<_, _>>()?;
        let mut queued = 0;
        let now = now_ms();
        for k in ids {
            let shape_id = codec::decode_shape_id(tree::SHAPES, &k)?;
            let new_job = self.new_job_id()?;
            let dkey = codec::descriptor_key(shape_id, descriptor_id);
            let _noted = self.noting_shape(shape_id)?;
            let (enq, pending_delta) =
                (&i.shapes, &i.descriptors, &i.jobs, &i.pending, &i.inflight)
                    .transaction(|(shapes, descs, jobs, pending, inflight)| {
                        let Some(sv) = shapes.get(&k)? else { return Ok((false, 0i64)) };
                        let mut s = match codec::decode_shape(shape_id, &sv) {
                            Ok(s) => s,
                            Err(e) => return abort(e),
                        };
                        if s.collection != DEFAULT_COLLECTION {
                            return Ok((false, 0));
                        }
                        let have = descs.get(&dkey)?.is_some();
                        let same_id = s.descriptor_id == descriptor_id;
                        if same_id
                            && (s.status == ShapeStatus::Queued
                                || (have && s.status == ShapeStatus::Ready))
                        {
                            return Ok((false, 0));
                        }
                        let mut delta = 0i64;
                        if s.status == ShapeStatus::Queued {
                            if let Some(old) = s.job_id {
                                let ok = old.to_key();
                                if pending.remove(&ok)?.is_some() {
                                    delta -= 1;
                                }
                                inflight.remove(&ok)?;
                                fail_if_pending(jobs, old, "superseded", now)?;
                            }
                        }
                        s.descriptor_id = descriptor_id.to_owned();
                        if have {
                            s.status = ShapeStatus::Ready;
                            shapes.insert(&k, codec::encode_shape(&s))?;
                            return Ok((false, delta));
                        }
                        let job = JobRecord::pending(new_job, shape_id, descriptor_id, now);
                        s.status = ShapeStatus::Queued;
                        s.job_id = Some(new_job);
                        shapes.insert(&k, codec::encode_shape(&s))?;
                        jobs.insert(&new_job.to_key(), codec::encode_job(&job))?;
                        pending.insert(&new_job.to_key(), &k)?;
                        Ok((true, delta + 1))
                    })
                    .map_err(tx_err)?;
            i.pending_count.fetch_add(pending_delta, Ordering::Relaxed);
            if enq {
                queued += 1;
            }
        }
        Ok(queued)
    }

    /// Records that the computation of claimed job `job_id` crashed (its child process died;
    /// `reason` says how), in one transaction: the claim stays counted, and the job is pending
    /// again, or, once it was claimed `max_attempts` times (every claim of a job that crashes
    /// is a crash: external kills are refunded by [`Store::recover_jobs_isolated`]), failed
    /// with its shape. Returns whether it failed; `false` too for a job not in flight.
    pub fn crash_job(
        &self,
        job_id: JobId,
        max_attempts: u32,
        reason: &str,
    ) -> Result<bool, StoreError> {
        let _writing = self.writing();
        let i = &*self.inner;
        let k = job_id.to_key();
        let now = now_ms();
        let _noted = self.noting_queued_shape(&i.inflight, &k)?;
        let step = (&i.inflight, &i.pending, &i.jobs, &i.shapes)
            .transaction(|(inflight, pending, jobs, shapes)| {
                let Some(v) = inflight.remove(&k)? else { return Ok(0) };
                let Some(jv) = jobs.get(k)? else { return Ok(0) };
                let job = match codec::decode_job(job_id, &jv) {
                    Ok(j) => j,
                    Err(e) => return abort(e),
                };
                if job.state != JobState::Pending {
                    return Ok(0);
                }
                if job.attempts < max_attempts {
                    pending.insert(&k, v)?;
                    return Ok(1);
                }
                let why = cap_reason(&format!(
                    "the descriptor computation of this mesh crashed {} times (the process \
                     computing it died: {reason}); not retried",
                    job.attempts
                ));
                write_failed_with_shape(jobs, shapes, &k, job, &why, now)?;
                Ok(2)
            })
            .map_err(tx_err)?;
        if step == 1 {
            i.pending_count.fetch_add(1, Ordering::Relaxed);
        }
        Ok(step == 2)
    }

    /// Cancels a pending job in one transaction: the job is failed with `reason`, leaves the
    /// queue, and its shape (if this is its current job) is failed with the same reason, so
    /// [`Store::retry_shape`] can queue it again. A job a worker holds is not touched
    /// ([`Cancelled::Running`]); a finished one neither. [`StoreError::UnknownJob`] for an
    /// unknown id. Not flushed.
    pub fn cancel_job(&self, job_id: JobId, reason: &str) -> Result<Cancelled, StoreError> {
        let _writing = self.writing();
        let i = &*self.inner;
        let k = job_id.to_key();
        let reason = cap_reason(reason);
        let now = now_ms();
        let _noted = self.noting_queued_shape(&i.pending, &k)?;
        let (outcome, removed) = (&i.jobs, &i.shapes, &i.pending, &i.inflight)
            .transaction(|(jobs, shapes, pending, inflight)| {
                let Some(jv) = jobs.get(k)? else { return abort(StoreError::UnknownJob(job_id)) };
                let job = match codec::decode_job(job_id, &jv) {
                    Ok(j) => j,
                    Err(e) => return abort(e),
                };
                if job.state != JobState::Pending {
                    return Ok((Cancelled::Finished(job.state), false));
                }
                if inflight.get(k)?.is_some() {
                    return Ok((Cancelled::Running, false));
                }
                let removed = pending.remove(&k)?.is_some();
                write_failed_with_shape(jobs, shapes, &k, job, &reason, now)?;
                Ok((Cancelled::Cancelled, removed))
            })
            .map_err(tx_err)?;
        if removed {
            i.pending_count.fetch_sub(1, Ordering::Relaxed);
        }
        Ok(outcome)
    }

    /// Queues a failed shape again under its descriptor id, in one transaction: a new pending
    /// job (attempts 0), the shape `Queued` with it. A shape that has not failed is left as it
    /// is ([`Retried::NotFailed`]); `None` for an unknown shape. Not flushed.
    pub fn retry_shape(&self, shape_id: ShapeId) -> Result<Option<Retried>, StoreError> {
        let _writing = self.writing();
        let i = &*self.inner;
        let k = shape_id.to_key();
        let new_job = self.new_job_id()?;
        let now = now_ms();
        let _noted = self.noting_shape(shape_id)?;
        let out = (&i.shapes, &i.jobs, &i.pending)
            .transaction(|(shapes, jobs, pending)| {
                let Some(sv) = shapes.get(k)? else { return Ok(None) };
                let mut s = match codec::decode_shape(shape_id, &sv) {
                    Ok(s) => s,
                    Err(e) => return abort(e),
                };
                if !matches!(s.status, ShapeStatus::Failed { .. }) {
                    return Ok(Some(Retried::NotFailed(s.status)));
                }
                let job = JobRecord::pending(new_job, shape_id, &s.descriptor_id, now);
                s.status = ShapeStatus::Queued;
                s.job_id = Some(new_job);
                shapes.insert(&k, codec::encode_shape(&s))?;
                jobs.insert(&new_job.to_key(), codec::encode_job(&job))?;
                pending.insert(&new_job.to_key(), &k)?;
                Ok(Some(Retried::Queued(new_job)))
            })
            .map_err(tx_err)?;
        if matches!(out, Some(Retried::Queued(_))) {
            i.pending_count.fetch_add(1, Ordering::Relaxed);
        }
        Ok(out)
    }

    /// Changes a shape's name, label or metadata in one transaction (the label index moves
    /// with the label); the geometry, status and descriptors stay. Returns the edited record,
    /// `None` for an unknown shape. [`StoreError::Invalid`] for a name or label over the
    /// record limits. Not flushed.
    pub fn edit_shape(
        &self,
        shape_id: ShapeId,
        edit: &ShapeEdit,
    ) -> Result<Option<ShapeRecord>, StoreError> {
        let _writing = self.writing();
        let i = &*self.inner;
        let k = shape_id.to_key();
        let _noted = self.noting_shape(shape_id)?;
        (&i.shapes, &i.by_label)
            .transaction(|(shapes, by_label)| {
                let Some(sv) = shapes.get(k)? else { return Ok(None) };
                let mut s = match codec::decode_shape(shape_id, &sv) {
                    Ok(s) => s,
                    Err(e) => return abort(e),
                };
                let old_label = s.label.clone();
                if let Some(name) = &edit.name {
                    s.name.clone_from(name);
                }
                if let Some(label) = &edit.label {
                    s.label.clone_from(label);
                }
                match &edit.metadata {
                    None => {}
                    Some(None) => s.metadata.clear(),
                    Some(Some(patch)) => crate::records::merge_metadata(&mut s.metadata, patch),
                }
                if let Err(e) = validate(&s) {
                    return abort(e);
                }
                if old_label != s.label {
                    if let Some(l) = &old_label {
                        by_label.remove(codec::label_key(l, shape_id))?;
                    }
                    if let Some(l) = &s.label {
                        by_label.insert(codec::label_key(l, shape_id), &[])?;
                    }
                }
                shapes.insert(&k, codec::encode_shape(&s))?;
                Ok(Some(s))
            })
            .map_err(tx_err)
    }

    /// Raises a job's recorded attempts to `attempts` (never lowers them): for a queue whose
    /// claims are counted elsewhere (JetStream's deliveries), so the job view shows them.
    /// `false` for an unknown job. Not flushed.
    pub fn record_attempts(&self, job_id: JobId, attempts: u32) -> Result<bool, StoreError> {
        let _writing = self.writing();
        let k = job_id.to_key();
        let mut bad = None;
        let old = self.inner.jobs.fetch_and_update(k, |v| {
            let v = v?;
            match codec::decode_job(job_id, v) {
                Ok(mut j) if j.attempts < attempts => {
                    j.attempts = attempts;
                    Some(codec::encode_job(&j))
                }
                Ok(_) => Some(v.to_vec()),
                Err(e) => {
                    bad = Some(e);
                    Some(v.to_vec())
                }
            }
        })?;
        match bad {
            Some(e) => Err(e),
            None => Ok(old.is_some()),
        }
    }

    /// Number of pending jobs (O(1): a counter beside the tree; in-flight jobs not included).
    pub fn pending_count(&self) -> usize {
        self.inner.pending_count.load(Ordering::Relaxed).max(0) as usize
    }

    /// Up to `limit` ids of pending jobs (claimed ones not included), oldest first, starting
    /// after `after`: what a backend that carries jobs elsewhere reconciles against.
    pub fn pending_jobs(
        &self,
        after: Option<JobId>,
        limit: usize,
    ) -> Result<Vec<JobId>, StoreError> {
        let start = after_key(after);
        let mut out = Vec::new();
        for k in self.inner.pending.range::<Vec<u8>, _>((start, std::ops::Bound::Unbounded)).keys()
        {
            if out.len() >= limit {
                break;
            }
            out.push(codec::decode_job_id(tree::PENDING, &k?)?);
        }
        Ok(out)
    }

    /// Number of jobs currently claimed (O(n) in the in-flight jobs, which the worker pool bounds).
    pub fn inflight_count(&self) -> usize {
        self.inner.inflight.len()
    }

    /// Up to `limit` jobs in submission order (job ids are FIFO), starting after `after`.
    pub fn list_jobs(
        &self,
        after: Option<JobId>,
        limit: usize,
    ) -> Result<Vec<JobRecord>, StoreError> {
        let start = after_key(after);
        let mut out = Vec::new();
        for kv in self.inner.jobs.range::<Vec<u8>, _>((start, std::ops::Bound::Unbounded)) {
            if out.len() >= limit {
                break;
            }
            let (k, v) = kv?;
            let id = codec::decode_job_id(tree::JOBS, &k)?;
            out.push(codec::decode_job(id, &v)?);
        }
        Ok(out)
    }

    /// The job with this id.
    pub fn job(&self, id: JobId) -> Result<Option<JobRecord>, StoreError> {
        match self.inner.jobs.get(id.to_key())? {
            Some(v) => Ok(Some(codec::decode_job(id, &v)?)),
            None => Ok(None),
        }
    }
}
