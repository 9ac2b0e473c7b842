//! Uniform point samples of a surface, and thinning of a point set to an even density.
//!
//! [`sample_surface`] draws points uniformly by area (seeded, so a mesh always gives the same
//! sample) and thins them with [`thin_points`], which keeps one point per cell of a cubic
//! grid whose cell size is chosen so that about the requested number of cells are occupied:
//! the result covers the surface evenly (no clumps of random sampling, no holes), whatever
//! the triangulation.

use std::collections::HashMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::TriMesh;

/// Random candidates drawn per requested point before thinning.
const OVERSAMPLING: usize = 4;

/// Points drawn uniformly by area on a mesh's surface: a face with probability proportional
/// to its area (binary search in the cumulative areas), then a uniform point of it
/// (`sqrt` warping of two uniforms). The one surface sampler of the project (D2, `L=points`).
pub struct AreaSampler<'a> {
    mesh: &'a TriMesh,
    cdf: Vec<f64>,
}

impl<'a> AreaSampler<'a> {
    /// The sampler of `mesh`; `None` when its area is zero or not finite.
    pub fn new(mesh: &'a TriMesh) -> Option<Self> {
        let mut acc = 0.0;
        let cdf: Vec<f64> = mesh
            .face_areas()
            .into_iter()
            .map(|a| {
                acc += a;
                acc
            })
            .collect();
        (acc > 0.0 && acc.is_finite()).then_some(Self { mesh, cdf })
    }

    /// One point (three draws from `rng`: the face, then the two barycentric uniforms).
    pub fn sample(&self, rng: &mut impl Rng) -> [f64; 3] {
        let (pos, faces) = (self.mesh.positions(), self.mesh.faces());
        let total = self.cdf[self.cdf.len() - 1];
        let u: f64 = rng.random::<f64>() * total;
        let f = self.cdf.partition_point(|&c| c < u).min(faces.len() - 1);
        let [a, b, c] = faces[f].map(|i| pos[i as usize]);
        let r1 = rng.random::<f64>().sqrt();
        let r2: f64 = rng.random();
        std::array::from_fn(|d| (1.0 - r1) * a[d] + r1 * (1.0 - r2) * b[d] + r1 * r2 * c[d])
    }
}

/// About `n` points spread evenly over the surface of `mesh` (uniform by area with
/// [`AreaSampler`], then thinned by [`thin_points`]; seeded ChaCha8 with `seed`). Empty when
/// the mesh has no area or `n == 0`. Time `O(F + n log F)`, memory `O(F + n)`.
pub fn sample_surface(mesh: &TriMesh, n: usize, seed: u64) -> Vec<[f64; 3]> {
    let Some(sampler) = AreaSampler::new(mesh).filter(|_| n > 0) else { return Vec::new() };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let candidates: Vec<[f64; 3]> =
        (0..n.saturating_mul(OVERSAMPLING)).map(|_| sampler.sample(&mut rng)).collect();
    thin_points(&candidates, n).into_iter().map(|i| candidates[i as usize]).collect()
}

/// Indices (ascending) of at most about `n` of `points` that cover them evenly: the points
/// are binned in a cubic grid, one point is kept per occupied cell (the one nearest the cell's
/// centre, ties by index), and the cell size is the smallest power-of-2^(1/8) step at which
/// no more than `n` cells are occupied. Every point when there are at most `n`. Non-finite
/// points are never kept.
pub fn thin_points(points: &[[f64; 3]], n: usize) -> Vec<u32> {
    let finite: Vec<u32> = (0..points.len() as u32)
        .filter(|&i| points[i as usize].iter().all(|c| c.is_finite()))
        .collect();
    if finite.len() <= n {
        return finite;
    }
    if n == 0 {
        return Vec::new();
    }
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for &i in &finite {
        for d in 0..3 {
            lo[d] = lo[d].min(points[i as usize][d]);
            hi[d] = hi[d].max(points[i as usize][d]);
        }
    }
    let diag = (0..3).map(|d| (hi[d] - lo[d]).powi(2)).sum::<f64>().sqrt();
    if diag.is_nan() || diag <= 0.0 {
        return vec![finite[0]];
    }
    let occupied = |h: f64| -> HashMap<[i64; 3], u32> {
        let mut cells: HashMap<[i64; 3], (f64, u32)> = HashMap::with_capacity(n * 2);
        for &i in &finite {
            let p = points[i as usize];
            let cell = [0, 1, 2].map(|d| ((p[d] - lo[d]) / h).floor() as i64);
            let d2: f64 = (0..3).map(|d| (p[d] - lo[d] - (cell[d] as f64 + 0.5) * h).powi(2)).sum();
            cells
                .entry(cell)
                .and_modify(|best| {
                    if d2 < best.0 {
                        *best = (d2, i);
                    }
                })
                .or_insert((d2, i));
        }
        cells.into_iter().map(|(k, (_, i))| (k, i)).collect()
    };
    // The cell size of a surface sampled at n points is about sqrt(area / n); start below any
    // plausible value and grow by 2^(1/8) until at most n cells are occupied.
    let step = 2f64.powf(0.125);
    let mut h = diag / (n as f64).sqrt() / 16.0;
    let mut cells = occupied(h);
    while cells.len() > n {
        h *= step;
        cells = occupied(h);
    }
    let mut kept: Vec<u32> = cells.into_values().collect();
    kept.sort_unstable();
    kept
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::primitives::{geodesic_sphere, grid_rect};

    #[test]
    fn samples_cover_the_surface_evenly() {
        let m = geodesic_sphere(3);
        let s = sample_surface(&m, 500, 7);
        assert!((350..=500).contains(&s.len()), "{}", s.len());
        for p in &s {
            let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            assert!((0.95..=1.0 + 1e-12).contains(&r), "{r}");
        }
        // Even: every octant of the sphere holds about an eighth of the points.
        let mut octants = [0usize; 8];
        for p in &s {
            octants[usize::from(p[0] > 0.0)
                | usize::from(p[1] > 0.0) << 1
                | usize::from(p[2] > 0.0) << 2] += 1;
        }
        let expected = s.len() as f64 / 8.0;
        for c in octants {
            assert!((c as f64 - expected).abs() < 0.25 * expected, "{octants:?}");
        }
        assert_eq!(s, sample_surface(&m, 500, 7), "seeded");
    }

    #[test]
    fn thinning_keeps_all_when_few_and_bounds_the_count() {
        let g = grid_rect(30, 30);
        let all = thin_points(g.positions(), 10_000);
        assert_eq!(all.len(), g.n_vertices());
        let some = thin_points(g.positions(), 100);
        assert!((50..=100).contains(&some.len()), "{}", some.len());
        assert!(some.windows(2).all(|w| w[0] < w[1]));
        assert!(thin_points(&[[f64::NAN; 3], [0.0; 3]], 1) == vec![1]);
        assert!(sample_surface(&g, 0, 0).is_empty());
    }
}
