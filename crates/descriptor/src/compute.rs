//! Computing descriptors of a mesh or a point cloud.

use std::time::Instant;

use tdsearch_mesh::{
    sample_surface, simplify_to_budget, thin_points, vertex_transfer, Geometry, TriMesh,
};
use tdsearch_spectral::{
    build_laplacian, generalized_eigen, point_cloud_laplacian, shape_dna, EigenConfig, KdTree,
    LaplacianKind, Spectrum, DEFAULT_MOLLIFY_FACTOR, DEFAULT_N_NEIGHBORS,
};

use crate::error::DescriptorError;
use crate::smooth::denoise;
use crate::spec::{DescriptorParams, DescriptorSpec, HybridSpec, SpectrumKey, DIM};
use crate::td::{td, td_len, UnitSpectrum};

/// Most Taubin pairs of the denoising step (each is two umbrella averages, O(edges)).
const MAX_DENOISE_PAIRS: usize = 100;

/// A spectrum shared by the spectral specs of one denoising setting and Laplacian.
struct Shared {
    key: SpectrumKey,
    spectrum: Spectrum,
    mass: Vec<f64>,
    area: f64,
    unit_area: f64,
    /// For each working vertex (of the simplified mesh, or each input point), the spectrum
    /// node its field value comes from; `None` when they are the same.
    to_node: Option<Vec<u32>>,
    timings: Vec<(&'static str, f64)>,
    /// What the spectrum was computed on.
    basis: SpectralBasis,
}

/// What the spectrum of a spectral descriptor was computed on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SpectralBasis {
    /// The Laplacian that ran (`Auto` resolved to `Robust` or `Points`; a point cloud's is
    /// always `Points`).
    pub laplacian: LaplacianKind,
    /// Nodes of that Laplacian: the (simplified) mesh's vertices, or the surface sample's /
    /// thinned cloud's points.
    pub nodes: usize,
}

/// One descriptor of one mesh.
#[derive(Debug, Clone, PartialEq)]
pub struct Descriptor {
    /// The [`DIM`] numbers compared with [`distance`].
    pub values: Vec<f32>,
    /// For the TD kinds: the per-vertex average-temperature quantity mapped to `[0, 1]`
    /// (of the middle heat time), for colouring the mesh. `None` for the other kinds.
    pub field: Option<Vec<f32>>,
    /// Seconds spent per stage (`"simplify"`, `"denoise"`, `"laplacian"` (building `W` and
    /// `M` of a mesh Laplacian), `"fallback"` when `auto` fell back to the points Laplacian,
    /// `"eigen"` (the eigensolve; for the points Laplacian its construction too), then the
    /// descriptor's own name). With
    /// [`compute_many`] a shared eigensolve is reported by every descriptor that used it.
    pub timings: Vec<(&'static str, f64)>,
    /// For the spectral kinds (TD family, ShapeDNA): which Laplacian ran on how many nodes.
    /// `None` for D2 and EVD.
    pub basis: Option<SpectralBasis>,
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
/// denoising setting and Laplacian ([`DescriptorSpec::spectrum_key`]) share one eigensolve of
/// the unit-area shape with the largest `k` any of them needs (more eigenpairs only make a
/// truncated heat kernel more accurate; `k` is clamped to the vertex count). The lumped
/// mass the TD kinds weigh by is that Laplacian's: Voronoi for cotan, the cover's
/// barycentric mass for robust, the local triangles' mass for points.
///
/// With [`LaplacianKind::Auto`] each mesh gets the robust Laplacian when its largest piece
/// holds [`AUTO_ONE_PIECE_AREA`] of the area, else the points Laplacian.
/// With [`LaplacianKind::Points`] the spectrum is that of [`SURFACE_SAMPLES`] points spread
/// evenly over the (denoised) surface ([`tdsearch_mesh::sample_surface`]), whatever the
/// triangulation, and the field is carried to each vertex from its nearest sample.
pub fn compute_many(
    mesh: &TriMesh,
    specs: &[DescriptorSpec],
    opts: &ComputeOptions,
) -> Result<Vec<Descriptor>, DescriptorError> {
    compute_input(Input::Mesh(mesh), specs, opts)
}

/// [`compute_many`] for a mesh or a point cloud. A point cloud has no faces: every spectral
/// kind is computed with the point-cloud Laplacian of its points (thinned to
/// [`SURFACE_SAMPLES`] with [`tdsearch_mesh::thin_points`]), whatever the spec's Laplacian,
/// without denoising, so its descriptor is comparable with the `L=points` descriptor of a
/// mesh of the same surface; D2 draws its pairs among the thinned points; EVD needs faces
/// ([`DescriptorError::UnsuitableMesh`]).
pub fn compute_geometry(
    geometry: &Geometry,
    specs: &[DescriptorSpec],
    opts: &ComputeOptions,
) -> Result<Vec<Descriptor>, DescriptorError> {
    match geometry {
        Geometry::Mesh(m) => compute_input(Input::Mesh(m), specs, opts),
        Geometry::Points(p) => compute_input(Input::Points(p.positions()), specs, opts),
    }
}

/// Points of the point-cloud Laplacian's spectrum ([`LaplacianKind::Points`]).
pub const SURFACE_SAMPLES: usize = 4096;

/// Seed of the surface sample (fixed: a mesh always gives the same descriptor).
const SAMPLE_SEED: u64 = 0x7d5e_a2c1;

#[derive(Clone, Copy)]
enum Input<'a> {
    Mesh(&'a TriMesh),
    Points(&'a [[f64; 3]]),
}

/// The unit-mass spectrum of the point-cloud Laplacian of `points`, its mass and the raw area.
fn points_spectrum(
    points: &[[f64; 3]],
    k: usize,
    opts: &ComputeOptions,
    name: &'static str,
) -> Result<(Spectrum, Vec<f64>, f64), DescriptorError> {
    if points.len() < 4 {
        return Err(DescriptorError::UnsuitableMesh {
            descriptor: name,
            reason: format!("{} points cannot carry a spectrum", points.len()),
        });
    }
    let spectral = |e: tdsearch_spectral::SpectralError| DescriptorError::Spectral(e.to_string());
    let (w, mut mass) = point_cloud_laplacian(points, DEFAULT_N_NEIGHBORS, DEFAULT_MOLLIFY_FACTOR)
        .map_err(spectral)?;
    let area: f64 = mass.iter().sum();
    if !(area > 0.0 && area.is_finite()) {
        return Err(DescriptorError::UnsuitableMesh {
            descriptor: name,
            reason: "the points span no area".into(),
        });
    }
    // W is scale-invariant and the mass scales with the area: this is the unit-area shape.
    mass.iter_mut().for_each(|m| *m /= area);
    let spectrum =
        generalized_eigen(&w, &mass, &eigen_config(k.min(points.len()), opts)).map_err(spectral)?;
    Ok((spectrum, mass, area))
}

fn eigen_config(k: usize, opts: &ComputeOptions) -> EigenConfig {
    let mut cfg = EigenConfig::with_k(k);
    cfg.parallel = opts.parallel_eigen;
    // Long thin triangles put the attainable residual above the strict 1e-8 for any
    // solver; the descriptor is insensitive far below 1e-5 (see DESCRIPTOR_ACCEPT_TOL).
    cfg.accept_tol = Some(tdsearch_spectral::DESCRIPTOR_ACCEPT_TOL);
    cfg.tol = tdsearch_spectral::DESCRIPTOR_TOL;
    cfg
}

/// Share of the surface area the largest connected piece must hold for
/// [`LaplacianKind::Auto`] to use the intrinsic (robust) Laplacian.
pub const AUTO_ONE_PIECE_AREA: f64 = 0.95;

/// True when the largest connected component holds at least [`AUTO_ONE_PIECE_AREA`] of the
/// surface area.
fn mostly_one_piece(mesh: &TriMesh) -> bool {
    let c = mesh.connected_components();
    if c.count <= 1 {
        return true;
    }
    let mut area = vec![0.0f64; c.count];
    for (f, a) in mesh.faces().iter().zip(mesh.face_areas()) {
        area[c.vertex_labels[f[0] as usize] as usize] += a;
    }
    let total: f64 = area.iter().sum();
    let largest = area.iter().copied().fold(0.0, f64::max);
    largest >= AUTO_ONE_PIECE_AREA * total
}

/// For each of `targets`, the index of its nearest point of `sources`.
fn nearest_map(sources: &[[f64; 3]], targets: &[[f64; 3]]) -> Vec<u32> {
    let tree = KdTree::new(sources);
    targets.iter().map(|&p| tree.nearest_to(p).unwrap_or(0)).collect()
}

fn compute_input(
    input: Input<'_>,
    specs: &[DescriptorSpec],
    opts: &ComputeOptions,
) -> Result<Vec<Descriptor>, DescriptorError> {
    // One spectrum per denoising setting and Laplacian, with the largest k its specs need.
    let mut groups: Vec<(SpectrumKey, usize)> = Vec::new();
    for s in specs {
        let k = match s.params() {
            DescriptorParams::Td(p) => p.k,
            DescriptorParams::ShapeDna(p) => p.n + 1,
            DescriptorParams::Hybrid(p) => p.td.k.max(p.dna + 1),
            _ => 0,
        };
        if let Some(key) = s.spectrum_key() {
            match groups.iter_mut().find(|g| g.0 == key) {
                Some(g) => g.1 = g.1.max(k),
                None => groups.push((key, k)),
            }
        }
    }
    let name = specs.iter().find(|s| s.kind().is_spectral()).map_or("td", |s| s.name());
    // A point cloud: one spectrum of its thinned points (with the largest k) serves every
    // spectral spec, whatever its denoising setting and Laplacian.
    let cloud = match input {
        Input::Points(points) => {
            if let Some(k) = groups.iter().map(|g| g.1).max() {
                groups.truncate(1);
                groups[0].1 = k;
            }
            let kept = thin_points(points, SURFACE_SAMPLES);
            kept.iter().map(|&i| points[i as usize]).collect()
        }
        Input::Mesh(_) => Vec::new(),
    };
    // Huge meshes: the spectrum of a simplified copy (docs/HUGE_MESHES.md).
    let t_simplify = Instant::now();
    let budget = opts.max_spectral_vertices;
    let simplified = match input {
        Input::Mesh(mesh) if !groups.is_empty() && budget > 0 && mesh.n_vertices() > budget => {
            let (m, report) = simplify_to_budget(mesh, budget);
            let transfer = vertex_transfer(mesh, &report);
            Some((m, transfer))
        }
        _ => None,
    };
    let simplify_s = t_simplify.elapsed().as_secs_f64();
    let mut shared: Vec<Shared> = Vec::with_capacity(groups.len());
    for (key, k) in groups {
        let t0 = Instant::now();
        let mut timings = Vec::new();
        let mesh = match input {
            Input::Mesh(full) => simplified.as_ref().map_or(full, |s| &s.0),
            Input::Points(points) => {
                let (spectrum, mass, area) = points_spectrum(&cloud, k, opts, name)?;
                timings.push(("eigen", t0.elapsed().as_secs_f64()));
                let to_node = (cloud.len() < points.len()).then(|| nearest_map(&cloud, points));
                let basis = SpectralBasis { laplacian: LaplacianKind::Points, nodes: cloud.len() };
                shared.push(Shared {
                    key,
                    spectrum,
                    mass,
                    area,
                    unit_area: 1.0,
                    to_node,
                    timings,
                    basis,
                });
                continue;
            }
        };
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
        if simplified.is_some() {
            timings.push(("simplify", simplify_s));
        }
        let denoised;
        let source = match key.denoise() {
            Some(d) => {
                let (m, _pairs) = denoise(mesh, &d, MAX_DENOISE_PAIRS);
                denoised = m;
                timings.push(("denoise", t0.elapsed().as_secs_f64()));
                &denoised
            }
            None => mesh,
        };
        let t1 = Instant::now();
        let spectral =
            |e: tdsearch_spectral::SpectralError| DescriptorError::Spectral(e.to_string());
        let mut laplacian = match key.laplacian() {
            LaplacianKind::Auto if !mostly_one_piece(source) => LaplacianKind::Points,
            LaplacianKind::Auto => LaplacianKind::Robust,
            other => other,
        };
        if laplacian != LaplacianKind::Points {
            let (unit, area) = source.normalized_to_unit_area();
            let mut laplacian_s = 0.0;
            let solved = build_laplacian(&unit, laplacian).and_then(|(w, mass)| {
                laplacian_s = t1.elapsed().as_secs_f64();
                let spectrum = generalized_eigen(&w, &mass, &eigen_config(k.min(n), opts))?;
                Ok((spectrum, mass))
            });
            match solved {
                Ok((spectrum, mass)) => {
                    timings.push(("laplacian", laplacian_s));
                    timings.push(("eigen", t1.elapsed().as_secs_f64() - laplacian_s));
                    let unit_area = unit.surface_area();
                    let to_node = None;
                    let basis = SpectralBasis { laplacian, nodes: n };
                    shared.push(Shared {
                        key,
                        spectrum,
                        mass,
                        area,
                        unit_area,
                        to_node,
                        timings,
                        basis,
                    });
                    continue;
                }
                // `auto` promises a descriptor for whatever passed validation: a mesh whose
                // intrinsic spectrum cannot be computed gets its surface sample's.
                // The failed attempt shows in the timings as `fallback`.
                Err(_) if key.laplacian() == LaplacianKind::Auto => {
                    timings.push(("fallback", t1.elapsed().as_secs_f64()));
                    laplacian = LaplacianKind::Points;
                }
                Err(e) => return Err(spectral(e)),
            }
        }
        debug_assert_eq!(laplacian, LaplacianKind::Points);
        let samples = sample_surface(source, SURFACE_SAMPLES, SAMPLE_SEED);
        let (spectrum, mass, area) = points_spectrum(&samples, k, opts, name)?;
        timings.push(("eigen", t1.elapsed().as_secs_f64()));
        let to_node = Some(nearest_map(&samples, source.positions()));
        let basis = SpectralBasis { laplacian, nodes: samples.len() };
        shared.push(Shared { key, spectrum, mass, area, unit_area: 1.0, to_node, timings, basis });
    }
    let find = |spec: &DescriptorSpec| match input {
        Input::Points(_) => shared.first().expect("the point cloud's spectrum"),
        Input::Mesh(_) => {
            let key = spec.spectrum_key();
            shared.iter().find(|s| Some(s.key) == key).expect("a spectrum per group")
        }
    };
    specs
        .iter()
        .map(|spec| {
            let t0 = Instant::now();
            let mut timings = Vec::new();
            let basis = spec.spectrum_key().map(|_| find(spec).basis);
            // Spectrum nodes -> working vertices (samples, thinned points) -> input vertices
            // (simplification).
            let to_input = |g: &Shared, f: Vec<f32>| -> Vec<f32> {
                let f = match &g.to_node {
                    Some(map) => map.iter().map(|&j| f[j as usize]).collect(),
                    None => f,
                };
                match &simplified {
                    Some((_, transfer)) => transfer.iter().map(|&j| f[j as usize]).collect(),
                    None => f,
                }
            };
            let (values, field, stage) = match spec.params() {
                DescriptorParams::Td(p) => {
                    let g = find(spec);
                    timings.extend_from_slice(&g.timings);
                    let u = UnitSpectrum { spectrum: &g.spectrum, mass: &g.mass, area: g.area };
                    let (v, f) = td(&u, p);
                    (v, Some(to_input(g, f)), "td")
                }
                DescriptorParams::Hybrid(p) => {
                    let g = find(spec);
                    timings.extend_from_slice(&g.timings);
                    let (v, f) = hybrid(g, p);
                    (v, Some(to_input(g, f)), "hybrid")
                }
                DescriptorParams::ShapeDna(p) => {
                    let g = find(spec);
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
                DescriptorParams::D2(p) => match input {
                    Input::Mesh(full) => (crate::d2::d2(full, p)?, None, "d2"),
                    Input::Points(_) => (crate::d2::d2_points(&cloud, p)?, None, "d2"),
                },
                DescriptorParams::Evd(p) => match input {
                    Input::Mesh(full) => (crate::evd::evd(full, p)?, None, "evd"),
                    Input::Points(_) => {
                        return Err(DescriptorError::UnsuitableMesh {
                            descriptor: "evd",
                            reason: "a point cloud has no faces (EVD needs a mesh)".into(),
                        })
                    }
                },
            };
            timings.push((stage, t0.elapsed().as_secs_f64()));
            debug_assert_eq!(values.len(), DIM);
            Ok(Descriptor { values, field, timings, basis })
        })
        .collect()
}

/// Entries of the hybrid's spectrum block are clamped to `[-HYBRID_LOG_CLAMP, HYBRID_LOG_CLAMP]`
/// (a ratio of `e^5 = 148` to Weyl's law either way; on the shared sets the block's entries
/// stay within `[-4.4, 3.1]` except where a mesh in loose pieces has near-zero eigenvalues).
const HYBRID_LOG_CLAMP: f64 = 5.0;

/// The hybrid vector ([`HybridSpec`]'s two blocks) and the TD block's per-vertex field.
fn hybrid(g: &Shared, p: &HybridSpec) -> (Vec<f32>, Vec<f32>) {
    let n_td = DIM - p.dna;
    let u = UnitSpectrum { spectrum: &g.spectrum, mass: &g.mass, area: g.area };
    let (quantiles, field) = td_len(&u, &p.td, n_td);
    let td_scale = 1.0 / (n_td as f64).sqrt();
    let mut v: Vec<f32> = quantiles.iter().map(|&q| (f64::from(q) * td_scale) as f32).collect();
    let dna_scale = p.dna_weight / (p.dna as f64).sqrt();
    let lambda_a = shape_dna(&g.spectrum, g.unit_area, p.dna);
    v.extend((0..p.dna).map(|i| {
        // lambda_i A / (4 pi i), i = 1.. (Weyl: about 1); a missing eigenvalue counts as 1.
        let weyl =
            lambda_a.get(i).map_or(1.0, |la| la / (4.0 * std::f64::consts::PI * (i + 1) as f64));
        let log = if weyl > 0.0 { weyl.ln() } else { -HYBRID_LOG_CLAMP };
        (dna_scale * log.clamp(-HYBRID_LOG_CLAMP, HYBRID_LOG_CLAMP)) as f32
    }));
    (v, field)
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
