//! Issue 15, "one copy of the vectors": what the exact path would cost if it read usearch's copy
//! of the vectors instead of `FlatIndex`'s own, and what each copy holds.
//!
//!     cargo run --profile ci -p tdsearch-index --example one_copy -- 1000000 200
//!
//! N TD-like vectors (non-negative, summing to 1, around 100 prototypes, as `tdsearch seed`),
//! Q queries (stored vectors, k = 10), one thread. Prints, per query: `FlatIndex::search` (the
//! exact scan today), `FlatIndex::search_batch` of 32 (the coalesced path), usearch's
//! `exact_search` over the graph's own copy (the only exhaustive search its Rust API has: no
//! filter, no exclusion, no batch), and `get` of every vector (what a filtered exact scan
//! over usearch's copy would have to do); then the bytes each index reports.

use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tdsearch_index::{FlatIndex, HnswIndex, HnswParams};

mod common;

use common::{td_like, DIM};

fn main() {
    let args: Vec<usize> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    let n = args.first().copied().unwrap_or(100_000);
    let nq = args.get(1).copied().unwrap_or(200);
    let data = td_like(n, 1);
    let mut flat = FlatIndex::with_capacity(DIM, n);
    for (i, v) in data.iter().enumerate() {
        flat.insert(i as u64, v).unwrap();
    }
    let t = Instant::now();
    let ann = HnswIndex::build(
        DIM,
        HnswParams::default(),
        data.iter().enumerate().map(|(i, v)| (i as u64, v.as_slice())),
        2,
    )
    .unwrap();
    eprintln!("built the graph of {n} in {:.1} s", t.elapsed().as_secs_f64());
    // The same vectors in a bare usearch index (the example cannot reach HnswIndex's): the
    // exhaustive search reads the same layout either way.
    let raw = usearch::Index::new(&usearch::IndexOptions {
        dimensions: DIM,
        metric: usearch::MetricKind::L2sq,
        quantization: usearch::ScalarKind::F32,
        connectivity: 16,
        expansion_add: 16,
        expansion_search: 16,
        multi: false,
    })
    .unwrap();
    raw.reserve(n).unwrap();
    for (i, v) in data.iter().enumerate() {
        // Insertion quality is irrelevant to an exhaustive search; ef_construction 16 is fast.
        raw.add(i as u64, v).unwrap();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let queries: Vec<usize> = (0..nq).map(|_| rng.random_range(0..n)).collect();

    let t = Instant::now();
    let mut check = 0u64;
    for &q in &queries {
        check += flat.search(&data[q], 10, None).unwrap()[0].key;
    }
    let flat_ms = t.elapsed().as_secs_f64() * 1e3 / nq as f64;

    let flat_q: Vec<f32> = queries.iter().flat_map(|&q| data[q].iter().copied()).collect();
    let t = Instant::now();
    for chunk in flat_q.chunks(32 * DIM) {
        check += flat.search_batch(chunk, 10, None).unwrap()[0][0].key;
    }
    let batch_ms = t.elapsed().as_secs_f64() * 1e3 / nq as f64;

    let t = Instant::now();
    let mut agree = 0usize;
    for &q in &queries {
        let m = raw.exact_search(&data[q], 10).unwrap();
        let truth = flat.search(&data[q], 10, None).unwrap();
        agree += m.keys.iter().filter(|k| truth.iter().any(|t| t.key == **k)).count();
    }
    // The exact_search loop above also ran one flat search per query: subtract it.
    let usearch_ms = t.elapsed().as_secs_f64() * 1e3 / nq as f64 - flat_ms;

    let gets = nq.min(20);
    let t = Instant::now();
    let mut buf = vec![0.0f32; DIM];
    for _ in 0..gets {
        for i in 0..n as u64 {
            raw.get(i, &mut buf).unwrap();
            check += u64::from(buf[0] > 0.5);
        }
    }
    let get_ms = t.elapsed().as_secs_f64() * 1e3 / gets as f64;

    println!("N = {n}, {nq} queries, k = 10, one thread (checksum {check})");
    println!("| exhaustive search over | ms a query |");
    println!("|---|---|");
    println!("| FlatIndex::search (own copy, pulp dispatch) | {flat_ms:.2} |");
    println!("| FlatIndex::search_batch, 32 queries (GEMM + exact re-rank) | {batch_ms:.2} |");
    println!(
        "| usearch exact_search (graph's copy; no filter, no exclusion) | {usearch_ms:.2} (agrees on {:.4} of the top 10) |",
        agree as f64 / (10 * nq) as f64
    );
    println!("| usearch get of every vector (a filtered scan's reads alone) | {get_ms:.2} |");
    println!(
        "memory: FlatIndex {:.0} MB, HnswIndex {:.0} MB (usearch {:.0} MB), raw vectors {:.0} MB",
        flat.memory_bytes() as f64 / 1e6,
        ann.memory_bytes() as f64 / 1e6,
        raw.memory_usage() as f64 / 1e6,
        (n * DIM * 4) as f64 / 1e6
    );
}
