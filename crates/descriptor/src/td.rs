//! The TD family computed from a Laplace-Beltrami spectrum of the unit-area mesh.

use tdsearch_spectral::{avg_temperature, Spectrum};

use crate::spec::{TdQuantity, TdRange, TdScaling, TdSpec, TdWeights, DIM};

/// What a TD computation needs: the spectrum and lumped mass of the mesh scaled to unit area,
/// and the original area (for [`TdScaling::Original`]).
pub(crate) struct UnitSpectrum<'a> {
    pub(crate) spectrum: &'a Spectrum,
    pub(crate) mass: &'a [f64],
    pub(crate) area: f64,
}

/// The TD vector ([`DIM`] numbers) and the per-vertex field in `[0, 1]` of `times[len / 2]`.
pub(crate) fn td(u: &UnitSpectrum<'_>, p: &TdSpec) -> (Vec<f32>, Vec<f32>) {
    td_len(u, p, DIM)
}

/// [`td`] with `len` numbers (`len / times` per heat time, zero-padded to `len`).
pub(crate) fn td_len(u: &UnitSpectrum<'_>, p: &TdSpec, len: usize) -> (Vec<f32>, Vec<f32>) {
    let per = len / p.times.len();
    let mut out = Vec::with_capacity(len);
    let mut field = Vec::new();
    let ones;
    let weights: &[f64] = match p.weights {
        TdWeights::Area => u.mass,
        TdWeights::Vertex => {
            ones = vec![1.0; u.mass.len()];
            &ones
        }
    };
    for (j, &t) in p.times.iter().enumerate() {
        // Heat time on the unit-area mesh: H^orig_t = H^unit_{t/A} / A.
        let (tu, scale) = match p.scaling {
            TdScaling::UnitArea => (t, 1.0),
            TdScaling::Original => (t / u.area, 1.0 / u.area),
        };
        let values: Vec<f64> = match p.quantity {
            TdQuantity::Avg => {
                avg_temperature(u.spectrum, tu).into_iter().map(|a| a * scale).collect()
            }
            TdQuantity::AvgDeficit => deficit(u.spectrum, tu)
                .into_iter()
                .map(|d| (4.0 * std::f64::consts::PI * tu * d).max(1e-30).log10())
                .collect(),
        };
        let (part, unit) = encode(&values, weights, p.range, per);
        out.extend(part.into_iter().map(|x| x as f32));
        if j == p.times.len() / 2 {
            field = unit.into_iter().map(|x| x as f32).collect();
        }
    }
    out.resize(len, 0.0);
    (out, field)
}

/// `H_t(x,x) - 1/A` on a connected mesh: the heat kernel diagonal without the zero modes.
fn deficit(s: &Spectrum, t: f64) -> Vec<f64> {
    let lam = s.eigenvalues();
    let last = lam.last().map_or(1.0, |l| l.abs().max(1.0));
    let mut d = vec![0.0f64; s.n_vertices()];
    for (i, &l) in lam.iter().enumerate() {
        if l.abs() < 1e-8 * last {
            continue;
        }
        let w = (-l * t).exp();
        for (dx, p) in d.iter_mut().zip(s.eigenvector(i)) {
            *dx += w * p * p;
        }
    }
    d
}

/// The `bins` numbers of one heat time, and every value mapped to `[0, 1]` (for colouring).
pub(crate) fn encode(
    values: &[f64],
    weights: &[f64],
    range: TdRange,
    bins: usize,
) -> (Vec<f64>, Vec<f64>) {
    let (lo, hi) = match range {
        TdRange::MinMax => min_max(values),
        TdRange::Quantiles(q) => {
            (weighted_quantile(values, weights, q), weighted_quantile(values, weights, 1.0 - q))
        }
        TdRange::Percentile(q) => (
            weighted_quantile(values, weights, q / 100.0),
            weighted_quantile(values, weights, 1.0 - q / 100.0),
        ),
        TdRange::Fixed(lo, hi) => (lo, hi),
    };
    let unit: Vec<f64> = values
        .iter()
        .map(|&v| if hi > lo { ((v - lo) / (hi - lo)).clamp(0.0, 1.0) } else { 0.0 })
        .collect();
    if let TdRange::Quantiles(trim) = range {
        return (quantile_function(values, weights, bins, trim), unit);
    }
    let mut h = vec![0.0f64; bins];
    for (a, w) in unit.iter().zip(weights) {
        let b = ((a * bins as f64) as usize).min(bins - 1);
        h[b] += w;
    }
    let total: f64 = h.iter().sum();
    if total > 0.0 {
        h.iter_mut().for_each(|x| *x /= total);
    }
    (h, unit)
}

fn min_max(v: &[f64]) -> (f64, f64) {
    v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| (lo.min(x), hi.max(x)))
}

/// Sorted values and their normalised cumulative weights `c_i = sum_{j <= i} w_j / W`.
fn cumulative(values: &[f64], weights: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let mut idx: Vec<usize> = (0..values.len()).collect();
    idx.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    let total: f64 = weights.iter().sum();
    let mut acc = 0.0;
    let mut c = Vec::with_capacity(idx.len());
    for &i in &idx {
        acc += weights[i];
        c.push(if total > 0.0 { acc / total } else { 0.0 });
    }
    (idx.into_iter().map(|i| values[i]).collect(), c)
}

/// Linear interpolation of `(c, v)` at `p`, constant outside (numpy's `interp`).
fn interp(c: &[f64], v: &[f64], p: f64) -> f64 {
    let j = c.partition_point(|&x| x < p);
    if j == 0 {
        return v[0];
    }
    if j >= c.len() {
        return v[v.len() - 1];
    }
    let (c0, c1) = (c[j - 1], c[j]);
    if c1 > c0 {
        v[j - 1] + (v[j] - v[j - 1]) * (p - c0) / (c1 - c0)
    } else {
        v[j]
    }
}

/// The weighted `p`-quantile of `values`.
pub(crate) fn weighted_quantile(values: &[f64], weights: &[f64], p: f64) -> f64 {
    let (v, c) = cumulative(values, weights);
    if v.is_empty() {
        return 0.0;
    }
    interp(&c, &v, p)
}

/// The weighted quantile function at `trim + (1 - 2 trim) (j + 1/2) / n`, `j = 0..n`.
pub(crate) fn quantile_function(values: &[f64], weights: &[f64], n: usize, trim: f64) -> Vec<f64> {
    let (v, c) = cumulative(values, weights);
    if v.is_empty() {
        return vec![0.0; n];
    }
    (0..n)
        .map(|j| interp(&c, &v, trim + (1.0 - 2.0 * trim) * (j as f64 + 0.5) / n as f64))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_bins_and_sums_to_one() {
        let v = [0.0, 0.25, 0.5, 1.0];
        let (h, unit) = encode(&v, &[1.0; 4], TdRange::MinMax, 4);
        assert_eq!(h, vec![0.25, 0.25, 0.25, 0.25]);
        assert_eq!(unit, vec![0.0, 0.25, 0.5, 1.0]);
        let (h, _) = encode(&v, &[1.0, 1.0, 1.0, 5.0], TdRange::MinMax, 2);
        assert_eq!(h, vec![0.25, 0.75]);
        // Fixed range: values outside clamp to the end bins.
        let (h, _) = encode(&[-5.0, 0.1, 9.0], &[1.0; 3], TdRange::Fixed(0.0, 1.0), 2);
        assert_eq!(h, vec![2.0 / 3.0, 1.0 / 3.0]);
    }

    #[test]
    fn quantiles_match_numpy_interp() {
        // np.interp((arange(4)+0.5)/4, cumsum(w)/sum(w), sorted v) for v = [3,1,2,4], w = 1.
        let q = quantile_function(&[3.0, 1.0, 2.0, 4.0], &[1.0; 4], 4, 0.0);
        // c = [.25,.5,.75,1]; p = .125 -> 1; .375 -> 1.5; .625 -> 2.5; .875 -> 3.5
        assert_eq!(q, vec![1.0, 1.5, 2.5, 3.5]);
        // Weights move the cumulative abscissae: c = [1/1001, 1] (numpy gives [2.4925, 7.4975]).
        let q = quantile_function(&[0.0, 10.0], &[1.0, 1000.0], 2, 0.0);
        let c0 = 1.0 / 1001.0;
        for (g, p) in q.iter().zip([0.25, 0.75]) {
            assert!((g - 10.0 * (p - c0) / (1.0 - c0)).abs() < 1e-12, "{q:?}");
        }
        assert!((weighted_quantile(&[1.0, 2.0, 3.0], &[1.0; 3], 0.5) - 1.5).abs() < 1e-12);
        // Trimming 1/8 at each end: p = 1/8 + (3/4)(j + 1/2)/2 = 5/16, 11/16 -> 1.25, 2.75.
        let q = quantile_function(&[3.0, 1.0, 2.0, 4.0], &[1.0; 4], 2, 0.125);
        assert_eq!(q, vec![1.25, 2.75]);
    }
}
