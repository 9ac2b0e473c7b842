//! The approximate index through the engine, on a real store: the graph is built in the
//! background once the collection is large enough, answers with recall against the exact scan,
//! never returns a shape deleted before, during or after its build, and leaves narrow filters and
//! `exact` requests to the exact scan.

use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tdsearch_engine::{
    AnnOptions, Engine, EngineError, EngineOptions, HitFilter, Interest, SearchPath,
};
use tdsearch_store::{
    now_ms, ContentHash, ShapeId, ShapeRecord, ShapeStatus, Store, StoredDescriptor, Submitted,
};

const SPEC: &str = "d2/pairs=20000";
const N: usize = 2000;

/// `N` ready shapes with clustered 128-d descriptors: label `rare` on 1 in 100, else `even` or
/// `odd` (half each).
fn seed(dir: &std::path::Path, descriptor_id: &str) -> Vec<ShapeId> {
    add_shapes(dir, descriptor_id, 0..N, 11)
}

/// Ready shapes `range` (distinct meshes per number) written straight to the store, as
/// [`seed`] does, their vectors drawn around the same 40 centres with `seed`'s noise.
fn add_shapes(
    dir: &std::path::Path,
    descriptor_id: &str,
    range: std::ops::Range<usize>,
    seed: u64,
) -> Vec<ShapeId> {
    let store = Store::open(dir).unwrap();
    let mut centre_rng = ChaCha8Rng::seed_from_u64(11);
    let centres: Vec<Vec<f32>> =
        (0..40).map(|_| (0..128).map(|_| centre_rng.random_range(0.0..1.0)).collect()).collect();
    let mut rng = if seed == 11 { centre_rng } else { ChaCha8Rng::seed_from_u64(seed) };
    let mut ids = Vec::new();
    for i in range {
        let bytes = format!("OFF\n3 1 0\n0 0 0\n{i} 0 0\n0 1 0\n3 0 1 2\n").into_bytes();
        let hash = ContentHash::of(&bytes);
        store.put_mesh_blob(&hash, &bytes).unwrap();
        let label = if i % 100 == 0 {
            "rare"
        } else if i % 2 == 0 {
            "even"
        } else {
            "odd"
        };
        let rec = ShapeRecord {
            id: ShapeId::random(),
            name: Some(format!("s{i}")),
            label: Some(label.into()),
            metadata: Default::default(),
            external_id: None,
            collection: tdsearch_store::DEFAULT_COLLECTION.to_owned(),
            mesh_hash: hash,
            format: "off".into(),
            n_vertices: 3,
            n_faces: 1,
            created_at_ms: now_ms(),
            status: ShapeStatus::Queued,
            job_id: None,
            descriptor_id: descriptor_id.into(),
        };
        let Submitted::Enqueued { shape_id, job_id } = store.submit(rec).unwrap() else {
            panic!("distinct meshes")
        };
        let c = &centres[rng.random_range(0..centres.len())];
        let values: Vec<f32> = c.iter().map(|x| x + rng.random_range(-0.05..0.05)).collect();
        let d = StoredDescriptor { values, field: None, compute_ms: 1.0 };
        store.complete_job(job_id, shape_id, &d).unwrap();
        ids.push(shape_id);
    }
    store.flush().unwrap();
    ids
}

/// A store of [`seed`]'s shapes and the options of an engine that builds a graph once 500
/// are indexed.
fn seeded_graph_store() -> (tempfile::TempDir, EngineOptions, Vec<ShapeId>) {
    let dir = tempfile::tempdir().unwrap();
    let opts = EngineOptions::new(dir.path()).with_spec(SPEC).unwrap();
    let ids = seed(dir.path(), &opts.spec.id());
    let opts =
        EngineOptions { ann: AnnOptions { min_vectors: 500, ..AnnOptions::default() }, ..opts };
    (dir, opts, ids)
}

fn wait_for_graph(engine: &Engine) {
    let start = Instant::now();
    while !engine.has_approximate_index(engine.spec_id()) {
        assert!(start.elapsed() < Duration::from_secs(120), "the graph was never built");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn graph_answers_with_recall_and_never_returns_deleted_shapes() {
    let (_dir, opts, ids) = seeded_graph_store();
    let engine = Engine::open(&opts).unwrap();
    // Deleted while the graph is (most likely) being built: replayed from the log.
    let building = !engine.has_approximate_index(engine.spec_id());
    let mut deleted: Vec<ShapeId> = ids.iter().step_by(97).copied().collect();
    for id in &deleted {
        assert!(engine.delete(*id).unwrap());
    }
    eprintln!("deleted {} shapes while building: {building}", deleted.len());
    wait_for_graph(&engine);

    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (mut found, mut total) = (0usize, 0usize);
    for _ in 0..200 {
        let q = ids[rng.random_range(0..ids.len())];
        if deleted.contains(&q) {
            continue;
        }
        let (_, approx) = engine.similar_where(q, 10, &HitFilter::default()).unwrap();
        let exact = HitFilter { exact: true, ..HitFilter::default() };
        let (_, truth) = engine.similar_where(q, 10, &exact).unwrap();
        assert_eq!(approx.path, SearchPath::Approximate);
        assert_eq!(truth.path, SearchPath::Exact);
        assert_eq!(approx.hits.len(), 10);
        for h in &approx.hits {
            assert!(!deleted.contains(&h.id), "a deleted shape was returned");
            assert_ne!(h.id, q, "the query itself");
        }
        found += approx.hits.iter().filter(|h| truth.hits.iter().any(|t| t.id == h.id)).count();
        total += 10;
    }
    let recall = found as f64 / total as f64;
    eprintln!("recall@10 {recall:.4}");
    assert!(recall >= 0.99, "recall@10 {recall}");

    // Deleted after the build: the nearest neighbours of a shape, then asked again.
    let q = ids[1];
    let (_, before) = engine.similar_where(q, 5, &HitFilter::default()).unwrap();
    for h in &before.hits {
        assert!(engine.delete(h.id).unwrap());
        deleted.push(h.id);
    }
    let (_, after) = engine.similar_where(q, 5, &HitFilter::default()).unwrap();
    assert_eq!(after.hits.len(), 5);
    assert!(after.hits.iter().all(|h| !deleted.contains(&h.id)), "deleted hits came back");

    // A broad filter (half the shapes) runs in the graph; a narrow one (1%) in the exact scan;
    // both return k admitted hits.
    let odd = HitFilter { labels: vec!["odd".into()], ..HitFilter::default() };
    let (_, a) = engine.similar_where(ids[3], 10, &odd).unwrap();
    assert_eq!(a.path, SearchPath::Approximate);
    assert_eq!(a.hits.len(), 10);
    assert!(a.hits.iter().all(|h| h.label.as_deref() == Some("odd")));
    let rare = HitFilter { labels: vec!["rare".into()], ..HitFilter::default() };
    let (_, r) = engine.similar_where(ids[3], 10, &rare).unwrap();
    assert_eq!(r.path, SearchPath::Exact);
    assert_eq!(r.hits.len(), 10);
    assert!(r.hits.iter().all(|h| h.label.as_deref() == Some("rare")));
}

#[test]
fn below_the_threshold_every_answer_is_exact() {
    let dir = tempfile::tempdir().unwrap();
    let opts = EngineOptions::new(dir.path()).with_spec(SPEC).unwrap();
    let ids = seed(dir.path(), &opts.spec.id());
    let opts =
        EngineOptions { ann: AnnOptions { min_vectors: N + 1, ..AnnOptions::default() }, ..opts };
    let engine = Engine::open(&opts).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    assert!(!engine.has_approximate_index(engine.spec_id()));
    let (_, a) = engine.similar_where(ids[0], 10, &HitFilter::default()).unwrap();
    assert_eq!(a.path, SearchPath::Exact);
    assert_eq!(a.hits.len(), 10);
}

/// Exact searches from many threads at once share scans ([`AnnOptions::exact_batch_max`]) and
/// answer exactly what each answers alone; a bad query vector among them fails alone.
#[test]
fn concurrent_exact_searches_share_scans_and_answer_as_alone() {
    let dir = tempfile::tempdir().unwrap();
    let opts = EngineOptions::new(dir.path()).with_spec(SPEC).unwrap();
    let ids = seed(dir.path(), &opts.spec.id());
    let opts =
        EngineOptions { ann: AnnOptions { min_vectors: 0, ..AnnOptions::default() }, ..opts };
    let engine = Engine::open(&opts).unwrap();
    let spec = engine.spec_id().to_owned();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let queries: Vec<(Vec<f32>, usize, Option<ShapeId>)> = (0..240)
        .map(|i| {
            let v: Vec<f32> = (0..128).map(|_| rng.random_range(0.0..1.0)).collect();
            let k = [1usize, 5, 10, 37][i % 4];
            (v, k, (i % 3 == 0).then(|| ids[i]))
        })
        .collect();
    // Alone: one search at a time, each its own scan.
    let alone: Vec<_> =
        queries.iter().map(|(v, k, ex)| engine.search(&spec, v, *k, *ex).unwrap()).collect();
    std::thread::scope(|s| {
        for t in 0..8 {
            let (engine, spec, queries, alone) = (&engine, &spec, &queries, &alone);
            s.spawn(move || {
                for (i, (v, k, ex)) in queries.iter().enumerate().skip(t).step_by(8) {
                    let got = engine.search(spec, v, *k, *ex).unwrap();
                    assert_eq!(&got, &alone[i], "query {i} (k {k})");
                    if i % 10 == 0 {
                        let bad = engine.search(spec, &v[..100], *k, *ex);
                        assert!(bad.is_err(), "a 100-value query vector was answered");
                    }
                }
            });
        }
    });
}

/// The files of the saved graphs (`DATA_DIR/graphs`), sorted: a new save has a new `.usearch`
/// name, so an unchanged list means the graph was loaded, not built again.
fn graph_files(dir: &std::path::Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir.join("graphs"))
        .map(|r| r.map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect())
        .unwrap_or_default();
    v.sort();
    v
}

/// [`Engine::open`], waiting (up to 10 s) while the store is still held by the engine of the
/// previous step, whose background graph thread may be returning.
fn reopen(opts: &EngineOptions) -> Engine {
    let start = Instant::now();
    loop {
        match Engine::open(opts) {
            Ok(e) => return e,
            Err(e)
                if start.elapsed() < Duration::from_secs(10)
                    && e.to_string().contains("in use") =>
            {
                std::thread::sleep(Duration::from_millis(20));
            }
            Err(e) => panic!("{e}"),
        }
    }
}

/// The graph's answers (ids and distances) for `queries`.
fn answers(engine: &Engine, queries: &[ShapeId]) -> Vec<Vec<(ShapeId, f32)>> {
    queries
        .iter()
        .map(|q| {
            let (_, a) = engine.similar_where(*q, 10, &HitFilter::default()).unwrap();
            assert_eq!(a.path, SearchPath::Approximate);
            a.hits.iter().map(|h| (h.id, h.distance)).collect()
        })
        .collect()
}

/// recall@10 of the graph against `exact=true` over `queries`.
fn recall(engine: &Engine, queries: &[ShapeId]) -> f64 {
    let (mut found, mut total) = (0usize, 0usize);
    for q in queries {
        let (_, approx) = engine.similar_where(*q, 10, &HitFilter::default()).unwrap();
        assert_eq!(approx.path, SearchPath::Approximate);
        let exact = HitFilter { exact: true, ..HitFilter::default() };
        let (_, truth) = engine.similar_where(*q, 10, &exact).unwrap();
        found += approx.hits.iter().filter(|h| truth.hits.iter().any(|t| t.id == h.id)).count();
        total += truth.hits.len();
    }
    found as f64 / total as f64
}

/// A graph saved after its build is loaded at the next start (no rebuild: the same files, the
/// same answers); deletes and inserts made after the save (through the engine, through the
/// store while no engine ran, and while the saved graph loads) are reconciled: a deleted shape
/// is never returned, a new one is found.
#[test]
fn the_saved_graph_is_loaded_at_restart_and_reconciled_with_the_store() {
    let (dir, opts, ids) = seeded_graph_store();
    let queries: Vec<ShapeId> = ids.iter().skip(1).step_by(37).copied().collect();
    let before = {
        let engine = reopen(&opts);
        wait_for_graph(&engine);
        answers(&engine, &queries)
    };
    let saved = graph_files(dir.path());
    assert_eq!(saved.len(), 2, "one manifest and one graph file: {saved:?}");

    // Restart, nothing changed: the saved graph answers, exactly as before.
    let mut deleted: Vec<(ShapeId, Vec<f32>)> = Vec::new();
    {
        let engine = reopen(&opts);
        wait_for_graph(&engine);
        assert_eq!(answers(&engine, &queries), before);
        assert_eq!(graph_files(dir.path()), saved, "the graph was built again");
        // Deleted after the save, through the engine.
        for id in ids.iter().skip(5).step_by(50) {
            deleted.push((*id, engine.query_of(*id).unwrap().1));
            assert!(engine.delete(*id).unwrap());
        }
    }
    // Changed while no engine ran: deleted from the store, and new shapes.
    {
        let engine = reopen(&EngineOptions {
            ann: AnnOptions { min_vectors: 0, ..opts.ann },
            ..opts.clone()
        });
        for id in ids.iter().skip(7).step_by(50) {
            deleted.push((*id, engine.query_of(*id).unwrap().1));
        }
    }
    {
        let store = Store::open(dir.path()).unwrap();
        for (id, _) in deleted.iter().skip(40) {
            assert!(store.delete_shape(*id).unwrap());
        }
        store.flush().unwrap();
    }
    let added = add_shapes(dir.path(), &opts.spec.id(), N..N + 30, 12);

    let engine = reopen(&opts);
    // Deleted while the saved graph loads (most likely): replayed from the log.
    for id in ids.iter().skip(9).step_by(50) {
        deleted.push((*id, engine.query_of(*id).unwrap().1));
        assert!(engine.delete(*id).unwrap());
    }
    wait_for_graph(&engine);
    let spec = engine.spec_id().to_owned();
    let gone: std::collections::HashSet<ShapeId> = deleted.iter().map(|(id, _)| *id).collect();
    assert_eq!(gone.len(), 120);
    for (id, v) in &deleted {
        // Its own vector as the query: it would be the nearest if the graph still held it.
        let hits = engine.search(&spec, v, 10, None).unwrap();
        assert_eq!(hits.len(), 10);
        assert!(hits.iter().all(|h| !gone.contains(&h.id)), "deleted shape {id} was returned");
    }
    for id in &added {
        let (_, v) = engine.query_of(*id).unwrap();
        let hits = engine.search(&spec, &v, 10, None).unwrap();
        assert_eq!((hits[0].id, hits[0].distance), (*id, 0.0), "a shape added after the save");
    }
    let live: Vec<ShapeId> = queries.iter().filter(|q| !gone.contains(q)).copied().collect();
    let r = recall(&engine, &live);
    eprintln!("recall@10 after reconciling: {r:.4}");
    assert!(r >= 0.99, "recall@10 {r}");
    // 150 changes, fewer than the 1,000 that make a reconciled graph worth saving again.
    assert_eq!(graph_files(dir.path()), saved);
}

/// A saved graph that cannot be trusted (damaged, built with other parameters, or not a
/// manifest at all) is never served: it is built again, answers with recall, and saved anew.
#[test]
fn a_damaged_or_mismatched_saved_graph_is_rebuilt() {
    let (dir, opts, ids) = seeded_graph_store();
    let queries: Vec<ShapeId> = ids.iter().step_by(23).copied().collect();
    drop({
        let engine = reopen(&opts);
        wait_for_graph(&engine);
        eprintln!("built: recall@10 {:.4}", recall(&engine, &queries));
        engine
    });
    let graphs = dir.path().join("graphs");
    let mut files = graph_files(dir.path());
    type Damage<'a> = &'a dyn Fn(&[String]);
    let damage: [Damage<'_>; 3] = [
        // Bytes of the graph file flipped.
        &|f: &[String]| {
            let p = graphs.join(f.iter().find(|n| n.ends_with(".usearch")).unwrap());
            let mut b = std::fs::read(&p).unwrap();
            let mid = b.len() / 2;
            b[mid..mid + 64].iter_mut().for_each(|x| *x ^= 0xa5);
            std::fs::write(&p, b).unwrap();
        },
        // The manifest truncated.
        &|f: &[String]| {
            let p = graphs.join(f.iter().find(|n| n.ends_with(".meta")).unwrap());
            let b = std::fs::read(&p).unwrap();
            std::fs::write(&p, &b[..b.len() / 3]).unwrap();
        },
        // Not a manifest.
        &|f: &[String]| {
            let p = graphs.join(f.iter().find(|n| n.ends_with(".meta")).unwrap());
            std::fs::write(&p, vec![7u8; 4096]).unwrap();
        },
    ];
    for (i, damage) in damage.iter().enumerate() {
        damage(&files);
        let engine = reopen(&opts);
        wait_for_graph(&engine);
        let r = recall(&engine, &queries);
        eprintln!("damage {i}: rebuilt, recall@10 {r:.4}");
        // A damaged file served would answer far worse, or crash. (The bound was 0.95 while
        // two-thread builds stranded nodes: 0.975 was seen once under load.)
        assert!(r >= 0.99, "damage {i}: recall@10 {r}");
        let now = graph_files(dir.path());
        assert_ne!(now, files, "damage {i}: the damaged graph was not replaced");
        assert_eq!(now.len(), 2, "{now:?}");
        files = now;
    }
    // Other construction parameters than the saved graph's: rebuilt too.
    let m8 = EngineOptions {
        ann: AnnOptions {
            params: tdsearch_index::HnswParams { connectivity: 8, ..opts.ann.params },
            ..opts.ann
        },
        ..opts.clone()
    };
    let engine = reopen(&m8);
    wait_for_graph(&engine);
    assert_ne!(graph_files(dir.path()), files, "a graph of M = 16 was served as M = 8");
}

/// The saved graph of the default collection under `descriptor_id`, loaded as the engine
/// would (the file naming of `tier::GraphFile`: the stem hashes the length-prefixed
/// descriptor id and collection).
fn saved_graph(dir: &std::path::Path, descriptor_id: &str) -> tdsearch_index::HnswIndex<ShapeId> {
    let collection = tdsearch_store::DEFAULT_COLLECTION;
    let mut tag = Vec::new();
    tag.extend_from_slice(&(descriptor_id.len() as u64).to_le_bytes());
    tag.extend_from_slice(descriptor_id.as_bytes());
    tag.extend_from_slice(&(collection.len() as u64).to_le_bytes());
    tag.extend_from_slice(collection.as_bytes());
    let stem = tdsearch_index::stem_of(&tag);
    let params = AnnOptions::default().params;
    tdsearch_index::HnswIndex::load(
        &dir.join("graphs"),
        &stem,
        &tag,
        128,
        params,
        ShapeId::from_u128,
    )
    .unwrap()
}

/// `Engine::save_graphs` (what the server runs at shutdown, after its workers stop) writes a
/// graph that changed since its last save, and only then: the file then holds the changes, so
/// the next start has nothing of them to reconcile.
#[test]
fn a_changed_graph_is_saved_at_shutdown_and_an_unchanged_one_is_not() {
    let (dir, opts, ids) = seeded_graph_store();
    let engine = reopen(&opts);
    wait_for_graph(&engine);
    let built = graph_files(dir.path());
    assert_eq!(engine.save_graphs(), 0, "saved after its build and unchanged since");
    assert_eq!(graph_files(dir.path()), built);

    let gone: Vec<ShapeId> = ids.iter().skip(3).step_by(100).copied().collect();
    for id in &gone {
        assert!(engine.delete(*id).unwrap());
    }
    assert_eq!(saved_graph(dir.path(), engine.spec_id()).len(), N, "the file has the build");
    assert_eq!(engine.save_graphs(), 1);
    let after = graph_files(dir.path());
    assert_ne!(after, built, "a new generation was written");
    let file = saved_graph(dir.path(), engine.spec_id());
    assert_eq!(file.len(), N - gone.len());
    assert!(gone.iter().all(|id| !file.contains(*id)));
    assert_eq!(engine.save_graphs(), 0, "nothing changed since");
    assert_eq!(graph_files(dir.path()), after);
    drop(engine);

    // The next start loads that file; its answers never hold a deleted shape.
    let engine = reopen(&opts);
    wait_for_graph(&engine);
    assert_eq!(graph_files(dir.path()), after, "loaded, not rebuilt or saved again");
    assert_eq!(engine.save_graphs(), 0, "nothing to reconcile, nothing to save");
    let spec = engine.spec_id().to_owned();
    for id in ids.iter().skip(1).step_by(97) {
        let (_, v) = engine.query_of(*id).unwrap();
        let hits = engine.search(&spec, &v, 10, None).unwrap();
        assert!(hits.iter().all(|h| !gone.contains(&h.id)));
    }
}

/// An exact search with a label filter is the brute-force answer among that label's shapes,
/// whichever way it runs: a label of a tenth of the shapes is read directly (below a quarter
/// of the collection), one of half of them by a full scan with the filter; with the graph
/// built and `exact` asked, and without a graph at all.
#[test]
fn exact_label_filtered_answers_are_the_brute_force_ones() {
    let dir = tempfile::tempdir().unwrap();
    let opts = EngineOptions::new(dir.path()).with_spec(SPEC).unwrap();
    let ids = seed(dir.path(), &opts.spec.id());
    for min_vectors in [500, N + 1] {
        let engine =
            reopen(&EngineOptions { ann: AnnOptions { min_vectors, ..opts.ann }, ..opts.clone() });
        if min_vectors == 500 {
            wait_for_graph(&engine);
            // A label on every tenth shape (the `even` ones among them lose theirs).
            for id in ids.iter().skip(1).step_by(10) {
                let edit = tdsearch_store::ShapeEdit {
                    label: Some(Some("tenth".into())),
                    ..Default::default()
                };
                engine.edit(*id, &edit).unwrap();
            }
            // Three shapes relabelled `few`: read through the label's shape set, not the
            // tag column (fewer than 1 in 256 of the shapes).
            for id in [ids[3], ids[500], ids[1700]] {
                let edit = tdsearch_store::ShapeEdit {
                    label: Some(Some("few".into())),
                    ..Default::default()
                };
                engine.edit(id, &edit).unwrap();
            }
        }
        let vectors: Vec<(ShapeId, Vec<f32>)> =
            ids.iter().map(|id| (*id, engine.query_of(*id).unwrap().1)).collect();
        let label_of = |id: ShapeId| engine.store().shape(id).unwrap().unwrap().label;
        let labels: std::collections::HashMap<ShapeId, Option<String>> =
            ids.iter().map(|id| (*id, label_of(*id))).collect();
        // `tenth` and `odd` (10% and about 45%: the tag column), `rare` (1%), `few` (3
        // shapes), a label no shape has; each through the exact path.
        for label in ["tenth", "odd", "rare", "few", "nobody"] {
            let filter =
                HitFilter { labels: vec![label.into()], exact: true, ..HitFilter::default() };
            for q in ids.iter().step_by(211) {
                let qv = &vectors.iter().find(|(id, _)| id == q).unwrap().1;
                let mut truth: Vec<(f32, ShapeId)> = vectors
                    .iter()
                    .filter(|(id, _)| id != q && labels[id].as_deref() == Some(label))
                    // The index's own kernel: the same rounding, so the same order of ties.
                    .map(|(id, v)| (tdsearch_index::l2_squared(qv, v), *id))
                    .collect();
                truth.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                let (_, got) = engine.similar_where(*q, 10, &filter).unwrap();
                assert_eq!(got.path, SearchPath::Exact);
                let got_ids: Vec<ShapeId> = got.hits.iter().map(|h| h.id).collect();
                let want: Vec<ShapeId> = truth.iter().take(10).map(|t| t.1).collect();
                assert_eq!(got_ids, want, "label {label}, graph {}", min_vectors == 500);
            }
        }
    }
}

#[test]
fn a_search_whose_caller_has_stopped_waiting_is_not_run() {
    let (_dir, opts, ids) = seeded_graph_store();
    let engine = Engine::open(&opts).unwrap();
    wait_for_graph(&engine);
    let labels = |l: &str| vec![l.to_string()];
    // Every way a search runs: the graph, the shared exact scan, a rare label's rows, a
    // common label through the graph.
    let kinds = [
        HitFilter::default(),
        HitFilter { exact: true, ..HitFilter::default() },
        HitFilter { labels: labels("rare"), ..HitFilter::default() },
        HitFilter { labels: labels("even"), ..HitFilter::default() },
    ];
    let did = engine.spec_id().to_string();
    for kind in kinds {
        let (interest, waiting) = Interest::guarded();
        let wanted = HitFilter { interest, ..kind.clone() };
        let (_, answer) = engine.similar_where(ids[5], 10, &wanted).unwrap();
        assert_eq!(answer.hits.len(), 10, "{kind:?}: answered while its caller waits");
        drop(waiting);
        let lost = engine.similar_where(ids[5], 10, &wanted);
        assert!(matches!(lost, Err(EngineError::Abandoned(_))), "{kind:?}: {lost:?}");
        let q = engine.query_of(ids[5]).unwrap().1;
        let many =
            engine.search_many("default", &did, &[(q.clone(), None), (q, None)], 10, &wanted);
        assert!(matches!(many, Err(EngineError::Abandoned(_))), "{kind:?}: batch {many:?}");
    }
}
