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
//!   database (and the held-out shapes ranked among themselves alone, for comparison);
//! - `summary.md`: those runs as one table, then the failures;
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

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{anyhow, bail, Context};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde_json::{json, Value};
use tdsearch_descriptor::{
    compute_many, ComputeOptions, Descriptor, DescriptorParams, DescriptorSpec, DIM,
};
use tdsearch_eval::{
    add_noise, class_overlays, distance_heatmap, distance_matrix, evaluate, evaluate_queries,
    line_chart, noise_seed, pr_chart, submatrix, top_k_table, Evaluation, Metrics, Series,
};
use tdsearch_mesh::TriMesh;

use super::eigen::load_mesh;
use super::noise::seed_name;

/// Arguments of `tdsearch eval`.
#[derive(Debug, clap::Args)]
pub(crate) struct Args {
    /// Dataset directory with `labels.csv` (`file,class`) and the meshes it names.
    #[arg(long)]
    dataset: PathBuf,
    /// The label file inside the dataset directory (`file,class`).
    #[arg(long, default_value = "labels.csv")]
    labels: String,
    /// Descriptor name (`td`, `td-paper`, `td-ms`, `shapedna`, `d2`, `evd`) or id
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
}

/// One item of the ranking: a mesh file at one noise level.
struct Item {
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
fn mesh_hash(m: &TriMesh) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for &b in bytes {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    };
    for p in m.positions() {
        for c in p {
            eat(&c.to_bits().to_le_bytes());
        }
    }
    for f in m.faces() {
        for i in f {
            eat(&i.to_le_bytes());
        }
    }
    h
}

fn str_hash(s: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in s.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

fn cache_path(cache: &Path, mesh: u64, id: &str) -> PathBuf {
    cache.join(format!("{mesh:016x}-{:016x}.json", str_hash(id)))
}

fn cache_get(path: &Path, id: &str) -> Option<Vec<f32>> {
    let v: Value = serde_json::from_slice(&std::fs::read(path).ok()?).ok()?;
    if v.get("id")?.as_str()? != id {
        return None;
    }
    v.get("values")?.as_array()?.iter().map(|x| x.as_f64().map(|f| f as f32)).collect()
}

fn cache_put(path: &Path, id: &str, values: &[f32]) -> anyhow::Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, serde_json::to_vec(&json!({ "id": id, "values": values }))?)?;
    std::fs::rename(&tmp, path)?;
    Ok(())
}

/// Seconds spent per spec (summed over its stages; a shared eigensolve counts for every spec
/// that used it) and the number of meshes it was computed for (not cached).
type Timing = Vec<(f64, usize)>;

/// Every spec's vector for one item, or why it could not be computed.
type ItemVectors = Vec<Result<Vec<f32>, String>>;

/// The text of a panic payload.
fn panic_text(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| (*s).to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

/// `compute_many`, with a panic turned into an error (a bug, but one bad mesh must not stop
/// an evaluation of hundreds).
fn compute_caught(
    mesh: &TriMesh,
    specs: &[DescriptorSpec],
    opts: &ComputeOptions,
) -> Result<Vec<Descriptor>, String> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| compute_many(mesh, specs, opts)))
    {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(e.to_string()),
        Err(p) => Err(format!("panicked: {}", panic_text(p.as_ref()))),
    }
}

/// The eigensolve a spec shares with others in `compute_many`: spectral specs by their
/// denoising setting (ShapeDNA with the undenoised TD kinds); `None` for the others (each is
/// computed on its own).
fn eigen_group(spec: &DescriptorSpec) -> Option<Option<(u64, u64)>> {
    match spec.params() {
        DescriptorParams::Td(p) => Some(p.denoise.map(|d| (d.start.to_bits(), d.stop.to_bits()))),
        DescriptorParams::ShapeDna(_) => Some(None),
        _ => None,
    }
}

/// Every spec of `specs` for `mesh`: all together (shared eigensolves), and when that fails,
/// each eigensolve group and every other spec on its own, so a failed spectrum does not take
/// D2 or EVD with it and each failure carries its own reason. The groups are those
/// `compute_many` forms, so a spec's vector is the same either way.
fn compute_each(
    mesh: &TriMesh,
    specs: &[DescriptorSpec],
    opts: &ComputeOptions,
) -> Vec<Result<Descriptor, String>> {
    let err = match compute_caught(mesh, specs, opts) {
        Ok(v) => return v.into_iter().map(Ok).collect(),
        Err(e) => e,
    };
    if specs.len() == 1 {
        return vec![Err(err)];
    }
    let keys: Vec<_> = specs.iter().map(eigen_group).collect();
    let mut out: Vec<Option<Result<Descriptor, String>>> = vec![None; specs.len()];
    for i in 0..specs.len() {
        if out[i].is_some() {
            continue;
        }
        let members: Vec<usize> = match keys[i] {
            Some(key) => (i..specs.len()).filter(|&j| keys[j] == Some(key)).collect(),
            None => vec![i],
        };
        let group: Vec<DescriptorSpec> = members.iter().map(|&j| specs[j].clone()).collect();
        match compute_caught(mesh, &group, opts) {
            Ok(v) => {
                for (&j, d) in members.iter().zip(v) {
                    out[j] = Some(Ok(d));
                }
            }
            Err(e) => {
                for &j in &members {
                    out[j] = Some(Err(e.clone()));
                }
            }
        }
    }
    out.into_iter().map(|r| r.unwrap_or_else(|| Err(err.clone()))).collect()
}

/// The mesh of one item: read, then perturbed for a noisy copy.
fn item_mesh(item: &Item) -> anyhow::Result<TriMesh> {
    let clean = load_mesh(&item.file)?;
    if item.nr > 0.0 {
        Ok(add_noise(&clean, item.nr, noise_seed(&seed_name(&item.file), item.nr))?)
    } else {
        Ok(clean)
    }
}

/// Every spec's vector for every item (or why it failed), computing only what the cache lacks.
/// Failures are not cached: they are computed again by the next run.
fn describe_all(
    items: &[Item],
    specs: &[DescriptorSpec],
    cache: &Path,
) -> anyhow::Result<(Vec<ItemVectors>, Timing)> {
    let timing = std::sync::Mutex::new(vec![(0.0f64, 0usize); specs.len()]);
    let ids: Vec<String> = specs.iter().map(DescriptorSpec::id).collect();
    let pb = ProgressBar::new(items.len() as u64);
    pb.set_style(
        ProgressStyle::with_template(
            "{spinner} describing [{bar:40}] {pos}/{len} {msg} ({elapsed}, eta {eta})",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    let computed = AtomicUsize::new(0);
    let failed = AtomicUsize::new(0);
    let opts = ComputeOptions { parallel_eigen: false, ..ComputeOptions::default() };
    let out: anyhow::Result<Vec<ItemVectors>> = items
        .par_iter()
        .map(|item| {
            pb.set_message(item.name.clone());
            let mesh = match item_mesh(item) {
                Ok(m) => m,
                Err(e) => {
                    let reason = format!("{e:#}");
                    pb.println(format!("{}: {reason} (every descriptor)", item.name));
                    failed.fetch_add(specs.len(), Ordering::Relaxed);
                    pb.inc(1);
                    return Ok(vec![Err(reason); specs.len()]);
                }
            };
            let h = mesh_hash(&mesh);
            let mut values: Vec<Option<Result<Vec<f32>, String>>> =
                ids.iter().map(|id| cache_get(&cache_path(cache, h, id), id).map(Ok)).collect();
            let missing: Vec<usize> = (0..specs.len()).filter(|&i| values[i].is_none()).collect();
            if !missing.is_empty() {
                let todo: Vec<DescriptorSpec> = missing.iter().map(|&i| specs[i].clone()).collect();
                let got = compute_each(&mesh, &todo, &opts);
                for (&i, d) in missing.iter().zip(got) {
                    match d {
                        Ok(d) => {
                            if let Ok(mut t) = timing.lock() {
                                t[i].0 += d.timings.iter().map(|x| x.1).sum::<f64>();
                                t[i].1 += 1;
                            }
                            cache_put(&cache_path(cache, h, &ids[i]), &ids[i], &d.values)?;
                            values[i] = Some(Ok(d.values));
                        }
                        Err(reason) => {
                            pb.println(format!("{}: {} failed: {reason}", item.name, ids[i]));
                            failed.fetch_add(1, Ordering::Relaxed);
                            values[i] = Some(Err(reason));
                        }
                    }
                }
                computed.fetch_add(missing.len(), Ordering::Relaxed);
            }
            pb.inc(1);
            Ok(values
                .into_iter()
                .map(|v| v.unwrap_or_else(|| Err("not computed".into())))
                .collect())
        })
        .collect();
    pb.finish_and_clear();
    eprintln!(
        "described {} items x {} descriptors ({} computed, the rest cached; {} failed)",
        items.len(),
        specs.len(),
        computed.load(Ordering::Relaxed),
        failed.load(Ordering::Relaxed)
    );
    Ok((out?, timing.into_inner().unwrap_or_default()))
}

fn metrics_json(m: &Metrics) -> Value {
    json!({ "nn": m.nn, "ft": m.ft, "st": m.st, "e": m.e, "dcg": m.dcg, "map": m.ap })
}

fn eval_json(ev: &Evaluation) -> Value {
    json!({
        "queries": ev.queries,
        "mean": metrics_json(&ev.mean),
        "pr": ev.pr.iter().map(|(r, p)| json!([r, p])).collect::<Vec<_>>(),
    })
}

/// What each entry of a run's `classes` measures (written into `metrics.json` as `scopes`).
const SCOPES: [(&str, &str); 5] = [
    (
        "all",
        "every shape is a query against every other; a shape without a descriptor is a miss: \
         ranked below every described shape in every list and, as a query, it finds nothing",
    ),
    ("described", "the shapes with a descriptor alone (queries and database)"),
    (
        "heldout_queries",
        "the --heldout classes' shapes as queries against the whole database (every shape, \
         failures as misses)",
    ),
    (
        "train_queries",
        "the other classes' shapes as queries against the whole database (every shape, failures \
         as misses)",
    ),
    (
        "heldout_alone",
        "the --heldout classes' shapes ranked among themselves only (a smaller, easier \
         database; not comparable with `all`)",
    ),
];

/// Version of the `metrics.json` layout: 2 added failures, `described` and the held-out
/// scopes against the whole database (version 1 had `heldout` and `train`, each ranked
/// among its own classes only).
const METRICS_VERSION: u64 = 2;

/// The runs of an existing `metrics.json`, or none when there is no such file. Anything else
/// (unreadable, not JSON, not `{"runs": [...]}`) is an error, so that earlier runs are never
/// silently replaced.
fn read_runs(path: &Path) -> anyhow::Result<Vec<Value>> {
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    let how = "it holds the earlier runs of this output directory: repair it, move it away \
               (e.g. `mv metrics.json metrics.json.bad`) to start a new record, or choose \
               another --out";
    let v: Value = serde_json::from_slice(&bytes)
        .map_err(|e| anyhow!("{} is not valid JSON ({e}); {how}", path.display()))?;
    match v.get("runs").and_then(Value::as_array) {
        Some(runs) => Ok(runs.clone()),
        None => bail!("{} has no `runs` array; {how}", path.display()),
    }
}

fn setting_name(noise: &[f64], mix: bool) -> String {
    if noise.is_empty() {
        return "clean".into();
    }
    let levels: Vec<String> = noise.iter().map(|n| format!("{n}")).collect();
    format!("{}{}", if mix { "mix-clean+" } else { "noisy-" }, levels.join("+"))
}

fn slug(s: &str) -> String {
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

fn run_in_pool(args: Args) -> anyhow::Result<()> {
    let Args { dataset, labels, descriptors, noise, mix, out, cache, heldout, jobs: _ } = args;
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
    let (vectors, timing) = describe_all(&items, &specs, &cache)?;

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
            "seconds_per_mesh": timing.get(s).filter(|t| t.1 > 0).map(|t| t.0 / t.1 as f64),
            "meshes_computed": timing.get(s).map_or(0, |t| t.1),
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

fn write_summary(out: &Path, runs: &[Value]) -> anyhow::Result<()> {
    let mut s = String::from(
        "Metrics over all shapes: a shape without a descriptor is a miss in every ranking. \
         `FT described`: the described shapes alone. `FT held-out` / `FT train`: the held-out \
         classes' / the other classes' shapes as queries against the whole database.\n\n\
         | setting | descriptor | shapes | failed | NN | FT | ST | E | DCG | mAP | FT described | FT train | FT held-out |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let f = |v: &Value| v.as_f64().map_or("-".to_string(), |x| format!("{x:.3}"));
    let int = |v: &Value| v.as_u64().map_or("-".to_string(), |x| x.to_string());
    for r in runs {
        let m = &r["classes"]["all"]["mean"];
        s.push_str(&format!(
            "| {} | `{}` | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            r["setting"].as_str().unwrap_or("?"),
            r["descriptor"].as_str().unwrap_or("?"),
            int(&r["items"]),
            int(&r["failed"]),
            f(&m["nn"]),
            f(&m["ft"]),
            f(&m["st"]),
            f(&m["e"]),
            f(&m["dcg"]),
            f(&m["map"]),
            f(&r["classes"]["described"]["mean"]["ft"]),
            f(&r["classes"]["train_queries"]["mean"]["ft"]),
            f(&r["classes"]["heldout_queries"]["mean"]["ft"]),
        ));
    }
    let failed: Vec<&Value> =
        runs.iter().filter(|r| r["failures"].as_array().is_some_and(|a| !a.is_empty())).collect();
    if !failed.is_empty() {
        s.push_str(
            "\n## Failures\n\n| setting | descriptor | shape | reason |\n|---|---|---|---|\n",
        );
        for r in failed {
            for x in r["failures"].as_array().into_iter().flatten() {
                s.push_str(&format!(
                    "| {} | `{}` | {} | {} |\n",
                    r["setting"].as_str().unwrap_or("?"),
                    r["descriptor"].as_str().unwrap_or("?"),
                    x["item"].as_str().unwrap_or("?"),
                    x["reason"].as_str().unwrap_or("?").replace('|', "\\|").replace('\n', " "),
                ));
            }
        }
    }
    std::fs::write(out.join("summary.md"), s)?;
    Ok(())
}

/// A TD spec with a single heat time: its id with the time blanked, and the time.
fn t_family(id: &str) -> Option<(String, f64)> {
    let spec = DescriptorSpec::parse(id).ok()?;
    let DescriptorParams::Td(p) = spec.params() else { return None };
    if p.times.len() != 1 {
        return None;
    }
    let t = p.times[0];
    Some((id.replace(&format!("/t={t}/"), "/t=*/"), t))
}

fn write_plots(out: &Path, runs: &[Value]) -> anyhow::Result<()> {
    let mut by_setting: BTreeMap<String, Vec<&Value>> = BTreeMap::new();
    for r in runs {
        by_setting.entry(r["setting"].as_str().unwrap_or("?").to_string()).or_default().push(r);
    }
    for (setting, rs) in by_setting {
        let pr = |r: &Value| -> Vec<(f64, f64)> {
            r["classes"]["all"]["pr"]
                .as_array()
                .map(|a| a.iter().filter_map(|p| Some((p[0].as_f64()?, p[1].as_f64()?))).collect())
                .unwrap_or_default()
        };
        // PR: every run except the members of t sweeps (those get their own chart), plus
        // the best of each sweep.
        let mut families: HashMap<String, Vec<(f64, &Value)>> = HashMap::new();
        for r in &rs {
            if let Some((fam, t)) = t_family(r["descriptor"].as_str().unwrap_or("")) {
                families.entry(fam).or_default().push((t, r));
            }
        }
        let ft = |r: &Value| r["classes"]["all"]["mean"]["ft"].as_f64().unwrap_or(0.0);
        let mut series: Vec<Series> = Vec::new();
        for r in &rs {
            let id = r["descriptor"].as_str().unwrap_or("?");
            let in_sweep =
                t_family(id).and_then(|(f, _)| families.get(&f)).is_some_and(|v| v.len() > 2);
            if in_sweep {
                let (fam, _) = t_family(id).unwrap_or_default();
                let best = families[&fam].iter().map(|x| ft(x.1)).fold(f64::MIN, f64::max);
                if ft(r) < best {
                    continue;
                }
            }
            series.push((format!("{id} (FT {:.2})", ft(r)), pr(r)));
        }
        series.sort_by(|a, b| a.0.cmp(&b.0));
        std::fs::write(
            out.join(format!("pr-{}.svg", slug(&setting))),
            pr_chart(&format!("precision-recall, {setting}"), &series)?,
        )?;
        for (fam, mut pts) in families.into_iter().filter(|f| f.1.len() > 2) {
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            let metric = |key: &str| -> Vec<(f64, f64)> {
                pts.iter()
                    .map(|(t, r)| (*t, r["classes"]["all"]["mean"][key].as_f64().unwrap_or(0.0)))
                    .collect()
            };
            let mut series: Vec<Series> =
                ["nn", "ft", "st", "dcg"].iter().map(|k| (k.to_uppercase(), metric(k))).collect();
            if pts.iter().all(|(_, r)| r["classes"].get("heldout_queries").is_some()) {
                series.push((
                    "FT held-out queries".into(),
                    pts.iter()
                        .map(|(t, r)| {
                            let ft = &r["classes"]["heldout_queries"]["mean"]["ft"];
                            (*t, ft.as_f64().unwrap_or(0.0))
                        })
                        .collect(),
                ));
            }
            let name = fam.split('/').next().unwrap_or("td").to_string();
            std::fs::write(
                out.join(format!(
                    "t-sensitivity-{}-{}.svg",
                    slug(&setting),
                    slug(&format!("{name}-{:x}", str_hash(&fam)))
                )),
                line_chart(
                    &format!("{fam}, {setting}"),
                    "t",
                    "retrieval score",
                    &series,
                    true,
                    (0.0, 1.02),
                )?,
            )?;
        }
    }
    Ok(())
}
