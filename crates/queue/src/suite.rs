//! The behaviour every [`JobQueue`] implementation must show, as checks that panic with the
//! name of the rule they found broken. Each implementation's tests call [`run_all`] with a
//! factory of fresh, empty queues (and a guard, such as a temporary directory, kept alive while
//! the queue is used), so the embedded and any distributed backend are held to one contract.

use std::collections::HashSet;

use tdsearch_store::{
    Cancelled, ContentHash, Finish, JobState, Retried, ShapeId, ShapeRecord, ShapeStatus,
    StoredDescriptor, Submitted,
};

use crate::queue::{run_once, JobFailure, JobQueue, Outcome, DEFAULT_MAX_ATTEMPTS};

/// Runs every check on fresh queues from `make`. `make` must return a queue with
/// [`DEFAULT_MAX_ATTEMPTS`].
pub fn run_all<Q: JobQueue, G>(make: impl Fn() -> (Q, G)) {
    submit_claim_complete(&make().0);
    duplicates_write_nothing(&make().0);
    claims_are_fifo_and_exclusive(&make().0);
    results_are_idempotent(&make().0);
    failures_are_recorded(&make().0);
    release_does_not_count_an_attempt(&make().0);
    recover_requeues_then_fails_a_poison_job(&make().0);
    crashes_are_counted_then_fail_the_job(&make().0);
    run_once_drains_and_records(&make().0);
    jobs_are_listed_in_order(&make().0);
    cancel_takes_back_a_pending_job_only(&make().0);
    retry_requeues_a_failed_shape_only(&make().0);
}

/// A mesh whose bytes depend on `n`, stored in `q`, and a record for it.
pub fn shape(q: &dyn JobQueue, n: u64) -> ShapeRecord {
    let bytes = format!("OFF\n3 1 0\n0 0 0\n{n} 0 0\n0 1 0\n3 0 1 2\n").into_bytes();
    let hash = ContentHash::of(&bytes);
    q.put_mesh(&hash, &bytes).expect("put_mesh");
    ShapeRecord {
        id: ShapeId::random(),
        name: Some(format!("shape {n}")),
        label: None,
        metadata: Default::default(),
        external_id: None,
        collection: tdsearch_store::DEFAULT_COLLECTION.to_owned(),
        mesh_hash: hash,
        format: "off".into(),
        n_vertices: 3,
        n_faces: 1,
        created_at_ms: 0,
        status: ShapeStatus::Queued,
        job_id: None,
        descriptor_id: "suite".into(),
    }
}

fn enqueue(q: &dyn JobQueue, n: u64) -> (ShapeId, tdsearch_store::JobId) {
    match q.submit(shape(q, n)).expect("submit") {
        Submitted::Enqueued { shape_id, job_id } => (shape_id, job_id),
        other => panic!("submit of a new mesh: expected Enqueued, got {other:?}"),
    }
}

fn descriptor(x: f32) -> StoredDescriptor {
    StoredDescriptor { values: vec![x; 4], field: None, compute_ms: 1.0 }
}

fn state(q: &dyn JobQueue, job: tdsearch_store::JobId) -> JobState {
    q.job(job).expect("job").expect("the job exists").state
}

/// submit -> claim -> complete: the job is done, the queue empty.
pub fn submit_claim_complete(q: &dyn JobQueue) {
    let (shape_id, job_id) = enqueue(q, 1);
    q.flush().expect("flush");
    assert_eq!(q.depth().unwrap(), 1, "submit: one pending job");
    let c = q.claim().unwrap().expect("claim: the pending job");
    assert_eq!((c.job.id, c.shape.id), (job_id, shape_id), "claim: the submitted job");
    assert_eq!(c.job.attempts, 1, "claim counts the attempt");
    assert_eq!((q.depth().unwrap(), q.in_flight()), (0, 1), "claim: pending -> in flight");
    assert_eq!(q.mesh_bytes(&c.shape).unwrap(), b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n");
    let f = q.complete(job_id, shape_id, descriptor(1.0)).unwrap();
    assert_eq!(f, Finish::Applied { shape_updated: true }, "complete applies");
    assert_eq!(state(q, job_id), JobState::Done, "complete: the job is done");
    assert_eq!((q.depth().unwrap(), q.in_flight()), (0, 0), "complete: nothing left");
    assert!(q.claim().unwrap().is_none(), "claim on an empty queue: None");
}

/// The same mesh twice is one shape and one job.
pub fn duplicates_write_nothing(q: &dyn JobQueue) {
    let (first, _) = enqueue(q, 2);
    match q.submit(shape(q, 2)).unwrap() {
        Submitted::Duplicate { shape_id } => assert_eq!(shape_id, first, "duplicate: the first"),
        other => panic!("duplicate submit: expected Duplicate, got {other:?}"),
    }
    assert_eq!(q.depth().unwrap(), 1, "a duplicate queues nothing");
}

/// Jobs are claimed oldest first, each by one claimer, also under concurrent claims.
pub fn claims_are_fifo_and_exclusive(q: &dyn JobQueue) {
    let jobs: Vec<_> = (10..14).map(|n| enqueue(q, n).1).collect();
    let first = q.claim().unwrap().expect("a job");
    assert_eq!(first.job.id, jobs[0], "claims are FIFO");
    let more: Vec<_> = (20..60).map(|n| enqueue(q, n).1).collect();
    let claimed = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..4 {
            s.spawn(|| {
                while let Some(c) = q.claim().unwrap() {
                    claimed.lock().unwrap().push(c.job.id);
                }
            });
        }
    });
    let claimed = claimed.into_inner().unwrap();
    let distinct: HashSet<_> = claimed.iter().collect();
    assert_eq!(claimed.len(), distinct.len(), "no job is claimed twice");
    assert_eq!(claimed.len(), jobs.len() - 1 + more.len(), "every job is claimed");
}

/// A second result for a finished job, or a failure after completion, changes nothing.
pub fn results_are_idempotent(q: &dyn JobQueue) {
    let (shape_id, job_id) = enqueue(q, 3);
    q.claim().unwrap().expect("a job");
    assert!(matches!(
        q.complete(job_id, shape_id, descriptor(1.0)).unwrap(),
        Finish::Applied { .. }
    ));
    assert_eq!(
        q.complete(job_id, shape_id, descriptor(2.0)).unwrap(),
        Finish::Dropped,
        "a replayed completion is dropped"
    );
    assert_eq!(q.fail(job_id, shape_id, "late").unwrap(), Finish::Dropped, "late failure dropped");
    assert_eq!(state(q, job_id), JobState::Done, "the first result stands");
}

/// A failure is recorded with its reason.
pub fn failures_are_recorded(q: &dyn JobQueue) {
    let (shape_id, job_id) = enqueue(q, 4);
    q.claim().unwrap().expect("a job");
    assert!(matches!(q.fail(job_id, shape_id, "no area").unwrap(), Finish::Applied { .. }));
    assert_eq!(state(q, job_id), JobState::Failed { reason: "no area".into() });
    assert_eq!(q.in_flight(), 0, "a failed job is not in flight");
}

/// A released job is pending again and its attempt is refunded.
pub fn release_does_not_count_an_attempt(q: &dyn JobQueue) {
    let (_, job_id) = enqueue(q, 5);
    q.claim().unwrap().expect("a job");
    assert!(q.release(job_id).unwrap(), "release of a claimed job");
    assert!(!q.release(job_id).unwrap(), "release of a job not in flight");
    assert_eq!((q.depth().unwrap(), q.in_flight()), (1, 0), "released: pending again");
    let again = q.claim().unwrap().expect("the released job");
    assert_eq!((again.job.id, again.job.attempts), (job_id, 1), "the attempt was refunded");
}

/// A job whose worker died is pending again after recovery; one that killed its worker
/// `DEFAULT_MAX_ATTEMPTS` times is failed with a reason.
pub fn recover_requeues_then_fails_a_poison_job(q: &dyn JobQueue) {
    let (_, job_id) = enqueue(q, 6);
    for attempt in 1..=DEFAULT_MAX_ATTEMPTS {
        let c = q.claim().unwrap().expect("the job");
        assert_eq!(c.job.attempts, attempt, "each claim counts");
        let r = q.recover().unwrap();
        if attempt < DEFAULT_MAX_ATTEMPTS {
            assert_eq!((r.requeued, r.failed), (1, 0), "recover requeues (attempt {attempt})");
        } else {
            assert_eq!((r.requeued, r.failed), (0, 1), "recover fails the poison job");
        }
    }
    assert!(
        matches!(state(q, job_id), JobState::Failed { reason } if reason.contains("died")),
        "a poison job fails with the reason"
    );
    assert!(q.claim().unwrap().is_none(), "a failed job is not claimed again");
}

/// A crash reported by [`run_once`] ([`JobFailure::Crashed`]) puts the job back with the
/// crash counted; the `DEFAULT_MAX_ATTEMPTS`-th fails it with the reason; the other jobs run.
pub fn crashes_are_counted_then_fail_the_job(q: &dyn JobQueue) {
    let (_, poison) = enqueue(q, 7);
    let (_, fine) = enqueue(q, 8);
    let mut crashes = 0;
    loop {
        let o = run_once(q, |s, _| {
            if s.name.as_deref() == Some("shape 7") {
                Err(JobFailure::Crashed("killed by signal 6 (SIGABRT)".into()))
            } else {
                Ok(descriptor(8.0))
            }
        })
        .unwrap();
        match o {
            Outcome::Empty => break,
            Outcome::Crashed { job, failed, .. } => {
                assert_eq!(job, poison);
                crashes += 1;
                assert_eq!(failed, crashes == DEFAULT_MAX_ATTEMPTS, "crash {crashes}");
            }
            Outcome::Completed { job, .. } => assert_eq!(job, fine),
            other => panic!("unexpected {other:?}"),
        }
        assert!(crashes <= DEFAULT_MAX_ATTEMPTS, "a poison job must stop being handed out");
    }
    assert_eq!(crashes, DEFAULT_MAX_ATTEMPTS, "every crash up to the limit was retried");
    assert!(
        matches!(state(q, poison), JobState::Failed { reason } if reason.contains("SIGABRT")),
        "a job that crashes its computation fails with the reason"
    );
    assert_eq!(state(q, fine), JobState::Done);
    assert_eq!(q.in_flight(), 0, "nothing left in flight");
}

/// [`run_once`] runs each job once, records successes and failures, then reports Empty.
pub fn run_once_drains_and_records(q: &dyn JobQueue) {
    let jobs: Vec<_> = (100..104).map(|n| enqueue(q, n).1).collect();
    let mut outcomes = Vec::new();
    loop {
        let o = run_once(q, |s, bytes| {
            if s.name.as_deref() == Some("shape 103") {
                Err("unlucky".into())
            } else {
                Ok(descriptor(bytes.len() as f32))
            }
        })
        .unwrap();
        if o == Outcome::Empty {
            break;
        }
        outcomes.push(o);
    }
    assert_eq!(outcomes.len(), 4, "every job ran once");
    assert!(matches!(&outcomes[3], Outcome::Failed { reason, .. } if reason == "unlucky"));
    for j in &jobs[..3] {
        assert_eq!(state(q, *j), JobState::Done);
    }
}

/// [`JobQueue::jobs`] pages through jobs in submission order.
pub fn jobs_are_listed_in_order(q: &dyn JobQueue) {
    let jobs: Vec<_> = (200..205).map(|n| enqueue(q, n).1).collect();
    let page = q.jobs(None, 3).unwrap();
    assert_eq!(page.iter().map(|j| j.id).collect::<Vec<_>>(), jobs[..3], "first page");
    let rest = q.jobs(Some(page[2].id), 10).unwrap();
    assert_eq!(rest.iter().map(|j| j.id).collect::<Vec<_>>(), jobs[3..], "after the cursor");
}

/// A pending job cancelled is failed with the reason and never handed to a worker; one held by
/// a worker, or finished, is left alone; an unknown id is an error.
pub fn cancel_takes_back_a_pending_job_only(q: &dyn JobQueue) {
    let (_, cancelled) = enqueue(q, 300);
    let (held_shape, held) = enqueue(q, 301);
    let c = q.claim().unwrap().expect("a pending job");
    assert_eq!(c.job.id, cancelled, "FIFO");
    // Give it back, then take the other one, so one job is pending and one in flight.
    assert!(q.release(cancelled).unwrap());
    assert_eq!(q.cancel(cancelled, "cancelled by test").unwrap(), Cancelled::Cancelled);
    assert_eq!(
        state(q, cancelled),
        JobState::Failed { reason: "cancelled by test".into() },
        "a cancelled job is failed with the reason"
    );
    let c = q.claim().unwrap().expect("the other job");
    assert_eq!(c.job.id, held, "a cancelled job is never claimed");
    assert_eq!(q.cancel(held, "x").unwrap(), Cancelled::Running, "a held job is not taken back");
    assert_eq!(
        q.complete(held, held_shape, descriptor(1.0)).unwrap(),
        Finish::Applied { shape_updated: true }
    );
    assert_eq!(
        q.cancel(held, "x").unwrap(),
        Cancelled::Finished(JobState::Done),
        "a finished job stays finished"
    );
    assert!(matches!(
        q.cancel(tdsearch_store::JobId::from_u128(u128::MAX - 7), "x"),
        Err(crate::QueueError::UnknownJob(_))
    ));
    assert!(q.claim().unwrap().is_none(), "nothing left to claim");
}

/// A failed shape retried gets a new job that a worker claims and completes; a ready shape is
/// not retried; an unknown shape is `None`.
pub fn retry_requeues_a_failed_shape_only(q: &dyn JobQueue) {
    let (shape, job) = enqueue(q, 310);
    let c = q.claim().unwrap().expect("a pending job");
    q.fail(c.job.id, shape, "no luck").unwrap();
    let Some(Retried::Queued(again)) = q.retry(shape).unwrap() else {
        panic!("a failed shape is queued again")
    };
    assert_ne!(again, job, "a retry is a new job");
    assert_eq!(state(q, again), JobState::Pending);
    let c = q.claim().unwrap().expect("the retried job");
    assert_eq!((c.job.id, c.shape.id, c.job.attempts), (again, shape, 1));
    q.complete(again, shape, descriptor(2.0)).unwrap();
    assert_eq!(q.retry(shape).unwrap(), Some(Retried::NotFailed(ShapeStatus::Ready)));
    assert_eq!(q.retry(ShapeId::random()).unwrap(), None);
}
