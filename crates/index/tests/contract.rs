//! The [`VectorIndex`] contract, one suite run against every implementation: the exact
//! [`FlatIndex`], the approximate [`HnswIndex`] with f32 vectors, and an i8 graph re-ranked
//! with an exact copy ([`Reranked`], what the engine serves). Exactness is the flat index's own test
//! (`tests/exact.rs`); here the approximate one must meet the same rules (never a removed or
//! excluded key, only admitted keys, `k` hits when `k` match, typed errors) and a recall bound on
//! clustered vectors like the service's descriptors.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tdsearch_index::{
    AnyIndex, FlatIndex, GraphScalar, HnswIndex, HnswParams, IndexError, Reranked, VectorIndex,
};

const DIM: usize = 16;

fn f32_params() -> HnswParams {
    HnswParams { scalar: GraphScalar::F32, ..HnswParams::default() }
}

fn i8_params() -> HnswParams {
    HnswParams { scalar: GraphScalar::I8, ..HnswParams::default() }
}

fn implementations() -> Vec<(&'static str, Box<dyn VectorIndex<u32>>)> {
    vec![
        ("flat", Box::new(FlatIndex::new(DIM))),
        ("hnsw-f32", Box::new(HnswIndex::new(DIM, f32_params()).unwrap())),
        ("hnsw-i8+exact", Box::new(Reranked::new(DIM, i8_params()).unwrap())),
        ("any-flat", Box::new(AnyIndex::flat(DIM))),
    ]
}

/// Clustered vectors: 20 centres, each vector a centre plus small noise.
fn clustered(n: usize, seed: u64) -> Vec<Vec<f32>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let centres: Vec<Vec<f32>> =
        (0..20).map(|_| (0..DIM).map(|_| rng.random_range(-1.0..1.0)).collect()).collect();
    (0..n)
        .map(|_| {
            let c = &centres[rng.random_range(0..centres.len())];
            c.iter().map(|x| x + rng.random_range(-0.15..0.15)).collect()
        })
        .collect()
}

fn exact_keys(
    data: &[(u32, Vec<f32>)],
    q: &[f32],
    k: usize,
    keep: impl Fn(u32) -> bool,
) -> Vec<u32> {
    let mut d: Vec<(f32, u32)> = data
        .iter()
        .filter(|(key, _)| keep(*key))
        .map(|(key, v)| (v.iter().zip(q).map(|(a, b)| (a - b) * (a - b)).sum(), *key))
        .collect();
    d.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    d.into_iter().take(k).map(|(_, k)| k).collect()
}

#[test]
fn every_implementation_keeps_the_contract() {
    let vs = clustered(3000, 1);
    for (name, mut ix) in implementations() {
        for (i, v) in vs.iter().enumerate() {
            ix.insert(i as u32, v).unwrap();
        }
        assert_eq!(ix.len(), vs.len(), "{name}");
        assert_eq!(ix.dim(), DIM, "{name}");
        assert!(ix.memory_bytes() >= vs.len() * DIM * 4, "{name}: memory counts the vectors");

        // Errors, not panics.
        assert_eq!(
            ix.search(&[0.0; 3], 5, None, None).unwrap_err(),
            IndexError::DimensionMismatch { expected: DIM, got: 3 },
            "{name}"
        );
        let mut nan = vs[0].clone();
        nan[2] = f32::NAN;
        assert_eq!(ix.search(&nan, 5, None, None).unwrap_err(), IndexError::NonFinite, "{name}");
        assert_eq!(ix.insert(99_999, &nan).unwrap_err(), IndexError::NonFinite, "{name}");
        assert!(!ix.contains(99_999), "{name}: a rejected insert leaves nothing");
        assert!(ix.search(&vs[0], 0, None, None).unwrap().is_empty(), "{name}");

        // Exclusion, order, distances.
        for q in [0usize, 17, 2999] {
            let hits = ix.search(&vs[q], 10, Some(q as u32), None).unwrap();
            assert_eq!(hits.len(), 10, "{name}");
            assert!(hits.iter().all(|h| h.key != q as u32), "{name}: the excluded key");
            assert!(hits.windows(2).all(|w| w[0].distance <= w[1].distance), "{name}: order");
            for h in &hits {
                let d: f32 = vs[h.key as usize]
                    .iter()
                    .zip(&vs[q])
                    .map(|(a, b)| (a - b) * (a - b))
                    .sum::<f32>()
                    .sqrt();
                assert!(
                    (h.distance - d).abs() <= 1e-4 * (1.0 + d),
                    "{name}: distance {h:?} vs {d}"
                );
            }
        }

        // Removal: a removed key never comes back, even as its own nearest neighbour.
        for r in (0..3000u32).step_by(3) {
            assert!(ix.remove(r), "{name}");
        }
        assert!(!ix.remove(0), "{name}: removing twice");
        assert_eq!(ix.len(), 2000, "{name}");
        for q in (0..3000usize).step_by(101) {
            let hits = ix.search(&vs[q], 10, None, None).unwrap();
            assert!(hits.iter().all(|h| h.key % 3 != 0), "{name}: a removed key came back");
            assert_eq!(hits.len(), 10, "{name}");
        }

        // Replacement: the new vector is the one found.
        ix.insert(1, &vs[2]).unwrap();
        let hits = ix.search(&vs[2], 2, None, None).unwrap();
        assert!(hits.iter().any(|h| h.key == 1 && h.distance == 0.0), "{name}: {hits:?}");
        ix.insert(1, &vs[1]).unwrap();

        // Filters: only admitted keys, and k of them when k are admitted (here 1 in 10 of the
        // remaining keys, 200).
        let keep = |k: u32| k % 10 == 7;
        for q in [5usize, 50, 500] {
            let hits = ix.search(&vs[q], 10, None, Some(&keep)).unwrap();
            assert_eq!(hits.len(), 10, "{name}: filtered search returns k hits");
            assert!(hits.iter().all(|h| keep(h.key)), "{name}: filtered search admitted a key");
        }
        // A filter that admits fewer than k returns all of them.
        let few = |k: u32| k == 7 || k == 17 || k == 29;
        let hits = ix.search(&vs[0], 10, None, Some(&few)).unwrap();
        let mut got: Vec<u32> = hits.iter().map(|h| h.key).collect();
        got.sort_unstable();
        assert_eq!(got, vec![7, 17, 29], "{name}");
    }
}

/// Recall of the approximate indexes against the exact answer on clustered vectors, as the
/// issue's goal states it (recall@10 >= 0.99), with and without a filter: the f32 graph, and
/// the i8 graph (its map fitted to the data by `build`) re-ranked with the exact copy.
#[test]
fn hnsw_recall_on_clustered_vectors() {
    let vs = clustered(20_000, 2);
    let data: Vec<(u32, Vec<f32>)> =
        vs.iter().cloned().enumerate().map(|(i, v)| (i as u32, v)).collect();
    let mut exact = FlatIndex::new(DIM);
    for (k, v) in &data {
        exact.insert(*k, v).unwrap();
    }
    let build = |params: HnswParams| {
        HnswIndex::build(DIM, params, data.iter().map(|(k, v)| (*k, v.as_slice())), 2).unwrap()
    };
    let implementations: Vec<(&str, Box<dyn VectorIndex<u32>>)> = vec![
        ("hnsw-f32", Box::new(build(f32_params()))),
        ("hnsw-i8+exact", Box::new(Reranked::of(exact, build(i8_params())).unwrap())),
    ];
    for (name, ix) in implementations {
        assert_eq!(ix.len(), vs.len());
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (mut hit, mut hit_f, mut total) = (0usize, 0usize, 0usize);
        let keep = |k: u32| k % 4 == 1;
        for _ in 0..300 {
            let q = rng.random_range(0..vs.len());
            let truth = exact_keys(&data, &vs[q], 10, |k| k != q as u32);
            let got = ix.search(&vs[q], 10, Some(q as u32), None).unwrap();
            hit += got.iter().filter(|h| truth.contains(&h.key)).count();
            let truth_f = exact_keys(&data, &vs[q], 10, |k| k != q as u32 && keep(k));
            let got_f = ix.search(&vs[q], 10, Some(q as u32), Some(&keep)).unwrap();
            hit_f += got_f.iter().filter(|h| truth_f.contains(&h.key)).count();
            total += 10;
        }
        let recall = hit as f64 / total as f64;
        let recall_f = hit_f as f64 / total as f64;
        eprintln!("{name}: recall@10 {recall:.4}, filtered (25%) {recall_f:.4}");
        assert!(recall >= 0.99, "{name}: recall@10 {recall}");
        assert!(recall_f >= 0.99, "{name}: filtered recall@10 {recall_f}");
    }
}

/// usearch's concurrent inserts strand nodes (unum-cloud/USearch#735): on these clustered
/// vectors a 2-thread build left 4-79 of 20,000 that a search for their own vector does not
/// find (`examples/stranded.rs`), in every build. `HnswIndex::insert_many` adds them again:
/// over three 2-thread builds (f32 and i8) 0-1 are left in 12 runs with a busy loop on the
/// cores, 16-18 with the relink call removed.
#[test]
fn concurrent_builds_leave_no_node_its_own_vector_cannot_find() {
    let vs = clustered(20_000, 2);
    let (mut stranded, mut not_found) = (Vec::new(), Vec::new());
    for params in [i8_params(), f32_params(), i8_params()] {
        let mut ix = HnswIndex::build(
            DIM,
            params,
            vs.iter().enumerate().map(|(i, v)| (i as u32, v.as_slice())),
            2,
        )
        .unwrap();
        assert_eq!(ix.len(), vs.len());
        stranded.extend(ix.stranded_slots(2).unwrap().into_iter().map(|s| (params.scalar, s)));
        for (i, v) in vs.iter().enumerate() {
            if !ix.search(v, 4, None, None).unwrap().iter().any(|h| h.key == i as u32) {
                not_found.push((params.scalar, i));
            }
        }
    }
    assert!(stranded.len() <= 8, "stranded slots: {stranded:?}");
    assert!(not_found.len() <= 8, "not found by their own vectors: {not_found:?}");
}

/// The i8 map: one mean and one scale, so code distances are the true ones times the scale
/// (up to rounding), and the graph's own distance estimates are close to the true ones.
#[test]
fn the_i8_map_preserves_l2_up_to_one_scale() {
    let vs = clustered(5_000, 5);
    let refs: Vec<&[f32]> = vs.iter().map(Vec::as_slice).collect();
    let z = tdsearch_index::Quantizer::fit(DIM, &refs);
    assert_eq!(z.mean.len(), DIM);
    let mut worst = 0.0f32;
    for i in (0..vs.len()).step_by(37) {
        let (a, b) = (&vs[i], &vs[(i * 7 + 1) % vs.len()]);
        let d: f32 = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f32>().sqrt();
        let (ca, cb) = (z.encode(a), z.encode(b));
        let dc: f32 = ca
            .iter()
            .zip(&cb)
            .map(|(x, y)| (f32::from(*x) - f32::from(*y)).powi(2))
            .sum::<f32>()
            .sqrt()
            / z.scale;
        // Rounding moves each coordinate by at most half a code: |dc - d| <= sqrt(DIM) / scale.
        let bound = (DIM as f32).sqrt() / z.scale * 1.01;
        worst = worst.max((dc - d).abs() / bound);
        assert!((dc - d).abs() <= bound, "{d} vs {dc} (bound {bound})");
    }
    assert!(worst > 0.0, "the codes are not the vectors");
    // The graph reports those estimates.
    let g = HnswIndex::build(
        DIM,
        i8_params(),
        vs.iter().enumerate().map(|(i, v)| (i as u32, v.as_slice())),
        1,
    )
    .unwrap();
    assert!(g.vector(0).is_none() && g.codes(0).as_deref() == Some(z.encode(&vs[0]).as_slice()));
    for h in g.search(&vs[3], 5, None, None).unwrap() {
        let d: f32 = vs[h.key as usize]
            .iter()
            .zip(&vs[3])
            .map(|(x, y)| (x - y) * (x - y))
            .sum::<f32>()
            .sqrt();
        assert!((h.distance - d).abs() <= (DIM as f32).sqrt() / z.scale * 1.01, "{h:?} vs {d}");
    }
}

/// More concurrent searches than usearch has thread contexts (a server's blocking pool runs
/// hundreds): every one answers, none fails.
#[test]
fn hnsw_serves_more_concurrent_searches_than_it_has_contexts() {
    let vs = clustered(2000, 4);
    let ix = HnswIndex::build(
        DIM,
        HnswParams::default(),
        vs.iter().enumerate().map(|(i, v)| (i as u32, v.as_slice())),
        2,
    )
    .unwrap();
    std::thread::scope(|s| {
        for t in 0..150usize {
            let (ix, vs) = (&ix, &vs);
            s.spawn(move || {
                for i in 0..20 {
                    let q = (t * 20 + i) % vs.len();
                    let hits = ix.search(&vs[q], 10, Some(q as u32), None).unwrap();
                    assert_eq!(hits.len(), 10);
                }
            });
        }
    });
}
