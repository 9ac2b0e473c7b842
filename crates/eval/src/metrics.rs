//! Retrieval metrics of the Princeton Shape Benchmark (Shilane et al. 2004) and the SHREC
//! tracks, from a distance matrix and class labels. Pure functions.

/// Recall levels of the precision-recall curve: 0.05, 0.10, ..., 1.00.
pub const PR_LEVELS: usize = 20;

/// Metrics of one query or their mean over queries. Every value is in `[0, 1]`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Metrics {
    /// Nearest neighbour: whether the closest other shape is in the query's class.
    pub nn: f64,
    /// First tier: hits in the top `K` divided by `K`, `K` = class size - 1.
    pub ft: f64,
    /// Second tier: hits in the top `2K` divided by `K`.
    pub st: f64,
    /// E-measure at cut-off 32: `2 c / (K + 32)` with `c` the hits in the top 32 (the harmonic
    /// mean of precision `c/32` and recall `c/K`).
    pub e: f64,
    /// Discounted cumulative gain `G_1 + sum_{i >= 2} G_i / log2(i)` over the whole ranked
    /// list, divided by the ideal (all `K` hits first).
    pub dcg: f64,
    /// Average precision: the mean over the `K` hits of the precision at each hit's rank.
    pub ap: f64,
}

/// The evaluation of a whole ranking experiment.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// Mean over the queries that have at least one other member of their class (`mAP` is
    /// `mean.ap`).
    pub mean: Metrics,
    /// Per item (`None` for an item alone in its class or not a query).
    pub per_query: Vec<Option<Metrics>>,
    /// Mean interpolated precision at recall `(j + 1) / PR_LEVELS`, `j = 0..PR_LEVELS`:
    /// for each query, the largest precision at any recall at least that level.
    pub pr: Vec<(f64, f64)>,
    /// Queries that counted (had a class mate), including those without a descriptor.
    pub queries: usize,
}

/// The ranked list of `q` against every other item: indices by ascending distance, ties by
/// index (the query itself left out).
pub fn ranking(dist_row: &[f32], q: usize) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..dist_row.len()).filter(|&i| i != q).collect();
    idx.sort_by(|&a, &b| dist_row[a].total_cmp(&dist_row[b]).then(a.cmp(&b)));
    idx
}

/// Metrics of one ranked list: `relevant[r]` says whether the item at rank `r` (0-based) is
/// in the query's class; `k` is the number of relevant items in the whole collection. `None`
/// when `k == 0`.
pub fn query_metrics(relevant: &[bool], k: usize) -> Option<Metrics> {
    if k == 0 {
        return None;
    }
    let hits_in = |n: usize| relevant.iter().take(n).filter(|&&r| r).count() as f64;
    let kf = k as f64;
    let nn = if relevant.first() == Some(&true) { 1.0 } else { 0.0 };
    let ft = hits_in(k) / kf;
    let st = hits_in(2 * k) / kf;
    let e = 2.0 * hits_in(32) / (kf + 32.0);
    let gain = |r: usize| if r == 0 { 1.0 } else { 1.0 / ((r + 1) as f64).log2() };
    let dcg: f64 = relevant.iter().enumerate().filter(|(_, &r)| r).map(|(i, _)| gain(i)).sum();
    let ideal: f64 = (0..k).map(gain).sum();
    let mut found = 0usize;
    let mut ap = 0.0;
    for (i, _) in relevant.iter().enumerate().filter(|(_, &r)| r) {
        found += 1;
        ap += found as f64 / (i + 1) as f64;
    }
    Some(Metrics { nn, ft, st, e, dcg: dcg / ideal, ap: ap / kf })
}

/// Interpolated precision at the [`PR_LEVELS`] recall levels for one ranked list.
pub fn query_pr(relevant: &[bool], k: usize) -> Vec<f64> {
    // (recall, precision) at every hit; interpolated precision = max precision at recall >= r.
    let mut points = Vec::with_capacity(k);
    let mut found = 0usize;
    for (i, &r) in relevant.iter().enumerate() {
        if r {
            found += 1;
            points.push((found as f64 / k as f64, found as f64 / (i + 1) as f64));
        }
    }
    (1..=PR_LEVELS)
        .map(|j| {
            let level = j as f64 / PR_LEVELS as f64;
            points.iter().filter(|(rc, _)| *rc >= level - 1e-12).map(|p| p.1).fold(0.0, f64::max)
        })
        .collect()
}

/// Ranks every item against all others (the query left out) by the square distance matrix
/// `dist` (row-major, `n x n`) and averages the metrics over queries. `labels[i]` is item
/// `i`'s class.
///
/// # Panics
/// If `dist.len() != labels.len()^2`.
pub fn evaluate<L: PartialEq>(dist: &[f32], labels: &[L]) -> Evaluation {
    let n = labels.len();
    evaluate_queries(dist, labels, &vec![false; n], &vec![true; n])
}

/// The ranked list of the present item `q` when some items have no descriptor
/// (`missing[i]`): the present others by ascending distance (ties by index), then the missing
/// ones, those outside `q`'s class first and its missing class mates last (the worst place a
/// shape that was never found can take). `dist_row`'s entries of missing items are ignored.
pub fn ranking_with_missing<L: PartialEq>(
    dist_row: &[f32],
    q: usize,
    missing: &[bool],
    labels: &[L],
) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..dist_row.len())
        .filter(|&i| i != q && !missing.get(i).copied().unwrap_or(false))
        .collect();
    idx.sort_by(|&a, &b| dist_row[a].total_cmp(&dist_row[b]).then(a.cmp(&b)));
    let absent = |i: usize| i != q && missing.get(i).copied().unwrap_or(false);
    idx.extend((0..dist_row.len()).filter(|&i| absent(i) && labels[i] != labels[q]));
    idx.extend((0..dist_row.len()).filter(|&i| absent(i) && labels[i] == labels[q]));
    idx
}

/// [`evaluate`] with items that have no descriptor and a chosen set of queries.
///
/// Every item is in the database; `missing[i]` says item `i` has no descriptor (its rows and
/// columns of `dist` are ignored). A missing item counts as a miss everywhere: it is ranked
/// below every present item in every list (see [`ranking_with_missing`]), still counts in its
/// class size `K`, and as a query it retrieves nothing relevant (every metric 0). Only the
/// items with `is_query[i]` are queries (the others stay in the database);
/// [`Evaluation::per_query`] is `None` for the rest. Restricting the queries to some classes
/// therefore scores them against the whole database, not a smaller one.
///
/// # Panics
/// If `dist.len() != n^2` or `missing` or `is_query` is not `n` long (`n = labels.len()`).
pub fn evaluate_queries<L: PartialEq>(
    dist: &[f32],
    labels: &[L],
    missing: &[bool],
    is_query: &[bool],
) -> Evaluation {
    let n = labels.len();
    assert_eq!(dist.len(), n * n, "distance matrix must be n x n");
    assert_eq!(missing.len(), n, "missing must have one flag per item");
    assert_eq!(is_query.len(), n, "is_query must have one flag per item");
    let mut per_query = Vec::with_capacity(n);
    let mut sum = Metrics::default();
    let mut pr_sum = [0.0; PR_LEVELS];
    let mut queries = 0usize;
    for q in 0..n {
        if !is_query[q] {
            per_query.push(None);
            continue;
        }
        let k = (0..n).filter(|&i| i != q && labels[i] == labels[q]).count();
        // A query without a descriptor finds nothing: a list of n - 1 misses.
        let relevant: Vec<bool> = if missing[q] {
            vec![false; n.saturating_sub(1)]
        } else {
            ranking_with_missing(&dist[q * n..(q + 1) * n], q, missing, labels)
                .iter()
                .map(|&i| labels[i] == labels[q])
                .collect()
        };
        let m = query_metrics(&relevant, k);
        if let Some(m) = m {
            queries += 1;
            sum.nn += m.nn;
            sum.ft += m.ft;
            sum.st += m.st;
            sum.e += m.e;
            sum.dcg += m.dcg;
            sum.ap += m.ap;
            for (s, p) in pr_sum.iter_mut().zip(query_pr(&relevant, k)) {
                *s += p;
            }
        }
        per_query.push(m);
    }
    let d = queries.max(1) as f64;
    let mean = Metrics {
        nn: sum.nn / d,
        ft: sum.ft / d,
        st: sum.st / d,
        e: sum.e / d,
        dcg: sum.dcg / d,
        ap: sum.ap / d,
    };
    let pr = pr_sum
        .iter()
        .enumerate()
        .map(|(j, s)| ((j + 1) as f64 / PR_LEVELS as f64, s / d))
        .collect();
    Evaluation { mean, per_query, pr, queries }
}

/// The rows and columns `idx` of the `n x n` row-major matrix `dist`, as an
/// `idx.len() x idx.len()` matrix (a smaller database made of those items alone).
///
/// # Panics
/// If `dist.len() != n^2` or an index is out of range.
pub fn submatrix(dist: &[f32], n: usize, idx: &[usize]) -> Vec<f32> {
    assert_eq!(dist.len(), n * n, "distance matrix must be n x n");
    let m = idx.len();
    let mut d = vec![0f32; m * m];
    for (a, &i) in idx.iter().enumerate() {
        for (b, &j) in idx.iter().enumerate() {
            d[a * m + b] = dist[i * n + j];
        }
    }
    d
}

/// The `n x n` L2 distance matrix of `vectors` (row-major).
pub fn distance_matrix(vectors: &[Vec<f32>]) -> Vec<f32> {
    let n = vectors.len();
    let mut d = vec![0f32; n * n];
    for i in 0..n {
        for j in i + 1..n {
            let v = tdsearch_descriptor::distance(&vectors[i], &vectors[j]);
            d[i * n + j] = v;
            d[j * n + i] = v;
        }
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) {
        assert!((a - b).abs() < 1e-12, "{a} != {b}");
    }

    /// Points on a line: classes far apart, so every ranking is perfect.
    #[test]
    fn perfect_ranking_scores_one_everywhere() {
        let xs = [0.0f32, 0.1, 0.2, 10.0, 10.1, 20.0, 20.2, 20.1];
        let labels = [0, 0, 0, 1, 1, 2, 2, 2];
        let n = xs.len();
        let d: Vec<f32> = (0..n * n).map(|i| (xs[i / n] - xs[i % n]).abs()).collect();
        let ev = evaluate(&d, &labels);
        let m = ev.mean;
        for v in [m.nn, m.ft, m.st, m.dcg, m.ap] {
            close(v, 1.0);
        }
        // E-measure with K < 32 cannot reach 1: 2K/(K+32) per query.
        let e: f64 = labels
            .iter()
            .map(|l| {
                let k = labels.iter().filter(|x| *x == l).count() as f64 - 1.0;
                2.0 * k / (k + 32.0)
            })
            .sum::<f64>()
            / n as f64;
        close(m.e, e);
        assert!(ev.pr.iter().all(|&(_, p)| (p - 1.0).abs() < 1e-12));
        assert_eq!(ev.queries, n);
    }

    /// A hand-computed list: relevance R N R N N R (K = 3 relevant among 6 others).
    #[test]
    fn hand_computed_query() {
        let rel = [true, false, true, false, false, true];
        let m = query_metrics(&rel, 3).unwrap();
        close(m.nn, 1.0);
        close(m.ft, 2.0 / 3.0); // hits in top 3: ranks 1 and 3
        close(m.st, 1.0); // top 6: all 3
        close(m.e, 2.0 * 3.0 / 35.0);
        // DCG = 1 + 1/log2(3) + 1/log2(6); ideal = 1 + 1/log2(2) + 1/log2(3)
        let dcg = 1.0 + 1.0 / 3f64.log2() + 1.0 / 6f64.log2();
        let ideal = 1.0 + 1.0 + 1.0 / 3f64.log2();
        close(m.dcg, dcg / ideal);
        // AP = (1/1 + 2/3 + 3/6) / 3
        close(m.ap, (1.0 + 2.0 / 3.0 + 0.5) / 3.0);
        // PR: hits at recall 1/3 (p 1), 2/3 (p 2/3), 1 (p 1/2).
        let pr = query_pr(&rel, 3);
        close(pr[0], 1.0); // recall 0.05
    }

    #[test]
    fn pr_levels_are_interpolated() {
        let rel = [true, false, true, false, false, true];
        let pr = query_pr(&rel, 3);
        // recall 0.30 <= 1/3: best precision over all hits = 1.
        close(pr[5], 1.0);
        // recall 0.35 and 0.65: hits at recall 2/3 (2/3) and 1 (1/2) -> 2/3.
        close(pr[6], 2.0 / 3.0);
        close(pr[12], 2.0 / 3.0);
        // recall 0.70 .. 1.0: only the last hit -> 1/2.
        close(pr[13], 0.5);
        close(pr[19], 0.5);
    }

    #[test]
    fn worst_ranking_and_singletons() {
        // Query 0's class mate is the farthest of 4 others; item 5 is alone in its class.
        let labels = [0, 1, 1, 1, 0, 2];
        let xs = [0.0f32, 1.0, 1.1, 1.2, 9.0, 100.0];
        let n = xs.len();
        let d: Vec<f32> = (0..n * n).map(|i| (xs[i / n] - xs[i % n]).abs()).collect();
        let ev = evaluate(&d, &labels);
        assert!(ev.per_query[5].is_none());
        assert_eq!(ev.queries, 5);
        let q0 = ev.per_query[0].unwrap();
        close(q0.nn, 0.0);
        close(q0.ft, 0.0);
        close(q0.st, 0.0); // 2K = 2: ranks 1..2 are class 1
                           // Ranked: items 1, 2, 3, 4 (the mate, rank 4), 5.
        close(q0.ap, 1.0 / 4.0);
        close(q0.dcg, 1.0 / 4f64.log2());
    }

    /// Three `a` shapes (one without a descriptor) and three `b` shapes, far apart on a line.
    fn with_one_missing() -> (Vec<f32>, [char; 6], [bool; 6]) {
        let xs = [0.0f32, 0.1, f32::NAN, 10.0, 10.1, 10.2];
        let n = xs.len();
        let d: Vec<f32> = (0..n * n).map(|i| (xs[i / n] - xs[i % n]).abs()).collect();
        (d, ['a', 'a', 'a', 'b', 'b', 'b'], [false, false, true, false, false, false])
    }

    #[test]
    fn missing_items_rank_last_and_their_mates_last_of_all() {
        let (d, labels, missing) = with_one_missing();
        let n = labels.len();
        // Item 0: its present mate, the three b's, then its missing mate 2.
        assert_eq!(ranking_with_missing(&d[0..n], 0, &missing, &labels), vec![1, 3, 4, 5, 2]);
        // Item 3: its mates, the present a's by distance, then the missing a.
        assert_eq!(
            ranking_with_missing(&d[3 * n..4 * n], 3, &missing, &labels),
            vec![4, 5, 1, 0, 2]
        );
    }

    /// Hand-computed: a missing shape costs its class mates (it is their last hit) and scores 0
    /// as a query.
    #[test]
    fn missing_shape_is_a_miss_in_every_ranking() {
        let (d, labels, missing) = with_one_missing();
        let ev = evaluate_queries(&d, &labels, &missing, &[true; 6]);
        assert_eq!(ev.queries, 6);
        // Items 0 and 1: relevance R N N N R (K = 2).
        let a = ev.per_query[0].unwrap();
        close(a.nn, 1.0);
        close(a.ft, 0.5);
        close(a.st, 0.5); // top 4: one hit
        close(a.e, 2.0 * 2.0 / 34.0);
        close(a.dcg, (1.0 + 1.0 / 5f64.log2()) / 2.0);
        close(a.ap, (1.0 + 2.0 / 5.0) / 2.0);
        assert_eq!(ev.per_query[1], ev.per_query[0]);
        // The missing query retrieves nothing.
        assert_eq!(ev.per_query[2], Some(Metrics::default()));
        // b's: perfect (K = 2).
        let b = ev.per_query[3].unwrap();
        for v in [b.nn, b.ft, b.st, b.dcg, b.ap] {
            close(v, 1.0);
        }
        close(ev.mean.nn, 5.0 / 6.0);
        close(ev.mean.ft, (0.5 + 0.5 + 0.0 + 3.0) / 6.0);
        close(ev.mean.ap, (2.0 * 0.7 + 3.0) / 6.0);
        // PR of item 0: hits at recall 1/2 (precision 1) and 1 (precision 2/5).
        close(ev.pr[9].1, (2.0 * 1.0 + 3.0) / 6.0); // recall 0.50
        close(ev.pr[19].1, (2.0 * 0.4 + 3.0) / 6.0); // recall 1.00
    }

    /// Queries restricted to one class are still ranked against every item.
    #[test]
    fn query_subset_keeps_the_whole_database() {
        let labels = [0, 0, 1, 1];
        // Item 0's mate is farther than item 2 (class 1); among class 0 alone it would be first.
        let xs = [0.0f32, 2.0, 1.0, 5.0];
        let n = xs.len();
        let d: Vec<f32> = (0..n * n).map(|i| (xs[i / n] - xs[i % n]).abs()).collect();
        let ev = evaluate_queries(&d, &labels, &[false; 4], &[true, true, false, false]);
        assert_eq!(ev.queries, 2);
        assert!(ev.per_query[2].is_none() && ev.per_query[3].is_none());
        // Item 0 ranks 2, 1, 3 and item 1 ranks 2, 0, 3: NN 0, the mate second (ST 1).
        close(ev.mean.nn, 0.0);
        close(ev.mean.st, 1.0);
        let alone = evaluate(&submatrix(&d, n, &[0, 1]), &labels[..2]);
        close(alone.mean.nn, 1.0);
    }

    #[test]
    fn no_missing_and_all_queries_is_evaluate() {
        let labels = [0, 1, 1, 1, 0, 2];
        let xs = [0.0f32, 1.0, 1.1, 1.2, 9.0, 100.0];
        let n = xs.len();
        let d: Vec<f32> = (0..n * n).map(|i| (xs[i / n] - xs[i % n]).abs()).collect();
        let ev = evaluate_queries(&d, &labels, &[false; 6], &[true; 6]);
        assert_eq!(ev, evaluate(&d, &labels));
        assert_eq!(ev.per_query[0].unwrap().nn, 0.0);
    }

    #[test]
    fn ties_break_by_index() {
        assert_eq!(ranking(&[0.0, 1.0, 1.0, 0.5], 0), vec![3, 1, 2]);
    }
}
