//! Snapshots of a running store: a restored store holds exactly what the original held at the
//! moment of the snapshot, also while other threads write; a damaged file restores nothing.

mod common;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use common::{assert_consistent, descriptor, shape};
use tdsearch_store::{ShapeEdit, ShapeStatus, Store, StoreError, Submitted};

/// Everything a client can read of a store, in a comparable form.
fn contents(store: &Store) -> String {
    let mut out = String::new();
    for rec in store.list_shapes(None, None, usize::MAX, None).unwrap() {
        out += &format!("{rec:?}\n");
        out += &format!("  mesh {:?}\n", store.mesh_blob(&rec.mesh_hash).unwrap().len());
        for d in store.descriptor_ids(rec.id).unwrap() {
            out += &format!("  {d}: {:?}\n", store.descriptor(rec.id, &d).unwrap());
        }
    }
    for job in store.list_jobs(None, usize::MAX).unwrap() {
        out += &format!("{job:?}\n");
    }
    out += &format!("pending {} shapes {}\n", store.pending_count(), store.shape_count().unwrap());
    out
}

fn enqueue(
    store: &Store,
    n: u64,
    label: Option<&str>,
) -> (tdsearch_store::ShapeId, tdsearch_store::JobId) {
    match store.submit(shape(store, n, label)).unwrap() {
        Submitted::Enqueued { shape_id, job_id } => (shape_id, job_id),
        d => panic!("{d:?}"),
    }
}

#[test]
fn a_restored_snapshot_holds_exactly_the_original() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let (ready, job) = enqueue(&store, 1, Some("cat"));
    let c = store.claim_job().unwrap().unwrap();
    assert_eq!(c.job.id, job);
    store.complete_job(job, ready, &descriptor(1)).unwrap();
    let (failed, fjob) = enqueue(&store, 2, None);
    store.cancel_job(fjob, "cancelled").unwrap();
    let (_queued, _) = enqueue(&store, 3, Some("dog"));
    let (_running, _) = enqueue(&store, 4, None);
    store.claim_job().unwrap().unwrap(); // shape 3's job, in flight
    let edit = ShapeEdit { label: Some(Some("edited".into())), ..Default::default() };
    store.edit_shape(failed, &edit).unwrap();
    store.flush().unwrap();

    let mut file = Vec::new();
    let info = store.snapshot(&mut file).unwrap();
    assert_eq!((info.shapes, info.blobs), (4, 4));
    let before = contents(&store);

    let into = tempfile::tempdir().unwrap();
    let target = into.path().join("restored");
    let (restored, got) = Store::restore(file.as_slice(), &target).unwrap();
    assert_eq!(got, info);
    assert_eq!(contents(&restored), before, "the restored store reads the same");
    assert_consistent(&restored);
    // The job that was in flight is recovered like after a crash, and completes.
    assert_eq!(restored.recover_jobs_isolated().unwrap().requeued, 1);
    assert_eq!(restored.list_shapes(None, None, 10, Some("edited")).unwrap().len(), 1);
    let mut done = 0;
    while let Some(c) = restored.claim_job().unwrap() {
        restored.complete_job(c.job.id, c.shape.id, &descriptor(9)).unwrap();
        done += 1;
    }
    assert_eq!(done, 2, "the queued and the in-flight job");
    assert_eq!(
        restored.shape(failed).unwrap().unwrap().status,
        ShapeStatus::Failed { reason: "cancelled".into() }
    );
    assert_consistent(&restored);
    // The original is untouched by all of this.
    assert_eq!(contents(&store), before);

    // A restore never goes into a directory that holds anything.
    drop(restored);
    assert!(matches!(Store::restore(file.as_slice(), &target), Err(StoreError::Invalid(_))));
}

#[test]
fn a_damaged_snapshot_restores_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    for n in 0..5 {
        enqueue(&store, n, None);
    }
    let mut file = Vec::new();
    store.snapshot(&mut file).unwrap();
    let into = tempfile::tempdir().unwrap();
    let mut cases: Vec<(&str, Vec<u8>)> = vec![
        ("truncated", file[..file.len() / 2].to_vec()),
        ("no checksum", file[..file.len() - 33].to_vec()),
        ("not a snapshot", b"OFF\n3 1 0\n".to_vec()),
        ("empty", Vec::new()),
    ];
    for at in [12, file.len() / 3, file.len() - 40, file.len() - 1] {
        let mut bad = file.clone();
        bad[at] ^= 0x40;
        cases.push(("one byte flipped", bad));
    }
    for (i, (what, bytes)) in cases.into_iter().enumerate() {
        let target = into.path().join(format!("t{i}"));
        let r = Store::restore(bytes.as_slice(), &target);
        assert!(r.is_err(), "{what}: restored anyway");
        assert!(!target.exists(), "{what}: left {} behind", target.display());
    }
}

#[test]
fn snapshots_taken_while_others_write_are_consistent() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let writer = {
        let (store, stop) = (store.clone(), Arc::clone(&stop));
        std::thread::spawn(move || {
            let mut n = 1000;
            while !stop.load(Ordering::Relaxed) {
                let (id, _) = enqueue(&store, n, Some("w"));
                if let Some(c) = store.claim_job().unwrap() {
                    store.complete_job(c.job.id, c.shape.id, &descriptor(n)).unwrap();
                }
                if n % 3 == 0 {
                    store.delete_shape(id).unwrap();
                }
                n += 1;
            }
            n - 1000
        })
    };
    let into = tempfile::tempdir().unwrap();
    for round in 0..8 {
        std::thread::sleep(std::time::Duration::from_millis(20));
        let mut file = Vec::new();
        let info = store.snapshot(&mut file).unwrap();
        let (restored, _) =
            Store::restore(file.as_slice(), &into.path().join(format!("r{round}"))).unwrap();
        assert_eq!(restored.shape_count().unwrap() as u64, info.shapes);
        assert_consistent(&restored);
    }
    stop.store(true, Ordering::Relaxed);
    let written = writer.join().unwrap();
    assert!(written > 8, "the writer ran during the snapshots ({written} shapes)");
}
