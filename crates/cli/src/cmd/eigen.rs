//! `tdsearch eigen`: the k smallest eigenpairs of the cotangent Laplace-Beltrami pencil
//! `W phi = lambda M phi` of a mesh file, with residuals and timings.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use serde_json::json;
use tdsearch_mesh::{read_geometry, read_mesh, Format, Geometry, Limits, TriMesh};
use tdsearch_spectral::{laplace_beltrami_spectrum, EigenConfig, SolveStats, SpectralError};

/// Arguments of `tdsearch eigen`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// Mesh file (PLY, OFF, OBJ or STL).
    mesh: PathBuf,
    /// Number of eigenpairs (zero modes included).
    #[arg(short, long, default_value_t = 100)]
    k: usize,
    /// Normalise the mesh to unit total area first (eigenvalues scale by the old area).
    #[arg(long)]
    unit_area: bool,
    /// Print JSON instead of a summary.
    #[arg(long)]
    json: bool,
    /// Required relative residual of every pair.
    #[arg(long, default_value_t = 1e-8)]
    tol: f64,
    /// Accept up to this residual when the iteration stops improving above `--tol` (meshes
    /// with long thin triangles); by default `--tol` is a hard bound.
    #[arg(long)]
    accept_tol: Option<f64>,
    /// Seed of the random start block.
    #[arg(long)]
    seed: Option<u64>,
    /// Krylov block size (default: from k).
    #[arg(long)]
    block_size: Option<usize>,
    /// Krylov basis size before a restart (default: 2k + 2b).
    #[arg(long)]
    max_basis: Option<usize>,
    /// Run on one thread (the result is the same).
    #[arg(long)]
    single_thread: bool,
}

/// Reads and validates a mesh file, the format detected from the bytes (the extension as a
/// fallback).
pub(crate) fn load_mesh(path: &Path) -> anyhow::Result<TriMesh> {
    let (bytes, hint) = read_file(path)?;
    let loaded = read_mesh(&bytes, hint, &Limits::default())
        .with_context(|| format!("parsing {}", path.display()))?;
    Ok(loaded.mesh)
}

/// Reads and validates a mesh or a point cloud (a file with vertices and no faces).
pub(crate) fn load_geometry(path: &Path) -> anyhow::Result<Geometry> {
    let (bytes, hint) = read_file(path)?;
    let loaded = read_geometry(&bytes, hint, &Limits::default())
        .with_context(|| format!("parsing {}", path.display()))?;
    Ok(loaded.geometry)
}

/// A file's bytes and the format its extension suggests.
fn read_file(path: &Path) -> anyhow::Result<(Vec<u8>, Option<Format>)> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let hint = path.extension().and_then(|e| e.to_str()).and_then(Format::from_extension);
    Ok((bytes, hint))
}

/// Solver timings and counters as JSON.
pub(crate) fn stats_json(s: &SolveStats) -> serde_json::Value {
    json!({
        "method": s.method.as_str(),
        "sigma": s.sigma,
        "zero_modes": s.zero_modes,
        "block_size": s.block_size,
        "max_basis": s.max_basis,
        "restarts": s.restarts,
        "block_solves": s.block_solves,
        "column_solves": s.column_solves,
        "factor_nnz": s.factor_nnz,
        "max_zero_mode_residual": s.max_zero_mode_residual,
        "max_orthogonality_error": s.max_orthogonality_error,
    })
}

pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    let Args {
        mesh: path,
        k,
        unit_area,
        json,
        tol,
        accept_tol,
        seed,
        block_size,
        max_basis,
        single_thread,
    } = args;
    let t0 = Instant::now();
    let mesh = load_mesh(&path)?;
    let load_s = t0.elapsed().as_secs_f64();
    let (mesh, area) = if unit_area {
        mesh.normalized_to_unit_area()
    } else {
        let a = mesh.surface_area();
        (mesh, a)
    };
    let mut cfg = EigenConfig::with_k(k);
    cfg.tol = tol;
    cfg.accept_tol = accept_tol;
    if let Some(s) = seed {
        cfg.seed = s;
    }
    cfg.block_size = block_size;
    cfg.max_basis = max_basis;
    cfg.parallel = !single_thread;
    let spectrum = match laplace_beltrami_spectrum(&mesh, &cfg) {
        Ok(s) => s,
        // Stopped at its attainable floor above --tol (long thin triangles): say how to
        // accept it rather than only that it failed.
        Err(SpectralError::NotConverged { max_rel_residual: r, .. })
            if accept_tol.is_none() && r.is_finite() && r < 1e-3 =>
        {
            anyhow::bail!(
                "solving {}: the residual stopped improving at {r:.3e}, above --tol {tol:e} \
                 (meshes with long thin triangles have such a floor for any double-precision \
                 solver); pass --accept-tol {:.0e} to accept it",
                path.display(),
                (r * 10.0).max(tol)
            );
        }
        Err(e) => return Err(e).with_context(|| format!("solving {}", path.display())),
    };
    let s = spectrum.stats();
    let stdout = std::io::stdout();
    let mut stdout = stdout.lock();
    let eigensolve_s = s.factorize_s + s.iterate_s + s.verify_s;
    if json {
        let out = json!({
            "mesh": path.display().to_string(),
            "n_vertices": mesh.n_vertices(),
            "n_faces": mesh.n_faces(),
            "k": spectrum.len(),
            "unit_area": unit_area,
            "input_area": area,
            "eigenvalues": spectrum.eigenvalues(),
            "max_rel_residual": spectrum.max_rel_residual(),
            "timings": {
                "load_s": load_s,
                "laplacian_s": s.assemble_s,
                "factorize_s": s.factorize_s,
                "iterate_s": s.iterate_s,
                "op_s": s.op_s,
                "orth_s": s.orth_s,
                "rayleigh_ritz_s": s.rayleigh_ritz_s,
                "restart_s": s.restart_s,
                "verify_s": s.verify_s,
                "eigensolve_s": eigensolve_s,
                "total_s": t0.elapsed().as_secs_f64(),
            },
            "solver": stats_json(s),
        });
        writeln!(stdout, "{}", serde_json::to_string(&out)?)?;
        return Ok(());
    }
    writeln!(
        stdout,
        "{}: {} vertices, {} faces, {} eigenpairs ({}, {} restarts, {} block solves)",
        path.display(),
        mesh.n_vertices(),
        mesh.n_faces(),
        spectrum.len(),
        s.method.as_str(),
        s.restarts,
        s.block_solves
    )?;
    writeln!(
        stdout,
        "eigensolve {eigensolve_s:.3} s (factorize {:.3} s), max relative residual {:.2e}",
        s.factorize_s,
        spectrum.max_rel_residual()
    )?;
    for (i, l) in spectrum.eigenvalues().iter().enumerate() {
        writeln!(stdout, "{i:>5} {l:.12e}")?;
    }
    Ok(())
}
