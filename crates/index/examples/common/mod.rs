//! What the examples share: the TD-like vectors they search.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The vectors' length (the service's descriptors).
pub(crate) const DIM: usize = 128;

/// `n` TD-like vectors: non-negative, summing to 1, around 100 prototypes (as `tdsearch seed`).
pub(crate) fn td_like(n: usize, seed: u64) -> Vec<Vec<f32>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let protos: Vec<Vec<f32>> =
        (0..100).map(|_| (0..DIM).map(|_| rng.random_range(0.0f32..1.0)).collect()).collect();
    (0..n)
        .map(|_| {
            let p = &protos[rng.random_range(0..protos.len())];
            let mut v: Vec<f32> =
                p.iter().map(|x| (x + rng.random_range(-0.2f32..0.2)).max(0.0)).collect();
            let s: f32 = v.iter().sum::<f32>().max(1e-6);
            v.iter_mut().for_each(|x| *x /= s);
            v
        })
        .collect()
}
