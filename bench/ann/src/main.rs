//! Issue 15: the two maintained approximate-index candidates side by side on TD-like vectors.
//!
//! `cargo run --release -- [N] [QUERIES]` (from `bench/ann`; default 100000 and 1000). For each
//! library: build time (2 threads), memory, recall@10 against the exact scan, queries/s on one
//! and two threads at several search expansions, save and load time. Queries are stored vectors
//! (as `GET /similar` asks), the vector itself excluded. The data are `tdsearch seed`'s
//! synthetic descriptors (a copy of its generator: 128 non-negative bins summing to 1 around
//! one of 100 class prototypes), so the figures are on the distribution the service's load
//! tests use, not on uniform noise (where HNSW's recall collapses).
//!
//! Not part of the workspace (its own lock file): CI never compiles usearch's C++.

use std::time::Instant;

use rayon::prelude::*;

const DIM: usize = 128;
const K: usize = 10;

struct Rng(u64);
impl Rng {
    fn new(seed: u64) -> Self {
        Rng(seed ^ 0x9e37_79b9_7f4a_7c15)
    }
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
    fn normal(&mut self) -> f64 {
        let u = self.unit().max(f64::MIN_POSITIVE);
        let v = self.unit();
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
}

fn normalise(h: &mut [f64]) {
    let s: f64 = h.iter().sum();
    h.iter_mut().for_each(|v| *v /= s);
}

fn prototype(rng: &mut Rng) -> Vec<f64> {
    let bumps = 1 + rng.below(3);
    let mut h = vec![1e-4; DIM];
    for _ in 0..bumps {
        let centre = rng.range(8.0, DIM as f64 - 8.0);
        let width = rng.range(2.0, 18.0);
        let weight = rng.range(0.2, 1.0);
        for (i, v) in h.iter_mut().enumerate() {
            let z = (i as f64 - centre) / width;
            *v += weight * (-0.5 * z * z).exp();
        }
    }
    normalise(&mut h);
    h
}

fn descriptor_near(proto: &[f64], rng: &mut Rng) -> Vec<f32> {
    let shift = rng.normal() * 1.5;
    let mut h: Vec<f64> = (0..DIM)
        .map(|i| {
            let x = (i as f64 - shift).clamp(0.0, (DIM - 1) as f64);
            let (lo, t) = (x.floor() as usize, x.fract());
            let hi = (lo + 1).min(DIM - 1);
            let base = proto[lo] * (1.0 - t) + proto[hi] * t;
            (base * (1.0 + 0.25 * rng.normal())).max(0.0)
        })
        .collect();
    normalise(&mut h);
    h.into_iter().map(|v| v as f32).collect()
}

fn data(n: usize) -> Vec<Vec<f32>> {
    let mut rng = Rng::new(1);
    let protos: Vec<Vec<f64>> = (0..100).map(|_| prototype(&mut rng)).collect();
    (0..n).map(|_| descriptor_near(&protos[rng.below(protos.len())], &mut rng)).collect()
}

fn l2(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

fn exact(vs: &[Vec<f32>], q: usize) -> Vec<usize> {
    let mut d: Vec<(f32, usize)> =
        vs.iter().enumerate().filter(|(i, _)| *i != q).map(|(i, v)| (l2(&vs[q], v), i)).collect();
    d.select_nth_unstable_by(K, |a, b| a.0.total_cmp(&b.0));
    d.truncate(K);
    d.into_iter().map(|(_, i)| i).collect()
}

fn recall(truth: &[Vec<usize>], got: &[Vec<usize>]) -> f64 {
    let hit: usize =
        truth.iter().zip(got).map(|(t, g)| g.iter().filter(|x| t.contains(x)).count()).sum();
    hit as f64 / (truth.len() * K) as f64
}

fn rss_mb() -> f64 {
    let s = std::fs::read_to_string("/proc/self/statm").unwrap();
    let pages: f64 = s.split_whitespace().nth(1).unwrap().parse().unwrap();
    pages * 4096.0 / 1e6
}

/// Runs `search` over the queries on `threads` threads; returns (answers, queries/s).
fn timed(
    queries: &[usize],
    threads: usize,
    search: &(dyn Fn(usize) -> Vec<usize> + Sync),
) -> (Vec<Vec<usize>>, f64) {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    // Repeat so a run lasts long enough to time.
    let reps = 3;
    let t = Instant::now();
    let mut out = Vec::new();
    for _ in 0..reps {
        out = pool.install(|| queries.par_iter().map(|&q| search(q)).collect());
    }
    let qps = (reps * queries.len()) as f64 / t.elapsed().as_secs_f64();
    (out, qps)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).map_or(100_000, |s| s.parse().unwrap());
    let nq: usize = args.get(2).map_or(1000, |s| s.parse().unwrap());
    let which = args.get(3).map_or("both".to_string(), |s| s.clone());
    let base_rss = rss_mb();
    let t = Instant::now();
    let vs = data(n);
    println!(
        "n = {n}, dim = {DIM}, raw vectors {:.0} MB, generated in {:.1} s",
        (n * DIM * 4) as f64 / 1e6,
        t.elapsed().as_secs_f64()
    );
    let mut rng = Rng::new(7);
    let queries: Vec<usize> = (0..nq).map(|_| rng.below(n)).collect();
    let t = Instant::now();
    let truth: Vec<Vec<usize>> = queries.par_iter().map(|&q| exact(&vs, q)).collect();
    let exact_qps = nq as f64 / t.elapsed().as_secs_f64();
    println!("exact scan (naive, 2 threads): {exact_qps:.0} queries/s");
    let data_rss = rss_mb();
    println!("rss: {base_rss:.0} MB at start, {data_rss:.0} MB with the vectors");
    let dir = std::env::temp_dir().join(format!("ann-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();

    if which == "both" || which == "usearch" {
        usearch_bench(&vs, &queries, &truth, &dir, data_rss);
    }
    if which == "both" || which == "hnsw_rs" {
        hnsw_rs_bench(&vs, &queries, &truth, &dir);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

const M: usize = 16;
const EF_ADD: usize = 128;
const EFS: [usize; 4] = [16, 32, 64, 128];

fn usearch_bench(
    vs: &[Vec<f32>],
    queries: &[usize],
    truth: &[Vec<usize>],
    dir: &std::path::Path,
    rss0: f64,
) {
    use usearch::{Index, IndexOptions, MetricKind, ScalarKind};
    println!("\n## usearch {} ({})", usearch::version(), usearch::hardware_acceleration_available());
    for quant in [ScalarKind::F32, ScalarKind::F16] {
        let opts = IndexOptions {
            dimensions: DIM,
            metric: MetricKind::L2sq,
            quantization: quant,
            connectivity: M,
            expansion_add: EF_ADD,
            expansion_search: 64,
            multi: false,
        };
        let index = Index::new(&opts).unwrap();
        index.reserve_capacity_and_threads(vs.len(), 2).unwrap();
        let t = Instant::now();
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        pool.install(|| {
            vs.par_iter().enumerate().for_each(|(i, v)| index.add(i as u64, v).unwrap())
        });
        let build = t.elapsed().as_secs_f64();
        println!(
            "{quant:?}: build {build:.1} s ({:.0} vectors/s, 2 threads), memory_usage {:.0} MB, rss +{:.0} MB, accel {}",
            vs.len() as f64 / build,
            index.memory_usage() as f64 / 1e6,
            rss_mb() - rss0,
            index.hardware_acceleration()
        );
        for ef in EFS {
            index.change_expansion_search(ef);
            let search = |q: usize| -> Vec<usize> {
                let m = index.search(&vs[q], K + 1).unwrap();
                m.keys.iter().map(|&k| k as usize).filter(|&k| k != q).take(K).collect()
            };
            let (got, qps1) = timed(queries, 1, &search);
            let (_, qps2) = timed(queries, 2, &search);
            println!(
                "  ef {ef:>3}: recall@10 {:.4}, {qps1:.0} q/s on 1 thread, {qps2:.0} q/s on 2",
                recall(truth, &got)
            );
        }
        // Filtered search: a predicate admitting 1% of the keys.
        index.change_expansion_search(64);
        let fsearch = |q: usize| -> Vec<usize> {
            let m = index.filtered_search(&vs[q], K, |k: u64| k % 100 == 3).unwrap();
            m.keys.iter().map(|&k| k as usize).collect()
        };
        let (got, qps1) = timed(&queries[..queries.len().min(200)], 1, &fsearch);
        let ftruth: Vec<Vec<usize>> = queries[..got.len()]
            .iter()
            .map(|&q| {
                let mut d: Vec<(f32, usize)> = (0..vs.len())
                    .filter(|i| i % 100 == 3)
                    .map(|i| (l2(&vs[q], &vs[i]), i))
                    .collect();
                d.sort_by(|a, b| a.0.total_cmp(&b.0));
                d.into_iter().take(K).map(|(_, i)| i).collect()
            })
            .collect();
        println!(
            "  filtered (1% admitted), ef 64: recall@10 {:.4}, {qps1:.0} q/s on 1 thread",
            recall(&ftruth, &got)
        );
        // Removal: 1% removed, then searched.
        let t = Instant::now();
        for i in (0..vs.len()).step_by(100) {
            index.remove(i as u64).unwrap();
        }
        println!(
            "  remove 1%: {:.1} us each; a removed key returned: {}",
            t.elapsed().as_secs_f64() * 1e6 / (vs.len() / 100) as f64,
            queries.iter().any(|&q| index
                .search(&vs[q], K)
                .unwrap()
                .keys
                .iter()
                .any(|&k| k % 100 == 0 && k as usize != q))
        );
        let path = dir.join("usearch.idx");
        let p = path.to_str().unwrap();
        let t = Instant::now();
        index.save(p).unwrap();
        let save = t.elapsed().as_secs_f64();
        let size = std::fs::metadata(&path).unwrap().len();
        let t = Instant::now();
        let loaded = Index::new(&opts).unwrap();
        loaded.load(p).unwrap();
        let load = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let viewed = Index::new(&opts).unwrap();
        viewed.view(p).unwrap();
        let view = t.elapsed().as_secs_f64();
        println!(
            "  save {save:.2} s ({:.0} MB), load {load:.2} s ({} vectors), view {view:.3} s",
            size as f64 / 1e6,
            loaded.size()
        );
        let _ = std::fs::remove_file(&path);
    }
}

fn hnsw_rs_bench(vs: &[Vec<f32>], queries: &[usize], truth: &[Vec<usize>], dir: &std::path::Path) {
    use hnsw_rs::prelude::*;
    println!("\n## hnsw_rs 0.3.5");
    let rss0 = rss_mb();
    let hnsw = Hnsw::<f32, DistL2>::new(M, vs.len(), 16, EF_ADD, DistL2 {});
    let t = Instant::now();
    let items: Vec<(&Vec<f32>, usize)> = vs.iter().zip(0..).collect();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
    pool.install(|| hnsw.parallel_insert(&items));
    let build = t.elapsed().as_secs_f64();
    println!(
        "build {build:.1} s ({:.0} vectors/s, 2 threads), rss +{:.0} MB (includes its own copy of the vectors)",
        vs.len() as f64 / build,
        rss_mb() - rss0
    );
    for ef in EFS {
        let search = |q: usize| -> Vec<usize> {
            hnsw.search(&vs[q], K + 1, ef.max(K + 1))
                .into_iter()
                .map(|n| n.d_id)
                .filter(|&k| k != q)
                .take(K)
                .collect()
        };
        let (got, qps1) = timed(queries, 1, &search);
        let (_, qps2) = timed(queries, 2, &search);
        println!(
            "  ef {ef:>3}: recall@10 {:.4}, {qps1:.0} q/s on 1 thread, {qps2:.0} q/s on 2",
            recall(truth, &got)
        );
    }
    println!("  remove: not supported (no delete in 0.3.5; tombstones + rebuild would be ours)");
    let t = Instant::now();
    let base = hnsw.file_dump(dir, "hnsw").unwrap();
    let save = t.elapsed().as_secs_f64();
    let size: u64 = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with(&base))
        .map(|e| e.metadata().unwrap().len())
        .sum();
    let t = Instant::now();
    let mut io = HnswIo::new(dir, &base);
    let loaded: Hnsw<f32, DistL2> = io.load_hnsw().unwrap();
    let load = t.elapsed().as_secs_f64();
    println!(
        "  save {save:.2} s ({:.0} MB), load {load:.2} s ({} points)",
        size as f64 / 1e6,
        loaded.get_nb_point()
    );
}
