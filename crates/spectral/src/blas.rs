//! Dense block kernels with a deterministic two-way split.
//!
//! Every product is split into two halves whose boundaries depend only on the matrix shapes,
//! and each half runs `Par::Seq`; the halves never share a reduction. The results are
//! therefore bitwise identical whether one or many threads run them.

use faer::linalg::matmul::matmul;
use faer::reborrow::ReborrowMut;
use faer::{Accum, MatMut, MatRef, Par};

use crate::kernels::{self, simd_level, Kernel, SimdLevel};

/// Below this many rows (or output rows) a product runs on one thread.
const SPLIT_MIN: usize = 4096;

/// Rows per step of the reduction in [`qt_z`]: the products are accumulated over fixed row
/// chunks (a fixed order, so deterministic), which keeps every operand in cache and the
/// GEMM's packing buffers small.
const ROW_CHUNK: usize = 4096;

/// `c = q^T z` (`q`: n x m, `z`: n x b, `c`: m x b). Split over the rows of `c`.
pub(crate) fn qt_z(c: MatMut<'_, f64>, q: MatRef<'_, f64>, z: MatRef<'_, f64>, parallel: bool) {
    qt_z_with(c, q, z, parallel, simd_level());
}

/// [`qt_z`] at vector level `level` (our kernels, or faer's GEMM for
/// [`SimdLevel::Portable`] and for a level this CPU lacks); returns the level that ran.
fn qt_z_with(
    c: MatMut<'_, f64>,
    q: MatRef<'_, f64>,
    z: MatRef<'_, f64>,
    parallel: bool,
    level: SimdLevel,
) -> SimdLevel {
    let m = q.ncols();
    let kernel = Kernel::new(level);
    let chunked = |mut c: MatMut<'_, f64>, q: MatRef<'_, f64>| {
        if let Some(kernel) = kernel {
            return kernels::qt_z(kernel, c, q, z);
        }
        let n = q.nrows();
        if n == 0 {
            c.fill(0.0);
        }
        let mut r0 = 0;
        while r0 < n {
            let r = ROW_CHUNK.min(n - r0);
            let acc = if r0 == 0 { Accum::Replace } else { Accum::Add };
            matmul(
                c.rb_mut(),
                acc,
                q.submatrix(r0, 0, r, q.ncols()).transpose(),
                z.submatrix(r0, 0, r, z.ncols()),
                1.0,
                Par::Seq,
            );
            r0 += r;
        }
    };
    if parallel && m >= 16 && q.nrows() >= SPLIT_MIN {
        let h = m / 2;
        let (c0, c1) = c.split_at_row_mut(h);
        let (q0, q1) = q.split_at_col(h);
        rayon::join(|| chunked(c0, q0), || chunked(c1, q1));
    } else {
        chunked(c, q);
    }
    kernel.map_or(SimdLevel::Portable, Kernel::level)
}

/// `z += alpha q c` (`q`: n x m, `c`: m x b, `z`: n x b). Split over the rows of `z`,
/// each half processed in row chunks (bounded GEMM packing buffers: faer packs a whole
/// left operand otherwise, which doubled the peak memory).
pub(crate) fn z_add_qc(
    z: MatMut<'_, f64>,
    q: MatRef<'_, f64>,
    c: MatRef<'_, f64>,
    alpha: f64,
    parallel: bool,
) {
    z_add_qc_with(z, q, c, alpha, parallel, simd_level());
}

/// [`z_add_qc`] at vector level `level` (as [`qt_z_with`]); returns the level that ran.
fn z_add_qc_with(
    z: MatMut<'_, f64>,
    q: MatRef<'_, f64>,
    c: MatRef<'_, f64>,
    alpha: f64,
    parallel: bool,
    level: SimdLevel,
) -> SimdLevel {
    if let Some(kernel) = Kernel::new(level) {
        rows_halves(z, q, parallel, |zc, qc| kernels::z_add_qc(kernel, zc, qc, c, alpha));
        return kernel.level();
    }
    rows_split(z, q, parallel, |zc, qc| matmul(zc, Accum::Add, qc, c, alpha, Par::Seq));
    SimdLevel::Portable
}

/// `dst = q c` (`dst`: n x p). Split over the rows of `dst`, in row chunks.
pub(crate) fn set_qc(dst: MatMut<'_, f64>, q: MatRef<'_, f64>, c: MatRef<'_, f64>, parallel: bool) {
    rows_split(dst, q, parallel, |dc, qc| matmul(dc, Accum::Replace, qc, c, 1.0, Par::Seq));
}

/// Runs `f` on matching row chunks of `dst` and `q`, the two halves of the rows on two
/// threads when `parallel` (the chunking depends only on the shapes).
fn rows_split(
    dst: MatMut<'_, f64>,
    q: MatRef<'_, f64>,
    parallel: bool,
    f: impl Fn(MatMut<'_, f64>, MatRef<'_, f64>) + Sync,
) {
    rows_halves(dst, q, parallel, |mut d, q| {
        let n = d.nrows();
        let mut r0 = 0;
        while r0 < n {
            let r = ROW_CHUNK.min(n - r0);
            f(d.rb_mut().subrows_mut(r0, r), q.subrows(r0, r));
            r0 += r;
        }
    });
}

/// Runs `f` on the two halves of the rows of `dst` and `q` on two threads when `parallel`
/// (whole halves: the kernel blocks for the cache itself).
fn rows_halves(
    dst: MatMut<'_, f64>,
    q: MatRef<'_, f64>,
    parallel: bool,
    f: impl Fn(MatMut<'_, f64>, MatRef<'_, f64>) + Sync,
) {
    let n = dst.nrows();
    if parallel && n >= SPLIT_MIN {
        let h = n / 2;
        let (d0, d1) = dst.split_at_row_mut(h);
        let (q0, q1) = q.split_at_row(h);
        rayon::join(|| f(d0, q0), || f(d1, q1));
    } else {
        f(dst, q);
    }
}

/// `c = a^T b` for small outputs, sequential.
pub(crate) fn at_b(c: MatMut<'_, f64>, a: MatRef<'_, f64>, b: MatRef<'_, f64>) {
    matmul(c, Accum::Replace, a.transpose(), b, 1.0, Par::Seq);
}

/// `c = a b`, sequential.
pub(crate) fn a_b(c: MatMut<'_, f64>, a: MatRef<'_, f64>, b: MatRef<'_, f64>) {
    matmul(c, Accum::Replace, a, b, 1.0, Par::Seq);
}

/// Euclidean norm of a slice.
pub(crate) fn norm2(x: &[f64]) -> f64 {
    dot(x, x).sqrt()
}

/// `x . y` over the common length with eight independent partial sums (a fixed order, so
/// deterministic; a single running sum is bound by the latency of one addition per entry).
pub(crate) fn dot(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len().min(y.len());
    let (x, y) = (&x[..n], &y[..n]);
    let mut acc = [0.0f64; 8];
    let (xc, yc) = (x.chunks_exact(8), y.chunks_exact(8));
    let (xr, yr) = (xc.remainder(), yc.remainder());
    for (a, b) in xc.zip(yc) {
        for l in 0..8 {
            acc[l] += a[l] * b[l];
        }
    }
    for (l, (a, b)) in xr.iter().zip(yr).enumerate() {
        acc[l] += a * b;
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::Mat;

    fn data(n: usize, m: usize, s: usize) -> Mat<f64> {
        Mat::from_fn(n, m, |i, j| (((i * 131 + j * 71 + s * 17) % 193) as f64 - 96.0) / 13.0)
    }

    /// Every level this CPU runs (the test fails if one it runs was not exercised: each call
    /// returns the level that ran) agrees with the portable path to rounding, and each gives
    /// bitwise the same result on one thread and on two.
    #[test]
    fn every_level_agrees_with_portable_and_is_thread_count_independent() {
        let levels = SimdLevel::available();
        eprintln!("levels compared: {levels:?}");
        // std's own detection: every level the CPU runs must be among those compared.
        assert_eq!(levels, crate::kernels::tests::detected(), "a level this CPU runs is missing");
        assert_eq!(levels[0], SimdLevel::Portable);
        for &(n, m, b) in &[(9000, 37, 15), (5000, 16, 8), (4097, 130, 3), (100, 5, 2)] {
            let q = data(n, m, 1);
            let z = data(n, b, 2);
            let mut out: Vec<(Mat<f64>, Mat<f64>)> = Vec::new();
            for &level in &levels {
                let mut per_thread: Vec<(Mat<f64>, Mat<f64>)> = Vec::new();
                for parallel in [false, true] {
                    let mut c = Mat::<f64>::zeros(m, b);
                    let ran = qt_z_with(c.as_mut(), q.as_ref(), z.as_ref(), parallel, level);
                    assert_eq!(ran, level, "qt_z ran {ran:?} when {level:?} was asked");
                    let mut z2 = z.clone();
                    let ran = z_add_qc_with(
                        z2.as_mut(),
                        q.as_ref(),
                        c.as_ref(),
                        -1.0 / n as f64,
                        parallel,
                        level,
                    );
                    assert_eq!(ran, level, "z_add_qc ran {ran:?} when {level:?} was asked");
                    per_thread.push((c, z2));
                }
                assert!(per_thread[0] == per_thread[1], "{n}x{m}x{b} {level:?}: threads differ");
                out.push(per_thread.swap_remove(0));
            }
            for (level, (c, z2)) in levels.iter().zip(&out).skip(1) {
                let ec = (c - &out[0].0).norm_max() / out[0].0.norm_max();
                let ez = (z2 - &out[0].1).norm_max() / out[0].1.norm_max();
                assert!(ec < 1e-13 && ez < 1e-13, "{n}x{m}x{b} {level:?}: {ec:e} / {ez:e}");
            }
        }
    }

    #[test]
    fn dot_matches_a_plain_sum() {
        for n in [0u32, 1, 7, 8, 9, 1000] {
            let x: Vec<f64> = (0..n).map(|i| f64::from(i).sin()).collect();
            let y: Vec<f64> = (0..n).map(|i| (f64::from(i) * 0.3).cos()).collect();
            let plain: f64 = x.iter().zip(&y).map(|(a, b)| a * b).sum();
            assert!((dot(&x, &y) - plain).abs() <= 1e-12 * (1.0 + plain.abs()), "n = {n}");
        }
    }
}
