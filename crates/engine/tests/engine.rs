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
