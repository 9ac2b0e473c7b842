//! `tdsearch describe`: the Temperature Distribution descriptor of a mesh file, optionally
//! with the `AVG_t` field written as a coloured PLY.

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use serde_json::json;
use tdsearch_mesh::{simplify_to_budget, vertex_transfer, write_ply};
use tdsearch_spectral::{temperature_distribution, Scaling, TdParams};

use super::eigen::{load_mesh, stats_json};

/// How the shape is scaled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum Mode {
    /// Normalise to unit area; t in those units (default t = 0.01).
    UnitArea,
    /// The paper's setting: original scale, t = 0.8, k = 200.
    Paper,
}

/// Arguments of `tdsearch describe`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// Mesh file (PLY, OFF, OBJ or STL).
    mesh: PathBuf,
    /// Heat diffusion time (default 0.01 in unit-area mode, 0.8 in paper mode).
    #[arg(long)]
    t: Option<f64>,
    /// Eigenpairs (default: chosen from t for a 1e-4 heat-trace truncation error in unit-area
    /// mode, 200 in paper mode).
    #[arg(short, long)]
    k: Option<usize>,
    /// Scale normalisation.
    #[arg(long, value_enum, default_value_t = Mode::UnitArea)]
    mode: Mode,
    /// Histogram bins.
    #[arg(long, default_value_t = 128)]
    bins: usize,
    /// Print JSON instead of a summary.
    #[arg(long)]
    json: bool,
    /// Write the mesh with AVG_t as a vertex scalar `avg_t` and a blue-to-red colour (PLY).
    #[arg(long, value_name = "OUT.ply")]
    field: Option<PathBuf>,
    /// Simplify a mesh with more vertices than this (quadric edge collapse) and compute the
    /// spectrum on the simplified copy; 0 = full resolution. The field is still written on the
    /// input mesh. docs/HUGE_MESHES.md has the measurements.
    #[arg(long, value_name = "N", default_value_t = tdsearch_descriptor::DEFAULT_SPECTRAL_VERTEX_BUDGET)]
    max_vertices: usize,
}

/// Blue (low) to red (high) through white, for `x` in `[0, 1]`.
fn blue_to_red(x: f64) -> [u8; 3] {
    let x = if x.is_finite() { x.clamp(0.0, 1.0) } else { 0.0 };
    let c = |v: f64| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
    if x < 0.5 {
        let s = x / 0.5;
        [c(s), c(s), 255]
    } else {
        let s = (1.0 - x) / 0.5;
        [255, c(s), c(s)]
    }
}

pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    let Args { mesh: path, t, k, mode, bins, json, field, max_vertices } = args;
    let t0 = Instant::now();
    let mesh = load_mesh(&path)?;
    let load_s = t0.elapsed().as_secs_f64();
    let mut params = match mode {
        Mode::UnitArea => TdParams::unit_area(t.unwrap_or(0.01)),
        Mode::Paper => {
            let mut p = TdParams::paper();
            if let Some(t) = t {
                p.t = t;
            }
            p
        }
    };
    if let Some(k) = k {
        params.k = k;
    }
    params.bins = bins;
    let t1 = Instant::now();
    let simplified = (max_vertices > 0 && mesh.n_vertices() > max_vertices)
        .then(|| simplify_to_budget(&mesh, max_vertices));
    let simplify_s = t1.elapsed().as_secs_f64();
    let spectral_mesh = simplified.as_ref().map_or(&mesh, |s| &s.0);
    let mut td = temperature_distribution(spectral_mesh, &params)
        .with_context(|| format!("describing {}", path.display()))?;
    if let (Some((_, report)), Some(_)) = (&simplified, &field) {
        let map = vertex_transfer(&mesh, report);
        td.avg_temperature = map.iter().map(|&j| td.avg_temperature[j as usize]).collect();
    }
    if let Some(out) = &field {
        let lo = td.avg_temperature.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = td.avg_temperature.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let colors: Vec<[u8; 3]> = td
            .avg_temperature
            .iter()
            .map(|&a| blue_to_red(if hi > lo { (a - lo) / (hi - lo) } else { 0.0 }))
            .collect();
        let bytes = write_ply(&mesh, &[("avg_t", &td.avg_temperature)], Some(&colors));
        std::fs::write(out, bytes).with_context(|| format!("writing {}", out.display()))?;
    }
    let s = &td.stats;
    let stdout = std::io::stdout();
    let mut stdout = stdout.lock();
    if json {
        let out = json!({
            "mesh": path.display().to_string(),
            "n_vertices": mesh.n_vertices(),
            "spectral_vertices": spectral_mesh.n_vertices(),
            "simplify": simplified.as_ref().map(|(_, r)| json!({
                "method": r.method.as_str(),
                "passes": r.passes,
                "welded_vertices": r.welded_vertices,
                "relative_error": r.relative_error,
            })),
            "descriptor": td.histogram,
            "params": {
                "id": params.id(),
                "k": params.k,
                "k_used": td.k_used,
                "t": params.t,
                "bins": params.bins,
                "scaling": match params.scaling { Scaling::UnitArea => "unit-area", Scaling::Original => "original" },
            },
            "input_area": td.area,
            "truncation_error": td.truncation_error,
            "max_rel_residual": s.max_rel_residual,
            "avg_t_min": td.avg_temperature.iter().copied().fold(f64::INFINITY, f64::min),
            "avg_t_max": td.avg_temperature.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            "timings": {
                "load_s": load_s,
                "simplify_s": simplify_s,
                "laplacian_s": s.assemble_s,
                "factorize_s": s.factorize_s,
                "iterate_s": s.iterate_s,
                "verify_s": s.verify_s,
                "eigensolve_s": s.factorize_s + s.iterate_s + s.verify_s,
                "descriptor_s": td.descriptor_s,
                "total_s": t0.elapsed().as_secs_f64(),
            },
            "solver": stats_json(s),
        });
        writeln!(stdout, "{}", serde_json::to_string(&out)?)?;
        return Ok(());
    }
    writeln!(
        stdout,
        "{}: {} vertices{}, {} ({} eigenpairs used, heat-trace truncation {:.1e}, residual {:.1e})",
        path.display(),
        mesh.n_vertices(),
        if simplified.is_some() {
            format!(" (spectrum on {} after simplification)", spectral_mesh.n_vertices())
        } else {
            String::new()
        },
        params.id(),
        td.k_used,
        td.truncation_error,
        s.max_rel_residual
    )?;
    let line: Vec<String> = td.histogram.iter().map(|v| format!("{v:.6}")).collect();
    writeln!(stdout, "{}", line.join(" "))?;
    if let Some(out) = &field {
        writeln!(stdout, "AVG_t field written to {}", out.display())?;
    }
    Ok(())
}
