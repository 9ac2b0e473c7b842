//! The index against a brute-force scan: same neighbours, same order, same distances.

use proptest::prelude::*;
use tdsearch_index::{l2_squared, FlatIndex, IndexError, Neighbor};

/// The naive answer: every distance, sorted by (squared distance, key), first k.
fn brute(items: &[(u16, Vec<f32>)], q: &[f32], k: usize, exclude: Option<u16>) -> Vec<(u16, f32)> {
    let mut all: Vec<(f32, u16)> = items
        .iter()
        .filter(|(key, _)| Some(*key) != exclude)
        .map(|(key, v)| (l2_squared(q, v), *key))
        .collect();
    all.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    all.into_iter().take(k).map(|(d, key)| (key, d.sqrt())).collect()
}

fn pairs(n: &[Neighbor<u16>]) -> Vec<(u16, f32)> {
    n.iter().map(|x| (x.key, x.distance)).collect()
}

#[derive(Debug, Clone)]
enum Op {
    Insert(u16, Vec<f32>),
    Remove(u16),
}

fn vec_strategy(dim: usize) -> impl Strategy<Value = Vec<f32>> {
    // Small integer grid values make exact ties common, so the key tie-break is exercised.
    prop::collection::vec((-3i8..=3).prop_map(|x| f32::from(x) * 0.5), dim)
}

fn op_strategy(dim: usize) -> impl Strategy<Value = Op> {
    prop_oneof![
        3 => (0u16..40, vec_strategy(dim)).prop_map(|(k, v)| Op::Insert(k, v)),
        1 => (0u16..40).prop_map(Op::Remove),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn search_equals_brute_force_after_random_inserts_and_removes(
        dim in prop::sample::select(vec![1usize, 3, 16, 17, 40]),
        seed_ops in prop::collection::vec(op_strategy(40), 0..120),
        q in vec_strategy(40),
        k in 0usize..12,
        exclude in prop::option::of(0u16..40),
    ) {
        let mut idx = FlatIndex::new(dim);
        let mut model: Vec<(u16, Vec<f32>)> = Vec::new();
        for op in seed_ops {
            match op {
                Op::Insert(key, v) => {
                    let v = v[..dim].to_vec();
                    idx.insert(key, &v).unwrap();
                    match model.iter_mut().find(|(k2, _)| *k2 == key) {
                        Some(slot) => slot.1 = v,
                        None => model.push((key, v)),
                    }
                }
                Op::Remove(key) => {
                    let had = model.iter().any(|(k2, _)| *k2 == key);
                    prop_assert_eq!(idx.remove(key), had);
                    model.retain(|(k2, _)| *k2 != key);
                }
            }
        }
        prop_assert_eq!(idx.len(), model.len());
        for (key, v) in &model {
            prop_assert_eq!(idx.get(*key), Some(v.as_slice()));
        }
        let q = &q[..dim];
        let got = idx.search(q, k, exclude).unwrap();
        prop_assert_eq!(pairs(&got), brute(&model, q, k, exclude));
        // The batched search answers the same, query by query.
        let qs: Vec<f32> = q.iter().chain(q.iter().rev()).copied().collect();
        let rq: Vec<f32> = q.iter().rev().copied().collect();
        let batch = idx.search_batch(&qs, k, Some(&[exclude, None])).unwrap();
        prop_assert_eq!(pairs(&batch[0]), brute(&model, q, k, exclude));
        prop_assert_eq!(pairs(&batch[1]), brute(&model, &rq, k, None));
    }
}

#[test]
fn batch_crosses_block_boundaries() {
    // More rows than one batch block (512), with random values.
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let dim = 128;
    let mut idx = FlatIndex::new(dim);
    let mut model = Vec::new();
    for key in 0..1500u16 {
        let v: Vec<f32> = (0..dim).map(|_| rng.random::<f32>()).collect();
        idx.insert(key, &v).unwrap();
        model.push((key, v));
    }
    let qs: Vec<f32> = (0..dim * 5).map(|_| rng.random::<f32>()).collect();
    let batch = idx.search_batch(&qs, 10, None).unwrap();
    for (i, q) in qs.chunks_exact(dim).enumerate() {
        assert_eq!(pairs(&batch[i]), brute(&model, q, 10, None));
        assert_eq!(pairs(&idx.search(q, 10, None).unwrap()), brute(&model, q, 10, None));
    }
}

#[test]
fn bad_vectors_are_errors_not_panics() {
    let mut idx = FlatIndex::<u32>::new(4);
    assert_eq!(
        idx.insert(1, &[1.0, 2.0]),
        Err(IndexError::DimensionMismatch { expected: 4, got: 2 })
    );
    assert_eq!(idx.insert(1, &[1.0, f32::NAN, 0.0, 0.0]), Err(IndexError::NonFinite));
    assert_eq!(idx.insert(1, &[1.0, f32::INFINITY, 0.0, 0.0]), Err(IndexError::NonFinite));
    assert!(idx.is_empty());
    assert!(idx.search(&[0.0; 3], 5, None).is_err());
    assert!(idx.search(&[f32::NAN; 4], 5, None).is_err());
    assert!(idx.search_batch(&[0.0; 5], 5, None).is_err());
    assert!(idx.search(&[0.0; 4], 5, None).unwrap().is_empty());
    idx.insert(1, &[0.0; 4]).unwrap();
    assert_eq!(idx.search(&[0.0; 4], usize::MAX, None).unwrap().len(), 1);
    assert!(!idx.remove(2));
}

#[test]
fn search_among_is_the_filtered_scan() {
    let dim = 8;
    let mut idx = FlatIndex::<u32>::new(dim);
    let mut model = Vec::new();
    for i in 0..500u32 {
        let v: Vec<f32> = (0..dim).map(|j| ((i * 31 + j as u32 * 7) % 97) as f32 / 9.0).collect();
        idx.insert(i, &v).unwrap();
        model.push((i as u16, v));
    }
    let keep = |k: u32| k % 7 == 3;
    let candidates: Vec<u32> = (0..600).filter(|k| keep(*k)).collect(); // some not in the index
    for q in [0u32, 10, 499] {
        let qv = idx.get(q).unwrap().to_vec();
        let among = idx.search_among(&qv, 10, Some(3), candidates.iter().copied()).unwrap();
        let scan = idx.search_where(&qv, 10, Some(3), keep).unwrap();
        assert_eq!(among, scan);
    }
    assert!(idx.search_among(&[0.0; 3], 5, None, [1u32]).is_err());
    assert!(idx.search_among(&[0.0; 8], 0, None, [1u32]).unwrap().is_empty());
}
