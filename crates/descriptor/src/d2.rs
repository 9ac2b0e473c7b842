//! D2 shape distribution (Osada, Funkhouser, Chazelle and Dobkin 2002).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tdsearch_mesh::{AreaSampler, TriMesh};

use crate::error::DescriptorError;
use crate::spec::{D2Spec, DIM};

/// Histogram ([`DIM`] bins on `[0, 1]`, sums to 1) of the distances between `pairs` random
/// surface point pairs (uniform by area, seeded ChaCha8), divided by the largest distance
/// drawn, as `ref_td.d2(norm="max")`. Invariant to scale and rigid motion.
pub(crate) fn d2(mesh: &TriMesh, spec: &D2Spec) -> Result<Vec<f32>, DescriptorError> {
    let Some(sampler) = AreaSampler::new(mesh) else {
        return Err(DescriptorError::UnsuitableMesh {
            descriptor: "d2",
            reason: "the surface area is zero".into(),
        });
    };
    let sample = |rng: &mut ChaCha8Rng| sampler.sample(rng);
    histogram(sample, spec)
}

/// D2 of a point cloud: as [`d2`], with the pairs drawn uniformly among `points` (thin
/// an unevenly sampled cloud first, `tdsearch_mesh::thin_points`).
pub(crate) fn d2_points(points: &[[f64; 3]], spec: &D2Spec) -> Result<Vec<f32>, DescriptorError> {
    if points.len() < 2 {
        return Err(DescriptorError::UnsuitableMesh {
            descriptor: "d2",
            reason: "fewer than two points".into(),
        });
    }
    histogram(|rng: &mut ChaCha8Rng| points[rng.random_range(0..points.len())], spec)
}

/// The normalised histogram of `spec.pairs` distances between points drawn by `sample`.
fn histogram(
    mut sample: impl FnMut(&mut ChaCha8Rng) -> [f64; 3],
    spec: &D2Spec,
) -> Result<Vec<f32>, DescriptorError> {
    let unsuitable =
        |reason: &str| DescriptorError::UnsuitableMesh { descriptor: "d2", reason: reason.into() };
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    let mut dists = Vec::with_capacity(spec.pairs);
    let mut max = 0.0f64;
    for _ in 0..spec.pairs {
        let p = sample(&mut rng);
        let q = sample(&mut rng);
        let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
        max = max.max(d);
        dists.push(d);
    }
    if max <= 0.0 {
        return Err(unsuitable("all sampled points coincide"));
    }
    let mut hist = vec![0f64; DIM];
    for d in dists {
        let b = ((d / max) * DIM as f64) as usize;
        hist[b.min(DIM - 1)] += 1.0;
    }
    let n = spec.pairs as f64;
    Ok(hist.into_iter().map(|h| (h / n) as f32).collect())
}
