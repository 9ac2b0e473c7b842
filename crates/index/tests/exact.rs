//! The index against a brute-force scan: same neighbours, same order, same distances.

use proptest::prelude::*;
use tdsearch_index::{l2_squared, FlatIndex, IndexError, Neighbor, TagSet};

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
        // Five queries: the matrix-product kernel (grid values: ties everywhere).
        let five: Vec<Vec<f32>> = (0..5)
            .map(|s| q.iter().enumerate().map(|(i, x)| if (i + s) % 3 == 0 { -x } else { *x }).collect())
            .collect();
        let flat: Vec<f32> = five.iter().flatten().copied().collect();
        let ex = [exclude, None, exclude, None, exclude];
        let batch = idx.search_batch(&flat, k, Some(&ex)).unwrap();
        for (i, qi) in five.iter().enumerate() {
            prop_assert_eq!(pairs(&batch[i]), brute(&model, qi, k, ex[i]));
        }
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

/// Many queries at once take the matrix-product kernel (4 or more queries); it must answer
/// exactly what the brute-force scan does, including across its 1,024-row blocks.
#[test]
fn gemm_batch_equals_brute_force_on_random_vectors() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let dim = 128;
    let mut idx = FlatIndex::new(dim);
    let mut model = Vec::new();
    for key in 0..2500u16 {
        let v: Vec<f32> = (0..dim).map(|_| rng.random::<f32>() - 0.5).collect();
        idx.insert(key, &v).unwrap();
        model.push((key, v));
    }
    // Queries near stored vectors (the similar-shape case) and far from all of them.
    let mut qs = Vec::new();
    for i in 0..9usize {
        let base = &model[i * 250].1;
        let scale = if i % 3 == 0 { 10.0 } else { 0.01 };
        qs.extend(base.iter().map(|x| x + scale * (rng.random::<f32>() - 0.5)));
    }
    let excludes: Vec<Option<u16>> = (0..9u16).map(|i| (i % 2 == 0).then_some(i * 250)).collect();
    for k in [1usize, 10, 50] {
        let batch = idx.search_batch(&qs, k, Some(&excludes)).unwrap();
        for (i, q) in qs.chunks_exact(dim).enumerate() {
            assert_eq!(pairs(&batch[i]), brute(&model, q, k, excludes[i]), "query {i}, k {k}");
        }
    }
}

/// Where the expansion |q|^2 + |x|^2 - 2 q.x cancels (vectors far from the origin, close to
/// each other) or ties abound (repeated vectors), the kernel's bound sends the query to the
/// row-by-row scan: still the brute-force answer.
#[test]
fn gemm_batch_is_exact_where_the_expansion_cancels_or_ties() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
    let dim = 16;
    let mut idx = FlatIndex::new(dim);
    let mut model = Vec::new();
    for key in 0..600u16 {
        let v: Vec<f32> = if key < 300 {
            (0..dim).map(|_| 1000.0 + 1e-3 * rng.random::<f32>()).collect()
        } else {
            vec![f32::from(key % 3); dim]
        };
        idx.insert(key, &v).unwrap();
        model.push((key, v));
    }
    let mut qs: Vec<f32> = Vec::new();
    qs.extend((0..dim).map(|_| 1000.0 + 1e-3 * rng.random::<f32>()));
    qs.extend(vec![1.0; dim]);
    qs.extend(vec![1.5; dim]);
    qs.extend(model[7].1.iter().copied());
    qs.extend(vec![0.0; dim]);
    for k in [1usize, 5, 40] {
        let batch = idx.search_batch(&qs, k, None).unwrap();
        for (i, q) in qs.chunks_exact(dim).enumerate() {
            assert_eq!(pairs(&batch[i]), brute(&model, q, k, None), "query {i}, k {k}");
        }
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

#[derive(Debug, Clone)]
enum TagOp {
    Insert(u16, Vec<f32>),
    InsertTagged(u16, Vec<f32>, u32),
    SetTag(u16, u32),
    Remove(u16),
}

fn tag_op_strategy(dim: usize) -> impl Strategy<Value = TagOp> {
    prop_oneof![
        2 => (0u16..40, vec_strategy(dim)).prop_map(|(k, v)| TagOp::Insert(k, v)),
        3 => (0u16..40, vec_strategy(dim), 0u32..70).prop_map(|(k, v, t)| TagOp::InsertTagged(k, v, t)),
        1 => (0u16..40, 0u32..70).prop_map(|(k, t)| TagOp::SetTag(k, t)),
        1 => (0u16..40).prop_map(TagOp::Remove),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    /// Tags follow their rows through replacements, retags and the swap-removes that move
    /// rows, and a tagged search is the brute force over the admitted rows.
    #[test]
    fn search_tagged_equals_brute_force_over_the_admitted_rows(
        ops in prop::collection::vec(tag_op_strategy(16), 0..120),
        q in vec_strategy(16),
        admitted in prop::collection::vec(0u32..70, 0..6),
        k in 0usize..12,
        exclude in prop::option::of(0u16..40),
        with_keep in any::<bool>(),
    ) {
        let mut idx = FlatIndex::new(16);
        // (key, vector, tag)
        let mut model: Vec<(u16, Vec<f32>, u32)> = Vec::new();
        for op in ops {
            match op {
                TagOp::Insert(key, v) => {
                    idx.insert(key, &v).unwrap();
                    match model.iter_mut().find(|e| e.0 == key) {
                        Some(e) => e.1 = v,
                        None => model.push((key, v, 0)),
                    }
                }
                TagOp::InsertTagged(key, v, t) => {
                    idx.insert_tagged(key, &v, t).unwrap();
                    match model.iter_mut().find(|e| e.0 == key) {
                        Some(e) => { e.1 = v; e.2 = t; }
                        None => model.push((key, v, t)),
                    }
                }
                TagOp::SetTag(key, t) => {
                    let had = model.iter().any(|e| e.0 == key);
                    prop_assert_eq!(idx.set_tag(key, t), had);
                    if let Some(e) = model.iter_mut().find(|e| e.0 == key) {
                        e.2 = t;
                    }
                }
                TagOp::Remove(key) => {
                    let had = model.iter().any(|e| e.0 == key);
                    prop_assert_eq!(idx.remove(key), had);
                    model.retain(|e| e.0 != key);
                }
            }
        }
        for (key, _, t) in &model {
            prop_assert_eq!(idx.tag(*key), Some(*t));
        }
        let set = TagSet::of(admitted.iter().copied());
        let keep_fn = |key: u16| key % 3 != 0;
        let keep: Option<&dyn Fn(u16) -> bool> = if with_keep { Some(&keep_fn) } else { None };
        let rows: Vec<(u16, Vec<f32>)> = model
            .iter()
            .filter(|(key, _, t)| admitted.contains(t) && (!with_keep || keep_fn(*key)))
            .map(|(key, v, _)| (*key, v.clone()))
            .collect();
        let got = idx.search_tagged(&q, k, exclude, &set, keep).unwrap();
        prop_assert_eq!(pairs(&got), brute(&rows, &q, k, exclude));
    }
}

/// Both ways [`FlatIndex::search_tagged`] reaches the admitted rows (their tags' lists for a
/// few tags, a pass over the tag column for many) answer as a filtered full scan, after the
/// removals, retags and replacements that move rows between lists and renumber them.
#[test]
fn tagged_search_by_lists_and_by_pass_equals_a_filtered_scan() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let v = |rng: &mut rand_chacha::ChaCha8Rng| -> Vec<f32> {
        (0..16).map(|_| rng.random_range(-1.0..1.0)).collect()
    };
    let mut idx = FlatIndex::new(16);
    for key in 0u32..2000 {
        let x = v(&mut rng);
        idx.insert_tagged(key, &x, key % 10).unwrap();
    }
    for _ in 0..600 {
        let key = rng.random_range(0u32..2000);
        match rng.random_range(0..3) {
            0 => {
                idx.remove(key);
            }
            1 => {
                idx.set_tag(key, rng.random_range(0..12));
            }
            _ => {
                let x = v(&mut rng);
                idx.insert_tagged(key, &x, rng.random_range(0..12)).unwrap();
            }
        }
    }
    for admitted in [vec![3u32], vec![0, 7], vec![11], vec![0, 1, 2, 3, 4, 5], (0..12).collect()] {
        let set = TagSet::of(admitted.iter().copied());
        let counted = idx.keys().iter().filter(|k| admitted.contains(&idx.tag(**k).unwrap()));
        assert_eq!(idx.count_tagged(&set), counted.count(), "tags {admitted:?}");
        let share = idx.count_tagged(&set) as f64 / idx.len() as f64;
        for _ in 0..20 {
            let q = v(&mut rng);
            let exclude = Some(rng.random_range(0u32..2000));
            let got = idx.search_tagged(&q, 10, exclude, &set, None).unwrap();
            let want = idx
                .search_where(&q, 10, exclude, |key| admitted.contains(&idx.tag(key).unwrap()))
                .unwrap();
            assert_eq!(got, want, "tags {admitted:?} ({share:.2} of the rows)");
        }
    }
}

/// [`FlatIndex::set_tags`] puts the rows in tag order (each tag's rows one run, in their old
/// order) and every key keeps its vector and tag: the same answers as the index before, for
/// every kind of search, and later inserts, retags and removals on the ordered index too.
#[test]
fn rows_ordered_by_tag_keep_every_key_vector_and_answer() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let v = |rng: &mut rand_chacha::ChaCha8Rng| -> Vec<f32> {
        (0..12).map(|_| rng.random_range(-1.0..1.0)).collect()
    };
    let (mut ordered, mut unordered) = (FlatIndex::new(12), FlatIndex::new(12));
    let mut tag_of = std::collections::HashMap::new();
    for key in 0u32..1500 {
        let x = v(&mut rng);
        ordered.insert(key, &x).unwrap();
        let tag = rng.random_range(0..9);
        unordered.insert_tagged(key, &x, tag).unwrap();
        tag_of.insert(key, tag);
    }
    let before: Vec<u32> = ordered.keys().to_vec();
    ordered.set_tags(|k| tag_of[&k]);
    let tags: Vec<u32> = ordered.keys().iter().map(|k| ordered.tag(*k).unwrap()).collect();
    assert!(tags.windows(2).all(|w| w[0] <= w[1]), "rows in tag order");
    for t in 0..9 {
        let run: Vec<u32> = ordered.keys().iter().copied().filter(|k| tag_of[k] == t).collect();
        let old: Vec<u32> = before.iter().copied().filter(|k| tag_of[k] == t).collect();
        assert_eq!(run, old, "tag {t}: its rows keep their order");
    }
    let check = |a: &FlatIndex<u32>, b: &FlatIndex<u32>, rng: &mut rand_chacha::ChaCha8Rng| {
        assert_eq!(a.len(), b.len());
        for (key, x) in b.iter() {
            assert_eq!(a.get(key), Some(x), "key {key}");
            assert_eq!(a.tag(key), b.tag(key), "key {key}");
        }
        for admitted in [vec![4u32], vec![0, 8], (0..9).collect()] {
            let set = TagSet::of(admitted.iter().copied());
            for _ in 0..10 {
                let q = v(rng);
                let exclude = Some(rng.random_range(0u32..1500));
                assert_eq!(a.search(&q, 10, exclude), b.search(&q, 10, exclude));
                assert_eq!(
                    a.search_tagged(&q, 10, exclude, &set, None).unwrap(),
                    b.search_tagged(&q, 10, exclude, &set, None).unwrap(),
                    "tags {admitted:?}"
                );
            }
        }
    };
    check(&ordered, &unordered, &mut rng);
    for _ in 0..400 {
        let key = rng.random_range(0u32..1600);
        match rng.random_range(0..3) {
            0 => {
                assert_eq!(ordered.remove(key), unordered.remove(key));
            }
            1 => {
                let t = rng.random_range(0..9);
                assert_eq!(ordered.set_tag(key, t), unordered.set_tag(key, t));
            }
            _ => {
                let (x, t) = (v(&mut rng), rng.random_range(0..9));
                ordered.insert_tagged(key, &x, t).unwrap();
                unordered.insert_tagged(key, &x, t).unwrap();
            }
        }
    }
    check(&ordered, &unordered, &mut rng);
}
