//! Times the two tall-skinny products of block Gram-Schmidt (`C = Q^T Z`, `Z -= Q C`) on the
//! shapes of a k = 200 solve of a 52k-vertex mesh, faer's GEMM against our kernels at every
//! vector level this CPU runs, one thread each:
//!
//! ```text
//! cargo run --release -p tdsearch-spectral --example blas_shapes
//! N=27894 MB=130x6,300x10 REPS=50 ...   # rows, (columns of Q)x(columns of Z) pairs, calls
//! RESTART=1 ...                          # the restart's V S by row chunks instead
//! ```
//!
//! Each figure is the fastest of `REPS` calls (the machine is shared).
use std::time::Instant;

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};
use tdsearch_spectral::kernels;

/// The restart's in-place `V[:, 0..p] = V[:, 0..j] S` by row chunks (one thread), for
/// chunk heights `chunks`.
fn restart_product(n: usize, j: usize, p: usize, chunks: &[usize]) {
    let mut v = Mat::<f64>::from_fn(n, j, |i, c| ((i * 7 + c * 13) % 101) as f64 * 0.01);
    let s = Mat::<f64>::from_fn(j, p, |i, c| ((i * 3 + c * 5) % 97) as f64 * 0.01);
    for &chunk in chunks {
        let mut best = f64::INFINITY;
        for _ in 0..3 {
            let t = Instant::now();
            let mut tmp = Mat::<f64>::zeros(chunk.min(n), p);
            let mut r0 = 0;
            while r0 < n {
                let r = chunk.min(n - r0);
                let mut t = tmp.as_mut().submatrix_mut(0, 0, r, p);
                matmul(
                    t.as_mut(),
                    Accum::Replace,
                    v.as_ref().submatrix(r0, 0, r, j),
                    s.as_ref(),
                    1.0,
                    Par::Seq,
                );
                v.as_mut().submatrix_mut(r0, 0, r, p).copy_from(t.as_ref());
                r0 += r;
            }
            best = best.min(t.elapsed().as_secs_f64());
        }
        let gf = 2.0 * (n * j * p) as f64 / best / 1e9;
        println!("restart n={n} j={j} p={p} chunk={chunk}: {:7.1} ms {gf:5.1} GFLOP/s", best * 1e3);
    }
}

fn main() {
    if std::env::var_os("RESTART").is_some() {
        restart_product(26282, 418, 272, &[256, 512, 1024, 2048, 4096]);
        restart_product(13947, 138, 88, &[256, 512, 1024, 2048, 4096]);
        return;
    }
    let levels: Vec<kernels::Kernel> =
        kernels::SimdLevel::available().into_iter().filter_map(kernels::Kernel::new).collect();
    if levels.is_empty() {
        println!("no AVX2 or AVX-512 on this CPU: the solver uses faer's GEMM");
        return;
    }
    let envu = |k: &str, d: usize| std::env::var(k).ok().and_then(|v| v.parse().ok()).unwrap_or(d);
    let n = envu("N", 52565);
    let reps: u32 = envu("REPS", 20) as u32;
    let shapes: Vec<(usize, usize)> = match std::env::var("MB") {
        Ok(v) => v
            .split(',')
            .map(|p| {
                let (a, b) = p.split_once('x').unwrap();
                (a.parse().unwrap(), b.parse().unwrap())
            })
            .collect(),
        Err(_) => vec![(300, 10), (100, 6)],
    };
    for &(m, b) in &shapes {
        let q = Mat::<f64>::from_fn(n, m, |i, j| ((i * 7 + j * 13) % 101) as f64 * 0.01);
        let z = Mat::<f64>::from_fn(n, b, |i, j| ((i * 3 + j * 5) % 97) as f64 * 0.01);
        let mut c = Mat::<f64>::zeros(m, b);
        let mut zz = z.clone();
        let gflops = |s: f64| 2.0 * (n * m * b) as f64 / s / 1e9;
        // The fastest of `reps` calls: the machine is shared, and the minimum is what the
        // kernel costs when it has its core.
        let time = |f: &mut dyn FnMut()| {
            let mut best = f64::INFINITY;
            for _ in 0..reps {
                let t = Instant::now();
                f();
                best = best.min(t.elapsed().as_secs_f64());
            }
            best
        };
        let s = time(&mut || {
            matmul(c.as_mut(), Accum::Replace, q.transpose(), z.as_ref(), 1.0, Par::Seq)
        });
        println!("n={n} m={m} b={b}  Q^T Z  faer     {:6.2} ms {:5.1} GFLOP/s", s * 1e3, gflops(s));
        for &kern in &levels {
            let s = time(&mut || kernels::qt_z(kern, c.as_mut(), q.as_ref(), z.as_ref()));
            let l = kern.level().as_str();
            println!(
                "n={n} m={m} b={b}  Q^T Z  {l:8} {:6.2} ms {:5.1} GFLOP/s",
                s * 1e3,
                gflops(s)
            );
        }
        let s =
            time(&mut || matmul(zz.as_mut(), Accum::Add, q.as_ref(), c.as_ref(), -1e-9, Par::Seq));
        println!("n={n} m={m} b={b}  Z-=QC  faer     {:6.2} ms {:5.1} GFLOP/s", s * 1e3, gflops(s));
        for &kern in &levels {
            let s =
                time(&mut || kernels::z_add_qc(kern, zz.as_mut(), q.as_ref(), c.as_ref(), -1e-9));
            let l = kern.level().as_str();
            println!(
                "n={n} m={m} b={b}  Z-=QC  {l:8} {:6.2} ms {:5.1} GFLOP/s",
                s * 1e3,
                gflops(s)
            );
        }
    }
}
