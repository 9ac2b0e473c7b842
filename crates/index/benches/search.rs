//! Exact top-10 search over uniform random 128-d vectors, at 100K and 1M rows.
//!
//! Limits to compare with (../shared/FACTS.md, this machine): one core reads about 14.5 GB/s,
//! so one query over 100K vectors (51 MB) cannot beat ~1.8 ms and over 1M (512 MB) ~35 ms;
//! faiss IndexFlatL2 takes 2.0-2.5 ms / 45 ms. `batch8` and `batch32` answer 8 and 32 queries
//! per pass (the matrix-product kernel with an exact re-rank; reported per query). The first
//! line printed says which instruction set the kernels ran with.
//!
//! `tagged{P}` and `among{P}` answer a label filter that admits P% of the rows (100 labels
//! spread at random, P of them asked): `search_tagged` reads the admitted rows from their
//! tags' lists (up to a quarter of the rows, `TAG_LISTS_BELOW`; above, one pass over the tag
//! column in row order) and their vectors, `search_among` looks every admitted key up (what
//! the exact re-rank of a graph's candidates does).
//!
//! Run: `cargo bench -p tdsearch-index --bench search` (add `-- 100000` to run only 100K).

use criterion::{criterion_main, BenchmarkId, Criterion, Throughput};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;
use std::time::Duration;
use tdsearch_index::{FlatIndex, TagSet};

const DIM: usize = 128;

fn build(n: usize, rng: &mut ChaCha8Rng) -> FlatIndex<u32> {
    let mut idx = FlatIndex::with_capacity(DIM, n);
    let mut v = vec![0f32; DIM];
    for i in 0..n {
        for x in &mut v {
            *x = rng.random::<f32>();
        }
        idx.insert(i as u32, &v).expect("valid vector");
    }
    idx
}

/// The widest x86 instruction set present (what pulp's and faer's dispatch choose).
fn simd_path() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            return "x86-64-v4 (AVX-512)";
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            return "x86-64-v3 (AVX2 + FMA, no AVX-512)";
        }
        "x86-64 baseline (SSE2)"
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        "not x86-64"
    }
}

fn bench(c: &mut Criterion) {
    eprintln!("SIMD path: {}", simd_path());
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for n in [100_000usize, 1_000_000] {
        let mut idx = build(n, &mut rng);
        // Labels 1..=100 at random (a hash of the key).
        let tag_of = |k: u32| (k.wrapping_mul(2_654_435_761) >> 7) % 100 + 1;
        idx.set_tags(tag_of);
        let queries: Vec<f32> = (0..DIM * 32).map(|_| rng.random::<f32>()).collect();
        let mut g = c.benchmark_group(format!("flat_l2_top10_{n}"));
        g.sample_size(if n >= 1_000_000 { 10 } else { 30 });
        g.measurement_time(Duration::from_secs(if n >= 1_000_000 { 8 } else { 5 }));
        g.throughput(Throughput::Bytes((n * DIM * 4) as u64));
        let mut qi = 0;
        g.bench_function(BenchmarkId::new("search", n), |b| {
            b.iter(|| {
                qi = (qi + 1) % 32;
                let q = &queries[qi * DIM..(qi + 1) * DIM];
                black_box(idx.search(black_box(q), 10, None).expect("valid query"))
            })
        });
        // 8 and 32 queries a call; throughput in queries, so criterion's thrpt is queries/s.
        for nq in [8usize, 32] {
            let qs = &queries[..nq * DIM];
            g.throughput(Throughput::Elements(nq as u64));
            g.bench_function(BenchmarkId::new(format!("batch{nq}"), n), |b| {
                b.iter(|| black_box(idx.search_batch(black_box(qs), 10, None).expect("valid")))
            });
        }
        g.throughput(Throughput::Elements(1));
        for share in [1u32, 8, 32] {
            let tags = TagSet::of(1..=share);
            g.bench_function(BenchmarkId::new(format!("tagged{share}"), n), |b| {
                b.iter(|| {
                    qi = (qi + 1) % 32;
                    let q = &queries[qi * DIM..(qi + 1) * DIM];
                    black_box(idx.search_tagged(black_box(q), 10, None, &tags, None).expect("ok"))
                })
            });
            let keys: Vec<u32> = (0..n as u32).filter(|&k| tag_of(k) <= share).collect();
            g.bench_function(BenchmarkId::new(format!("among{share}"), n), |b| {
                b.iter(|| {
                    qi = (qi + 1) % 32;
                    let q = &queries[qi * DIM..(qi + 1) * DIM];
                    black_box(idx.search_among(black_box(q), 10, None, keys.iter().copied()))
                })
            });
        }
        g.finish();
    }
}

#[allow(missing_docs)]
mod group {
    criterion::criterion_group!(benches, super::bench);
}
use group::benches;
criterion_main!(benches);
