//! Issue 15 experiment: an i8 graph (vectors quantised with one affine map, L2 preserved up to
//! scale) re-ranked with the exact f32 copy, against the f32 graph.
//!
//!     cargo run --profile ci -p tdsearch-index --example quantized -- 100000 1000 96

use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tdsearch_index::FlatIndex;
use usearch::{Index, IndexOptions, MetricKind, ScalarKind};

mod common;

use common::{td_like, DIM};

fn opts(q: ScalarKind, ef: usize) -> IndexOptions {
    IndexOptions {
        dimensions: DIM,
        metric: MetricKind::L2sq,
        quantization: q,
        connectivity: 16,
        expansion_add: 128,
        expansion_search: ef,
        multi: false,
    }
}

fn build<T: usearch::VectorType + Sync>(ix: &Index, data: &[Vec<T>]) {
    ix.reserve_capacity_and_threads(data.len(), 8).unwrap();
    let chunk = data.len().div_ceil(2);
    std::thread::scope(|s| {
        for (c, part) in data.chunks(chunk).enumerate() {
            s.spawn(move || {
                for (i, v) in part.iter().enumerate() {
                    ix.add((c * chunk + i) as u64, v).unwrap();
                }
            });
        }
    });
}

fn main() {
    let args: Vec<usize> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    let n = args.first().copied().unwrap_or(100_000);
    let nq = args.get(1).copied().unwrap_or(1000);
    let ef = args.get(2).copied().unwrap_or(96);
    let data = td_like(n, 1);
    let mut flat = FlatIndex::with_capacity(DIM, n);
    for (i, v) in data.iter().enumerate() {
        flat.insert(i as u64, v).unwrap();
    }
    // One affine map for every vector: subtract the mean, one scale for all dimensions.
    let mut mu = vec![0.0f64; DIM];
    for v in &data {
        for (m, x) in mu.iter_mut().zip(v) {
            *m += f64::from(*x);
        }
    }
    mu.iter_mut().for_each(|m| *m /= n as f64);
    let mut devs: Vec<f32> = data
        .iter()
        .flat_map(|v| v.iter().zip(&mu).map(|(x, m)| (f64::from(*x) - m).abs() as f32))
        .collect();
    devs.sort_by(f32::total_cmp);
    let p = devs[(devs.len() as f64 * 0.9999) as usize - 1];
    let scale = 127.0 / f64::from(p);
    let quant = |v: &[f32]| -> Vec<i8> {
        v.iter()
            .zip(&mu)
            .map(|(x, m)| ((f64::from(*x) - m) * scale).round().clamp(-127.0, 127.0) as i8)
            .collect()
    };
    let qdata: Vec<Vec<i8>> = data.iter().map(|v| quant(v)).collect();

    let f = Index::new(&opts(ScalarKind::F32, ef)).unwrap();
    let t = Instant::now();
    build(&f, &data);
    let fb = t.elapsed().as_secs_f64();
    let q8 = Index::new(&opts(ScalarKind::I8, ef)).unwrap();
    let t = Instant::now();
    build(&q8, &qdata);
    let qb = t.elapsed().as_secs_f64();
    eprintln!(
        "built f32 {fb:.1} s, i8 {qb:.1} s; mem f32 {} MB, i8 {} MB",
        f.memory_usage() / 1_000_000,
        q8.memory_usage() / 1_000_000
    );

    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let queries: Vec<usize> = (0..nq).map(|_| rng.random_range(0..n)).collect();
    let truth: Vec<Vec<u64>> = queries
        .iter()
        .map(|&q| flat.search(&data[q], 10, None).unwrap().iter().map(|h| h.key).collect())
        .collect();
    let recall = |got: &[Vec<u64>]| -> f64 {
        got.iter()
            .zip(&truth)
            .map(|(g, t)| g.iter().filter(|k| t.contains(k)).count())
            .sum::<usize>() as f64
            / (10 * nq) as f64
    };
    for round in 0..3 {
        let t = Instant::now();
        let got: Vec<Vec<u64>> =
            queries.iter().map(|&q| f.search(&data[q], 10).unwrap().keys).collect();
        let f_us = t.elapsed().as_secs_f64() * 1e6 / nq as f64;
        println!("round {round} f32 graph ef {ef}: {f_us:.0} us, recall {:.4}", recall(&got));
        for r in [10usize, 20, 40, 80] {
            let t = Instant::now();
            let got: Vec<Vec<u64>> = queries
                .iter()
                .map(|&q| {
                    let m = q8.search(&quant(&data[q]), r).unwrap();
                    let mut c: Vec<(f32, u64)> = m
                        .keys
                        .iter()
                        .map(|&k| {
                            let v = flat.get(k).unwrap();
                            let d: f32 =
                                v.iter().zip(&data[q]).map(|(a, b)| (a - b) * (a - b)).sum();
                            (d, k)
                        })
                        .collect();
                    c.sort_by(|a, b| a.0.total_cmp(&b.0));
                    c.iter().take(10).map(|x| x.1).collect()
                })
                .collect();
            let q_us = t.elapsed().as_secs_f64() * 1e6 / nq as f64;
            println!(
                "round {round} i8 graph ef {ef} rerank {r}: {q_us:.0} us, recall {:.4}",
                recall(&got)
            );
        }
    }
}
