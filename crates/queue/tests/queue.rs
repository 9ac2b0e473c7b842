//! The queue on a real store: run_once cycles, failures, duplicates, recovery.

use tdsearch_queue::{
    suite, JobQueue, Outcome, QueueError, ShapeStatus, SledQueue as Queue, Store, StoredDescriptor,
    Submitted,
};
use tdsearch_store::{ShapeId, ShapeRecord};

/// Submits the suite's one-triangle shape `n` (descriptor id `suite`).
fn submit(q: &Queue, n: u64) -> Submitted {
    q.submit(suite::shape(q, n)).unwrap()
}

/// A "descriptor" that depends on the mesh bytes, so the test can check the right bytes were used.
fn compute(_: &ShapeRecord, bytes: &[u8]) -> Result<StoredDescriptor, tdsearch_queue::JobFailure> {
    if bytes.windows(3).any(|w| w == b"\n13") {
        return Err("thirteen is unlucky".into());
    }
    Ok(StoredDescriptor { values: vec![bytes.len() as f32], field: None, compute_ms: 0.0 })
}

#[test]
fn run_once_drains_the_queue() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let q = Queue::new(&store);
    let mut ids = Vec::new();
    for n in [10, 11, 12, 13] {
        let Submitted::Enqueued { shape_id, .. } = submit(&q, n) else { panic!() };
        ids.push(shape_id);
    }
    assert!(matches!(submit(&q, 10), Submitted::Duplicate { shape_id } if shape_id == ids[0]));
    assert_eq!(q.depth().unwrap(), 4);
    let mut outcomes = Vec::new();
    loop {
        let o = q.run_once(compute).unwrap();
        if o == Outcome::Empty {
            break;
        }
        outcomes.push(o);
    }
    store.flush().unwrap();
    assert_eq!(outcomes.len(), 4);
    assert!(matches!(&outcomes[3], Outcome::Failed { shape, reason, .. }
        if *shape == ids[3] && reason == "thirteen is unlucky"));
    assert_eq!(q.depth().unwrap(), 0);
    for id in &ids[..3] {
        let s = store.shape(*id).unwrap().unwrap();
        assert_eq!(s.status, ShapeStatus::Ready);
        let bytes = store.mesh_blob(&s.mesh_hash).unwrap();
        assert_eq!(
            store.descriptor(*id, "suite").unwrap().unwrap().values,
            vec![bytes.len() as f32]
        );
    }
    let failed = store.shape(ids[3]).unwrap().unwrap();
    assert_eq!(failed.status, ShapeStatus::Failed { reason: "thirteen is unlucky".into() });
    assert!(store.check_consistency().unwrap().is_empty());
}

#[test]
fn recover_after_a_crash_runs_the_job_again() {
    let dir = tempfile::tempdir().unwrap();
    let job = {
        let store = Store::open(dir.path()).unwrap();
        let q = Queue::new(&store);
        submit(&q, 1);
        let c = q.claim().unwrap().unwrap();
        store.flush().unwrap();
        c.job.id
    };
    let store = Store::open(dir.path()).unwrap();
    let q = Queue::new(&store);
    assert_eq!(q.run_once(compute).unwrap(), Outcome::Empty);
    assert_eq!(q.recover().unwrap().requeued, 1);
    assert!(matches!(q.run_once(compute).unwrap(), Outcome::Completed { job: j, .. } if j == job));
    assert_eq!(q.job(job).unwrap().unwrap().attempts, 2);
}

#[test]
fn unknown_jobs_are_typed_errors() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let q = Queue::new(&store);
    let job = tdsearch_queue::JobId::from_u128(42);
    assert!(
        matches!(q.fail(job, ShapeId::random(), "x"), Err(QueueError::UnknownJob(j)) if j == job)
    );
    assert!(q.job(job).unwrap().is_none());
}

#[test]
fn a_deleted_shape_in_flight_is_dropped() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let q = Queue::new(&store);
    let Submitted::Enqueued { shape_id, .. } = submit(&q, 1) else { panic!() };
    let o = q
        .run_once(|s, b| {
            assert!(store.delete_shape(s.id).unwrap());
            compute(s, b)
        })
        .unwrap();
    assert!(matches!(o, Outcome::Dropped { shape, .. } if shape == shape_id));
    assert!(store.check_consistency().unwrap().is_empty());
}

#[test]
fn concurrent_workers_and_submitters_compute_each_job_once() {
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let q = Queue::new(&store);
    let computed = AtomicUsize::new(0);
    let submitting = AtomicBool::new(true);
    let n_shapes = 150u64;
    std::thread::scope(|s| {
        for _ in 0..4 {
            s.spawn(|| loop {
                let o = q
                    .run_once(|sh, b| {
                        computed.fetch_add(1, Ordering::SeqCst);
                        compute(sh, b)
                    })
                    .unwrap();
                if o == Outcome::Empty {
                    if !submitting.load(Ordering::SeqCst) && q.depth().unwrap() == 0 {
                        break;
                    }
                    std::thread::yield_now();
                }
            });
        }
        for n in 0..n_shapes {
            // 1000.. avoids the "unlucky" 13 prefix in `compute`.
            assert!(matches!(submit(&q, 1000 + n), Submitted::Enqueued { .. }));
        }
        store.flush().unwrap();
        submitting.store(false, Ordering::SeqCst);
    });
    assert_eq!(computed.load(Ordering::SeqCst) as u64, n_shapes, "each job computed exactly once");
    let all = store.list_shapes(None, None, 1000, None).unwrap();
    assert_eq!(all.len() as u64, n_shapes);
    assert!(all.iter().all(|s| s.status == ShapeStatus::Ready));
    assert!(store.check_consistency().unwrap().is_empty());
}
