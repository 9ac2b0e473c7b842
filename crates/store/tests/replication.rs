//! The change log of a primary and the state imports of a replica, on real sled directories:
//! every change to a shape or collection is logged once the log is on, a drained entity's
//! exported state imported into another store gives the same records, descriptors, fields and
//! index entries, and a re-import after an edit or a delete moves them.

mod common;

use std::collections::BTreeSet;

use common::{assert_consistent, descriptor, mesh_bytes, shape};
use tdsearch_store::{
    decode_collection_state, encode_collection_state, Changed, CollectionRecord, ContentHash,
    ShapeEdit, ShapeId, ShapeState, ShapeStatus, Store, Submitted,
};

fn enqueue(store: &Store, n: u64, label: Option<&str>) -> (ShapeId, tdsearch_store::JobId) {
    match store.submit(shape(store, n, label)).unwrap() {
        Submitted::Enqueued { shape_id, job_id } => (shape_id, job_id),
        d => panic!("expected a new shape, got {d:?}"),
    }
}

/// Drains the log: the distinct entities it named, in first-logged order.
fn drain(store: &Store) -> Vec<Changed> {
    let entries = store.changes(10_000).unwrap();
    let seqs: Vec<u64> = entries.iter().map(|(s, _)| *s).collect();
    assert!(seqs.windows(2).all(|w| w[0] < w[1]), "sequences increase: {seqs:?}");
    store.forget_changes(&seqs).unwrap();
    let mut seen = Vec::new();
    for (_, c) in entries {
        if !seen.contains(&c) {
            seen.push(c);
        }
    }
    seen
}

/// Copies the named entities' current states from `primary` to `replica`, as the feed does.
fn replicate(primary: &Store, replica: &Store, changed: &[Changed]) {
    for c in changed {
        match c {
            Changed::Shape(id) => match primary.export_shape(*id).unwrap() {
                Some(state) => {
                    let bytes = state.encode();
                    let back = ShapeState::decode(&bytes).unwrap();
                    assert_eq!(back, state, "the state survives its encoding");
                    let hash = back.record.mesh_hash;
                    replica.put_mesh_blob(&hash, &primary.mesh_blob(&hash).unwrap()).unwrap();
                    replica.import_shape(&back).unwrap();
                }
                None => {
                    replica.delete_shape(*id).unwrap();
                }
            },
            Changed::Collection(name) => match primary.collection(name).unwrap() {
                Some(rec) => {
                    let back = decode_collection_state(&encode_collection_state(&rec)).unwrap();
                    assert_eq!(back, rec);
                    replica.import_collection(&back).unwrap();
                }
                None => {
                    replica.delete_collection(name).unwrap();
                }
            },
        }
    }
}

/// Every shape of `a` is in `b` with the same record and descriptors, and nothing else.
fn assert_same(a: &Store, b: &Store) {
    let list = |s: &Store| s.list_shapes(None, None, 10_000, None).unwrap();
    let (la, lb) = (list(a), list(b));
    assert_eq!(la, lb, "same records");
    for r in &la {
        assert_eq!(a.export_shape(r.id).unwrap(), b.export_shape(r.id).unwrap(), "{}", r.id);
        assert_eq!(b.shape_by_hash(&r.collection, &r.mesh_hash).unwrap(), Some(r.id));
    }
    assert_eq!(a.collections().unwrap(), b.collections().unwrap());
    let labels = |s: &Store, l: &str| -> BTreeSet<ShapeId> {
        s.list_shapes(None, None, 10_000, Some(l)).unwrap().into_iter().map(|r| r.id).collect()
    };
    for l in ["cat", "dog"] {
        assert_eq!(labels(a, l), labels(b, l), "label {l}");
    }
}

#[test]
fn a_replica_built_from_the_change_log_equals_the_primary() {
    let (pd, rd) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let primary = Store::open(pd.path()).unwrap();
    // Before the log is on nothing is logged; turning it on logs everything once.
    let (a, ja) = enqueue(&primary, 1, Some("cat"));
    assert!(!primary.change_log_enabled());
    assert_eq!(primary.change_log_len(), 0);
    primary
        .create_collection(&CollectionRecord {
            name: "parts".into(),
            descriptor_id: "td-test".into(),
            created_at_ms: 5,
        })
        .unwrap();
    assert_eq!(primary.enable_change_log().unwrap(), 2);
    assert_eq!(primary.enable_change_log().unwrap(), 0, "once per data directory");
    let replica = Store::open(rd.path()).unwrap();
    replica.mark_follower("td-test").unwrap();
    let first = drain(&primary);
    assert_eq!(first, vec![Changed::Collection("parts".into()), Changed::Shape(a)]);
    replicate(&primary, &replica, &first);
    assert_same(&primary, &replica);
    assert_consistent(&replica);

    // Each kind of change is logged: submit, completion, edit, failure, retry, a shape in a
    // collection, delete.
    let (b, jb) = enqueue(&primary, 2, Some("dog"));
    let mut in_parts = shape(&primary, 3, None);
    in_parts.collection = "parts".into();
    in_parts.external_id = Some("part-3".into());
    let Submitted::Enqueued { shape_id: c, .. } = primary.submit(in_parts).unwrap() else {
        panic!("not enqueued")
    };
    primary.claim_job().unwrap().unwrap();
    primary.complete_job(ja, a, &descriptor(1)).unwrap();
    primary
        .edit_shape(a, &ShapeEdit { label: Some(Some("dog".into())), ..ShapeEdit::default() })
        .unwrap();
    primary.fail_job(jb, b, "no").unwrap();
    let changed = drain(&primary);
    assert_eq!(changed, vec![Changed::Shape(b), Changed::Shape(c), Changed::Shape(a)]);
    replicate(&primary, &replica, &changed);
    assert_same(&primary, &replica);
    assert_eq!(replica.shape(a).unwrap().unwrap().status, ShapeStatus::Ready);
    assert_eq!(replica.descriptor(a, "td-test").unwrap(), Some(descriptor(1)));
    assert_eq!(replica.shape_by_external_id("parts", "part-3").unwrap(), Some(c));
    assert_consistent(&replica);

    primary.retry_shape(b).unwrap();
    assert!(primary.delete_shape(a).unwrap());
    let changed = drain(&primary);
    assert_eq!(changed, vec![Changed::Shape(b), Changed::Shape(a)]);
    replicate(&primary, &replica, &changed);
    assert_same(&primary, &replica);
    assert!(replica.shape(a).unwrap().is_none());
    assert!(replica.descriptor(a, "td-test").unwrap().is_none());

    primary.delete_collection("parts").unwrap();
    let changed = drain(&primary);
    assert_eq!(changed, vec![Changed::Collection("parts".into()), Changed::Shape(c)]);
    replicate(&primary, &replica, &changed);
    assert_same(&primary, &replica);
    assert_consistent(&replica);

    // The log and a replica's position survive a reopen; the log stays on.
    replica.set_feed_position(41).unwrap();
    replica.flush().unwrap();
    drop((primary, replica));
    let primary = Store::open(pd.path()).unwrap();
    let replica = Store::open(rd.path()).unwrap();
    assert!(primary.change_log_enabled());
    assert_eq!(replica.feed_position().unwrap(), 41);
    assert!(replica.is_follower().unwrap());
    // A change is logged before its transaction and again after it (for a publisher that
    // took the first entry while the transaction ran).
    enqueue(&primary, 9, None);
    assert_eq!(primary.change_log_len(), 2);
}

#[test]
fn a_state_import_needs_its_mesh_and_refuses_damaged_bytes() {
    let (pd, rd) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let primary = Store::open(pd.path()).unwrap();
    let replica = Store::open(rd.path()).unwrap();
    let (a, _) = enqueue(&primary, 1, None);
    let state = primary.export_shape(a).unwrap().unwrap();
    assert!(matches!(
        replica.import_shape(&state),
        Err(tdsearch_store::StoreError::BlobMissing(_))
    ));
    let bytes = state.encode();
    for cut in [0, 5, 21, bytes.len() - 1] {
        assert!(ShapeState::decode(&bytes[..cut]).is_err(), "cut at {cut}");
    }
    let mut longer = bytes.clone();
    longer.push(0);
    assert!(ShapeState::decode(&longer).is_err());
    assert!(decode_collection_state(b"TDSC\x01\x05ab").is_err());
    let hash = ContentHash::of(&mesh_bytes(1));
    replica.put_mesh_blob(&hash, &mesh_bytes(1)).unwrap();
    replica.import_shape(&ShapeState::decode(&bytes).unwrap()).unwrap();
    assert_eq!(replica.shape(a).unwrap(), primary.shape(a).unwrap());
}

/// A waiter on the change log is woken by the next logged change (the feed publisher waits so
/// instead of polling), and returns at once when one was logged after the generation it read.
#[test]
fn a_logged_change_wakes_the_waiting_publisher() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    store.enable_change_log().unwrap();
    let (id, _) = enqueue(&store, 1, None);
    let before = store.log_generation();
    let waiter = {
        let store = store.clone();
        std::thread::spawn(move || {
            let t0 = std::time::Instant::now();
            store.wait_for_logged_change(before, std::time::Duration::from_secs(60));
            t0.elapsed()
        })
    };
    std::thread::sleep(std::time::Duration::from_millis(100));
    let edit = ShapeEdit { label: Some(Some("woken".into())), ..Default::default() };
    store.edit_shape(id, &edit).unwrap();
    let waited = waiter.join().unwrap();
    assert!(waited < std::time::Duration::from_secs(30), "woken by the edit, not the timeout");
    assert!(store.log_generation() > before);
    let t0 = std::time::Instant::now();
    store.wait_for_logged_change(before, std::time::Duration::from_secs(60));
    assert!(t0.elapsed() < std::time::Duration::from_secs(30), "a change since: no wait");
}
