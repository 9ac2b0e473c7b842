//! Nodes a concurrent usearch build strands (stored, never found by a search:
//! unum-cloud/USearch#735), and what [`HnswIndex::build`] leaves after relinking them.
//!
//!     cargo run --profile ci -p tdsearch-index --example stranded -- 100000 3
//!
//! Each round builds three i8 graphs of the same TD-like vectors (default parameters): usearch
//! alone on 2 threads (what `HnswIndex` did before it relinked), `HnswIndex::build` on 1 thread
//! and on 2 threads, and counts the nodes a search for their own vector (4 hits, `ef` 96) does
//! not find (stranded ones, and some an approximate search passes by), and for the two
//! `HnswIndex` graphs the time [`HnswIndex::stranded_slots`] takes to find them (the check a
//! 2-thread build runs).
//! With `clustered` as a third argument the vectors are the 16-d clusters of
//! `tests/contract.rs` instead, where the stranding is worst.

use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tdsearch_index::{GraphScalar, HnswIndex, HnswParams, Quantizer};
use usearch::{Index, IndexOptions, MetricKind, ScalarKind};

mod common;

fn clustered(n: usize, dim: usize, seed: u64) -> Vec<Vec<f32>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let centres: Vec<Vec<f32>> =
        (0..20).map(|_| (0..dim).map(|_| rng.random_range(-1.0..1.0)).collect()).collect();
    (0..n)
        .map(|_| {
            let c = &centres[rng.random_range(0..centres.len())];
            c.iter().map(|x| x + rng.random_range(-0.15..0.15)).collect()
        })
        .collect()
}

/// How many of `0..n` `found(i)` misses, on 2 threads.
fn missing(n: usize, found: impl Fn(usize) -> bool + Sync) -> usize {
    let half = n.div_ceil(2);
    std::thread::scope(|s| {
        let parts: Vec<_> = (0..2)
            .map(|t| {
                let found = &found;
                s.spawn(move || (t * half..n.min((t + 1) * half)).filter(|&i| !found(i)).count())
            })
            .collect();
        parts.into_iter().map(|h| h.join().unwrap()).sum()
    })
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let n: usize = args.first().and_then(|a| a.parse().ok()).unwrap_or(100_000);
    let rounds: usize = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(3);
    let (dim, data) = if args.get(2).map(String::as_str) == Some("clustered") {
        (16, clustered(n, 16, 2))
    } else {
        (common::DIM, common::td_like(n, 1))
    };
    let params = HnswParams { scalar: GraphScalar::I8, ..HnswParams::default() };
    let refs: Vec<&[f32]> = data.iter().map(Vec::as_slice).collect();
    let z = Quantizer::fit(dim, &refs);
    let codes: Vec<Vec<i8>> = data.iter().map(|v| z.encode(v)).collect();
    println!("{n} vectors of {dim} dimensions, i8 graphs, M 16, ef_construction 128");
    for round in 0..rounds {
        // usearch alone, as HnswIndex::insert_many did before relinking.
        let raw = Index::new(&IndexOptions {
            dimensions: dim,
            metric: MetricKind::L2sq,
            quantization: ScalarKind::I8,
            connectivity: params.connectivity,
            expansion_add: params.expansion_add,
            expansion_search: params.expansion_search,
            multi: false,
        })
        .unwrap();
        raw.reserve_capacity_and_threads(n, 8).unwrap();
        let t = Instant::now();
        let chunk = n.div_ceil(2);
        std::thread::scope(|s| {
            for (c, part) in codes.chunks(chunk).enumerate() {
                let raw = &raw;
                s.spawn(move || {
                    for (i, v) in part.iter().enumerate() {
                        raw.add((c * chunk + i) as u64, v).unwrap();
                    }
                });
            }
        });
        let raw_s = t.elapsed().as_secs_f64();
        let raw_lost = missing(n, |i| raw.search(&codes[i], 4).unwrap().keys.contains(&(i as u64)));
        let mut line =
            format!("round {round}: usearch 2 threads {raw_s:.1} s, {raw_lost} not found");
        for threads in [1, 2] {
            let t = Instant::now();
            let mut ix = HnswIndex::build(
                dim,
                params,
                data.iter().enumerate().map(|(i, v)| (i as u32, v.as_slice())),
                threads,
            )
            .unwrap();
            let s = t.elapsed().as_secs_f64();
            let lost = missing(n, |i| {
                ix.search(&data[i], 4, None, None).unwrap().iter().any(|h| h.key == i as u32)
            });
            let t = Instant::now();
            let stranded = ix.stranded_slots(2).unwrap().len();
            let pass_ms = t.elapsed().as_secs_f64() * 1e3;
            line += &format!(
                "; HnswIndex::build {threads} thread(s) {s:.1} s, {lost} not found, {stranded} \
                 stranded (check {pass_ms:.0} ms)"
            );
        }
        println!("{line}");
    }
}
