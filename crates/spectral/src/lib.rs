//! Spectral geometry for tdsearch: the cotangent Laplacian, a fast sparse generalized
//! eigensolver, and heat-kernel descriptors.
//!
//! The operators are [`cotan_laplacian`] (the PSD stiffness `W`, equal to `-igl::cotmatrix`)
//! and [`vertex_lumped_mass`] (the diagonal of `M`, mixed Voronoi areas by default). The
//! solver [`generalized_eigen`] returns a [`Spectrum`]: the `k` smallest eigenpairs of
//! `W phi = lambda M phi`, `M`-orthonormal, ascending, each with a verified residual, found by
//! shift-invert block Krylov-Schur over faer's sparse Cholesky (or densely for small
//! problems), configured by [`EigenConfig`]. From a spectrum: [`avg_temperature`] (paper
//! Eq. 4), [`heat_kernel_signature`], [`shape_dna`] and [`td_histogram`];
//! [`temperature_distribution`] runs the whole TD pipeline for one [`TdParams`].
//!
//! This crate does no I/O, has no async, and keeps every faer type except `SparseColMat`
//! out of its API.
//!
//! # Example
//! ```
//! use tdsearch_mesh::TriMesh;
//! use tdsearch_spectral::{temperature_distribution, TdParams};
//! // A regular octahedron.
//! let p = vec![[1., 0., 0.], [-1., 0., 0.], [0., 1., 0.], [0., -1., 0.], [0., 0., 1.], [0., 0., -1.]];
//! let f = vec![[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]];
//! let mesh = TriMesh::from_raw(p, f).unwrap();
//! let td = temperature_distribution(&mesh, &TdParams::default()).unwrap();
//! assert_eq!(td.histogram.len(), 128);
//! assert!((td.histogram.iter().sum::<f64>() - 1.0).abs() < 1e-12);
//! ```

// Negated comparisons are how this crate rejects NaN along with out-of-range values, and
// numerical loops index several arrays by the same position.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop)]

mod blas;
mod dense;
mod eigen;
mod error;
mod heat;
// Public (hidden) only for `examples/blas_shapes.rs`, which times it against faer.
#[doc(hidden)]
pub mod kernels;
mod krylov;
mod laplacian;
mod robust;
mod shift_invert;
mod sparse;
mod supernodal;
mod td;

pub use crate::{
    eigen::{
        default_sigma, generalized_eigen, laplace_beltrami_spectrum, EigenConfig, SolveMethod,
        SolveStats, Spectrum, AIM_FACTOR, DENSE_MAX_VERTICES, DESCRIPTOR_ACCEPT_TOL,
        DESCRIPTOR_TOL,
    },
    error::SpectralError,
    heat::{avg_temperature, heat_kernel_signature, heat_truncation_error, k_for_t, shape_dna},
    kernels::{simd_level, SimdLevel},
    laplacian::{cotan_laplacian, vertex_lumped_mass, MassKind},
    robust::{
        build_laplacian, laplacian_spectrum, point_cloud_laplacian, robust_laplacian, KdTree,
        LaplacianKind, DEFAULT_MOLLIFY_FACTOR, DEFAULT_N_NEIGHBORS,
    },
    td::{td_histogram, temperature_distribution, Scaling, Td, TdParams, DEFAULT_TRUNCATION_EPS},
};

/// faer's compressed sparse column matrix, the type of [`cotan_laplacian`]'s result.
pub use faer::sparse::SparseColMat;
