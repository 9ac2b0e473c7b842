//! Schema upgrades: the v0 fixture in `migrations/fixtures/v0` opens as v1 with every record
//! intact; a database newer than the binary is refused and left untouched.
//!
//! The fixture is generated (once, and committed) by the ignored test `write_v0_fixture`:
//! `cargo test -p tdsearch-store --test upgrade -- --ignored write_v0_fixture`.

use std::path::{Path, PathBuf};

use tdsearch_store::{
    ContentHash, JobId, JobState, ShapeId, ShapeStatus, Store, StoreError, SCHEMA_VERSION,
};

fn fixture(version: u32) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../../migrations/fixtures/v{version}"))
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dest = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &dest);
        } else {
            std::fs::copy(e.path(), &dest).unwrap();
        }
    }
}

const A: ShapeId = ShapeId::from_u128(0x0a0a_0000_0000_0000_0000_0000_0000_0001);
const B: ShapeId = ShapeId::from_u128(0x0b0b_0000_0000_0000_0000_0000_0000_0002);
const C: ShapeId = ShapeId::from_u128(0x0c0c_0000_0000_0000_0000_0000_0000_0003);
const D: ShapeId = ShapeId::from_u128(0x0d0d_0000_0000_0000_0000_0000_0000_0004);
const JA: JobId = JobId::from_u128((1u128 << 64) | 0xaaaa);
const JB: JobId = JobId::from_u128((2u128 << 64) | 0xbbbb);
const JC: JobId = JobId::from_u128((3u128 << 64) | 0xcccc);
const JD: JobId = JobId::from_u128((4u128 << 64) | 0xdddd);

fn mesh(n: u32) -> Vec<u8> {
    format!("OFF\n3 1 0\n0 0 0\n{n} 0 0\n0 1 0\n3 0 1 2\n").into_bytes()
}

fn v0_values() -> Vec<f32> {
    (0..128).map(|i| i as f32 * 0.125 - 3.0).collect()
}

/// Writes the v0 layout with raw sled (what a v0 binary would have left behind).
#[test]
#[ignore = "generates migrations/fixtures/v0; run by hand when the fixture must be rebuilt"]
fn write_v0_fixture() {
    let dir = fixture(0);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let db = sled::Config::new().path(dir.join("db")).open().unwrap();
    let t = |n: &str| db.open_tree(n).unwrap();
    let (shapes, by_hash, descs, fields, jobs, pending, inflight) = (
        t("shapes"),
        t("by_hash"),
        t("descriptors"),
        t("fields"),
        t("jobs"),
        t("pending"),
        t("inflight"),
    );
    let shape_list = [
        (A, 1, Some("cat"), "ready", None, JA, "done"),
        (B, 2, Some("dog"), "queued", None, JB, "pending"),
        (C, 3, None, "failed", Some("mesh has no faces"), JC, "failed"),
        (D, 4, Some("cat"), "queued", None, JD, "pending"),
    ];
    for (id, n, label, status, reason, job, state) in shape_list {
        let bytes = mesh(n);
        let hash = ContentHash::of(&bytes);
        let hex = hash.to_string();
        let bdir = dir.join("meshes").join(&hex[..2]);
        std::fs::create_dir_all(&bdir).unwrap();
        std::fs::write(bdir.join(&hex), &bytes).unwrap();
        let mut s = serde_json::json!({
            "name": format!("shape {n}"),
            "metadata": { "source": "v0 fixture", "n": n },
            "mesh_hash": hex,
            "format": "off",
            "n_vertices": 3,
            "n_faces": 1,
            "created_at_ms": 1_600_000_000_000u64 + u64::from(n),
            "status": status,
            "job_id": job.to_string(),
            "descriptor_id": "td-v0",
        });
        if let Some(l) = label {
            s["label"] = l.into();
        }
        if let Some(r) = reason {
            s["reason"] = r.into();
        }
        shapes.insert(id.as_u128().to_be_bytes(), serde_json::to_vec(&s).unwrap()).unwrap();
        by_hash.insert(hash.as_bytes(), &id.as_u128().to_be_bytes()).unwrap();
        let mut j = serde_json::json!({
            "shape_id": id.to_string(),
            "descriptor_id": "td-v0",
            "state": state,
            "attempts": if id == D { 1 } else { 0 },
            "created_at_ms": 1_600_000_000_000u64 + u64::from(n),
        });
        if let Some(r) = reason {
            j["reason"] = r.into();
        }
        jobs.insert(job.as_u128().to_be_bytes(), serde_json::to_vec(&j).unwrap()).unwrap();
    }
    let mut dkey = A.as_u128().to_be_bytes().to_vec();
    dkey.extend_from_slice(b"td-v0");
    let d = serde_json::json!({ "values": v0_values(), "compute_ms": 12.5 });
    descs.insert(&dkey, serde_json::to_vec(&d).unwrap()).unwrap();
    fields.insert(&dkey, serde_json::to_vec(&[0.5f32, 1.5, 2.5]).unwrap()).unwrap();
    pending.insert(JB.as_u128().to_be_bytes(), &B.as_u128().to_be_bytes()).unwrap();
    inflight.insert(JD.as_u128().to_be_bytes(), &D.as_u128().to_be_bytes()).unwrap();
    db.flush().unwrap();
}

fn check_upgraded(store: &Store) {
    assert_eq!(store.schema_version(), SCHEMA_VERSION);
    let a = store.shape(A).unwrap().unwrap();
    assert_eq!(a.status, ShapeStatus::Ready);
    assert_eq!(a.label.as_deref(), Some("cat"));
    assert_eq!(a.name.as_deref(), Some("shape 1"));
    assert_eq!(a.metadata["source"], "v0 fixture");
    assert_eq!(a.job_id, Some(JA));
    let d = store.descriptor(A, "td-v0").unwrap().unwrap();
    assert_eq!(d.values, v0_values());
    assert_eq!(d.compute_ms, 12.5);
    assert_eq!(d.field, Some(vec![0.5, 1.5, 2.5]));
    assert_eq!(store.descriptors("td-v0").unwrap(), vec![(A, v0_values())]);
    let c = store.shape(C).unwrap().unwrap();
    assert_eq!(c.status, ShapeStatus::Failed { reason: "mesh has no faces".into() });
    assert_eq!(
        store.job(JC).unwrap().unwrap().state,
        JobState::Failed { reason: "mesh has no faces".into() }
    );
    assert_eq!(
        store
            .shape_by_hash(tdsearch_store::DEFAULT_COLLECTION, &ContentHash::of(&mesh(2)))
            .unwrap(),
        Some(B)
    );
    assert_eq!(store.mesh_blob(&ContentHash::of(&mesh(4))).unwrap(), mesh(4));
    // The label index was built by the upgrade.
    let cats: Vec<_> =
        store.list_shapes(None, None, 10, Some("cat")).unwrap().into_iter().map(|s| s.id).collect();
    assert_eq!(cats, vec![A, D]);
    assert_eq!(store.list_shapes(None, None, 10, None).unwrap().len(), 4);
    assert_eq!(store.shape_count().unwrap(), 4);
}

#[test]
fn v0_fixture_upgrades_to_current() {
    let dir = tempfile::tempdir().unwrap();
    copy_dir(&fixture(0), dir.path());
    {
        let store = Store::open(dir.path()).unwrap();
        check_upgraded(&store);
        // D was in flight when the v0 process stopped: recovery queues it again.
        assert_eq!(store.pending_count(), 1);
        assert_eq!(store.recover_jobs(3).unwrap().requeued, 1);
        assert_eq!(store.pending_count(), 2);
        let bad = store.check_consistency().unwrap();
        assert!(bad.is_empty(), "{}", bad.join("\n"));
        // The queue runs in FIFO order: B's job, then D's.
        let first = store.claim_job().unwrap().unwrap();
        assert_eq!(first.job.id, JB);
    }
    // Opening again does not run the upgrade again (or, if it did, changes nothing).
    let store = Store::open(dir.path()).unwrap();
    check_upgraded(&store);
}

#[test]
fn an_interrupted_upgrade_is_finished_on_the_next_open() {
    let dir = tempfile::tempdir().unwrap();
    copy_dir(&fixture(0), dir.path());
    {
        // Simulate a crash in the middle of the v0 -> v1 step: one record already rewritten.
        let db = sled::Config::new().path(dir.path().join("db")).open().unwrap();
        let shapes = db.open_tree("shapes").unwrap();
        let k = A.as_u128().to_be_bytes();
        let v = shapes.get(k).unwrap().unwrap();
        let mut nv = vec![1u8];
        nv.extend_from_slice(&v);
        shapes.insert(k, nv).unwrap();
        db.flush().unwrap();
    }
    let store = Store::open(dir.path()).unwrap();
    check_upgraded(&store);
}

#[test]
fn a_newer_schema_is_refused_and_left_untouched() {
    let dir = tempfile::tempdir().unwrap();
    drop(Store::open(dir.path()).unwrap());
    {
        let db = sled::Config::new().path(dir.path().join("db")).open().unwrap();
        db.open_tree("meta").unwrap().insert("schema_version", &99u32.to_be_bytes()).unwrap();
        db.flush().unwrap();
    }
    match Store::open(dir.path()) {
        Err(StoreError::SchemaTooNew { found: 99, supported }) => {
            assert_eq!(supported, SCHEMA_VERSION)
        }
        other => panic!("expected SchemaTooNew, got {other:?}"),
    }
    let db = sled::Config::new().path(dir.path().join("db")).open().unwrap();
    let v = db.open_tree("meta").unwrap().get("schema_version").unwrap().unwrap();
    assert_eq!(v.as_ref(), &99u32.to_be_bytes());
}

#[test]
fn a_new_database_is_stamped_with_the_current_version() {
    let dir = tempfile::tempdir().unwrap();
    drop(Store::open(dir.path()).unwrap());
    let db = sled::Config::new().path(dir.path().join("db")).open().unwrap();
    let v = db.open_tree("meta").unwrap().get("schema_version").unwrap().unwrap();
    assert_eq!(v.as_ref(), &SCHEMA_VERSION.to_be_bytes());
}
