//! The engine on a real store: ingest, compute, search, delete, and the refusal of unknown
//! descriptor ids before any scan.

use tdsearch_engine::{prepare_mesh, Engine, EngineError, EngineOptions, Ingested, UploadMeta};
use tdsearch_mesh::primitives::torus;

fn open(dir: &std::path::Path) -> Engine {
    Engine::open(&EngineOptions::new(dir).with_spec("d2/pairs=20000").unwrap()).unwrap()
}

fn ingest(engine: &Engine, major: usize, minor: usize, name: &str) -> Ingested {
    let off = tdsearch_mesh::write_off(&torus(major, minor));
    let prepared = prepare_mesh(&off, None, engine.limits()).unwrap();
    let meta = UploadMeta { name: Some(name.into()), ..UploadMeta::default() };
    engine.ingest(&prepared, meta).unwrap()
}

#[test]
fn ingest_compute_similar_delete() {
    let dir = tempfile::tempdir().unwrap();
    let engine = open(dir.path());
    let a = ingest(&engine, 24, 12, "a").shape_id();
    let b = ingest(&engine, 32, 16, "b").shape_id();
    let c = ingest(&engine, 40, 8, "c").shape_id();
    assert!(
        matches!(ingest(&engine, 24, 12, "again"), Ingested::Duplicate { shape_id } if shape_id == a)
    );
    assert!(matches!(engine.similar(a, 2), Err(EngineError::NotReady(_))), "not ready yet");
    engine.store().flush().unwrap();
    assert_eq!(engine.drain(|_| {}).unwrap(), (3, 0));
    let (id, hits) = engine.similar(a, 5).unwrap();
    assert_eq!(id, engine.spec_id());
    assert_eq!(hits.len(), 2, "itself excluded");
    assert_eq!(hits[0].id, b, "the finer torus of the same proportions is nearest");
    assert!(hits[0].distance <= hits[1].distance);
    assert_eq!(hits[0].name.as_deref(), Some("b"));
    assert!(engine.delete(c).unwrap());
    assert!(!engine.delete(c).unwrap(), "a second delete finds nothing");
    let (_, hits) = engine.similar(a, 5).unwrap();
    assert_eq!(hits.iter().map(|h| h.id).collect::<Vec<_>>(), [b], "a deleted shape is gone");
    assert!(matches!(engine.similar(c, 1), Err(EngineError::NotFound(_))));
    // The index is rebuilt from the store at the next open.
    drop(engine);
    let engine = open(dir.path());
    assert_eq!(engine.indexed(engine.spec_id()), 2);
}

#[test]
fn unknown_descriptor_ids_are_refused_without_a_scan() {
    let dir = tempfile::tempdir().unwrap();
    let engine = open(dir.path());
    let q = vec![0.0f32; tdsearch_descriptor::DIM];
    for i in 0..1000 {
        let id = format!("td/v1/unit/t=0.{i}/k=64/b=128");
        let e = engine.search(&id, &q, 5, None).unwrap_err();
        assert!(matches!(e, EngineError::InvalidParameter(_)), "{e}");
        assert!(!engine.knows_descriptor(&id));
    }
    // Nothing was loaded or kept for them.
    assert_eq!(engine.indexed("td/v1/unit/t=0.1/k=64/b=128"), 0);
    assert!(engine.search(engine.spec_id(), &q, 5, None).unwrap().is_empty());
    assert!(matches!(
        engine.search(engine.spec_id(), &q[..3], 5, None),
        Err(EngineError::InvalidParameter(_))
    ));
}

fn ingest_into(engine: &Engine, coll: &str, major: usize, minor: usize, name: &str) -> Ingested {
    let off = tdsearch_mesh::write_off(&torus(major, minor));
    let prepared = prepare_mesh(&off, None, engine.limits()).unwrap();
    let meta = UploadMeta {
        name: Some(name.into()),
        collection: Some(coll.into()),
        ..UploadMeta::default()
    };
    engine.ingest(&prepared, meta).unwrap()
}

#[test]
fn collections_keep_their_descriptor_and_their_own_neighbours() {
    let dir = tempfile::tempdir().unwrap();
    let engine = open(dir.path());
    // One collection with another descriptor, one with the default's: each searches itself.
    let parts = engine.create_collection("parts", "d2/pairs=10000").unwrap();
    assert!(parts.descriptor_id.starts_with("d2/v1/pairs=10000/"), "{}", parts.descriptor_id);
    let twin = engine.create_collection("twin", engine.spec_id()).unwrap();
    assert_eq!(twin.descriptor_id, engine.spec_id());
    assert!(matches!(engine.create_collection("parts", "d2"), Err(EngineError::Conflict(_))));
    assert!(matches!(engine.create_collection("default", "d2"), Err(EngineError::Conflict(_))));
    assert!(matches!(
        engine.create_collection("Bad Name", "d2"),
        Err(EngineError::InvalidParameter(_))
    ));
    assert!(matches!(engine.create_collection("x", "nope"), Err(EngineError::InvalidParameter(_))));

    let a = ingest(&engine, 24, 12, "a").shape_id();
    let b = ingest(&engine, 32, 16, "b").shape_id();
    let ta = ingest_into(&engine, "twin", 24, 12, "ta").shape_id();
    let tb = ingest_into(&engine, "twin", 40, 8, "tb").shape_id();
    let pa = ingest_into(&engine, "parts", 24, 12, "pa").shape_id();
    let pb = ingest_into(&engine, "parts", 32, 16, "pb").shape_id();
    assert_ne!(a, ta, "the same geometry in another collection is another shape");
    assert!(matches!(
        ingest_into(&engine, "twin", 24, 12, "again"),
        Ingested::Duplicate { shape_id } if shape_id == ta
    ));
    let off = tdsearch_mesh::write_off(&torus(20, 10));
    let prepared = prepare_mesh(&off, None, engine.limits()).unwrap();
    let meta = UploadMeta { collection: Some("nope".into()), ..UploadMeta::default() };
    assert!(matches!(engine.ingest(&prepared, meta), Err(EngineError::NotFound(_))));
    engine.store().flush().unwrap();
    assert_eq!(engine.drain(|_| {}).unwrap(), (6, 0));

    let ids = |hits: Vec<tdsearch_engine::Hit>| hits.into_iter().map(|h| h.id).collect::<Vec<_>>();
    let (d, hits) = engine.similar(a, 10).unwrap();
    assert_eq!((d.as_str(), ids(hits)), (engine.spec_id(), vec![b]));
    let (d, hits) = engine.similar(ta, 10).unwrap();
    assert_eq!((d.as_str(), ids(hits)), (engine.spec_id(), vec![tb]));
    let (d, hits) = engine.similar(pa, 10).unwrap();
    assert_eq!((d, ids(hits)), (parts.descriptor_id.clone(), vec![pb]));
    let counts: Vec<(String, usize)> =
        engine.collections().into_iter().map(|c| (c.name, c.shapes)).collect();
    assert_eq!(counts, [("default".into(), 2), ("parts".into(), 2), ("twin".into(), 2)]);
    assert_eq!(engine.collection_of(pa).unwrap(), "parts");
    // A reindex re-describes the default collection only.
    assert_eq!(engine.reindex().unwrap(), 0);

    // Collections and their indexes come back at the next open.
    drop(engine);
    let engine = open(dir.path());
    let (_, hits) = engine.similar(pb, 10).unwrap();
    assert_eq!(ids(hits), vec![pa]);
    let (_, hits) = engine.similar(tb, 10).unwrap();
    assert_eq!(ids(hits), vec![ta]);
    assert!(matches!(engine.delete_collection("default"), Err(EngineError::Conflict(_))));
    assert_eq!(engine.delete_collection("twin").unwrap(), 2);
    assert!(matches!(engine.delete_collection("twin"), Err(EngineError::NotFound(_))));
    assert!(matches!(engine.similar(ta, 1), Err(EngineError::NotFound(_))));
    let (_, hits) = engine.similar(a, 10).unwrap();
    assert_eq!(ids(hits), vec![b], "the default collection is untouched");
    assert!(engine.store().check_consistency().unwrap().is_empty());
    let names: Vec<String> = engine.collections().into_iter().map(|c| c.name).collect();
    assert_eq!(names, ["default", "parts"]);
}

/// A collection is gone when `start_collection_delete` returns (not found, uploads refused,
/// its shapes out of every search); its shapes leave the store at `finish`, and until then
/// its name cannot be taken again.
#[test]
fn a_deleted_collection_is_gone_at_once_and_its_shapes_follow() {
    let dir = tempfile::tempdir().unwrap();
    let engine = open(dir.path());
    engine.create_collection("parts", engine.spec_id()).unwrap();
    let a = ingest(&engine, 24, 12, "a").shape_id();
    let pa = ingest_into(&engine, "parts", 32, 16, "pa").shape_id();
    let pb = ingest_into(&engine, "parts", 40, 8, "pb").shape_id();
    engine.store().flush().unwrap();
    assert_eq!(engine.drain(|_| {}).unwrap(), (3, 0));

    let q = engine.query_of(a).unwrap().1;
    let all = tdsearch_engine::HitFilter::default();
    let in_parts = || engine.search_where("parts", engine.spec_id(), &q, 10, None, &all);
    assert_eq!(in_parts().unwrap().hits.len(), 2);
    let deletion = engine.start_collection_delete("parts").unwrap();
    assert_eq!((deletion.name(), deletion.shapes()), ("parts", 2));
    assert!(in_parts().unwrap().hits.is_empty(), "out of every search at once");
    assert!(matches!(engine.similar(pa, 5), Err(EngineError::NotFound(_))));
    assert!(matches!(engine.collection("parts"), Err(EngineError::NotFound(_))));
    assert!(matches!(engine.delete_collection("parts"), Err(EngineError::NotFound(_))));
    let off = tdsearch_mesh::write_off(&torus(20, 10));
    let prepared = prepare_mesh(&off, None, engine.limits()).unwrap();
    let meta = UploadMeta { collection: Some("parts".into()), ..UploadMeta::default() };
    assert!(matches!(engine.ingest(&prepared, meta), Err(EngineError::NotFound(_))));
    let hits = engine.search(engine.spec_id(), &q, 10, None).unwrap();
    assert_eq!(hits.iter().map(|h| h.id).collect::<Vec<_>>(), [a], "the default's shape");
    assert!(matches!(engine.create_collection("parts", "d2"), Err(EngineError::Conflict(_))));
    assert!(engine.store().shape(pa).unwrap().is_some(), "still stored until finish");

    assert_eq!(deletion.finish().unwrap(), 2);
    assert!(
        engine.store().shape(pa).unwrap().is_none() && engine.store().shape(pb).unwrap().is_none()
    );
    let again = engine.create_collection("parts", "d2").unwrap();
    assert_eq!(again.shapes, 0, "a new collection, none of the old shapes");
    assert_eq!(engine.store().shape_count().unwrap(), 1);
}

/// A deletion that never finishes (the process stopped) is finished by the next start: the
/// shapes of a collection that does not exist are deleted before anything else.
#[test]
fn a_deletion_cut_short_is_finished_by_the_next_start() {
    let dir = tempfile::tempdir().unwrap();
    let engine = open(dir.path());
    engine.create_collection("parts", engine.spec_id()).unwrap();
    let a = ingest(&engine, 24, 12, "a").shape_id();
    let pa = ingest_into(&engine, "parts", 32, 16, "pa").shape_id();
    engine.store().flush().unwrap();
    assert_eq!(engine.drain(|_| {}).unwrap(), (2, 0));
    let deletion = engine.start_collection_delete("parts").unwrap();
    engine.store().flush().unwrap();
    engine.request_stop();
    assert_eq!(
        deletion.finish().unwrap(),
        0,
        "a stopping engine leaves the rest to the next start"
    );
    assert!(engine.store().shape(pa).unwrap().is_some());
    drop(engine);
    let engine = open(dir.path());
    assert!(engine.store().shape(pa).unwrap().is_none());
    assert!(engine.store().shape(a).unwrap().is_some());
    assert_eq!(engine.collections().len(), 1);
    engine.create_collection("parts", engine.spec_id()).unwrap();
    assert_eq!(engine.collection("parts").unwrap().shapes, 0);
}
