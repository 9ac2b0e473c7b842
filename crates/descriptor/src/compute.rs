//! Computing descriptors of a mesh.

use std::time::Instant;

use tdsearch_mesh::{simplify_to_budget, vertex_transfer, TriMesh};
use tdsearch_spectral::{
    build_laplacian, generalized_eigen, shape_dna, EigenConfig, LaplacianKind, Spectrum,
};

use crate::error::DescriptorError;
use crate::smooth::denoise;
use crate::spec::{Denoise, DescriptorParams, DescriptorSpec, DIM};
use crate::td::{td, UnitSpectrum};

/// Most Taubin pairs of the denoising step (each is two umbrella averages, O(edges)).
const MAX_DENOISE_PAIRS: usize = 100;

/// The grouping key of a denoising setting.
fn denoise_key(d: Denoise) -> (u64, u64) {
    (d.start.to_bits(), d.stop.to_bits())
}

/// The grouping key of a spectrum: the denoising setting and the Laplacian.
type SpectrumKey = (Option<(u64, u64)>, LaplacianKind);

/// A spectrum shared by the spectral specs of one denoising setting and Laplacian.
struct Shared {
    key: SpectrumKey,
    spectrum: Spectrum,
    mass: Vec<f64>,
    area: f64,
    unit_area: f64,
    timings: Vec<(&'static str, f64)>,
}

/// One descriptor of one mesh.
#[derive(Debug, Clone, PartialEq)]
pub struct Descriptor {
    /// The [`DIM`] numbers compared with [`distance`].
    pub values: Vec<f32>,
    /// For the TD kinds: the per-vertex average-temperature quantity mapped to `[0, 1]`
    /// (of the middle heat time), for colouring the mesh. `None` for the other kinds.
    pub field: Option<Vec<f32>>,
    /// Seconds spent per stage (`"denoise"`, `"eigen"`, then the descriptor's own name). With
    /// [`compute_many`] a shared eigensolve is reported by every descriptor that used it.
    pub timings: Vec<(&'static str, f64)>,
}

/// The default [`ComputeOptions::max_spectral_vertices`] (docs/HUGE_MESHES.md: the
/// descriptors of the TOSCA scans move by a few percent of a typical inter-shape distance at
/// this budget, and an 840k-vertex scan is described in seconds instead of minutes).
pub const DEFAULT_SPECTRAL_VERTEX_BUDGET: usize = 20_000;

/// How [`compute_many`] runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ComputeOptions {
    /// Let the eigensolver use two threads (turn off when meshes are computed in parallel).
    pub parallel_eigen: bool,
    /// Vertex budget of the spectral kinds: a mesh with more vertices is first simplified to
    /// at most this many ([`tdsearch_mesh::simplify_to_budget`], quadric edge collapse) and
    /// its denoising, eigensolve and TD field run on the simplified mesh (the field is carried
    /// back to every input vertex by [`tdsearch_mesh::vertex_transfer`]). D2 and EVD always see
    /// the input mesh. `0` turns simplification off. Default
    /// [`DEFAULT_SPECTRAL_VERTEX_BUDGET`].
    pub max_spectral_vertices: usize,
}

impl Default for ComputeOptions {
    fn default() -> Self {
        Self { parallel_eigen: true, max_spectral_vertices: DEFAULT_SPECTRAL_VERTEX_BUDGET }
    }
}

/// The descriptor `spec` of `mesh`.
pub fn compute(mesh: &TriMesh, spec: &DescriptorSpec) -> Result<Descriptor, DescriptorError> {
    let mut v = compute_many(mesh, std::slice::from_ref(spec), &ComputeOptions::default())?;
    Ok(v.remove(0))
}

/// Every descriptor of `specs` for `mesh`, in order. The spectral kinds with the same
/// denoising setting and Laplacian ([`DescriptorSpec::laplacian`]) share one eigensolve of
/// the unit-area mesh with the largest `k` any of them needs (more eigenpairs only make a
/// truncated heat kernel more accurate; `k` is clamped to the vertex count). The lumped
/// mass the TD kinds weigh by is that Laplacian's: Voronoi for cotan, the cover's
/// barycentric mass for robust.
pub fn compute_many(
    mesh: &TriMesh,
    specs: &[DescriptorSpec],
    opts: &ComputeOptions,
) -> Result<Vec<Descriptor>, DescriptorError> {
    // One spectrum per denoising setting, with the largest k its specs need.
    let mut groups: Vec<(SpectrumKey, usize)> = Vec::new();
    for s in specs {
        let need = match s.params() {
            DescriptorParams::Td(p) => Some(((p.denoise.map(denoise_key), s.laplacian()), p.k)),
            DescriptorParams::ShapeDna(p) => Some(((None, s.laplacian()), p.n + 1)),
            _ => None,
        };
        if let Some((key, k)) = need {
            match groups.iter_mut().find(|g| g.0 == key) {
                Some(g) => g.1 = g.1.max(k),
                None => groups.push((key, k)),
            }
        }
    }
    // Huge meshes: the spectrum of a simplified copy (docs/HUGE_MESHES.md).
    let t_simplify = Instant::now();
    let budget = opts.max_spectral_vertices;
    let simplified = (!groups.is_empty() && budget > 0 && mesh.n_vertices() > budget).then(|| {
        let (m, report) = simplify_to_budget(mesh, budget);
        let transfer = vertex_transfer(mesh, &report);
        (m, transfer)
    });
    let simplify_s = t_simplify.elapsed().as_secs_f64();
    let full = mesh;
    let mesh = simplified.as_ref().map_or(full, |s| &s.0);
    let mut shared: Vec<Shared> = Vec::with_capacity(groups.len());
    for (key, k) in groups {
        let t0 = Instant::now();
        let name = specs.iter().find(|s| s.kind().is_spectral()).map_or("td", |s| s.name());
        let n = mesh.n_vertices();
        let area = mesh.surface_area();
        if n < 3 || mesh.n_faces() == 0 || !(area > 0.0 && area.is_finite()) {
            return Err(DescriptorError::UnsuitableMesh {
                descriptor: name,
                reason: format!(
                    "{n} vertices, {} faces and area {area} cannot carry a spectrum",
                    mesh.n_faces()
                ),
            });
        }
        let mut timings = Vec::new();
        if simplified.is_some() {
            timings.push(("simplify", simplify_s));
        }
        let denoised;
        let source = match key.0 {
            Some((start, stop)) => {
                let (start, stop) = (f64::from_bits(start), f64::from_bits(stop));
                let (m, _pairs) = denoise(mesh, start, stop, MAX_DENOISE_PAIRS);
                denoised = m;
                timings.push(("denoise", t0.elapsed().as_secs_f64()));
                &denoised
            }
            None => mesh,
        };
        let t1 = Instant::now();
        let (unit, area) = source.normalized_to_unit_area();
        let mut cfg = EigenConfig::with_k(k.min(n));
        cfg.parallel = opts.parallel_eigen;
        // Long thin triangles put the attainable residual above the strict 1e-8 for any
        // solver; the descriptor is insensitive far below 1e-5 (see DESCRIPTOR_ACCEPT_TOL).
        cfg.accept_tol = Some(tdsearch_spectral::DESCRIPTOR_ACCEPT_TOL);
        let spectral =
            |e: tdsearch_spectral::SpectralError| DescriptorError::Spectral(e.to_string());
        let (w, mass) = build_laplacian(&unit, key.1).map_err(spectral)?;
        let spectrum = generalized_eigen(&w, &mass, &cfg).map_err(spectral)?;
        timings.push(("eigen", t1.elapsed().as_secs_f64()));
        shared.push(Shared { key, spectrum, mass, area, unit_area: unit.surface_area(), timings });
    }
    let find =
        |key: SpectrumKey| shared.iter().find(|s| s.key == key).expect("a spectrum per group");
    specs
        .iter()
        .map(|spec| {
            let t0 = Instant::now();
            let mut timings = Vec::new();
            let (values, field, stage) = match spec.params() {
                DescriptorParams::Td(p) => {
                    let g = find((p.denoise.map(denoise_key), spec.laplacian()));
                    timings.extend_from_slice(&g.timings);
                    let u = UnitSpectrum { spectrum: &g.spectrum, mass: &g.mass, area: g.area };
                    let (v, f) = td(&u, p);
                    let f = match &simplified {
                        Some((_, transfer)) => transfer.iter().map(|&j| f[j as usize]).collect(),
                        None => f,
                    };
                    (v, Some(f), "td")
                }
                DescriptorParams::ShapeDna(p) => {
                    let g = find((None, spec.laplacian()));
                    timings.extend_from_slice(&g.timings);
                    let (s, unit_area) = (&g.spectrum, &g.unit_area);
                    // lambda_i A / i: Weyl's law (lambda_i ~ 4 pi i / A) makes every entry about
                    // 4 pi, so all eigenvalues weigh alike in L2 (raw lambda A lets the last
                    // ones dominate; docs/EVALUATION.md has both).
                    let mut v: Vec<f32> = shape_dna(s, *unit_area, p.n)
                        .into_iter()
                        .enumerate()
                        .map(|(i, x)| (x / (i + 1) as f64) as f32)
                        .collect();
                    v.resize(DIM, 0.0);
                    (v, None, "shapedna")
                }
                DescriptorParams::D2(p) => (crate::d2::d2(full, p)?, None, "d2"),
                DescriptorParams::Evd(p) => (crate::evd::evd(full, p)?, None, "evd"),
            };
            timings.push((stage, t0.elapsed().as_secs_f64()));
            debug_assert_eq!(values.len(), DIM);
            Ok(Descriptor { values, field, timings })
        })
        .collect()
}

/// Euclidean (L2) distance between two descriptors; a length mismatch counts the missing
/// entries as zeros.
pub fn distance(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().max(b.len());
    let mut s = 0.0f64;
    for i in 0..n {
        let d = f64::from(*a.get(i).unwrap_or(&0.0)) - f64::from(*b.get(i).unwrap_or(&0.0));
        s += d * d;
    }
    s.sqrt() as f32
}
