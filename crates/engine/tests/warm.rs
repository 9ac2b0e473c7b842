//! The warm start: a clean shutdown's copy of the in-memory state (`Engine::save_warm_start`),
//! read by the next open instead of the store's records only when nothing wrote to the store
//! since; whatever it reads, an engine answers as one that read the store.

use std::path::Path;

use tdsearch_engine::{prepare_mesh, Engine, EngineError, EngineOptions, HitFilter, UploadMeta};
use tdsearch_mesh::primitives::torus;
use tdsearch_store::{ShapeEdit, ShapeId, Store};

const SPEC: &str = "d2/pairs=20000";

fn open(dir: &Path) -> Engine {
    Engine::open(&EngineOptions::new(dir).with_spec(SPEC).unwrap()).unwrap()
}

fn upload(engine: &Engine, i: usize, collection: Option<&str>) -> ShapeId {
    let off = tdsearch_mesh::write_off(&torus(16 + 4 * i, 6 + i % 5));
    let prepared = prepare_mesh(&off, None, engine.limits()).unwrap();
    let mut metadata = serde_json::Map::new();
    metadata.insert("batch".into(), serde_json::Value::from(i % 3));
    let meta = UploadMeta {
        name: Some(format!("torus-{i}")),
        label: (i % 4 != 0).then(|| format!("class-{}", i % 2)),
        metadata,
        collection: collection.map(str::to_owned),
        ..UploadMeta::default()
    };
    engine.ingest(&prepared, meta).unwrap().shape_id()
}

/// A store with shapes in two collections, one queued (never computed), one relabelled, one
/// deleted; returns every id ever made.
fn workload(dir: &Path) -> Vec<ShapeId> {
    let engine = open(dir);
    engine.create_collection("parts", "d2/pairs=10000").unwrap();
    let mut ids: Vec<ShapeId> = (0..9).map(|i| upload(&engine, i, None)).collect();
    ids.extend((9..13).map(|i| upload(&engine, i, Some("parts"))));
    engine.store().flush().unwrap();
    assert_eq!(engine.drain(|_| {}).unwrap(), (13, 0));
    ids.push(upload(&engine, 13, None)); // stays queued
    let relabel = ShapeEdit { label: Some(Some("renamed".into())), ..ShapeEdit::default() };
    engine.edit(ids[2], &relabel).unwrap();
    assert!(engine.delete(ids[5]).unwrap());
    engine.store().flush().unwrap();
    ids
}

/// What a user can see of every shape: its neighbours (names, labels, distances), with a
/// label and a metadata filter, the collections and the count.
fn answers(engine: &Engine, ids: &[ShapeId]) -> Vec<String> {
    let mut out: Vec<String> = ids
        .iter()
        .flat_map(|&id| {
            let filters = [
                HitFilter::default(),
                HitFilter { labels: vec!["class-1".into()], ..HitFilter::default() },
                HitFilter { metadata: vec![("batch".into(), "1".into())], ..HitFilter::default() },
            ];
            filters.map(|f| match engine.similar_where(id, 20, &f) {
                Ok((did, a)) => format!(
                    "{id} {did}: {:?}",
                    a.hits
                        .iter()
                        .map(|h| (h.id, &h.name, &h.label, h.distance))
                        .collect::<Vec<_>>()
                ),
                Err(e) => format!("{id}: {e}"),
            })
        })
        .collect();
    out.extend(engine.collections().iter().map(|c| format!("{c:?}")));
    out.push(format!("count {}", engine.store().shape_count().unwrap()));
    out
}

fn copy_dir(from: &Path, to: &Path) {
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            std::fs::create_dir_all(&target).unwrap();
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

#[test]
fn a_warm_start_answers_as_the_store_does() {
    let dir = tempfile::tempdir().unwrap();
    let ids = workload(dir.path());
    // What an engine that reads the store answers.
    let cold = open(dir.path());
    assert!(!cold.warm_started(), "no clean shutdown wrote a file yet");
    let expected = answers(&cold, &ids);
    assert!(cold.save_warm_start().unwrap() > 0);
    drop(cold);
    assert!(dir.path().join("warm-start").exists());
    let warm = open(dir.path());
    assert!(warm.warm_started());
    assert!(!dir.path().join("warm-start").exists(), "one start at most");
    assert_eq!(answers(&warm, &ids), expected);
    // It goes on working as usual: a write, then the next start reads the store again.
    let new = upload(&warm, 20, Some("parts"));
    warm.store().flush().unwrap();
    assert_eq!(warm.drain(|_| {}).unwrap(), (2, 0), "the queued shape and the new one");
    let after = answers(&warm, &[ids.clone(), vec![new]].concat());
    drop(warm);
    let cold = open(dir.path());
    assert!(!cold.warm_started());
    assert_eq!(answers(&cold, &[ids, vec![new]].concat()), after);
}

#[test]
fn a_write_after_the_shutdown_makes_the_next_start_read_the_store() {
    let dir = tempfile::tempdir().unwrap();
    let ids = workload(dir.path());
    let engine = open(dir.path());
    assert!(engine.save_warm_start().unwrap() > 0);
    drop(engine);
    // Another process (an older binary, `tdsearch import`, ...) deletes a shape and relabels
    // another through the store alone, after the file was written.
    {
        let store = Store::open(dir.path()).unwrap();
        assert!(store.delete_shape(ids[0]).unwrap());
        let edit = ShapeEdit { label: Some(Some("moved".into())), ..ShapeEdit::default() };
        store.edit_shape(ids[1], &edit).unwrap();
        store.flush().unwrap();
    }
    let engine = open(dir.path());
    assert!(!engine.warm_started(), "the file no longer describes the store");
    assert!(engine.similar(ids[0], 5).is_err(), "the deleted shape is gone");
    let (_, hits) = engine.similar(ids[3], 20).unwrap();
    assert!(hits.iter().all(|h| h.id != ids[0]));
    assert!(hits.iter().any(|h| h.id == ids[1] && h.label.as_deref() == Some("moved")));
}

#[test]
fn a_damaged_file_is_not_used() {
    let dir = tempfile::tempdir().unwrap();
    let ids = workload(dir.path());
    let expected = answers(&open(dir.path()), &ids);
    // A byte changed in the middle (the hash), the file cut short, the seal's bytes changed:
    // each start reads the store instead, and answers the same.
    for damage in 0..3 {
        let engine = open(dir.path());
        assert!(!engine.warm_started() || damage == 0);
        assert!(engine.save_warm_start().unwrap() > 0);
        drop(engine);
        let p = dir.path().join("warm-start");
        let mut bytes = std::fs::read(&p).unwrap();
        match damage {
            0 => {
                let at = bytes.len() / 2;
                bytes[at] ^= 0x40;
            }
            1 => bytes.truncate(bytes.len() * 2 / 3),
            _ => bytes[20] ^= 0x01,
        }
        std::fs::write(&p, bytes).unwrap();
        let engine = open(dir.path());
        assert!(!engine.warm_started(), "damage {damage}");
        assert_eq!(answers(&engine, &ids), expected, "damage {damage}");
        assert!(!p.exists());
    }
    // Undamaged, the same file is used (the control).
    let engine = open(dir.path());
    assert!(engine.save_warm_start().unwrap() > 0);
    drop(engine);
    let engine = open(dir.path());
    assert!(engine.warm_started());
    assert_eq!(answers(&engine, &ids), expected);
}

#[test]
fn a_copied_directory_reads_its_store() {
    // `cp -r` of a stopped service's directory: the copy's database files are new files, so
    // its seal differs and the copy reads its store (as it must: it may be changed apart).
    let dir = tempfile::tempdir().unwrap();
    let ids = workload(dir.path());
    let engine = open(dir.path());
    let expected = answers(&engine, &ids);
    assert!(engine.save_warm_start().unwrap() > 0);
    drop(engine);
    let other = tempfile::tempdir().unwrap();
    copy_dir(dir.path(), other.path());
    let copy = open(other.path());
    assert!(!copy.warm_started());
    assert_eq!(answers(&copy, &ids), expected);
}

/// A collection's own descriptor id goes with the collection: refused by the running engine,
/// after a warm start and after a start that reads the store alike (the warm file once kept
/// every id the process had seen, so it stayed searchable, with empty answers, after a warm
/// start only).
#[test]
fn a_deleted_collections_descriptor_is_refused_after_any_start() {
    let dir = tempfile::tempdir().unwrap();
    let engine = open(dir.path());
    let parts = engine.create_collection("parts", "d2/pairs=10000").unwrap().descriptor_id;
    let twin = engine.create_collection("twin", "d2/pairs=10000").unwrap().descriptor_id;
    assert_eq!(parts, twin);
    let kept = upload(&engine, 1, None);
    upload(&engine, 2, Some("parts"));
    engine.store().flush().unwrap();
    assert_eq!(engine.drain(|_| {}).unwrap(), (2, 0));
    assert_eq!(engine.delete_collection("parts").unwrap(), 1);
    assert!(engine.knows_descriptor(&parts), "`twin` still names it");
    assert_eq!(engine.delete_collection("twin").unwrap(), 0);
    engine.store().flush().unwrap();
    let refused = |e: &Engine| {
        let q = vec![0.0f32; tdsearch_descriptor::DIM];
        assert!(!e.knows_descriptor(&parts));
        let err = e.search(&parts, &q, 5, None).unwrap_err();
        assert!(matches!(err, EngineError::InvalidParameter(_)), "{err}");
        assert!(e.knows_descriptor(e.spec_id()));
        assert_eq!(e.similar(kept, 5).unwrap().1.len(), 0, "alone in its collection");
    };
    refused(&engine);
    assert!(engine.save_warm_start().unwrap() > 0);
    drop(engine);
    let warm = open(dir.path());
    assert!(warm.warm_started());
    refused(&warm);
    drop(warm);
    let cold = open(dir.path());
    assert!(!cold.warm_started());
    refused(&cold);
}
