//! `tdsearch describe`: one descriptor of a mesh or point-cloud file, by default the service's
//! (`DescriptorSpec::default()`, so a vector printed here can be sent to `POST /v1/search`
//! and compared with the stored ones), optionally with the TD field written as a coloured PLY.
//!
//! `--t`, `--k` and `--mode` adjust a TD kind (`td`, `td-paper`, `td-ms`) or the TD block of
//! `hybrid`: they replace the heat times, the eigenpair count and the scaling of the chosen
//! spec, exactly as the id parts `t=`, `k=` and `unit`/`orig` do (the printed id says what was
//! computed). They are refused for the other kinds, whose parameters are set in their id
//! (`shapedna/n=30`).

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context};
use serde_json::{json, Value};
use tdsearch_descriptor::{
    compute_geometry, ComputeOptions, DescriptorKind, DescriptorSpec, TdScaling,
};
use tdsearch_mesh::write_ply;

use super::eigen::load_geometry;

/// The scaling of a TD kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum Mode {
    /// Normalise to unit area before diffusion; t in those units (id part `unit`).
    UnitArea,
    /// The paper's setting: the mesh's original scale (id part `orig`). Without
    /// `--descriptor` it selects `td-paper` (t = 0.8, k = 200).
    Paper,
}

/// Arguments of `tdsearch describe`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// Mesh file (PLY, OFF, OBJ or STL).
    mesh: PathBuf,
    /// Descriptor name (`hybrid`, `td-ms`, `td`, `td-paper`, `shapedna`, `d2`, `evd`) or id
    /// (`td/t=0.003`). Default: the service's default descriptor.
    #[arg(long, short = 'd', value_name = "NAME_OR_ID")]
    descriptor: Option<String>,
    /// Heat diffusion time of a TD kind (replaces its heat times; id part `t=`).
    #[arg(long)]
    t: Option<f64>,
    /// Eigenpairs of a TD kind (id part `k=`).
    #[arg(short, long)]
    k: Option<usize>,
    /// Scaling of a TD kind; `paper` without `--descriptor` means `td-paper`.
    #[arg(long, value_enum)]
    mode: Option<Mode>,
    /// Print JSON instead of a summary (`descriptor` and `descriptor_id` are the body of a
    /// `POST /v1/search`).
    #[arg(long)]
    json: bool,
    /// Write the mesh with the TD field of a TD kind (its per-vertex quantity mapped to
    /// `[0, 1]`) as the vertex scalar `td_field` and a blue-to-red colour (PLY).
    #[arg(long, value_name = "OUT.ply")]
    field: Option<PathBuf>,
    /// Spectral steps run on a copy simplified to at most this many vertices (0: full
    /// resolution); the service's default budget unless given.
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

/// The spec `--descriptor`, `--t`, `--k` and `--mode` select.
fn select_spec(
    descriptor: Option<&str>,
    t: Option<f64>,
    k: Option<usize>,
    mode: Option<Mode>,
) -> anyhow::Result<DescriptorSpec> {
    let base = match (descriptor, mode) {
        (Some(d), _) => DescriptorSpec::parse(d).with_context(|| format!("--descriptor {d}"))?,
        (None, Some(Mode::Paper)) => DescriptorSpec::default_for(DescriptorKind::TdPaper),
        (None, _) => DescriptorSpec::default(),
    };
    if t.is_none() && k.is_none() && mode.is_none() {
        return Ok(base);
    }
    let mut params = base.params().clone();
    let Some(p) = params.td_mut() else {
        bail!(
            "--t, --k and --mode apply to the TD kinds (td, td-paper, td-ms, hybrid), not {}; \
             set its parameters in the id instead (e.g. {})",
            base.name(),
            base.id()
        );
    };
    if let Some(t) = t {
        p.times = vec![t];
    }
    if let Some(k) = k {
        p.k = k;
    }
    match mode {
        Some(Mode::UnitArea) => p.scaling = TdScaling::UnitArea,
        Some(Mode::Paper) => p.scaling = TdScaling::Original,
        None => {}
    }
    DescriptorSpec::new(base.kind(), params).context("--t, --k and --mode give invalid parameters")
}

/// The TD parameters as JSON (`null` for the other kinds).
fn td_params_json(spec: &DescriptorSpec) -> Value {
    match spec.params().td() {
        Some(p) => json!({
            "k": p.k,
            "t": p.times,
            "scaling": match p.scaling { TdScaling::UnitArea => "unit-area", TdScaling::Original => "original" },
        }),
        None => Value::Null,
    }
}

pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    let Args { mesh: path, descriptor, t, k, mode, json, field, max_vertices } = args;
    let spec = select_spec(descriptor.as_deref(), t, k, mode)?;
    if field.is_some() && spec.params().td().is_none() {
        bail!(
            "--field needs a TD kind (td, td-paper, td-ms, hybrid); {} has no per-vertex field",
            spec.id()
        );
    }
    let t0 = Instant::now();
    let geometry = load_geometry(&path)?;
    let load_s = t0.elapsed().as_secs_f64();
    let id = spec.id();
    let opts = ComputeOptions { max_spectral_vertices: max_vertices, ..ComputeOptions::default() };
    let d = compute_geometry(&geometry, std::slice::from_ref(&spec), &opts)
        .map(|mut v| v.remove(0))
        .with_context(|| format!("describing {} with {id}", path.display()))?;
    if let Some(out) = &field {
        let Some(mesh) = geometry.as_mesh() else {
            bail!("--field writes a coloured mesh; {} is a point cloud", path.display());
        };
        let values = d.field.as_deref().unwrap_or_default();
        if values.len() != mesh.n_vertices() {
            bail!("the TD field has {} values for {} vertices", values.len(), mesh.n_vertices());
        }
        let scalar: Vec<f64> = values.iter().map(|&v| f64::from(v)).collect();
        let colors: Vec<[u8; 3]> = scalar.iter().map(|&v| blue_to_red(v)).collect();
        let bytes = write_ply(mesh, &[("td_field", &scalar)], Some(&colors));
        std::fs::write(out, bytes).with_context(|| format!("writing {}", out.display()))?;
    }
    let stdout = std::io::stdout();
    let mut stdout = stdout.lock();
    if json {
        let mut timings = serde_json::Map::new();
        timings.insert("load_s".into(), json!(load_s));
        for (stage, s) in &d.timings {
            timings.insert(format!("{stage}_s"), json!(s));
        }
        timings.insert("total_s".into(), json!(t0.elapsed().as_secs_f64()));
        let out = json!({
            "mesh": path.display().to_string(),
            "kind": geometry.kind_str(),
            "n_vertices": geometry.n_vertices(),
            "n_faces": geometry.n_faces(),
            // What the spectrum ran on (the spectral kinds): the Laplacian `auto` chose and
            // its node count (the simplified mesh's vertices, or the surface sample's points).
            "laplacian": d.basis.map(|b| b.laplacian.as_str()),
            "spectral_vertices": d.basis.map(|b| b.nodes),
            "descriptor_id": id,
            "service_default": spec == DescriptorSpec::default(),
            "descriptor": d.values,
            "params": td_params_json(&spec),
            "timings": timings,
        });
        writeln!(stdout, "{}", serde_json::to_string(&out)?)?;
        return Ok(());
    }
    let default = if spec == DescriptorSpec::default() { " (the service default)" } else { "" };
    writeln!(
        stdout,
        "{}: {} {}, {id}{default}, {:.2} s",
        path.display(),
        geometry.n_vertices(),
        if geometry.as_mesh().is_some() { "vertices" } else { "points" },
        t0.elapsed().as_secs_f64()
    )?;
    let line: Vec<String> = d.values.iter().map(|v| format!("{v:.6}")).collect();
    writeln!(stdout, "{}", line.join(" "))?;
    if let Some(out) = &field {
        writeln!(stdout, "TD field written to {}", out.display())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_the_service_default() {
        assert_eq!(select_spec(None, None, None, None).unwrap(), DescriptorSpec::default());
        assert_eq!(
            select_spec(None, None, None, Some(Mode::Paper)).unwrap(),
            DescriptorSpec::default_for(DescriptorKind::TdPaper)
        );
    }

    #[test]
    fn t_k_mode_adjust_the_chosen_td_kind() {
        let s = select_spec(Some("td"), Some(0.05), Some(100), None).unwrap();
        assert_eq!(s.id(), "td/v1/unit/t=0.05/k=100/b=128");
        let s = select_spec(None, Some(0.2), None, None).unwrap();
        assert_eq!(s.kind(), DescriptorKind::Hybrid);
        assert_eq!(s, DescriptorSpec::parse("hybrid/t=0.2").unwrap());
        let s = select_spec(Some("td"), None, None, Some(Mode::Paper)).unwrap();
        assert_eq!(s.id(), "td/v1/orig/t=0.01/k=200/b=128");
        let s = select_spec(None, Some(1.5), None, Some(Mode::Paper)).unwrap();
        assert_eq!(s.id(), "td-paper/v1/orig/t=1.5/k=200/b=128");
    }

    #[test]
    fn t_k_mode_are_refused_for_other_kinds_and_bad_values() {
        let e = select_spec(Some("shapedna"), Some(0.1), None, None).unwrap_err();
        assert!(format!("{e:#}").contains("TD kinds"), "{e:#}");
        assert!(select_spec(Some("d2"), None, None, Some(Mode::UnitArea)).is_err());
        assert!(select_spec(None, Some(-1.0), None, None).is_err());
        assert!(select_spec(None, None, Some(1), None).is_err());
        assert!(select_spec(Some("nope"), None, None, None).is_err());
    }
}
