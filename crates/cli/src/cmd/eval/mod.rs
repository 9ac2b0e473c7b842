//! `tdsearch eval`: retrieval quality of descriptors on a labelled dataset.
//!
//! Reads `DIR/labels.csv` (`file,class`, paths relative to DIR), computes every requested
//! descriptor (default: the service's, `DescriptorSpec::default()`) of every mesh (and of its
//! noisy copies with `--noise`) in parallel, cached by mesh hash and descriptor id, ranks
//! every shape against all others (the query left out), and writes into OUT:
//! - `metrics.json`: every run so far (a run is one descriptor in one setting; a new run
//!   replaces the run with the same descriptor id and setting), with NN, FT, ST, E, DCG,
//!   mAP, the PR curve, every shape whose descriptor failed and why, and the scopes of
//!   `SCOPES`: all shapes (failures count as misses), the described shapes alone, and with
//!   `--heldout` the held-out classes' and the other classes' queries against the whole
//!   database (and the held-out shapes ranked among themselves alone, for comparison), and
//!   the seconds per mesh (mean, p50, p95, p99, max of the meshes this run computed);
//! - `summary.md`: those runs as one table, then the failures;
//! - `vectors.jsonl`: this run's vectors (or failures), one line per item and descriptor;
//! - `pr-<setting>.svg`: the precision-recall curves of every run of a setting (Figure 7);
//! - `t-sensitivity-<setting>.svg`: NN/FT/ST/DCG against t for single-time TD runs that
//!   differ only in t;
//! - `runs/<setting>/<descriptor>/`: `distances.svg` (Figure 6), `classes.svg` (Figure 2),
//!   `top5.md` (Figure 5), over the described shapes.
//!
//! A mesh that cannot be read or described never stops the run: it is listed with its reason
//! and scored as a miss (`tdsearch_eval::evaluate_queries`). A `metrics.json` that is not
//! the JSON this command writes is an error naming the file (nothing is computed), so earlier
//! runs are never silently discarded.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};
use serde_json::{json, Value};
use tdsearch_descriptor::{ComputeOptions, DescriptorSpec, DEFAULT_SPECTRAL_VERTEX_BUDGET, DIM};
use tdsearch_eval::{
    class_overlays, distance_heatmap, distance_matrix, evaluate, evaluate_queries, submatrix,
    top_k_table,
};

mod describe;
mod report;

use describe::{describe_all, timing_summary};
use report::{eval_json, read_runs, write_plots, write_summary, METRICS_VERSION, SCOPES};

/// Arguments of `tdsearch eval`.

#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// Dataset directory with `labels.csv` (`file,class`) and the meshes it names.
    #[arg(long)]
    dataset: PathBuf,
    /// The label file inside the dataset directory (`file,class`).
    #[arg(long, default_value = "labels.csv")]
    labels: String,
    /// Descriptor name (`hybrid`, `td-ms`, `td`, `td-paper`, `shapedna`, `d2`, `evd`) or id
    /// (`td/t=0.003`); repeat for several (they share one eigensolve per mesh). Default: the
    /// service's default descriptor.
    #[arg(long = "descriptor", short = 'd')]
    descriptors: Vec<String>,
    /// Noise ratio of the noisy copies (repeatable). Without `--mix` only the noisy copies are
    /// ranked; with it, the clean shapes and every noisy level together.
    #[arg(long = "noise")]
    noise: Vec<f64>,
    /// Rank the clean shapes and the noisy copies together (the paper's tests 1 to 3).
    #[arg(long)]
    mix: bool,
    /// Output directory.
    #[arg(long, default_value = "eval-out")]
    out: PathBuf,
    /// Descriptor cache directory (default OUT/cache).
    #[arg(long)]
    cache: Option<PathBuf>,
    /// Classes held out from parameter choices (comma-separated): metrics are also reported
    /// for their shapes as queries against the whole database, and for the other classes'
    /// shapes as queries against the whole database.
    #[arg(long, value_delimiter = ',')]
    heldout: Vec<String>,
    /// Worker threads of this run's own pool (default: all cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// Vertex budget of the spectral step (docs/HUGE_MESHES.md; 0 = full resolution). The
    /// cache is keyed by mesh and descriptor id only: give each budget its own `--cache`.
    #[arg(long, hide = true, default_value_t = DEFAULT_SPECTRAL_VERTEX_BUDGET)]
    max_spectral_vertices: usize,
}

/// One item of the ranking: a mesh file at one noise level.
pub(super) struct Item {
    name: String,
    class: String,
    file: PathBuf,
    nr: f64,
}

fn read_labels(dir: &Path, file: &str) -> anyhow::Result<Vec<(PathBuf, String)>> {
    let path = dir.join(file);
    let text = std::fs::read_to_string(&path).with_context(|| {
        format!(
            "reading {} (the dataset is not there? evaluations read ../shared/data)",
            path.display()
        )
    })?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || (i == 0 && line.starts_with("file,")) {
            continue;
        }
        let Some((file, class)) = line.split_once(',') else {
            bail!("{}:{}: expected `file,class`, got {line:?}", path.display(), i + 1);
        };
        out.push((dir.join(file.trim()), class.trim().to_string()));
    }
    if out.is_empty() {
        bail!("{} lists no meshes", path.display());
    }
    Ok(out)
}

/// FNV-1a (64 bit) of the mesh's coordinates and faces: the cache key of its descriptors.
fn setting_name(noise: &[f64], mix: bool) -> String {
    if noise.is_empty() {
        return "clean".into();
    }
    let levels: Vec<String> = noise.iter().map(|n| format!("{n}")).collect();
    format!("{}{}", if mix { "mix-clean+" } else { "noisy-" }, levels.join("+"))
}

pub(super) fn slug(s: &str) -> String {
    s.chars()
        .map(|c| if c.is_ascii_alphanumeric() || c == '.' || c == '-' { c } else { '_' })
        .collect()
}

/// The specs of `--descriptor`, or the service default.
fn parse_specs(names: &[String]) -> anyhow::Result<Vec<DescriptorSpec>> {
    if names.is_empty() {
        return Ok(vec![DescriptorSpec::default()]);
    }
    names
        .iter()
        .map(|d| DescriptorSpec::parse(d).with_context(|| format!("--descriptor {d}")))
        .collect()
}

pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    match args.jobs {
        Some(0) => bail!("--jobs must be at least 1"),
        Some(j) => {
            // Our own pool: the global one may already exist (then `build_global` fails and
            // the count would be ignored).
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(j)
                .build()
                .context("building the --jobs thread pool")?;
            pool.install(|| run_in_pool(args))
        }
        None => run_in_pool(args),
    }
}

/// `vectors.jsonl`: one line per item and descriptor of this run (`item`, `class`, `file`,
/// `noise`, `descriptor`, and `values` or the failure's `error`, and `seconds` when this run
/// computed it), for analyses of one's own.
fn write_vectors(
    path: &Path,
    items: &[Item],
    specs: &[DescriptorSpec],
    vectors: &[describe::ItemVectors],
    timing: &describe::Timing,
) -> anyhow::Result<()> {
    use std::io::Write;
    let ids: Vec<String> = specs.iter().map(DescriptorSpec::id).collect();
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut w = std::io::BufWriter::new(file);
    let mut seconds = vec![vec![None; specs.len()]; items.len()];
    for (s, t) in timing.iter().enumerate() {
        for &(i, secs) in t {
            seconds[i][s] = Some(secs);
        }
    }
    for ((item, got), secs) in items.iter().zip(vectors).zip(&seconds) {
        for ((id, v), secs) in ids.iter().zip(got).zip(secs) {
            let mut line = json!({
                "item": item.name,
                "class": item.class,
                "file": item.file.display().to_string(),
                "noise": item.nr,
                "descriptor": id,
            });
            match v {
                Ok(values) => line["values"] = json!(values),
                Err(e) => line["error"] = json!(e),
            }
            if let Some(secs) = secs {
                line["seconds"] = json!(secs);
            }
            writeln!(w, "{line}")?;
        }
    }
    w.flush()?;
    Ok(())
}

fn run_in_pool(args: Args) -> anyhow::Result<()> {
    let Args {
        dataset,
        labels,
        descriptors,
        noise,
        mix,
        out,
        cache,
        heldout,
        jobs: _,
        max_spectral_vertices,
    } = args;
    let t0 = Instant::now();
    let specs = parse_specs(&descriptors)?;
    if let Some(nr) = noise.iter().find(|n| !(n.is_finite() && **n > 0.0)) {
        bail!("--noise must be positive, got {nr}");
    }
    let labels = read_labels(&dataset, &labels)?;
    if let Some(h) = heldout.iter().find(|h| !labels.iter().any(|(_, c)| c == *h)) {
        bail!("--heldout class {h:?} is not in the labels of {}", dataset.display());
    }
    let metrics_path = out.join("metrics.json");
    let mut runs = read_runs(&metrics_path)?;
    let mut levels: Vec<f64> = Vec::new();
    if noise.is_empty() || mix {
        levels.push(0.0);
    }
    levels.extend(&noise);
    let items: Vec<Item> = levels
        .iter()
        .flat_map(|&nr| {
            labels.iter().map(move |(file, class)| {
                let stem =
                    file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
                let name = if nr > 0.0 { format!("{stem}+nr{nr}") } else { stem };
                Item { name, class: class.clone(), file: file.clone(), nr }
            })
        })
        .collect();
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let cache = cache.unwrap_or_else(|| out.join("cache"));
    std::fs::create_dir_all(&cache).with_context(|| format!("creating {}", cache.display()))?;
    eprintln!(
        "{} meshes from {} x {} noise level(s) = {} items, {} descriptor(s)",
        labels.len(),
        dataset.display(),
        levels.len(),
        items.len(),
        specs.len()
    );
    let opts = ComputeOptions { parallel_eigen: false, max_spectral_vertices };
    let (vectors, timing) = describe_all(&items, &specs, &cache, &opts)?;
    write_vectors(&out.join("vectors.jsonl"), &items, &specs, &vectors, &timing)?;

    // Order by class (then name) for the pictures.
    let mut order: Vec<usize> = (0..items.len()).collect();
    order.sort_by(|&a, &b| {
        items[a].class.cmp(&items[b].class).then(items[a].name.cmp(&items[b].name))
    });
    let classes: Vec<String> = order.iter().map(|&i| items[i].class.clone()).collect();
    let is_heldout: Vec<bool> = classes.iter().map(|c| heldout.contains(c)).collect();
    let is_train: Vec<bool> = is_heldout.iter().map(|h| !h).collect();
    let setting = setting_name(&noise, mix);
    let n = order.len();

    for (s, spec) in specs.iter().enumerate() {
        let id = spec.id();
        let missing: Vec<bool> = order.iter().map(|&i| vectors[i][s].is_err()).collect();
        let vecs: Vec<Vec<f32>> = order
            .iter()
            .map(|&i| vectors[i][s].as_ref().map_or_else(|_| vec![0.0; DIM], Clone::clone))
            .collect();
        let failures: Vec<Value> = order
            .iter()
            .filter_map(|&i| {
                let reason = vectors[i][s].as_ref().err()?;
                let it = &items[i];
                Some(json!({
                    "item": it.name,
                    "class": it.class,
                    "file": it.file.display().to_string(),
                    "noise": it.nr,
                    "reason": reason,
                }))
            })
            .collect();
        let dist = distance_matrix(&vecs);
        let ev = evaluate_queries(&dist, &classes, &missing, &vec![true; n]);
        let present: Vec<usize> = (0..n).filter(|&i| !missing[i]).collect();
        let p_dist = submatrix(&dist, n, &present);
        let p_classes: Vec<String> = present.iter().map(|&i| classes[i].clone()).collect();
        let p_names: Vec<String> = present.iter().map(|&i| items[order[i]].name.clone()).collect();
        let described = evaluate(&p_dist, &p_classes);
        let mut scopes = json!({ "all": eval_json(&ev), "described": eval_json(&described) });
        if !heldout.is_empty() {
            let h = evaluate_queries(&dist, &classes, &missing, &is_heldout);
            let t = evaluate_queries(&dist, &classes, &missing, &is_train);
            let idx: Vec<usize> = (0..n).filter(|&i| is_heldout[i]).collect();
            let sub_missing: Vec<bool> = idx.iter().map(|&i| missing[i]).collect();
            let sub_classes: Vec<&String> = idx.iter().map(|&i| &classes[i]).collect();
            let alone = evaluate_queries(
                &submatrix(&dist, n, &idx),
                &sub_classes,
                &sub_missing,
                &vec![true; idx.len()],
            );
            scopes["heldout_queries"] = eval_json(&h);
            scopes["train_queries"] = eval_json(&t);
            scopes["heldout_alone"] = eval_json(&alone);
        }
        let mut run = json!({
            "descriptor": id,
            "name": spec.name(),
            "setting": setting,
            "noise": noise,
            "mix": mix,
            "dataset": dataset.display().to_string(),
            "items": n,
            "described": present.len(),
            "failed": failures.len(),
            "failures": failures,
            "seconds_per_mesh": timing
                .get(s)
                .filter(|t| !t.is_empty())
                .map(|t| t.iter().map(|x| x.1).sum::<f64>() / t.len() as f64),
            "meshes_computed": timing.get(s).map_or(0, Vec::len),
            // Of the meshes computed by this run (cached ones are not timed), one mesh per
            // thread (`--jobs`), the eigensolver on one thread.
            "seconds": timing.get(s).map_or(Value::Null, |t| {
                timing_summary(&t.iter().map(|x| x.1).collect::<Vec<_>>())
            }),
            "classes": scopes,
        });
        if !heldout.is_empty() {
            run["heldout_classes"] = json!(heldout);
        }
        let (m, d) = (ev.mean, described.mean);
        eprintln!(
            "{setting:>24} {id:50} NN {:.3} FT {:.3} ST {:.3} E {:.3} DCG {:.3} mAP {:.3} \
             ({} of {n} failed, counted as misses; described alone: NN {:.3} FT {:.3})",
            m.nn,
            m.ft,
            m.st,
            m.e,
            m.dcg,
            m.ap,
            n - present.len(),
            d.nn,
            d.ft
        );
        if !heldout.is_empty() {
            let f = |k: &str| run["classes"][k]["mean"]["ft"].as_f64().unwrap_or(f64::NAN);
            eprintln!(
                "{:>24} FT of the held-out queries against all {n}: {:.3}, of the other \
                 queries: {:.3} (held-out shapes ranked among themselves: {:.3})",
                "",
                f("heldout_queries"),
                f("train_queries"),
                f("heldout_alone")
            );
        }
        // Pictures of this run, over the described shapes.
        let boundaries: Vec<usize> =
            (1..p_classes.len()).filter(|&i| p_classes[i] != p_classes[i - 1]).collect();
        let dir = out.join("runs").join(slug(&setting)).join(slug(&id));
        std::fs::create_dir_all(&dir)?;
        std::fs::write(
            dir.join("distances.svg"),
            distance_heatmap(&format!("{id} ({setting})"), &p_dist, present.len(), &boundaries)?,
        )?;
        let mut by_class: BTreeMap<String, Vec<Vec<f32>>> = BTreeMap::new();
        for &i in &present {
            by_class.entry(classes[i].clone()).or_default().push(vecs[i].clone());
        }
        let by_class: Vec<(String, Vec<Vec<f32>>)> = by_class.into_iter().collect();
        std::fs::write(
            dir.join("classes.svg"),
            class_overlays(&format!("{id} per class ({setting})"), &by_class)?,
        )?;
        std::fs::write(
            dir.join("top5.md"),
            format!(
                "# Top 5 of every query: {id} ({setting})\n\nBold: same class. Shapes without \
                 a descriptor ({}) are left out.\n\n{}",
                n - present.len(),
                top_k_table(&p_names, &p_classes, &p_dist, 5)
            ),
        )?;
        runs.retain(|r| !(r["descriptor"] == json!(id) && r["setting"] == json!(setting)));
        runs.push(run);
    }
    let scopes: serde_json::Map<String, Value> =
        SCOPES.iter().map(|(k, v)| ((*k).to_string(), json!(v))).collect();
    let all = json!({ "version": METRICS_VERSION, "scopes": scopes, "runs": runs });
    let tmp = metrics_path.with_extension("json.tmp");
    std::fs::write(&tmp, serde_json::to_vec_pretty(&all)?)
        .with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, &metrics_path)
        .with_context(|| format!("writing {}", metrics_path.display()))?;
    write_summary(&out, &runs)?;
    write_plots(&out, &runs)?;
    eprintln!("wrote {} ({:.1} s)", metrics_path.display(), t0.elapsed().as_secs_f64());
    Ok(())
}
