//! The store on a real sled directory: shapes, blobs, descriptors, jobs, crash recovery.

mod common;

use common::{assert_consistent, descriptor, shape};
use tdsearch_store::{
    ContentHash, Finish, JobState, ShapeId, ShapeStatus, Store, StoreError, Submitted,
    SCHEMA_VERSION,
};

fn enqueue(store: &Store, n: u64, label: Option<&str>) -> (ShapeId, tdsearch_store::JobId) {
    match store.submit(shape(store, n, label)).unwrap() {
        Submitted::Enqueued { shape_id, job_id } => (shape_id, job_id),
        d => panic!("expected a new shape, got {d:?}"),
    }
}

#[test]
fn submit_claim_complete_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    assert_eq!(store.schema_version(), SCHEMA_VERSION);
    let rec = shape(&store, 1, Some("cat"));
    let (id, job) = match store.submit(rec.clone()).unwrap() {
        Submitted::Enqueued { shape_id, job_id } => (shape_id, job_id),
        d => panic!("{d:?}"),
    };
    store.flush().unwrap();
    let got = store.shape(id).unwrap().unwrap();
    assert_eq!(got.status, ShapeStatus::Queued);
    assert_eq!(got.job_id, Some(job));
    assert_eq!(got.metadata, rec.metadata);
    assert_eq!(got.name, rec.name);
    assert_eq!(
        store.shape_by_hash(tdsearch_store::DEFAULT_COLLECTION, &rec.mesh_hash).unwrap(),
        Some(id)
    );
    assert_eq!(store.pending_count(), 1);
    assert_eq!(store.shape_count().unwrap(), 1);

    let c = store.claim_job().unwrap().unwrap();
    assert_eq!((c.job.id, c.shape.id, c.job.attempts), (job, id, 1));
    assert_eq!(store.pending_count(), 0);
    assert_eq!(store.inflight_count(), 1);
    assert!(store.claim_job().unwrap().is_none());
    assert_consistent(&store);

    let d = descriptor(1);
    assert_eq!(store.complete_job(job, id, &d).unwrap(), Finish::Applied { shape_updated: true });
    assert_eq!(store.shape(id).unwrap().unwrap().status, ShapeStatus::Ready);
    assert_eq!(store.job(job).unwrap().unwrap().state, JobState::Done);
    assert_eq!(store.descriptor(id, "td-test").unwrap().unwrap(), d);
    assert_eq!(store.field(id, "td-test").unwrap(), d.field);
    assert_eq!(store.descriptors("td-test").unwrap(), vec![(id, d.values.clone())]);
    assert!(store.descriptors("other").unwrap().is_empty());
    assert_eq!(store.inflight_count(), 0);
    // Replay of the completion is a no-op.
    assert_eq!(store.complete_job(job, id, &descriptor(2)).unwrap(), Finish::Dropped);
    assert_eq!(store.descriptor(id, "td-test").unwrap().unwrap(), d);
    assert_consistent(&store);

    // Everything survives a reopen.
    drop(store);
    let store = Store::open(dir.path()).unwrap();
    assert_eq!(store.shape(id).unwrap().unwrap().status, ShapeStatus::Ready);
    assert_eq!(store.descriptor(id, "td-test").unwrap().unwrap(), d);
    assert_eq!(store.mesh_blob(&rec.mesh_hash).unwrap(), common::mesh_bytes(1));
    assert_consistent(&store);
}

#[test]
fn duplicates_are_recognised_by_hash() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let (id, _) = enqueue(&store, 7, None);
    let again = shape(&store, 7, None);
    assert_eq!(store.submit(again).unwrap(), Submitted::Duplicate { shape_id: id });
    assert_eq!(store.shape_count().unwrap(), 1);
    assert_eq!(store.pending_count(), 1);
    assert_consistent(&store);
}

/// External ids: unique; the same geometry under the same id is the stored shape (a retried
/// upload); other geometry under a taken id is refused; a duplicate of stored geometry under
/// another id is the stored shape (geometry is the identity); deleting frees the id; a
/// snapshot keeps them; bad ids are refused.
#[test]
fn external_ids_are_unique_and_freed_by_delete() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let with = |n: u64, x: &str| {
        let mut r = shape(&store, n, None);
        r.external_id = Some(x.to_owned());
        r
    };
    let Submitted::Enqueued { shape_id: a, .. } = store.submit(with(1, "sku-1")).unwrap() else {
        panic!("new")
    };
    assert_eq!(
        store.shape_by_external_id(tdsearch_store::DEFAULT_COLLECTION, "sku-1").unwrap(),
        Some(a)
    );
    assert_eq!(store.shape(a).unwrap().unwrap().external_id.as_deref(), Some("sku-1"));
    assert_eq!(store.submit(with(1, "sku-1")).unwrap(), Submitted::Duplicate { shape_id: a });
    assert_eq!(store.submit(with(1, "sku-9")).unwrap(), Submitted::Duplicate { shape_id: a });
    assert_eq!(
        store.shape_by_external_id(tdsearch_store::DEFAULT_COLLECTION, "sku-9").unwrap(),
        None,
        "a duplicate registers nothing"
    );
    match store.submit(with(2, "sku-1")) {
        Err(StoreError::ExternalIdTaken { external_id, shape }) => {
            assert_eq!((external_id.as_str(), shape), ("sku-1", a));
        }
        other => panic!("other geometry under a taken id: {other:?}"),
    }
    assert_eq!(store.shape_count().unwrap(), 1, "the refused one wrote nothing");
    for bad in ["", "a\nb", &"x".repeat(257)] {
        assert!(matches!(store.submit(with(3, bad)), Err(StoreError::Invalid(_))), "{bad:?}");
    }
    assert_consistent(&store);
    let mut snap = Vec::new();
    store.snapshot(&mut snap).unwrap();
    let into = tempfile::tempdir().unwrap();
    let (restored, _) = Store::restore(snap.as_slice(), &into.path().join("r")).unwrap();
    assert_eq!(
        restored.shape_by_external_id(tdsearch_store::DEFAULT_COLLECTION, "sku-1").unwrap(),
        Some(a),
        "a snapshot keeps it"
    );
    assert_consistent(&restored);
    assert!(store.delete_shape(a).unwrap());
    assert_eq!(
        store.shape_by_external_id(tdsearch_store::DEFAULT_COLLECTION, "sku-1").unwrap(),
        None
    );
    assert!(matches!(store.submit(with(2, "sku-1")).unwrap(), Submitted::Enqueued { .. }));
    assert_consistent(&store);
}

#[test]
fn collections_scope_geometry_external_ids_listing_reindex_and_delete() {
    use tdsearch_store::{CollectionRecord, DEFAULT_COLLECTION};
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let parts = common::parts(&store, "d2-test");
    assert!(matches!(store.create_collection(&parts), Err(StoreError::CollectionExists(_))));
    let named = |name: &str| CollectionRecord { name: name.into(), ..parts.clone() };
    assert!(matches!(
        store.create_collection(&named(DEFAULT_COLLECTION)),
        Err(StoreError::CollectionExists(_))
    ));
    for bad in ["", "Parts", "a b", "-x", "a/b", &"x".repeat(65)] {
        assert!(
            matches!(store.create_collection(&named(bad)), Err(StoreError::Invalid(_))),
            "{bad:?}"
        );
    }
    assert_eq!(store.collections().unwrap(), vec![parts.clone()]);
    assert_eq!(store.collection("parts").unwrap(), Some(parts.clone()));
    assert_eq!(store.collection(DEFAULT_COLLECTION).unwrap(), None);

    let into = |n: u64, coll: &str, x: Option<&str>| {
        let mut r = shape(&store, n, Some("bolt"));
        r.collection = coll.into();
        r.external_id = x.map(str::to_owned);
        if coll == "parts" {
            r.descriptor_id = "d2-test".into();
        }
        r
    };
    let new = |r| match store.submit(r).unwrap() {
        Submitted::Enqueued { shape_id, .. } => shape_id,
        d => panic!("expected a new shape, got {d:?}"),
    };
    // The same geometry and the same external id in two collections are two shapes.
    let a = new(into(1, DEFAULT_COLLECTION, Some("sku-1")));
    let b = new(into(1, "parts", Some("sku-1")));
    assert_ne!(a, b);
    assert_eq!(store.submit(into(1, "parts", None)).unwrap(), Submitted::Duplicate { shape_id: b });
    assert!(matches!(
        store.submit(into(2, "parts", Some("sku-1"))),
        Err(StoreError::ExternalIdTaken { shape, .. }) if shape == b
    ));
    assert_eq!(
        store.shape_by_hash("parts", &ContentHash::of(&common::mesh_bytes(1))).unwrap(),
        Some(b)
    );
    assert_eq!(store.shape_by_external_id("parts", "sku-1").unwrap(), Some(b));
    assert_eq!(store.shape_by_external_id(DEFAULT_COLLECTION, "sku-1").unwrap(), Some(a));
    let c = new(into(3, "parts", None));
    // A collection's shapes carry its descriptor; an unknown collection takes none.
    let mut wrong = into(4, "parts", None);
    wrong.descriptor_id = "td-test".into();
    assert!(matches!(store.submit(wrong), Err(StoreError::Invalid(_))));
    assert!(matches!(store.submit(into(4, "nope", None)), Err(StoreError::UnknownCollection(_))));
    assert_consistent(&store);

    let ids = |coll: Option<&str>, label: Option<&str>| {
        let mut v: Vec<ShapeId> =
            store.list_shapes(coll, None, 100, label).unwrap().into_iter().map(|s| s.id).collect();
        v.sort();
        v
    };
    let sorted = |mut v: Vec<ShapeId>| {
        v.sort();
        v
    };
    assert_eq!(ids(Some(DEFAULT_COLLECTION), None), vec![a]);
    assert_eq!(ids(Some("parts"), None), sorted(vec![b, c]));
    assert_eq!(ids(Some("parts"), Some("bolt")), sorted(vec![b, c]));
    assert_eq!(ids(Some(DEFAULT_COLLECTION), Some("bolt")), vec![a]);
    assert_eq!(ids(None, None), sorted(vec![a, b, c]));
    assert!(ids(Some("nope"), None).is_empty());
    // Pages of a collection follow its own cursor.
    let first = store.list_shapes(Some("parts"), None, 1, None).unwrap();
    let second = store.list_shapes(Some("parts"), Some(first[0].id), 1, None).unwrap();
    assert_eq!(sorted(vec![first[0].id, second[0].id]), sorted(vec![b, c]));

    // A reindex re-describes the default collection only.
    assert_eq!(store.requeue_all("td-new").unwrap(), 1);
    assert_eq!(store.shape(b).unwrap().unwrap().descriptor_id, "d2-test");
    assert_consistent(&store);

    // A snapshot keeps collections and their shapes.
    let mut snap = Vec::new();
    store.snapshot(&mut snap).unwrap();
    let to = tempfile::tempdir().unwrap();
    let (restored, _) = Store::restore(snap.as_slice(), &to.path().join("r")).unwrap();
    assert_eq!(restored.collections().unwrap(), vec![parts.clone()]);
    assert_eq!(restored.shape_by_external_id("parts", "sku-1").unwrap(), Some(b));
    assert_consistent(&restored);

    // Deleting the collection deletes its shapes, and keeps the mesh the default one shares.
    assert_eq!(store.delete_collection("parts").unwrap(), Some(2));
    assert_eq!(store.delete_collection("parts").unwrap(), None);
    assert!(matches!(store.delete_collection(DEFAULT_COLLECTION), Err(StoreError::Invalid(_))));
    assert!(store.shape(b).unwrap().is_none() && store.shape(c).unwrap().is_none());
    assert!(store.has_mesh_blob(&ContentHash::of(&common::mesh_bytes(1))).unwrap());
    assert!(!store.has_mesh_blob(&ContentHash::of(&common::mesh_bytes(3))).unwrap());
    assert!(store.collections().unwrap().is_empty());
    assert!(store.orphaned_shapes().unwrap().is_empty());
    assert_eq!(ids(None, None), vec![a]);
    assert_consistent(&store);
}

#[test]
fn a_collection_deleted_half_way_leaves_orphans_that_are_found() {
    use tdsearch_store::CollectionRecord;
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let parts = common::parts(&store, "td-test");
    let mut r = shape(&store, 1, None);
    r.collection = "parts".into();
    let Submitted::Enqueued { shape_id, .. } = store.submit(r).unwrap() else { panic!("new") };
    store.create_collection(&CollectionRecord { name: "other".into(), ..parts }).unwrap();
    assert!(store.orphaned_shapes().unwrap().is_empty());
    store.flush().unwrap();
    drop(store);
    // What a crash right after `delete_collection` removed the record leaves: the collection
    // is gone, its shape is not (written with raw sled, as the crash would leave it).
    {
        // sled's background flusher can hold the file lock a moment after the drop (seen
        // once under load: "could not acquire lock"); wait for it rather than fail.
        let mut tries = 0;
        let db = loop {
            match sled::open(dir.path().join("db")) {
                Ok(db) => break db,
                Err(e) if tries < 100 => {
                    tries += 1;
                    eprintln!("sled open, try {tries}: {e}");
                    std::thread::sleep(std::time::Duration::from_millis(20));
                }
                Err(e) => panic!("sled open: {e}"),
            }
        };
        db.open_tree("collections").unwrap().remove("parts").unwrap();
        db.flush().unwrap();
    }
    let store = Store::open(dir.path()).unwrap();
    assert_eq!(store.orphaned_shapes().unwrap(), vec![shape_id]);
    assert!(!store.check_consistency().unwrap().is_empty(), "an orphan is inconsistent");
    assert!(store.delete_shape(shape_id).unwrap());
    assert!(store.orphaned_shapes().unwrap().is_empty());
    assert_consistent(&store);
}

#[test]
fn submit_requires_the_blob_and_rejects_wrong_hashes() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let mut rec = shape(&store, 1, None);
    rec.mesh_hash = ContentHash::of(b"never stored");
    assert!(matches!(store.submit(rec).unwrap_err(), StoreError::BlobMissing(_)));
    let err = store.put_mesh_blob(&ContentHash::of(b"a"), b"b").unwrap_err();
    assert!(matches!(err, StoreError::HashMismatch { .. }));
    let mut rec = shape(&store, 2, None);
    rec.label = Some("x".repeat(5000));
    assert!(matches!(store.submit(rec).unwrap_err(), StoreError::Invalid(_)));
    assert_eq!(store.shape_count().unwrap(), 0);
    assert_consistent(&store);
}

#[test]
fn fail_records_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let (id, job) = enqueue(&store, 1, None);
    store.claim_job().unwrap().unwrap();
    store.fail_job(job, id, "mesh has no faces").unwrap();
    let s = store.shape(id).unwrap().unwrap();
    assert_eq!(s.status, ShapeStatus::Failed { reason: "mesh has no faces".into() });
    assert_eq!(
        store.job(job).unwrap().unwrap().state,
        JobState::Failed { reason: "mesh has no faces".into() }
    );
    assert!(store.descriptor(id, "td-test").unwrap().is_none());
    // Wrong shape for a job is a typed error.
    let other = ShapeId::random();
    assert!(matches!(
        store.fail_job(job, other, "x").unwrap_err(),
        StoreError::JobShapeMismatch { .. }
    ));
    assert_consistent(&store);
}

#[test]
fn crash_with_a_claimed_job_runs_it_again() {
    let dir = tempfile::tempdir().unwrap();
    let (id, job) = {
        let store = Store::open(dir.path()).unwrap();
        let ids = enqueue(&store, 1, None);
        let c = store.claim_job().unwrap().unwrap();
        assert_eq!(c.job.id, ids.1);
        store.flush().unwrap();
        ids
        // Dropped without completing: the process "died".
    };
    let store = Store::open(dir.path()).unwrap();
    assert_eq!(store.shape(id).unwrap().unwrap().status, ShapeStatus::Queued);
    assert!(store.claim_job().unwrap().is_none(), "in flight until recovered");
    let r = store.recover_jobs(3).unwrap();
    assert_eq!((r.requeued, r.failed), (1, 0));
    assert_eq!(store.pending_count(), 1);
    assert_consistent(&store);
    let c = store.claim_job().unwrap().unwrap();
    assert_eq!((c.job.id, c.job.attempts), (job, 2));
    store.complete_job(job, id, &descriptor(1)).unwrap();
    assert_eq!(store.shape(id).unwrap().unwrap().status, ShapeStatus::Ready);
    assert_consistent(&store);
}

#[test]
fn a_job_that_keeps_killing_the_process_is_failed_by_recovery() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let (id, job) = enqueue(&store, 1, None);
    // max_attempts = 3: the first two crashed claims are requeued, the third is failed.
    for _ in 0..2 {
        store.claim_job().unwrap().unwrap();
        assert_eq!(store.recover_jobs(3).unwrap().requeued, 1);
    }
    store.claim_job().unwrap().unwrap();
    let r = store.recover_jobs(3).unwrap();
    assert_eq!((r.requeued, r.failed), (0, 1));
    assert_eq!(store.pending_count(), 0);
    assert!(matches!(store.job(job).unwrap().unwrap().state, JobState::Failed { .. }));
    assert!(matches!(store.shape(id).unwrap().unwrap().status, ShapeStatus::Failed { .. }));
    assert_consistent(&store);
}

#[test]
fn external_kills_with_several_jobs_in_flight_never_fail_them() {
    // RELIABILITY.md F2: SIGKILLs from outside (deploys, operators) while two workers run must
    // not be blamed on the jobs in flight, however often they happen.
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let (a, _) = enqueue(&store, 1, None);
    let (b, _) = enqueue(&store, 2, None);
    for _ in 0..10 {
        store.claim_job().unwrap().unwrap();
        store.claim_job().unwrap().unwrap();
        let r = store.recover_jobs(3).unwrap();
        assert_eq!((r.requeued, r.failed), (2, 0));
        assert_consistent(&store);
    }
    for id in [a, b] {
        assert_eq!(store.shape(id).unwrap().unwrap().status, ShapeStatus::Queued);
    }
    let c = store.claim_job().unwrap().unwrap();
    assert_eq!(c.job.attempts, 1, "refunded claims do not accumulate");
}

#[test]
fn release_gives_a_job_back_without_counting_it() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let (_, job) = enqueue(&store, 1, None);
    store.claim_job().unwrap().unwrap();
    assert!(store.release_job(job).unwrap());
    assert!(!store.release_job(job).unwrap());
    let c = store.claim_job().unwrap().unwrap();
    assert_eq!(c.job.attempts, 1);
    assert_consistent(&store);
}

#[test]
fn delete_while_queued_drops_the_job() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let rec = shape(&store, 1, Some("dog"));
    let hash = rec.mesh_hash;
    let Submitted::Enqueued { shape_id: id, job_id: job } = store.submit(rec).unwrap() else {
        panic!()
    };
    let (id2, job2) = enqueue(&store, 2, Some("dog"));
    assert!(store.delete_shape(id).unwrap());
    assert!(!store.delete_shape(id).unwrap());
    assert!(store.shape(id).unwrap().is_none());
    assert!(store.shape_by_hash(tdsearch_store::DEFAULT_COLLECTION, &hash).unwrap().is_none());
    assert!(!store.has_mesh_blob(&hash).unwrap());
    assert!(matches!(store.job(job).unwrap().unwrap().state, JobState::Failed { .. }));
    assert_eq!(store.pending_count(), 1);
    assert_eq!(store.list_shapes(None, None, 10, Some("dog")).unwrap().len(), 1);
    // The next claim is the other shape's job.
    let c = store.claim_job().unwrap().unwrap();
    assert_eq!((c.job.id, c.shape.id), (job2, id2));
    // Deleting a shape whose job is in flight: the worker's completion is dropped.
    assert!(store.delete_shape(id2).unwrap());
    assert_eq!(store.complete_job(job2, id2, &descriptor(2)).unwrap(), Finish::Dropped);
    assert!(store.descriptors("td-test").unwrap().is_empty());
    assert_eq!(store.shape_count().unwrap(), 0);
    assert_consistent(&store);
    // The same bytes can be uploaded again after deletion.
    let (id3, _) = enqueue(&store, 1, None);
    assert_ne!(id3, id);
    assert_consistent(&store);
}

#[test]
fn delete_removes_every_descriptor_of_the_shape() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let (id, job) = enqueue(&store, 1, None);
    store.complete_job(job, id, &descriptor(1)).unwrap();
    assert_eq!(store.requeue_all("td-v2").unwrap(), 1);
    let c = store.claim_job().unwrap().unwrap();
    assert_eq!(c.job.descriptor_id, "td-v2");
    store.complete_job(c.job.id, id, &descriptor(2)).unwrap();
    assert_eq!(store.descriptor_ids(id).unwrap(), vec!["td-test".to_owned(), "td-v2".to_owned()]);
    assert_eq!(store.shape(id).unwrap().unwrap().descriptor_id, "td-v2");
    assert!(store.delete_shape(id).unwrap());
    assert!(store.descriptor_ids(id).unwrap().is_empty());
    assert!(store.field(id, "td-v2").unwrap().is_none());
    assert_consistent(&store);
}

#[test]
fn requeue_all_queues_only_what_is_missing() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let (a, ja) = enqueue(&store, 1, None);
    let (b, _jb) = enqueue(&store, 2, None);
    let (c, jc) = enqueue(&store, 3, None);
    store.claim_job().unwrap();
    store.complete_job(ja, a, &descriptor(1)).unwrap();
    store.fail_job(jc, c, "bad").unwrap();
    // Same id: a is ready, b is queued already, c failed and is retried.
    assert_eq!(store.requeue_all("td-test").unwrap(), 1);
    assert_eq!(store.shape(c).unwrap().unwrap().status, ShapeStatus::Queued);
    assert_consistent(&store);
    // New id: all three; b's old job is superseded.
    assert_eq!(store.requeue_all("td-v2").unwrap(), 3);
    assert_eq!(store.pending_count(), 3);
    assert!(store.shape(b).unwrap().unwrap().descriptor_id == "td-v2");
    assert_consistent(&store);
    // Running it again queues nothing.
    assert_eq!(store.requeue_all("td-v2").unwrap(), 0);
    // Back to the first id: a has that descriptor and is Ready again at once.
    store.requeue_all("td-test").unwrap();
    assert_eq!(store.shape(a).unwrap().unwrap().status, ShapeStatus::Ready);
    assert_consistent(&store);
}

#[test]
fn list_pages_with_a_cursor_and_filters_by_label() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let mut all = Vec::new();
    let mut cats = Vec::new();
    for n in 0..25 {
        let label = if n % 3 == 0 { Some("cat") } else { Some("horse") };
        let (id, _) = enqueue(&store, n, label);
        all.push(id);
        if n % 3 == 0 {
            cats.push(id);
        }
    }
    all.sort();
    cats.sort();
    let mut got = Vec::new();
    let mut after = None;
    loop {
        let page = store.list_shapes(None, after, 7, None).unwrap();
        if page.is_empty() {
            break;
        }
        assert!(page.len() <= 7);
        after = page.last().map(|s| s.id);
        got.extend(page.into_iter().map(|s| s.id));
    }
    assert_eq!(got, all);
    let mut got = Vec::new();
    let mut after = None;
    loop {
        let page = store.list_shapes(None, after, 2, Some("cat")).unwrap();
        if page.is_empty() {
            break;
        }
        assert!(page.iter().all(|s| s.label.as_deref() == Some("cat")));
        after = page.last().map(|s| s.id);
        got.extend(page.into_iter().map(|s| s.id));
    }
    assert_eq!(got, cats);
    assert!(store.list_shapes(None, None, 10, Some("zebra")).unwrap().is_empty());
    assert!(store.list_shapes(None, None, 0, None).unwrap().is_empty());
}

#[test]
fn claims_are_fifo_and_exclusive_across_threads() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let mut jobs = Vec::new();
    for n in 0..40 {
        jobs.push(enqueue(&store, n, None).1);
    }
    let first = store.claim_job().unwrap().unwrap();
    assert_eq!(first.job.id, jobs[0]);
    let claimed: Vec<_> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..4)
            .map(|_| {
                s.spawn(|| {
                    let mut mine = Vec::new();
                    while let Some(c) = store.claim_job().unwrap() {
                        mine.push(c.job.id);
                    }
                    mine
                })
            })
            .collect();
        hs.into_iter().flat_map(|h| h.join().unwrap()).collect()
    });
    let mut claimed = claimed;
    claimed.sort();
    let mut expect = jobs[1..].to_vec();
    expect.sort();
    assert_eq!(claimed, expect, "every job claimed exactly once");
    assert_eq!(store.pending_count(), 0);
    assert_consistent(&store);
}

#[test]
fn a_second_open_of_the_same_directory_is_a_lock_error() {
    let dir = tempfile::tempdir().unwrap();
    let _store = Store::open(dir.path()).unwrap();
    let start = std::time::Instant::now();
    let err = Store::open(dir.path()).unwrap_err();
    assert!(err.is_locked(), "{err}");
    assert!(start.elapsed() >= tdsearch_store::LOCK_PATIENCE, "the lock was not waited for");
}

#[test]
fn corrupt_blob_is_detected() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let bytes = common::mesh_bytes(3);
    let hash = ContentHash::of(&bytes);
    store.put_mesh_blob(&hash, &bytes).unwrap();
    store.put_mesh_blob(&hash, &bytes).unwrap(); // idempotent
    let hex = hash.to_string();
    let path = dir.path().join("meshes").join(&hex[..2]).join(&hex);
    std::fs::write(&path, b"tampered").unwrap();
    let err = store.mesh_blob(&hash).unwrap_err();
    assert!(err.is_corruption(), "{err}");
    std::fs::remove_file(&path).unwrap();
    assert!(matches!(store.mesh_blob(&hash).unwrap_err(), StoreError::BlobMissing(_)));
}

/// A stored blob of the right length whose bytes no longer hash to its name (a torn or
/// corrupted file) is replaced by the next put of the same mesh, not trusted for its length.
#[test]
fn a_corrupt_blob_of_the_same_length_is_replaced_on_put() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let bytes = common::mesh_bytes(4);
    let hash = ContentHash::of(&bytes);
    store.put_mesh_blob(&hash, &bytes).unwrap();
    let hex = hash.to_string();
    let path = dir.path().join("meshes").join(&hex[..2]).join(&hex);
    let mut torn = bytes.clone();
    let last = torn.len() - 2;
    torn[last] ^= 0x01;
    std::fs::write(&path, &torn).unwrap();
    assert!(store.mesh_blob(&hash).unwrap_err().is_corruption());
    store.put_mesh_blob(&hash, &bytes).unwrap();
    assert_eq!(store.mesh_blob(&hash).unwrap(), bytes, "the put repaired the file");
}

/// The start-up reads: the shape count is not taken at open (a pass over every record) but
/// on first use, and is right whatever was written before it; `for_each_shape` reads each
/// shape's name, label, collection and metadata in one pass and sets the count;
/// `scan_descriptors` reads every descriptor id and only the wanted ids' values.
#[test]
fn start_up_reads_count_summarise_and_scan_in_one_pass() {
    let dir = tempfile::tempdir().unwrap();
    let mut ids = Vec::new();
    let described = {
        let store = Store::open(dir.path()).unwrap();
        for n in 0..5 {
            ids.push(enqueue(&store, n, (n % 2 == 0).then_some("even")));
        }
        // Two completed under "td-test", then both requeued under "td-new" and one of those
        // completed: "td-test" keeps two descriptors, "td-new" gets one.
        for _ in 0..2 {
            let c = store.claim_job().unwrap().unwrap();
            store.complete_job(c.job.id, c.shape.id, &descriptor(7)).unwrap();
        }
        assert_eq!(store.requeue_all("td-new").unwrap(), 5);
        let c = store.claim_job().unwrap().unwrap();
        store.complete_job(c.job.id, c.shape.id, &descriptor(9)).unwrap();
        store.flush().unwrap();
        c.shape.id
    };
    // Deleted below: not the shape holding the one "td-new" descriptor (which shape that is
    // depends on the random ids' order).
    let deleted = ids.iter().map(|(s, _)| *s).rev().find(|s| *s != described).unwrap();
    // Reopened: writes before the first count are not lost from it.
    let extra = {
        let store = Store::open(dir.path()).unwrap();
        let (extra, _) = enqueue(&store, 100, None);
        assert!(store.delete_shape(deleted).unwrap());
        assert_eq!(store.shape_count().unwrap(), 5, "5 stored + 1 new - 1 deleted");
        assert_consistent(&store);
        store.flush().unwrap();
        extra
    };

    let store = Store::open(dir.path()).unwrap();
    let mut seen = Vec::new();
    let n = store
        .for_each_shape(|s| {
            let full = s.metadata.clone();
            seen.push((
                s.id,
                s.name.map(|n| n.into_owned()),
                s.label.map(|l| l.into_owned()),
                full,
            ));
            assert_eq!(s.collection, tdsearch_store::DEFAULT_COLLECTION);
        })
        .unwrap();
    assert_eq!(n, 5);
    assert_eq!(store.shape_count().unwrap(), 5);
    let mut expect: Vec<ShapeId> =
        ids.iter().map(|(s, _)| *s).filter(|s| *s != deleted).chain([extra]).collect();
    expect.sort();
    assert_eq!(seen.iter().map(|s| s.0).collect::<Vec<_>>(), expect, "every shape, in id order");
    for (id, name, label, metadata) in &seen {
        let rec = store.shape(*id).unwrap().unwrap();
        assert_eq!((&rec.name, &rec.label, &rec.metadata), (name, label, metadata));
    }

    let mut wanted_rows = Vec::new();
    let stored = store
        .scan_descriptors(
            |d| d == "td-new",
            |d, id, v| wanted_rows.push((d.to_owned(), id, v.to_vec())),
        )
        .unwrap();
    assert_eq!(stored, store.stored_descriptor_ids().unwrap());
    assert_eq!(stored.iter().map(String::as_str).collect::<Vec<_>>(), ["td-new", "td-test"]);
    let new: Vec<_> = store.descriptors("td-new").unwrap();
    assert_eq!(new.len(), 1);
    assert_eq!(
        wanted_rows,
        new.into_iter().map(|(id, v)| ("td-new".to_owned(), id, v)).collect::<Vec<_>>()
    );
}

#[test]
fn a_seal_holds_until_the_next_write_from_any_store() {
    use tdsearch_store::{DbSeal, ShapeEdit};
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let (id, _) = enqueue(&store, 1, Some("a"));
    let sealed = store.seal().unwrap();
    // Nothing written: sled's background flushes, and a while later, change nothing.
    std::thread::sleep(std::time::Duration::from_millis(1200));
    assert_eq!(DbSeal::current(dir.path()).unwrap(), sealed);
    drop(store);
    std::thread::sleep(std::time::Duration::from_millis(300));
    assert_eq!(DbSeal::current(dir.path()).unwrap(), sealed, "closing writes nothing");
    let bytes = sealed.to_bytes();
    assert_eq!(DbSeal::from_bytes(&bytes), Some((sealed.clone(), bytes.len())));
    assert!(DbSeal::from_bytes(&[9, 9, 9, 9, 0]).is_none(), "a count beyond the bytes");
    // Reopened (the caller checks the seal before opening) and written: the seal breaks.
    let store = Store::open(dir.path()).unwrap();
    assert!(store.shape(id).unwrap().is_some());
    let edit = ShapeEdit { label: Some(Some("b".into())), ..ShapeEdit::default() };
    store.edit_shape(id, &edit).unwrap();
    store.flush().unwrap();
    assert_ne!(DbSeal::current(dir.path()).unwrap(), sealed, "a write after the seal shows");
}

/// A collection larger than one delete transaction (256 shapes) goes whole: ready and queued
/// shapes, labels, external ids and descriptors, the blobs only it had, the one the default
/// collection shares kept; the default collection's shapes and queue untouched.
#[test]
fn a_collection_of_many_chunks_is_deleted_whole() {
    use tdsearch_store::DEFAULT_COLLECTION;
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    common::parts(&store, "d2-test");
    let submit = |n: u64, coll: &str| {
        let mut r = shape(&store, n, Some(if n % 2 == 0 { "even" } else { "odd" }));
        r.collection = coll.into();
        r.external_id = Some(format!("sku-{n}"));
        if coll == "parts" {
            r.descriptor_id = "d2-test".into();
        }
        match store.submit(r).unwrap() {
            Submitted::Enqueued { shape_id, job_id } => (shape_id, job_id),
            d => panic!("expected a new shape, got {d:?}"),
        }
    };
    let kept: Vec<_> = (0..5).map(|n| submit(n, DEFAULT_COLLECTION)).collect();
    let members: Vec<_> = (3..603).map(|n| submit(n, "parts")).collect();
    for (k, &(shape, job)) in members.iter().enumerate() {
        if k % 3 != 0 {
            store.complete_job(job, shape, &common::descriptor(k as u64)).unwrap();
        }
    }
    assert_eq!(store.shape_count().unwrap(), 605);
    assert_consistent(&store);

    assert_eq!(store.delete_collection("parts").unwrap(), Some(600));
    assert_eq!(store.shape_count().unwrap(), 5);
    assert!(members.iter().all(|&(id, _)| store.shape(id).unwrap().is_none()));
    assert!(kept.iter().all(|&(id, _)| store.shape(id).unwrap().is_some()));
    assert_eq!(store.pending_count(), 5, "the default collection's jobs stay queued");
    for n in [3u64, 4] {
        assert!(store.has_mesh_blob(&ContentHash::of(&common::mesh_bytes(n))).unwrap(), "shared");
    }
    for n in [5u64, 300, 602] {
        assert!(!store.has_mesh_blob(&ContentHash::of(&common::mesh_bytes(n))).unwrap());
    }
    assert!(store.stored_descriptor_ids().unwrap().is_empty());
    assert!(store.orphaned_shapes().unwrap().is_empty());
    assert_consistent(&store);
}
