//! The descriptor catalogue of tdsearch: every shape descriptor is [`DIM`] = 128 numbers,
//! compared with the L2 [`distance`].
//!
//! A [`DescriptorSpec`] is a [`DescriptorKind`] with its typed parameters; its
//! [`DescriptorSpec::id`] (e.g. `td/v1/unit/t=0.01/k=200/b=128`) is stored beside every
//! descriptor, and [`DescriptorSpec::parse`] reads names and ids back.
//! [`DescriptorSpec::default`] is the service default, the best TD-family descriptor we
//! measured (`docs/EVALUATION.md`). [`compute`] turns a mesh into a [`Descriptor`];
//! [`compute_many`] computes several specs sharing one eigensolve.
//!
//! Kinds: `td` (TD of Fang, Sun and Ramani 2011 at unit area), `td-paper` (as published:
//! original scale, `t = 0.8`), `td-ms` (our improved TD: area-weighted average-temperature
//! deficit, absolute scale kept), `shapedna` (Reuter et al.), `d2` (Osada et al.) and `evd`
//! (Jain and Zhang 2007).
//!
//! # Example
//! ```
//! use tdsearch_descriptor::{compute, distance, DescriptorSpec, DIM};
//! use tdsearch_mesh::primitives::torus;
//! let spec = DescriptorSpec::parse("d2/pairs=20000").unwrap();
//! let a = compute(&torus(24, 12), &spec).unwrap();
//! let b = compute(&torus(32, 16), &spec).unwrap();
//! assert_eq!(a.values.len(), DIM);
//! assert!(distance(&a.values, &b.values) < 0.05);
//! ```

mod adjacency;
mod compute;
mod d2;
mod error;
mod evd;
mod smooth;
mod spec;
mod symeig;
mod td;

pub use crate::{
    compute::{
        compute, compute_geometry, compute_many, distance, ComputeOptions, Descriptor,
        SpectralBasis, AUTO_ONE_PIECE_AREA, DEFAULT_SPECTRAL_VERTEX_BUDGET, SURFACE_SAMPLES,
    },
    error::DescriptorError,
    spec::{
        D2Spec, Denoise, DescriptorKind, DescriptorParams, DescriptorSpec, EvdSpec, HybridSpec,
        ShapeDnaSpec, SpectrumKey, TdQuantity, TdRange, TdScaling, TdSpec, TdWeights, DIM,
    },
};
/// The Laplacian a spectral descriptor is computed on ([`DescriptorSpec::laplacian`]).
pub use tdsearch_spectral::LaplacianKind;
