//! The Temperature Distribution descriptor (Fang, Sun and Ramani 2011): the histogram of the
//! average temperature `AVG_t` over the vertices.

use std::time::Instant;

use tdsearch_mesh::TriMesh;

use crate::eigen::{laplace_beltrami_spectrum, EigenConfig, SolveStats};
use crate::error::SpectralError;
use crate::heat::{avg_temperature, heat_truncation_error, k_for_t};

/// The TD histogram: `avg` min-max normalised to `[0, 1]`, counted in `bins` equal bins on
/// `[0, 1]` (the last bin closed) exactly as `numpy.histogram(a, bins, range=(0, 1))`, then
/// divided by the count so it sums to 1. A constant `avg` puts everything in the first bin.
/// Empty input or `bins == 0` gives zeros.
pub fn td_histogram(avg: &[f64], bins: usize) -> Vec<f64> {
    let mut h = vec![0.0f64; bins];
    if bins == 0 || avg.is_empty() {
        return h;
    }
    let lo = avg.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = avg.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    // numpy: edges = linspace(0, 1, bins + 1) = arange(bins + 1) * (1 / bins), last = 1.
    let step = 1.0 / bins as f64;
    let edge = |i: usize| if i == bins { 1.0 } else { i as f64 * step };
    let norm = bins as f64; // bins / (last_edge - first_edge)
    let mut count = 0usize;
    for &x in avg {
        let a = if hi > lo { (x - lo) / (hi - lo) } else { 0.0 };
        if !(0.0..=1.0).contains(&a) {
            continue; // NaN or out of range: numpy drops it too
        }
        // numpy's fast path for uniform bins, with its two corrections.
        let mut idx = (a * norm) as usize;
        if idx == bins {
            idx -= 1;
        }
        if a < edge(idx) {
            idx -= 1;
        } else if a >= edge(idx + 1) && idx != bins - 1 {
            idx += 1;
        }
        h[idx] += 1.0;
        count += 1;
    }
    if count > 0 {
        h.iter_mut().for_each(|v| *v /= count as f64);
    }
    h
}

/// How the shape is scaled before the heat kernel is evaluated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Scaling {
    /// Normalised to unit total area about its vertex centroid (`ref_td --normalize-area`);
    /// `t` is in those units. Scale invariant. The default.
    #[default]
    UnitArea,
    /// The shape's own scale, as in the paper (t = 0.8 there).
    Original,
}

/// The relative heat-trace truncation error [`TdParams::unit_area`] chooses `k` for.
pub const DEFAULT_TRUNCATION_EPS: f64 = 1e-4;

/// All parameters of a TD descriptor. Two descriptors are comparable only when their
/// [`TdParams::id`] strings are equal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TdParams {
    /// Eigenpairs used (zero mode included); clamped to the vertex count of small meshes.
    pub k: usize,
    /// Heat diffusion time.
    pub t: f64,
    /// Histogram bins.
    pub bins: usize,
    /// Scale normalisation.
    pub scaling: Scaling,
}

impl TdParams {
    /// Unit-area mode at time `t`, with `k` chosen from `t` by Weyl's law for a relative
    /// heat-trace truncation error of [`DEFAULT_TRUNCATION_EPS`] (see [`k_for_t`]), 128 bins.
    pub fn unit_area(t: f64) -> Self {
        Self { k: k_for_t(t, DEFAULT_TRUNCATION_EPS), t, bins: 128, scaling: Scaling::UnitArea }
    }

    /// The paper's setting: original scale, `t = 0.8`, `k = 200`, 128 bins.
    pub fn paper() -> Self {
        Self { k: 200, t: 0.8, bins: 128, scaling: Scaling::Original }
    }

    /// The stable identifier stored with every descriptor:
    /// `td/v1/{unit|orig}/t={t}/k={k}/bins={bins}`, `t` printed by Rust's shortest
    /// round-trip formatting (`0.01`, `0.8`). Changing the algorithm bumps `v1`.
    pub fn id(&self) -> String {
        let s = match self.scaling {
            Scaling::UnitArea => "unit",
            Scaling::Original => "orig",
        };
        format!("td/v1/{s}/t={}/k={}/bins={}", self.t, self.k, self.bins)
    }

    fn validate(&self) -> Result<(), SpectralError> {
        if !(self.t > 0.0) || !self.t.is_finite() {
            return Err(SpectralError::InvalidParameter {
                name: "t",
                reason: format!("must be positive and finite, got {}", self.t),
            });
        }
        if self.bins == 0 || self.bins > 1 << 20 {
            return Err(SpectralError::InvalidParameter {
                name: "bins",
                reason: format!("must be in 1..=1048576, got {}", self.bins),
            });
        }
        if self.k == 0 {
            return Err(SpectralError::InvalidParameter {
                name: "k",
                reason: "at least one eigenpair".into(),
            });
        }
        Ok(())
    }
}

impl Default for TdParams {
    /// `TdParams::unit_area(0.01)`.
    fn default() -> Self {
        Self::unit_area(0.01)
    }
}

/// A computed TD descriptor and what went into it.
#[derive(Debug, Clone)]
pub struct Td {
    /// The histogram (`bins` values summing to 1).
    pub histogram: Vec<f64>,
    /// `AVG_t` per vertex.
    pub avg_temperature: Vec<f64>,
    /// The eigenvalues used (of the scaled mesh).
    pub eigenvalues: Vec<f64>,
    /// Eigenpairs actually used (`k` clamped to the vertex count).
    pub k_used: usize,
    /// The mesh's original surface area.
    pub area: f64,
    /// [`heat_truncation_error`] of the eigenvalues used at `t`.
    pub truncation_error: f64,
    /// Solver statistics.
    pub stats: SolveStats,
    /// Seconds from the eigenpairs to the histogram.
    pub descriptor_s: f64,
}

/// The TD descriptor of `mesh` with parameters `p`.
///
/// # Errors
/// Invalid parameters, an empty mesh, or any [`SpectralError`] of the eigensolver.
pub fn temperature_distribution(mesh: &TriMesh, p: &TdParams) -> Result<Td, SpectralError> {
    p.validate()?;
    if mesh.n_vertices() == 0 {
        return Err(SpectralError::Empty);
    }
    let area = mesh.surface_area();
    let scaled;
    let m = match p.scaling {
        Scaling::UnitArea => {
            scaled = mesh.normalized_to_unit_area().0;
            &scaled
        }
        Scaling::Original => mesh,
    };
    let k_used = p.k.min(m.n_vertices());
    let cfg = EigenConfig {
        accept_tol: Some(crate::eigen::DESCRIPTOR_ACCEPT_TOL),
        ..EigenConfig::with_k(k_used)
    };
    let spectrum = laplace_beltrami_spectrum(m, &cfg)?;
    let t0 = Instant::now();
    let avg = avg_temperature(&spectrum, p.t);
    let histogram = td_histogram(&avg, p.bins);
    let descriptor_s = t0.elapsed().as_secs_f64();
    Ok(Td {
        histogram,
        avg_temperature: avg,
        eigenvalues: spectrum.eigenvalues().to_vec(),
        k_used,
        area,
        truncation_error: heat_truncation_error(spectrum.eigenvalues(), p.t),
        stats: spectrum.stats().clone(),
        descriptor_s,
    })
}
