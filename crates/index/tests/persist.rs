//! Saving and loading an HNSW graph: a loaded graph answers as the saved one did; every damaged
//! or mismatched file is a typed error (never a panic, never a graph); reconciliation makes a
//! stale graph hold exactly the truth's keys and vectors.

use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tdsearch_index::{FlatIndex, GraphScalar, HnswIndex, HnswParams, PersistError};

const DIM: usize = 16;
const TAG: &[u8] = b"descriptor d/collection c";

fn vectors(n: usize, seed: u64) -> Vec<(u128, Vec<f32>)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|i| {
            let key = (u128::from(seed) << 64) | i as u128;
            (key, (0..DIM).map(|_| rng.random_range(0.0..1.0)).collect())
        })
        .collect()
}

fn flat(items: &[(u128, Vec<f32>)]) -> FlatIndex<u128> {
    let mut f = FlatIndex::new(DIM);
    for (k, v) in items {
        f.insert(*k, v).unwrap();
    }
    f
}

fn graph(items: &[(u128, Vec<f32>)]) -> HnswIndex<u128> {
    graph_of(items, HnswParams::default())
}

fn graph_of(items: &[(u128, Vec<f32>)], params: HnswParams) -> HnswIndex<u128> {
    HnswIndex::build(DIM, params, items.iter().map(|(k, v)| (*k, v.as_slice())), 2).unwrap()
}

fn load(dir: &Path, stem: &str) -> Result<HnswIndex<u128>, PersistError> {
    HnswIndex::load(dir, stem, TAG, DIM, HnswParams::default(), |v| v)
}

fn scalars() -> [HnswParams; 2] {
    [GraphScalar::I8, GraphScalar::F32].map(|scalar| HnswParams { scalar, ..HnswParams::default() })
}

fn files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

fn usearch_file(dir: &Path) -> std::path::PathBuf {
    let name = files(dir).into_iter().find(|f| f.ends_with(".usearch")).unwrap();
    dir.join(name)
}

#[test]
fn a_loaded_graph_answers_as_the_saved_one() {
    let dir = tempfile::tempdir().unwrap();
    let items = vectors(3000, 1);
    let mut g = graph(&items);
    // Removals before the save: the removed keys stay gone after the load.
    for (k, _) in items.iter().step_by(10) {
        assert!(g.remove(*k));
    }
    g.save(dir.path(), "g", TAG, |k| k).unwrap();
    let back = load(dir.path(), "g").unwrap();
    assert_eq!(back.len(), g.len());
    let queries = vectors(100, 2);
    for (_, q) in &queries {
        let a = g.search(q, 10, None, None).unwrap();
        let b = back.search(q, 10, None, None).unwrap();
        assert_eq!(a, b);
        assert!(b.iter().all(|n| (n.key as u64) % 10 != 0), "a removed key came back");
    }
    // Saving again replaces the file: one manifest, one graph file.
    back.save(dir.path(), "g", TAG, |k| k).unwrap();
    let names = files(dir.path());
    assert_eq!(names.len(), 2, "{names:?}");
    assert_eq!(load(dir.path(), "g").unwrap().len(), g.len());
}

#[test]
fn damaged_and_mismatched_files_are_errors_not_graphs() {
    let dir = tempfile::tempdir().unwrap();
    let items = vectors(1500, 3);
    let g = graph(&items);
    assert!(matches!(load(dir.path(), "g"), Err(PersistError::Missing)));
    g.save(dir.path(), "g", TAG, |k| k).unwrap();
    let meta = dir.path().join("g.meta");
    let good_meta = std::fs::read(&meta).unwrap();
    let data = usearch_file(dir.path());
    let good_data = std::fs::read(&data).unwrap();

    // Another tag, dimension or construction parameters.
    let other =
        HnswIndex::<u128>::load(dir.path(), "g", b"other", DIM, HnswParams::default(), |v| v);
    assert!(matches!(other, Err(PersistError::Mismatch(_))), "{other:?}");
    let dim = HnswIndex::<u128>::load(dir.path(), "g", TAG, DIM + 1, HnswParams::default(), |v| v);
    assert!(matches!(dim, Err(PersistError::Mismatch(_))), "{dim:?}");
    let m8 = HnswParams { connectivity: 8, ..HnswParams::default() };
    let params = HnswIndex::<u128>::load(dir.path(), "g", TAG, DIM, m8, |v| v);
    assert!(matches!(params, Err(PersistError::Mismatch(_))), "{params:?}");
    // Another search ef is not a mismatch: it is applied.
    let ef = HnswParams { expansion_search: 10, ..HnswParams::default() };
    assert!(HnswIndex::<u128>::load(dir.path(), "g", TAG, DIM, ef, |v| v).is_ok());
    // Another scalar type (the default graph is i8).
    let f32s = HnswParams { scalar: GraphScalar::F32, ..HnswParams::default() };
    let scalar = HnswIndex::<u128>::load(dir.path(), "g", TAG, DIM, f32s, |v| v);
    assert!(matches!(scalar, Err(PersistError::Mismatch(_))), "{scalar:?}");

    // Every single flipped byte of the graph file, a sample of positions.
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for _ in 0..40 {
        let mut bad = good_data.clone();
        let at = rng.random_range(0..bad.len());
        bad[at] ^= 1 << rng.random_range(0..8);
        std::fs::write(&data, &bad).unwrap();
        let r = load(dir.path(), "g");
        assert!(matches!(r, Err(PersistError::Corrupt(_))), "byte {at}: {r:?}");
    }
    // Truncated, empty, missing.
    for len in [0, 10, good_data.len() / 2, good_data.len() - 1] {
        std::fs::write(&data, &good_data[..len]).unwrap();
        assert!(matches!(load(dir.path(), "g"), Err(PersistError::Corrupt(_))), "length {len}");
    }
    std::fs::remove_file(&data).unwrap();
    assert!(matches!(load(dir.path(), "g"), Err(PersistError::Corrupt(_))));
    std::fs::write(&data, &good_data).unwrap();
    assert!(load(dir.path(), "g").is_ok());

    // The manifest: flipped bytes, truncation, garbage.
    for at in [0, 9, 20, good_meta.len() / 2, good_meta.len() - 1] {
        let mut bad = good_meta.clone();
        bad[at] ^= 0x40;
        std::fs::write(&meta, &bad).unwrap();
        let r = load(dir.path(), "g");
        assert!(matches!(r, Err(PersistError::Corrupt(_))), "manifest byte {at}: {r:?}");
    }
    for len in [0, 5, 31, 32, 100, good_meta.len() - 1] {
        std::fs::write(&meta, &good_meta[..len]).unwrap();
        assert!(matches!(load(dir.path(), "g"), Err(PersistError::Corrupt(_))), "length {len}");
    }
    std::fs::write(&meta, b"not a manifest at all, but longer than a hash is").unwrap();
    assert!(matches!(load(dir.path(), "g"), Err(PersistError::Corrupt(_))));
    std::fs::write(&meta, &good_meta).unwrap();
    assert_eq!(load(dir.path(), "g").unwrap().len(), g.len());
}

#[test]
fn an_interrupted_save_leaves_the_previous_one_loadable() {
    let dir = tempfile::tempdir().unwrap();
    let first = vectors(1200, 5);
    let g = graph(&first);
    g.save(dir.path(), "g", TAG, |k| k).unwrap();
    // A save that died after writing its graph file and a temporary manifest: neither is
    // committed, so the first save loads.
    let second = graph(&vectors(1300, 6));
    let other = tempfile::tempdir().unwrap();
    second.save(other.path(), "g", TAG, |k| k).unwrap();
    let orphan = usearch_file(other.path());
    std::fs::copy(&orphan, dir.path().join("g.00000000000000ff.usearch")).unwrap();
    std::fs::write(dir.path().join("g.meta.tmp"), b"half a manifest").unwrap();
    let back = load(dir.path(), "g").unwrap();
    assert_eq!(back.len(), 1200);
    // The next save cleans the leftover graph file up.
    back.save(dir.path(), "g", TAG, |k| k).unwrap();
    assert_eq!(files(dir.path()).iter().filter(|f| f.ends_with(".usearch")).count(), 1);
}

#[test]
fn reconcile_makes_a_stale_graph_hold_exactly_the_truth() {
    for params in scalars() {
        reconcile_case(params);
    }
}

fn reconcile_case(params: HnswParams) {
    let dir = tempfile::tempdir().unwrap();
    let old = vectors(2000, 7);
    graph_of(&old, params).save(dir.path(), "g", TAG, |k| k).unwrap();
    // Since the save: 150 removed, 100 added, 50 changed.
    let mut now: Vec<(u128, Vec<f32>)> = old[150..].to_vec();
    now.extend(vectors(100, 8));
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for (_, v) in now.iter_mut().take(50) {
        v.iter_mut().for_each(|x| *x = rng.random_range(0.0..1.0));
    }
    let truth = flat(&now);
    let mut g = HnswIndex::load(dir.path(), "g", TAG, DIM, params, |v| v).unwrap();
    assert_eq!(g.params().scalar, params.scalar);
    // Too many changes for the limit: nothing changes.
    assert_eq!(g.reconcile(&truth, 2, 299).unwrap(), None);
    assert_eq!(g.len(), 2000);
    let r = g.reconcile(&truth, 2, 300).unwrap().unwrap();
    assert_eq!((r.removed, r.inserted, r.replaced), (150, 100, 50));
    assert_eq!(g.len(), truth.len());
    for (k, v) in &now {
        match g.quantizer() {
            None => assert_eq!(g.vector(*k).as_deref(), Some(v.as_slice())),
            Some(z) => assert_eq!(g.codes(*k), Some(z.encode(v))),
        }
    }
    for (k, _) in &old[..150] {
        assert!(!g.contains(*k));
    }
    // Searches never return a removed key and find the changed and inserted vectors.
    for (k, v) in now.iter().take(50).chain(now.iter().rev().take(100)) {
        let hits = g.search(v, 10, None, None).unwrap();
        assert_eq!(hits[0].key, *k);
        assert_eq!(hits[0].distance, 0.0);
    }
    for (_, q) in &vectors(200, 10) {
        let hits = g.search(q, 20, None, None).unwrap();
        assert!(hits.iter().all(|n| truth.contains(n.key)));
    }
    // Reconciled again: nothing to do.
    assert_eq!(g.reconcile(&truth, 2, 0).unwrap().unwrap().changes(), 0);
}
