//! The matrix-product kernel of [`FlatIndex::search_batch`](crate::FlatIndex::search_batch):
//! many queries against every row with one GEMM per block of rows, then an exact re-rank.
//!
//! For `B` queries `Q` (`B x dim`) and a block of rows `X` (`r x dim`), the squared distances
//! are `|q|^2 + |x|^2 - 2 X Q^T` (faiss's `IndexFlatL2` batched path). The product runs at the
//! FMA units' rate (faer's GEMM, one thread), where the row-by-row kernel
//! ([`l2_squared`]) does a subtract, a multiply and an add per value and query. The expansion
//! is not the index's distance: it cancels when `|q - x|` is small against `|q| + |x|`, and it
//! rounds differently. So it only *selects candidates*: the `m = 2k + 8` smallest expanded
//! distances of each query are re-ranked with [`l2_squared`], and the answer is proven equal
//! to the brute-force one before it is returned:
//!
//! - Every expanded distance is within `E = 4 (dim + 4) u (|q| + max|x|)^2` of the
//!   [`l2_squared`] value of the same pair (`u = 2^-24`; the dot product, the norms and the
//!   kernel each err by at most about `(dim + 2) u (|q| + |x|)^2`, Higham's bound for any
//!   summation order, fused or not; `E` is twice their sum).
//! - Let `t` be the largest expanded distance among the `m` candidates. A row that is not a
//!   candidate has an expanded distance `>= t`, so a kernel distance `>= t - E`. If the k-th
//!   smallest kernel distance among the candidates is `< t - E`, no other row can enter the
//!   top k (not even by the key tie-break), and the re-ranked candidates are the answer.
//! - Otherwise (many rows at nearly the same distance: duplicates, a query far from every
//!   row) the caller answers that query with the row-by-row scan. Either way the result is
//!   bit-identical to [`FlatIndex::search`](crate::FlatIndex::search).

use std::hash::Hash;

use faer::linalg::matmul::matmul;
use faer::prelude::{Reborrow, ReborrowMut};
use faer::{Accum, Mat, MatRef, Par};

use crate::distance::l2_squared;
use crate::flat::{Neighbor, TopK};

/// Rows per GEMM block: 1,024 rows of 128 f32 = 512 KiB read once per batch (256 and 4,096
/// measured no faster).
const BLOCK_ROWS: usize = 1024;

/// Queries from which the GEMM kernel is used (below it the product is a few matrix-vector
/// products, bound by memory like the row-by-row scan).
pub(crate) const MIN_QUERIES: usize = 4;

/// The answers of `queries` (row after row) among the rows of `data` (row after row, keyed by
/// `keys`), `skips[i]` the row query `i` must not return (`usize::MAX`: none). `None` at
/// position `i`: the bound did not prove query `i`'s candidates complete; the caller scans.
pub(crate) fn search<K: Copy + Eq + Hash + Ord>(
    dim: usize,
    data: &[f32],
    keys: &[K],
    queries: &[f32],
    k: usize,
    skips: &[usize],
) -> Vec<Option<Vec<Neighbor<K>>>> {
    let nq = queries.len() / dim;
    let n = keys.len();
    let m = k.saturating_mul(2).saturating_add(8);
    // Squared norms with the kernel's lane accumulators (a plain `sum()` is one serial chain).
    let zero = vec![0f32; dim];
    let q_sq: Vec<f32> = queries.chunks_exact(dim).map(|q| l2_squared(q, &zero)).collect();
    let q_mat = MatRef::from_row_major_slice(queries, nq, dim);
    // Column i holds row i's products with every query (column-major, so contiguous): `Q X^T`
    // is the faster orientation of faer's kernel here (24 against 30 ms for 32 queries and
    // 100K rows, AVX2).
    let mut g = Mat::<f32>::zeros(nq, BLOCK_ROWS.min(n).max(1));
    let mut d = vec![0f32; nq];
    let mut max_x_sq = 0f32;
    // Candidates by (expanded distance, row): the row finds the vector for the re-rank.
    let mut cands: Vec<TopK<usize>> = (0..nq).map(|_| TopK::new(m)).collect();
    pulp::Arch::new().dispatch(|| {
        for (b, chunk) in data.chunks(BLOCK_ROWS * dim).enumerate() {
            let r = chunk.len() / dim;
            let base = b * BLOCK_ROWS;
            let x_mat = MatRef::from_row_major_slice(chunk, r, dim);
            let mut gb = g.as_mut().subcols_mut(0, r);
            matmul(gb.rb_mut(), Accum::Replace, q_mat, x_mat.transpose(), 1.0f32, Par::Seq);
            let gb = gb.rb();
            for (i, row) in chunk.chunks_exact(dim).enumerate() {
                let xs = l2_squared(row, &zero);
                max_x_sq = max_x_sq.max(xs);
                let col = gb.col(i);
                for ((dj, &qs), &p) in d.iter_mut().zip(&q_sq).zip(col.iter()) {
                    *dj = qs + xs - 2.0 * p;
                }
                for ((top, &dj), &skip) in cands.iter_mut().zip(&d).zip(skips) {
                    if base + i != skip {
                        top.offer(dj, base + i);
                    }
                }
            }
        }
    });
    let u = f32::EPSILON / 2.0;
    let max_x = max_x_sq.sqrt();
    queries
        .chunks_exact(dim)
        .zip(cands)
        .zip(&q_sq)
        .map(|((q, top), &qs)| {
            // Not full: every row but the skipped one is a candidate, nothing to prove.
            let bound = (top.len() == m).then(|| {
                let e = 4.0 * (dim as f32 + 4.0) * u * (qs.sqrt() + max_x).powi(2);
                top.worst_kept() - e
            });
            let mut exact: Vec<(f32, K)> = top
                .into_keys()
                .into_iter()
                .map(|row| (l2_squared(q, &data[row * dim..(row + 1) * dim]), keys[row]))
                .collect();
            exact.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then_with(|| a.1.cmp(&b.1)));
            exact.truncate(k);
            let proven = match (bound, exact.last()) {
                (Some(t), Some(&(dk, _))) => dk < t,
                _ => true,
            };
            proven.then(|| {
                exact.into_iter().map(|(d, key)| Neighbor { key, distance: d.sqrt() }).collect()
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn rows(n: usize, dim: usize, offset: f32, seed: u64) -> (Vec<f32>, Vec<u32>) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let data = (0..n * dim).map(|_| offset + rng.random::<f32>()).collect();
        (data, (0..n as u32).collect())
    }

    /// On ordinary vectors the bound proves the candidates (the kernel answers, no rescan).
    #[test]
    fn the_bound_proves_ordinary_queries() {
        let dim = 128;
        let (data, keys) = rows(3000, dim, 0.0, 1);
        let queries: Vec<f32> = data[..8 * dim].iter().map(|x| x + 0.01).collect();
        let skips = vec![usize::MAX; 8];
        let got = search(dim, &data, &keys, &queries, 10, &skips);
        assert!(got.iter().all(Option::is_some), "a query needed the row-by-row scan");
        for (j, a) in got.iter().enumerate() {
            assert_eq!(a.as_ref().unwrap()[0].key, j as u32, "query {j}: its own row is nearest");
        }
    }

    /// Far from the origin and close together, the expansion cancels: the bound refuses.
    #[test]
    fn the_bound_refuses_where_the_expansion_cancels() {
        let dim = 32;
        let (mut data, keys) = rows(500, dim, 0.0, 2);
        for x in &mut data {
            *x = 1.0e4 + *x * 1.0e-3;
        }
        let queries = data[..4 * dim].to_vec();
        let got = search(dim, &data, &keys, &queries, 5, &[usize::MAX; 4]);
        assert!(got.iter().all(Option::is_none));
    }
}
