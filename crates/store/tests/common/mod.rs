//! Helpers shared by the store's integration tests.
#![allow(dead_code, unreachable_pub)]

use tdsearch_store::{
    CollectionRecord, ContentHash, ShapeId, ShapeRecord, ShapeStatus, Store, StoredDescriptor,
};

/// Distinct small OFF files (a triangle with coordinates depending on `n`).
pub fn mesh_bytes(n: u64) -> Vec<u8> {
    format!("OFF\n3 1 0\n0 0 0\n{n} 0 0\n0 1 {n}\n3 0 1 2\n").into_bytes()
}

/// Stores the blob and returns a record ready to submit.
pub fn shape(store: &Store, n: u64, label: Option<&str>) -> ShapeRecord {
    let bytes = mesh_bytes(n);
    let hash = ContentHash::of(&bytes);
    store.put_mesh_blob(&hash, &bytes).unwrap();
    ShapeRecord {
        id: ShapeId::random(),
        name: Some(format!("mesh {n}")),
        label: label.map(str::to_owned),
        metadata: serde_json::json!({ "n": n }).as_object().unwrap().clone(),
        external_id: None,
        collection: tdsearch_store::DEFAULT_COLLECTION.to_owned(),
        mesh_hash: hash,
        format: "off".into(),
        n_vertices: 3,
        n_faces: 1,
        created_at_ms: 1_700_000_000_000 + n,
        status: ShapeStatus::Failed { reason: "ignored by submit".into() },
        job_id: None,
        descriptor_id: "td-test".into(),
    }
}

/// Creates the collection `parts` with `descriptor_id` and returns its record.
pub fn parts(store: &Store, descriptor_id: &str) -> CollectionRecord {
    let parts = CollectionRecord {
        name: "parts".into(),
        descriptor_id: descriptor_id.into(),
        created_at_ms: 1,
    };
    store.create_collection(&parts).unwrap();
    parts
}

/// A descriptor derived from `n`.
pub fn descriptor(n: u64) -> StoredDescriptor {
    StoredDescriptor {
        values: (0..128).map(|i| (i as f32 + n as f32) * 0.25).collect(),
        field: Some(vec![n as f32, 1.0, 2.0]),
        compute_ms: 3.5,
    }
}

/// Panics with the list of violations if the store is inconsistent.
pub fn assert_consistent(store: &Store) {
    let bad = store.check_consistency().unwrap();
    assert!(bad.is_empty(), "store inconsistent:\n{}", bad.join("\n"));
}
