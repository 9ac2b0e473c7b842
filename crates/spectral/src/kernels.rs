//! AVX-512 kernels for the two tall-skinny products of block orthogonalisation.
//!
//! Block Gram-Schmidt spends its time in `C = Q^T Z` and `Z += alpha Q C` with `Q` tall
//! (`n` ~ 5e4 rows, `m` ~ 400 columns) and `Z` a block of `b` ~ 8-64 columns. General GEMM
//! kernels pack their operands for a large inner dimension on the *output* side and reach
//! 20-30 GFLOP/s on these shapes here; both products are really one streaming pass over `Q`,
//! which these kernels make (register tiles of 4 x 4 and 16 x 8, cache blocks of `Q`;
//! `examples/blas_shapes.rs` times them against faer).
//!
//! On this machine both products are bound by memory bandwidth at `b` ~ 15 (about 8 GB/s a
//! core once the basis outgrows the cache); the kernels reach that bound, faer's GEMM about
//! 60-70 % of it. Safe code only: `pulp` provides the vector types and selects the AVX-512 path at run
//! time ([`V4::try_new`]); the callers in [`crate::blas`] keep faer's GEMM for CPUs without
//! it. The order of every floating-point operation depends only on the shapes, so results
//! are deterministic (and independent of the thread count, which splits outputs only).

use faer::{MatMut, MatRef};
use pulp::{Simd, WithSimd};

#[cfg(target_arch = "x86_64")]
pub use pulp::x86::V4;

/// Rows of `Q` per cache block in [`qt_z`] (a 4-column strip is 16 KB, `Z`'s block is
/// `512 b` doubles).
const QTZ_ROWS: usize = 512;
/// Rows and columns of `Q` per cache block in [`z_add_qc`] (512 KB of `Q`; 16 columns or
/// fewer, or 256 rows, left the hardware prefetcher too many streams and ran at half speed).
const ZQC_ROWS: usize = 2048;
const ZQC_COLS: usize = 32;

/// Columns of `c` as mutable slices (`c` column-major with unit row stride).
fn cols_mut<'a>(c: MatMut<'a, f64>) -> Vec<&'a mut [f64]> {
    c.col_iter_mut()
        .map(|col| col.try_as_col_major_mut().expect("unit row stride").as_slice_mut())
        .collect()
}

fn cols<'a>(q: MatRef<'a, f64>) -> Vec<&'a [f64]> {
    q.col_iter().map(|col| col.try_as_col_major().expect("unit row stride").as_slice()).collect()
}

/// `c = q^T z` on the AVX-512 path (`q`: n x m, `z`: n x b, `c`: m x b; unit row strides).
/// Every entry is a sum of lane-wise partial sums over blocks of `QTZ_ROWS` rows.
#[cfg(target_arch = "x86_64")]
pub fn qt_z(simd: V4, c: MatMut<'_, f64>, q: MatRef<'_, f64>, z: MatRef<'_, f64>) {
    Simd::vectorize(simd, QtZ { c, q: cols(q), z: cols(z), n: q.nrows() });
}

/// `z += alpha q c` on the AVX-512 path (`q`: n x m, `c`: m x b, `z`: n x b), `z` updated once
/// per block of `ZQC_COLS` columns of `q`.
#[cfg(target_arch = "x86_64")]
pub fn z_add_qc(simd: V4, z: MatMut<'_, f64>, q: MatRef<'_, f64>, c: MatRef<'_, f64>, alpha: f64) {
    let (m, b) = (c.nrows(), c.ncols());
    // alpha C, row-major: the broadcasts of one row of C are adjacent.
    let mut cs = vec![0.0f64; m * b];
    for j in 0..b {
        for i in 0..m {
            cs[i * b + j] = alpha * c[(i, j)];
        }
    }
    let n = z.nrows();
    Simd::vectorize(simd, ZAddQc { z: cols_mut(z), q: cols(q), cs, n, b });
}

struct QtZ<'a> {
    c: MatMut<'a, f64>,
    q: Vec<&'a [f64]>,
    z: Vec<&'a [f64]>,
    n: usize,
}

impl WithSimd for QtZ<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, simd: S) {
        let QtZ { mut c, q, z, n } = self;
        let (m, b) = (q.len(), z.len());
        let zero = simd.splat_f64s(0.0);
        // Lane-wise partial sums, reduced once at the end: a fixed order.
        let mut part = vec![zero; m * b];
        let mut r0 = 0;
        while r0 < n {
            let r1 = (r0 + QTZ_ROWS).min(n);
            let mut i0 = 0;
            while i0 < m {
                let a = (m - i0).min(4);
                let mut j0 = 0;
                while j0 < b {
                    let cc = (b - j0).min(4);
                    let qs = &q[i0..i0 + a];
                    let zs = &z[j0..j0 + cc];
                    let out = &mut part[..];
                    match (a, cc) {
                        (4, 4) => dot_tile::<S, 4, 4>(simd, qs, zs, r0, r1, out, i0, j0, b),
                        (4, 3) => dot_tile::<S, 4, 3>(simd, qs, zs, r0, r1, out, i0, j0, b),
                        (4, 2) => dot_tile::<S, 4, 2>(simd, qs, zs, r0, r1, out, i0, j0, b),
                        (4, 1) => dot_tile::<S, 4, 1>(simd, qs, zs, r0, r1, out, i0, j0, b),
                        (3, _) => dot_tile::<S, 3, 1>(simd, qs, zs, r0, r1, out, i0, j0, b),
                        (2, _) => dot_tile::<S, 2, 1>(simd, qs, zs, r0, r1, out, i0, j0, b),
                        _ => dot_tile::<S, 1, 1>(simd, qs, zs, r0, r1, out, i0, j0, b),
                    }
                    // The narrow-row tiles above take one column of z at a time.
                    j0 += if a == 4 { cc } else { 1 };
                }
                i0 += a;
            }
            r0 = r1;
        }
        for j in 0..b {
            for i in 0..m {
                c[(i, j)] = simd.reduce_sum_f64s(part[i * b + j]);
            }
        }
    }
}

/// Adds `q[a][r0..r1] . z[c][r0..r1]` (lane-wise) to `part[(i0 + a) * b + j0 + c]`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn dot_tile<S: Simd, const A: usize, const C: usize>(
    simd: S,
    q: &[&[f64]],
    z: &[&[f64]],
    r0: usize,
    r1: usize,
    part: &mut [S::f64s],
    i0: usize,
    j0: usize,
    b: usize,
) {
    let qv: [(&[S::f64s], &[f64]); A] = core::array::from_fn(|a| S::as_simd_f64s(&q[a][r0..r1]));
    let zv: [(&[S::f64s], &[f64]); C] = core::array::from_fn(|c| S::as_simd_f64s(&z[c][r0..r1]));
    let len = zv[0].0.len();
    let mut acc = [[simd.splat_f64s(0.0); C]; A];
    for t in 0..len {
        let x: [S::f64s; A] = core::array::from_fn(|a| qv[a].0[t]);
        for c in 0..C {
            let y = zv[c].0[t];
            for a in 0..A {
                acc[a][c] = simd.mul_add_e_f64s(x[a], y, acc[a][c]);
            }
        }
    }
    if !zv[0].1.is_empty() {
        let x: [S::f64s; A] = core::array::from_fn(|a| simd.partial_load_f64s(qv[a].1));
        for c in 0..C {
            let y = simd.partial_load_f64s(zv[c].1);
            for a in 0..A {
                acc[a][c] = simd.mul_add_e_f64s(x[a], y, acc[a][c]);
            }
        }
    }
    for a in 0..A {
        for c in 0..C {
            let p = &mut part[(i0 + a) * b + j0 + c];
            *p = simd.add_f64s(*p, acc[a][c]);
        }
    }
}

struct ZAddQc<'a, 'b> {
    z: Vec<&'b mut [f64]>,
    q: Vec<&'a [f64]>,
    /// `alpha C`, row-major `m` by `b`.
    cs: Vec<f64>,
    n: usize,
    b: usize,
}

impl WithSimd for ZAddQc<'_, '_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, simd: S) {
        let ZAddQc { mut z, q, cs, n, b } = self;
        let m = q.len();
        let lanes = S::F64_LANES;
        let mut r0 = 0;
        while r0 < n {
            let r1 = (r0 + ZQC_ROWS).min(n);
            let mut i0 = 0;
            while i0 < m {
                let i1 = (i0 + ZQC_COLS).min(m);
                let qs = &q[i0..i1];
                let cb = &cs[i0 * b..i1 * b];
                // Row tiles of two vectors, then one vector, then the partial tail.
                let mut r = r0;
                while r + 2 * lanes <= r1 {
                    axpy_rows::<S, 2>(simd, qs, cb, b, &mut z, r, 2 * lanes);
                    r += 2 * lanes;
                }
                while r < r1 {
                    let rows = (r1 - r).min(lanes);
                    axpy_rows::<S, 1>(simd, qs, cb, b, &mut z, r, rows);
                    r += rows;
                }
                i0 = i1;
            }
            r0 = r1;
        }
    }
}

/// `z[r..r + rows, :] += q[r..r + rows, :] cs` for `rows <= RT * lanes` (a partial last
/// vector only when `RT == 1`), eight columns of `z` at a time.
#[inline(always)]
fn axpy_rows<S: Simd, const RT: usize>(
    simd: S,
    q: &[&[f64]],
    cs: &[f64],
    b: usize,
    z: &mut [&mut [f64]],
    r: usize,
    rows: usize,
) {
    let mut j0 = 0;
    while j0 < b {
        let cc = (b - j0).min(8);
        match cc {
            8 => axpy_tile::<S, RT, 8>(simd, q, cs, b, j0, z, r, rows),
            7 => axpy_tile::<S, RT, 7>(simd, q, cs, b, j0, z, r, rows),
            6 => axpy_tile::<S, RT, 6>(simd, q, cs, b, j0, z, r, rows),
            5 => axpy_tile::<S, RT, 5>(simd, q, cs, b, j0, z, r, rows),
            4 => axpy_tile::<S, RT, 4>(simd, q, cs, b, j0, z, r, rows),
            3 => axpy_tile::<S, RT, 3>(simd, q, cs, b, j0, z, r, rows),
            2 => axpy_tile::<S, RT, 2>(simd, q, cs, b, j0, z, r, rows),
            _ => axpy_tile::<S, RT, 1>(simd, q, cs, b, j0, z, r, rows),
        }
        j0 += cc;
    }
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn axpy_tile<S: Simd, const RT: usize, const C: usize>(
    simd: S,
    q: &[&[f64]],
    cs: &[f64],
    b: usize,
    j0: usize,
    z: &mut [&mut [f64]],
    r: usize,
    rows: usize,
) {
    let lanes = S::F64_LANES;
    let full = rows == RT * lanes;
    let mut acc = [[simd.splat_f64s(0.0); C]; RT];
    for (i, qi) in q.iter().enumerate() {
        let seg = &qi[r..r + rows];
        let x: [S::f64s; RT] = if full {
            let v = S::as_simd_f64s(seg).0;
            core::array::from_fn(|t| v[t])
        } else {
            core::array::from_fn(|_| simd.partial_load_f64s(seg))
        };
        let crow = &cs[i * b + j0..i * b + j0 + C];
        for c in 0..C {
            let s = simd.splat_f64s(crow[c]);
            for t in 0..RT {
                acc[t][c] = simd.mul_add_e_f64s(x[t], s, acc[t][c]);
            }
        }
    }
    for c in 0..C {
        let seg = &mut z[j0 + c][r..r + rows];
        if full {
            let v = S::as_mut_simd_f64s(seg).0;
            for t in 0..RT {
                v[t] = simd.add_f64s(v[t], acc[t][c]);
            }
        } else {
            let old = simd.partial_load_f64s(seg);
            simd.partial_store_f64s(seg, simd.add_f64s(old, acc[0][c]));
        }
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;
    use faer::Mat;

    fn data(n: usize, m: usize, s: usize) -> Mat<f64> {
        Mat::from_fn(n, m, |i, j| (((i * 31 + j * 17 + s) % 97) as f64 - 48.0) / 7.0)
    }

    #[test]
    fn kernels_match_the_definition_on_ragged_shapes() {
        let Some(simd) = V4::try_new() else { return };
        for &(n, m, b) in &[(1, 1, 1), (7, 3, 2), (600, 13, 15), (1031, 130, 9), (2000, 5, 17)] {
            let q = data(n, m, 1);
            let z = data(n, b, 2);
            let mut c = Mat::<f64>::zeros(m, b);
            qt_z(simd, c.as_mut(), q.as_ref(), z.as_ref());
            let want = q.transpose() * &z;
            let err = (&c - &want).norm_max() / want.norm_max().max(1.0);
            assert!(err < 1e-13, "qt_z {n}x{m}x{b}: {err}");
            let mut z2 = z.clone();
            z_add_qc(simd, z2.as_mut(), q.as_ref(), c.as_ref(), -0.5);
            let want2 = &z - (&q * &c) * faer::Scale(0.5);
            let err2 = (&z2 - &want2).norm_max() / want2.norm_max().max(1.0);
            assert!(err2 < 1e-13, "z_add_qc {n}x{m}x{b}: {err2}");
        }
    }
}
