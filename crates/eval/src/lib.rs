//! Retrieval evaluation for tdsearch: the Princeton Shape Benchmark / SHREC metrics
//! ([`evaluate`] gives an [`Evaluation`] of [`Metrics`]: NN, FT, ST, E, DCG, mAP and the
//! precision-recall curve; [`evaluate_queries`] scores shapes without a descriptor as misses
//! and restricts the queries, not the database, to a subset), the paper's noise model
//! ([`add_noise`], Eq. 9), and the pictures of an experiment as SVG strings ([`pr_chart`],
//! [`distance_heatmap`], [`class_overlays`], [`line_chart`]) and the top-k table
//! ([`top_k_table`]).
//!
//! Everything here is a pure function of its inputs: reading datasets, caching and writing
//! files is the command line's job (`tdsearch eval`).
//!
//! # Example
//! ```
//! use tdsearch_eval::{distance_matrix, evaluate};
//! let vectors = vec![vec![0.0f32], vec![0.1], vec![5.0], vec![5.2]];
//! let labels = ["a", "a", "b", "b"];
//! let ev = evaluate(&distance_matrix(&vectors), &labels);
//! assert_eq!(ev.mean.nn, 1.0);
//! assert_eq!(ev.mean.ft, 1.0);
//! ```

mod metrics;
mod noise;
mod plots;
mod table;

pub use crate::{
    metrics::{
        distance_matrix, evaluate, evaluate_queries, query_metrics, query_pr, ranking,
        ranking_with_missing, submatrix, Evaluation, Metrics, PR_LEVELS,
    },
    noise::{add_noise, noise_seed, vertex_covariance, NoiseError},
    plots::{class_overlays, distance_heatmap, line_chart, pr_chart, PlotError, Series},
    table::top_k_table,
};
