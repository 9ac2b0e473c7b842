//! AVX-512 and AVX2 kernels for the two tall-skinny products of block orthogonalisation,
//! and the choice of vector level ([`simd_level`]).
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
//! 60-70 % of it. Safe code only: `pulp` provides the vector types; the level is chosen at
//! run time, once ([`simd_level`]): AVX-512 (pulp's x86-v4, register tiles 4 x 4 and 16 x 8)
//! or AVX2 + FMA (x86-v3, 16 registers of 4 lanes: tiles 3 x 4 and 12 x 4, so the
//! accumulators, the loaded vectors and a broadcast fit without spilling); the callers in
//! [`crate::blas`] keep faer's GEMM as the portable path. The order of every floating-point
//! operation depends only on the shapes and the level, so results are deterministic (and
//! independent of the thread count, which splits outputs only); the levels round differently
//! (about 1e-15 relative in these products).

use std::sync::OnceLock;

use faer::{MatMut, MatRef};
use pulp::{Simd, WithSimd};

#[cfg(target_arch = "x86_64")]
pub use pulp::x86::{V3, V4};

/// The vector instruction level of the orthogonalisation kernels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub enum SimdLevel {
    /// faer's GEMM (whatever it dispatches to); every CPU.
    #[default]
    Portable,
    /// Our kernels on AVX2 + FMA (pulp's x86-v3).
    Avx2,
    /// Our kernels on AVX-512 (pulp's x86-v4).
    Avx512,
}

impl SimdLevel {
    /// Every level, lowest first.
    pub const ALL: [SimdLevel; 3] = [SimdLevel::Portable, SimdLevel::Avx2, SimdLevel::Avx512];

    /// The name `TDSEARCH_SIMD` takes: `portable`, `avx2`, `avx512`.
    pub fn as_str(self) -> &'static str {
        match self {
            SimdLevel::Portable => "portable",
            SimdLevel::Avx2 => "avx2",
            SimdLevel::Avx512 => "avx512",
        }
    }

    /// Parses [`SimdLevel::as_str`]'s names (case-insensitive).
    pub fn parse(s: &str) -> Option<SimdLevel> {
        Self::ALL.into_iter().find(|l| l.as_str().eq_ignore_ascii_case(s.trim()))
    }

    /// Whether this CPU can run the level.
    pub fn is_available(self) -> bool {
        match self {
            SimdLevel::Portable => true,
            #[cfg(target_arch = "x86_64")]
            SimdLevel::Avx2 => V3::try_new().is_some(),
            #[cfg(target_arch = "x86_64")]
            SimdLevel::Avx512 => V4::try_new().is_some(),
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// The best level this CPU runs.
    pub fn best() -> SimdLevel {
        Self::ALL.into_iter().rev().find(|l| l.is_available()).unwrap_or(SimdLevel::Portable)
    }

    /// The levels this CPU runs, lowest first.
    pub fn available() -> Vec<SimdLevel> {
        Self::ALL.into_iter().filter(|l| l.is_available()).collect()
    }
}

/// The level the solver uses, decided once per process: the best the CPU has, or the one the
/// environment variable `TDSEARCH_SIMD` (`avx512`, `avx2`, `portable`) names when the CPU can
/// run it (a level the CPU lacks, or an unknown name, gives the best it has). For tests and
/// benchmarks of the lower paths on a CPU that has the higher ones.
pub fn simd_level() -> SimdLevel {
    static LEVEL: OnceLock<SimdLevel> = OnceLock::new();
    *LEVEL.get_or_init(|| {
        let asked = std::env::var("TDSEARCH_SIMD").ok().and_then(|v| SimdLevel::parse(&v));
        asked.filter(|l| l.is_available()).unwrap_or_else(SimdLevel::best)
    })
}

/// One of our kernels' vector levels, with the proof that the CPU runs it.
#[derive(Debug, Clone, Copy)]
pub enum Kernel {
    /// AVX-512.
    #[cfg(target_arch = "x86_64")]
    V4(V4),
    /// AVX2 + FMA.
    #[cfg(target_arch = "x86_64")]
    V3(V3),
}

impl Kernel {
    /// The kernel of `level`, or `None` for [`SimdLevel::Portable`] or a level this CPU
    /// lacks.
    pub fn new(level: SimdLevel) -> Option<Kernel> {
        match level {
            SimdLevel::Portable => None,
            #[cfg(target_arch = "x86_64")]
            SimdLevel::Avx2 => V3::try_new().map(Kernel::V3),
            #[cfg(target_arch = "x86_64")]
            SimdLevel::Avx512 => V4::try_new().map(Kernel::V4),
            #[cfg(not(target_arch = "x86_64"))]
            _ => None,
        }
    }

    /// The level this kernel runs.
    pub fn level(self) -> SimdLevel {
        match self {
            #[cfg(target_arch = "x86_64")]
            Kernel::V4(_) => SimdLevel::Avx512,
            #[cfg(target_arch = "x86_64")]
            Kernel::V3(_) => SimdLevel::Avx2,
        }
    }
}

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

/// `c = q^T z` (`q`: n x m, `z`: n x b, `c`: m x b; unit row strides). Every entry is a
/// sum of lane-wise partial sums over blocks of `QTZ_ROWS` rows.
pub fn qt_z(kernel: Kernel, c: MatMut<'_, f64>, q: MatRef<'_, f64>, z: MatRef<'_, f64>) {
    let op = QtZ { c, q: cols(q), z: cols(z), n: q.nrows() };
    match kernel {
        #[cfg(target_arch = "x86_64")]
        Kernel::V4(simd) => Simd::vectorize(simd, op),
        #[cfg(target_arch = "x86_64")]
        Kernel::V3(simd) => Simd::vectorize(simd, op),
    }
}

/// `z += alpha q c` (`q`: n x m, `c`: m x b, `z`: n x b), `z` updated once per block of
/// `ZQC_COLS` columns of `q`.
pub fn z_add_qc(
    kernel: Kernel,
    z: MatMut<'_, f64>,
    q: MatRef<'_, f64>,
    c: MatRef<'_, f64>,
    alpha: f64,
) {
    let (m, b) = (c.nrows(), c.ncols());
    // alpha C, row-major: the broadcasts of one row of C are adjacent.
    let mut cs = vec![0.0f64; m * b];
    for j in 0..b {
        for i in 0..m {
            cs[i * b + j] = alpha * c[(i, j)];
        }
    }
    let n = z.nrows();
    let op = ZAddQc { z: cols_mut(z), q: cols(q), cs, n, b };
    match kernel {
        #[cfg(target_arch = "x86_64")]
        Kernel::V4(simd) => Simd::vectorize(simd, op),
        #[cfg(target_arch = "x86_64")]
        Kernel::V3(simd) => Simd::vectorize(simd, op),
    }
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
        // Rows of a register tile: 4 with 32 vector registers, 3 with 16 (3 x 4 tiles).
        let rows_max = if S::F64_LANES >= 8 { 4 } else { 3 };
        let zero = simd.splat_f64s(0.0);
        // Lane-wise partial sums, reduced once at the end: a fixed order.
        let mut part = vec![zero; m * b];
        let mut r0 = 0;
        while r0 < n {
            let r1 = (r0 + QTZ_ROWS).min(n);
            let mut i0 = 0;
            while i0 < m {
                let a = (m - i0).min(rows_max);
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
                        (3, 4) if rows_max == 3 => {
                            dot_tile::<S, 3, 4>(simd, qs, zs, r0, r1, out, i0, j0, b)
                        }
                        (3, 3) if rows_max == 3 => {
                            dot_tile::<S, 3, 3>(simd, qs, zs, r0, r1, out, i0, j0, b)
                        }
                        (3, 2) if rows_max == 3 => {
                            dot_tile::<S, 3, 2>(simd, qs, zs, r0, r1, out, i0, j0, b)
                        }
                        (3, _) => dot_tile::<S, 3, 1>(simd, qs, zs, r0, r1, out, i0, j0, b),
                        (2, _) => dot_tile::<S, 2, 1>(simd, qs, zs, r0, r1, out, i0, j0, b),
                        _ => dot_tile::<S, 1, 1>(simd, qs, zs, r0, r1, out, i0, j0, b),
                    }
                    // Tiles narrower than `rows_max` take one column of z at a time.
                    j0 += if a == rows_max { cc } else { 1 };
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
        if S::F64_LANES == 4 {
            return z_add_qc_avx2(simd, &mut z, &q, &cs, n, b);
        }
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
                // Row tiles of two vectors (three with 16 registers: 3 x 4 tiles load 7
                // vectors for 12 FMAs), then one vector, then the partial tail.
                let mut r = r0;
                if S::F64_LANES >= 8 {
                    while r + 2 * lanes <= r1 {
                        axpy_rows::<S, 2>(simd, qs, cb, b, &mut z, r, 2 * lanes);
                        r += 2 * lanes;
                    }
                } else {
                    while r + 3 * lanes <= r1 {
                        axpy_rows::<S, 3>(simd, qs, cb, b, &mut z, r, 3 * lanes);
                        r += 3 * lanes;
                    }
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

/// Rows of a register tile of the AVX2 `z += q cs` (three vectors of four).
const AVX2_TILE: usize = 12;
/// Rows and columns of `q` per cache block of the AVX2 `z += q cs`.
const AVX2_ROWS: usize = 480;
const AVX2_COLS: usize = 12;

/// The column tiles of `z` for the AVX2 kernel: widths of at most 4, as even as possible
/// (10 = 4 + 3 + 3, 6 = 3 + 3), so no tile is much narrower than the others.
fn col_tiles(b: usize) -> Vec<(usize, usize)> {
    let count = b.div_ceil(4);
    let mut out = Vec::with_capacity(count);
    let mut j0 = 0;
    for t in 0..count {
        let w = (b - j0).div_ceil(count - t);
        out.push((j0, w));
        j0 += w;
    }
    out
}

/// `z += q cs` with 16 vector registers (AVX2): register tiles of 12 rows (three vectors)
/// by at most 4 columns of `z`, accumulated over blocks of `AVX2_COLS` columns of `q` and
/// `AVX2_ROWS` rows. Measured on an AMD EPYC (Zen 1, one thread, n = 52565, m = 300,
/// b = 10, and n = 27894, m = 130, b = 6): 11-13 and 10-12 GFLOP/s against 7.4 and 6 for
/// the AVX-512-shaped tiles below (32 columns a block, a runtime check of the tile's
/// fullness inside the loop) and 10-12 and 4-6 for faer's GEMM. Blocks of 16 or more
/// columns of `q` ran slower (more concurrent streams than the prefetcher follows), 8 too
/// (`z` read and written too often).
fn z_add_qc_avx2<S: Simd>(
    simd: S,
    z: &mut [&mut [f64]],
    q: &[&[f64]],
    cs: &[f64],
    n: usize,
    b: usize,
) {
    let m = q.len();
    let full = n / AVX2_TILE * AVX2_TILE;
    let tiles = col_tiles(b);
    let mut r0 = 0;
    while r0 < full {
        let r1 = (r0 + AVX2_ROWS).min(full);
        let mut i0 = 0;
        while i0 < m {
            let kb = (m - i0).min(AVX2_COLS);
            let qs = &q[i0..i0 + kb];
            let cb = &cs[i0 * b..(i0 + kb) * b];
            let mut r = r0;
            while r < r1 {
                for &(j0, w) in &tiles {
                    match w {
                        4 => avx2_tile::<S, 4>(simd, qs, cb, b, j0, z, r),
                        3 => avx2_tile::<S, 3>(simd, qs, cb, b, j0, z, r),
                        2 => avx2_tile::<S, 2>(simd, qs, cb, b, j0, z, r),
                        _ => avx2_tile::<S, 1>(simd, qs, cb, b, j0, z, r),
                    }
                }
                r += AVX2_TILE;
            }
            i0 += kb;
        }
        r0 = r1;
    }
    // The last rows (fewer than a tile): every entry rounded exactly as a lane of a tile
    // (the same fused products over the same column blocks, then one addition to `z`), so
    // where the two halves of a parallel call meet does not change any bit.
    for r in full..n {
        for (j, zj) in z.iter_mut().enumerate() {
            let mut i0 = 0;
            while i0 < m {
                let i1 = (i0 + AVX2_COLS).min(m);
                let mut acc = 0.0;
                for (i, qi) in q.iter().enumerate().take(i1).skip(i0) {
                    acc = f64::mul_add(qi[r], cs[i * b + j], acc);
                }
                zj[r] += acc;
                i0 = i1;
            }
        }
    }
}

/// One tile: `z[r..r + 12, j0..j0 + C] += q[r..r + 12, ..] cb[.., j0..j0 + C]`.
#[inline(always)]
fn avx2_tile<S: Simd, const C: usize>(
    simd: S,
    q: &[&[f64]],
    cb: &[f64],
    b: usize,
    j0: usize,
    z: &mut [&mut [f64]],
    r: usize,
) {
    let mut acc = [[simd.splat_f64s(0.0); C]; 3];
    for (qi, crow) in q.iter().zip(cb.chunks_exact(b)) {
        let x = S::as_simd_f64s(&qi[r..r + AVX2_TILE]).0;
        let crow = &crow[j0..j0 + C];
        for c in 0..C {
            let s = simd.splat_f64s(crow[c]);
            for t in 0..3 {
                acc[t][c] = simd.mul_add_e_f64s(x[t], s, acc[t][c]);
            }
        }
    }
    for c in 0..C {
        let v = S::as_mut_simd_f64s(&mut z[j0 + c][r..r + AVX2_TILE]).0;
        for t in 0..3 {
            v[t] = simd.add_f64s(v[t], acc[t][c]);
        }
    }
}

/// `z[r..r + rows, :] += q[r..r + rows, :] cs` for `rows <= RT * lanes` (a partial last
/// vector only when `RT == 1`), `cols_max` columns of `z` at a time.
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
    // Columns of a register tile: 8 with 32 vector registers (16 accumulators), 4 with 16
    // (12 accumulators, three row vectors and a broadcast).
    let cols_max = if S::F64_LANES >= 8 { 8 } else { 4 };
    let mut j0 = 0;
    while j0 < b {
        let cc = (b - j0).min(cols_max);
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

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use faer::Mat;

    fn data(n: usize, m: usize, s: usize) -> Mat<f64> {
        Mat::from_fn(n, m, |i, j| (((i * 31 + j * 17 + s) % 97) as f64 - 48.0) / 7.0)
    }

    /// The levels this CPU runs by std's own feature detection (independent of pulp's,
    /// with the feature sets of pulp's x86-v3 and x86-v4).
    pub(crate) fn detected() -> Vec<SimdLevel> {
        let mut v = vec![SimdLevel::Portable];
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::is_x86_feature_detected as has;
            let v3 = has!("avx") && has!("avx2") && has!("fma") && has!("bmi1") && has!("bmi2");
            let v3 = v3 && has!("lzcnt") && has!("popcnt") && has!("sse4.2");
            if v3 {
                v.push(SimdLevel::Avx2);
            }
            let v4 = has!("avx512f") && has!("avx512bw") && has!("avx512cd");
            if v3 && v4 && has!("avx512dq") && has!("avx512vl") {
                v.push(SimdLevel::Avx512);
            }
        }
        v
    }

    #[test]
    fn avx2_column_tiles_cover_every_column_evenly() {
        assert_eq!(col_tiles(10), vec![(0, 4), (4, 3), (7, 3)]);
        assert_eq!(col_tiles(6), vec![(0, 3), (3, 3)]);
        assert_eq!(col_tiles(1), vec![(0, 1)]);
        for b in 1..70 {
            let t = col_tiles(b);
            assert_eq!(t.iter().map(|&(_, w)| w).sum::<usize>(), b);
            assert!(t.iter().all(|&(_, w)| (1..=4).contains(&w)));
            assert!(t.windows(2).all(|p| p[0].0 + p[0].1 == p[1].0));
        }
    }

    #[test]
    fn levels_parse_and_the_detected_ones_are_available() {
        for l in SimdLevel::ALL {
            assert_eq!(SimdLevel::parse(l.as_str()), Some(l));
        }
        assert_eq!(SimdLevel::parse(" AVX2 "), Some(SimdLevel::Avx2));
        assert_eq!(SimdLevel::parse("sse2"), None);
        assert_eq!(SimdLevel::available(), detected());
        assert_eq!(SimdLevel::best(), *detected().last().unwrap());
        assert!(simd_level().is_available());
    }

    /// Every kernel level this CPU runs (all of them, by std's detection: a missing one fails)
    /// against the definition, on ragged shapes that hit every tile and tail.
    #[test]
    fn kernels_match_the_definition_on_ragged_shapes() {
        let levels: Vec<Kernel> = detected().into_iter().filter_map(Kernel::new).collect();
        let ran: Vec<SimdLevel> = levels.iter().map(|k| k.level()).collect();
        eprintln!("kernel levels compared with the definition: {ran:?}");
        assert_eq!(
            ran,
            detected().into_iter().filter(|&l| l != SimdLevel::Portable).collect::<Vec<_>>()
        );
        for kernel in levels {
            for &(n, m, b) in &[(1, 1, 1), (7, 3, 2), (600, 13, 15), (1031, 130, 9), (2000, 5, 17)]
            {
                let q = data(n, m, 1);
                let z = data(n, b, 2);
                let mut c = Mat::<f64>::zeros(m, b);
                qt_z(kernel, c.as_mut(), q.as_ref(), z.as_ref());
                let want = q.transpose() * &z;
                let err = (&c - &want).norm_max() / want.norm_max().max(1.0);
                let l = kernel.level();
                assert!(err < 1e-13, "{l:?} qt_z {n}x{m}x{b}: {err}");
                let mut z2 = z.clone();
                z_add_qc(kernel, z2.as_mut(), q.as_ref(), c.as_ref(), -0.5);
                let want2 = &z - (&q * &c) * faer::Scale(0.5);
                let err2 = (&z2 - &want2).norm_max() / want2.norm_max().max(1.0);
                assert!(err2 < 1e-13, "{l:?} z_add_qc {n}x{m}x{b}: {err2}");
            }
        }
    }
}
