//! Times the two tall-skinny products of block Gram-Schmidt (`C = Q^T Z`, `Z -= Q C`) on the
//! shapes of a k = 200 solve of a 52k-vertex mesh, faer's GEMM against our kernels at every
//! vector level this CPU runs, one thread each:
//!
//! ```text
//! cargo run --release -p tdsearch-spectral --example blas_shapes
//! ```
use std::time::Instant;

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};
use tdsearch_spectral::kernels;

fn main() {
    let levels: Vec<kernels::Kernel> =
        kernels::SimdLevel::available().into_iter().filter_map(kernels::Kernel::new).collect();
    if levels.is_empty() {
        println!("no AVX2 or AVX-512 on this CPU: the solver uses faer's GEMM");
        return;
    }
    let n = 52565usize;
    let reps: u32 = 20;
    for &(m, b) in &[(300usize, 15usize), (300, 32), (100, 15)] {
        let q = Mat::<f64>::from_fn(n, m, |i, j| ((i * 7 + j * 13) % 101) as f64 * 0.01);
        let z = Mat::<f64>::from_fn(n, b, |i, j| ((i * 3 + j * 5) % 97) as f64 * 0.01);
        let mut c = Mat::<f64>::zeros(m, b);
        let mut zz = z.clone();
        let gflops = |s: f64| 2.0 * (n * m * b) as f64 / s / 1e9;
        let time = |f: &mut dyn FnMut()| {
            let t = Instant::now();
            for _ in 0..reps {
                f();
            }
            t.elapsed().as_secs_f64() / f64::from(reps)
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
