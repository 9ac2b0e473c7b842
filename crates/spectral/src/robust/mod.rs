//! The robust Laplacian of Sharp & Crane 2020 for meshes and point clouds, and the choice
//! between it and the cotan Laplacian ([`LaplacianKind`]).

mod point_cloud;
pub use point_cloud::KdTree;
mod tufted;

use std::time::Instant;

use faer::sparse::SparseColMat;
use tdsearch_mesh::TriMesh;

use crate::eigen::{generalized_eigen, EigenConfig, Spectrum};
use crate::error::SpectralError;
use crate::laplacian::{cotan_laplacian, vertex_lumped_mass, MassKind};

/// The mollification factor of `robust_laplacian` 1.1.0 (relative to the mean edge length).
pub const DEFAULT_MOLLIFY_FACTOR: f64 = 1e-5;

/// The number of nearest neighbours of `robust_laplacian.point_cloud_laplacian`.
pub const DEFAULT_N_NEIGHBORS: usize = 30;

/// Which discrete Laplacian (stiffness `W` and lumped mass `M`) to build from a mesh.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum LaplacianKind {
    /// [`cotan_laplacian`] with the mixed Voronoi mass ([`MassKind::Voronoi`]): the reference
    /// of the TD paper and of `shared/reference/ref_td.py`. Fails on meshes whose triangles
    /// around a vertex all have zero area, and can be badly conditioned on slivers.
    #[default]
    Cotan,
    /// [`robust_laplacian`] with [`DEFAULT_MOLLIFY_FACTOR`]: intrinsic Delaunay on the tufted
    /// cover, barycentric mass of the cover. Defined for every triangle soup; equal to
    /// `Cotan`'s `W` on a Delaunay manifold mesh (the masses differ: barycentric, not Voronoi).
    Robust,
    /// [`point_cloud_laplacian`] with [`DEFAULT_N_NEIGHBORS`] and [`DEFAULT_MOLLIFY_FACTOR`]:
    /// the same paper's Laplacian of points, which needs no faces at all. [`build_laplacian`]
    /// builds it on the mesh's vertices; the descriptors build it on a uniform sample of the
    /// surface (`tdsearch_mesh::sample_surface`), which also joins pieces that touch.
    Points,
    /// Chosen per mesh by the descriptors: [`LaplacianKind::Robust`] when one connected piece
    /// holds most of the surface (intrinsic, so articulated shapes keep their heat
    /// diffusion), [`LaplacianKind::Points`] for meshes in many pieces (which an intrinsic
    /// Laplacian cannot see as one shape). [`build_laplacian`] builds `Robust` for it.
    Auto,
}

impl LaplacianKind {
    /// The name used in descriptor ids and on the command line: `cotan`, `robust`, `points` or `auto`.
    pub fn as_str(self) -> &'static str {
        match self {
            LaplacianKind::Cotan => "cotan",
            LaplacianKind::Robust => "robust",
            LaplacianKind::Points => "points",
            LaplacianKind::Auto => "auto",
        }
    }

    /// Parses [`LaplacianKind::as_str`]'s names.
    pub fn parse(s: &str) -> Option<LaplacianKind> {
        match s {
            "cotan" => Some(LaplacianKind::Cotan),
            "robust" => Some(LaplacianKind::Robust),
            "points" => Some(LaplacianKind::Points),
            "auto" => Some(LaplacianKind::Auto),
            _ => None,
        }
    }
}

/// The robust Laplacian of a triangle mesh (Sharp & Crane, "A Laplacian for Nonmanifold
/// Triangle Meshes", SGP 2020), as `robust_laplacian.mesh_laplacian(V, F, mollify_factor)`
/// 1.1.0: `(W, mass)`.
///
/// - `W`: `#V` by `#V`, symmetric positive semi-definite, the weak (integrated) Laplacian
///   with our sign convention (`W = -igl::cotmatrix` on a Delaunay manifold mesh; the
///   package's `L`). Off-diagonal `W[i][j] = -sum of the weights of the cover edges joining
///   `i` and `j``, each weight `(cot a + cot b) / 4` of the intrinsic Delaunay triangulation
///   of the tufted cover (half of the cover's cotan weight, since the cover holds every
///   triangle twice), clamped at 0 so every edge weight is `>= 0` (flipping stops at a cotan
///   weight of `-1e-6`, geometry-central's tolerance); the diagonal makes every row sum to 0.
/// - `mass`: `#V`, the lumped mass diagonal: a third of each cover triangle's area to each
///   corner, halved; it sums to the (mollified) surface area and is `> 0` for every vertex.
///
/// The eigenproblem is `W phi = lambda diag(mass) phi`. Input may be non-manifold,
/// non-orientable, have boundary, many components, slivers and zero-area triangles (the
/// mollification lengthens every edge by the same small amount, at most a relative
/// `mollify_factor` of the mean edge length past what the worst triangle needs, until every
/// triangle inequality holds strictly). A face that repeats a vertex index is ignored. A
/// vertex that no face uses (possible through [`TriMesh::from_raw`]; [`TriMesh::new`] drops
/// them) gets `W_ii = 1` and `1e-3` times the smallest positive mass, as the package does: it
/// is decoupled with a very large eigenvalue instead of a spurious zero.
///
/// Errors: [`SpectralError::Empty`] for a mesh without vertices,
/// [`SpectralError::InvalidParameter`] for a negative or non-finite `mollify_factor`,
/// [`SpectralError::NonPositiveMass`] only with `mollify_factor = 0` and a vertex whose every
/// triangle has zero area.
pub fn robust_laplacian(
    mesh: &TriMesh,
    mollify_factor: f64,
) -> Result<(SparseColMat<usize, f64>, Vec<f64>), SpectralError> {
    tufted::tufted_laplacian(mesh.positions(), mesh.faces(), mollify_factor, 1.0)
}

/// The point-cloud Laplacian of Sharp & Crane 2020, as
/// `robust_laplacian.point_cloud_laplacian(P, mollify_factor, n_neighbors)` 1.1.0:
/// `(W, mass)`, `#P` by `#P` and `#P`, with the signs and weak form of [`robust_laplacian`].
///
/// Every point's `n_neighbors` nearest neighbours (default [`DEFAULT_N_NEIGHBORS`]) are
/// projected onto their PCA tangent plane; the 2D Delaunay triangles there that contain the
/// point are collected over all points, and the tufted Laplacian of that soup, divided by 3
/// (each triangle is usually found from each of its corners), is returned. Duplicate,
/// coplanar and collinear points do not panic: a point without a local triangle is treated
/// as a vertex no face uses (`W_ii = 1`, mass `1e-3` times the smallest other). Time `O(N k^2)` plus the tufted Laplacian of `O(N k)` triangles;
/// memory `O(N k)`.
///
/// Errors: [`SpectralError::Empty`] for no points, [`SpectralError::InvalidParameter`] for a
/// non-finite coordinate, `n_neighbors < 2` or a bad `mollify_factor`.
pub fn point_cloud_laplacian(
    points: &[[f64; 3]],
    n_neighbors: usize,
    mollify_factor: f64,
) -> Result<(SparseColMat<usize, f64>, Vec<f64>), SpectralError> {
    if points.is_empty() {
        return Err(SpectralError::Empty);
    }
    if n_neighbors < 2 {
        return Err(SpectralError::InvalidParameter {
            name: "n_neighbors",
            reason: format!("needs at least 2 neighbours, got {n_neighbors}"),
        });
    }
    if let Some(i) = points.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
        return Err(SpectralError::InvalidParameter {
            name: "points",
            reason: format!("point {i} has a non-finite coordinate"),
        });
    }
    let faces = point_cloud::local_triangles(points, n_neighbors);
    tufted::tufted_laplacian(points, &faces, mollify_factor, 1.0 / 3.0)
}

/// The stiffness and lumped mass of the chosen kind: `(W, mass)`, `#V` by `#V` and `#V`.
pub fn build_laplacian(
    mesh: &TriMesh,
    kind: LaplacianKind,
) -> Result<(SparseColMat<usize, f64>, Vec<f64>), SpectralError> {
    if mesh.n_vertices() == 0 {
        return Err(SpectralError::Empty);
    }
    match kind {
        LaplacianKind::Cotan => {
            Ok((cotan_laplacian(mesh), vertex_lumped_mass(mesh, MassKind::Voronoi)))
        }
        LaplacianKind::Robust | LaplacianKind::Auto => {
            robust_laplacian(mesh, DEFAULT_MOLLIFY_FACTOR)
        }
        LaplacianKind::Points => {
            point_cloud_laplacian(mesh.positions(), DEFAULT_N_NEIGHBORS, DEFAULT_MOLLIFY_FACTOR)
        }
    }
}

/// [`crate::laplace_beltrami_spectrum`] with a chosen Laplacian: builds `(W, mass)` with
/// [`build_laplacian`] and returns the `cfg.k` smallest eigenpairs of
/// `W phi = lambda M phi` from [`generalized_eigen`] (assembly time in
/// `stats().assemble_s`). `LaplacianKind::Cotan` gives exactly what
/// `laplace_beltrami_spectrum` gives.
pub fn laplacian_spectrum(
    mesh: &TriMesh,
    kind: LaplacianKind,
    cfg: &EigenConfig,
) -> Result<Spectrum, SpectralError> {
    let t0 = Instant::now();
    let (w, m) = build_laplacian(mesh, kind)?;
    let assemble = t0.elapsed().as_secs_f64();
    let mut s = generalized_eigen(&w, &m, cfg)?;
    s.stats_mut().assemble_s = assemble;
    Ok(s)
}
