//! `tdsearch eval`: retrieval quality of descriptors on a labelled dataset.
//!
//! Reads `DIR/labels.csv` (`file,class`, paths relative to DIR), computes every requested
//! descriptor of every mesh (and of its noisy copies with `--noise`) in parallel, cached by
//! mesh hash and descriptor id, ranks every shape against all others (the query left out),
//! and writes into OUT:
//! - `metrics.json`: every run so far (a run is one descriptor in one setting; a new run
//!   replaces the run with the same descriptor id and setting), with NN, FT, ST, E, DCG,
//!   mAP, the PR curve, and the same on the `--heldout` classes and the rest;
//! - `summary.md`: those runs as one table;
//! - `pr-<setting>.svg`: the precision-recall curves of every run of a setting (Figure 7);
//! - `t-sensitivity-<setting>.svg`: NN/FT/ST/DCG against t for single-time TD runs that
//!   differ only in t;
//! - `runs/<setting>/<descriptor>/`: `distances.svg` (Figure 6), `classes.svg` (Figure 2),
//!   `top5.md` (Figure 5).

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde_json::{json, Value};
use tdsearch_descriptor::{
    compute_many, ComputeOptions, DescriptorParams, DescriptorSpec, DEFAULT_SPECTRAL_VERTEX_BUDGET,
};
use tdsearch_eval::{
    add_noise, class_overlays, distance_heatmap, distance_matrix, evaluate, line_chart, noise_seed,
    pr_chart, top_k_table, Evaluation, Metrics, Series,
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
    /// (`td/t=0.003`); repeat for several (they share one eigensolve per mesh).
    #[arg(long = "descriptor", short = 'd', required = true)]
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
    /// Classes held out from parameter choices: metrics are also reported on them alone and
    /// on the remaining classes alone (comma-separated).
    #[arg(long, value_delimiter = ',')]
    heldout: Vec<String>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// Vertex budget of the spectral step (0 = full resolution), for docs/HUGE_MESHES.md. Not
    /// part of the cache key: give each budget its own --cache.
    #[arg(long, hide = true, default_value_t = DEFAULT_SPECTRAL_VERTEX_BUDGET)]
    max_spectral_vertices: usize,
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

/// Every spec's vector for every item, computing only what the cache lacks.
fn describe_all(
    items: &[Item],
    specs: &[DescriptorSpec],
    cache: &Path,
    max_spectral_vertices: usize,
) -> anyhow::Result<(Vec<Vec<Vec<f32>>>, Timing)> {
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
    let opts = ComputeOptions { parallel_eigen: false, max_spectral_vertices };
    let out: anyhow::Result<Vec<Vec<Vec<f32>>>> = items
        .par_iter()
        .map(|item| {
            let clean = load_mesh(&item.file)?;
            let mesh = if item.nr > 0.0 {
                add_noise(&clean, item.nr, noise_seed(&seed_name(&item.file), item.nr))?
            } else {
                clean
            };
            let h = mesh_hash(&mesh);
            let mut values: Vec<Option<Vec<f32>>> =
                ids.iter().map(|id| cache_get(&cache_path(cache, h, id), id)).collect();
            let missing: Vec<usize> = (0..specs.len()).filter(|&i| values[i].is_none()).collect();
            if !missing.is_empty() {
                let todo: Vec<DescriptorSpec> = missing.iter().map(|&i| specs[i].clone()).collect();
                let got = compute_many(&mesh, &todo, &opts)
                    .with_context(|| format!("describing {}", item.name))?;
                for (&i, d) in missing.iter().zip(got) {
                    if let Ok(mut t) = timing.lock() {
                        t[i].0 += d.timings.iter().map(|x| x.1).sum::<f64>();
                        t[i].1 += 1;
                    }
                    cache_put(&cache_path(cache, h, &ids[i]), &ids[i], &d.values)?;
                    values[i] = Some(d.values);
                }
                computed.fetch_add(missing.len(), Ordering::Relaxed);
            }
            pb.set_message(item.name.clone());
            pb.inc(1);
            Ok(values.into_iter().map(|v| v.unwrap_or_default()).collect())
        })
        .collect();
    pb.finish_and_clear();
    eprintln!(
        "described {} items x {} descriptors ({} computed, the rest cached)",
        items.len(),
        specs.len(),
        computed.load(Ordering::Relaxed)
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

/// The evaluation restricted to the items whose class satisfies `keep`.
fn sub_eval(dist: &[f32], labels: &[String], keep: impl Fn(&str) -> bool) -> Option<Evaluation> {
    let n = labels.len();
    let idx: Vec<usize> = (0..n).filter(|&i| keep(&labels[i])).collect();
    if idx.is_empty() {
        return None;
    }
    let m = idx.len();
    let mut d = vec![0f32; m * m];
    for (a, &i) in idx.iter().enumerate() {
        for (b, &j) in idx.iter().enumerate() {
            d[a * m + b] = dist[i * n + j];
        }
    }
    let l: Vec<&String> = idx.iter().map(|&i| &labels[i]).collect();
    Some(evaluate(&d, &l))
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

pub(crate) fn run(args: Args) -> anyhow::Result<()> {
    let Args {
        dataset,
        labels,
        descriptors,
        noise,
        mix,
        out,
        cache,
        heldout,
        jobs,
        max_spectral_vertices,
    } = args;
    let t0 = Instant::now();
    if let Some(j) = jobs {
        rayon::ThreadPoolBuilder::new().num_threads(j).build_global().ok();
    }
    let specs: Vec<DescriptorSpec> =
        descriptors.iter().map(|d| DescriptorSpec::parse(d)).collect::<Result<_, _>>()?;
    if let Some(nr) = noise.iter().find(|n| !(n.is_finite() && **n > 0.0)) {
        bail!("--noise must be positive, got {nr}");
    }
    let labels = read_labels(&dataset, &labels)?;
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
    let (vectors, timing) = describe_all(&items, &specs, &cache, max_spectral_vertices)?;

    // Order by class (then name) for the pictures.
    let mut order: Vec<usize> = (0..items.len()).collect();
    order.sort_by(|&a, &b| {
        items[a].class.cmp(&items[b].class).then(items[a].name.cmp(&items[b].name))
    });
    let names: Vec<String> = order.iter().map(|&i| items[i].name.clone()).collect();
    let classes: Vec<String> = order.iter().map(|&i| items[i].class.clone()).collect();
    let boundaries: Vec<usize> =
        (1..classes.len()).filter(|&i| classes[i] != classes[i - 1]).collect();
    let setting = setting_name(&noise, mix);

    let metrics_path = out.join("metrics.json");
    let mut all: Value = std::fs::read(&metrics_path)
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok())
        .unwrap_or_else(|| json!({ "runs": [] }));
    let mut runs: Vec<Value> = all["runs"].as_array().cloned().unwrap_or_default();

    for (s, spec) in specs.iter().enumerate() {
        let id = spec.id();
        let vecs: Vec<Vec<f32>> = order.iter().map(|&i| vectors[i][s].clone()).collect();
        let dist = distance_matrix(&vecs);
        let ev = evaluate(&dist, &classes);
        let mut run = json!({
            "descriptor": id,
            "name": spec.name(),
            "setting": setting,
            "noise": noise,
            "mix": mix,
            "dataset": dataset.display().to_string(),
            "items": items.len(),
            "seconds_per_mesh": timing.get(s).filter(|t| t.1 > 0).map(|t| t.0 / t.1 as f64),
            "meshes_computed": timing.get(s).map_or(0, |t| t.1),
            "classes": { "all": eval_json(&ev) },
        });
        if !heldout.is_empty() {
            if let Some(e) = sub_eval(&dist, &classes, |c| heldout.iter().any(|h| h == c)) {
                run["classes"]["heldout"] = eval_json(&e);
            }
            if let Some(e) = sub_eval(&dist, &classes, |c| !heldout.iter().any(|h| h == c)) {
                run["classes"]["train"] = eval_json(&e);
            }
            run["heldout_classes"] = json!(heldout);
        }
        let m = ev.mean;
        eprintln!(
            "{setting:>24} {id:50} NN {:.3} FT {:.3} ST {:.3} E {:.3} DCG {:.3} mAP {:.3}",
            m.nn, m.ft, m.st, m.e, m.dcg, m.ap
        );
        // Pictures of this run.
        let dir = out.join("runs").join(slug(&setting)).join(slug(&id));
        std::fs::create_dir_all(&dir)?;
        std::fs::write(
            dir.join("distances.svg"),
            distance_heatmap(&format!("{id} ({setting})"), &dist, vecs.len(), &boundaries)?,
        )?;
        let mut by_class: BTreeMap<String, Vec<Vec<f32>>> = BTreeMap::new();
        for (v, c) in vecs.iter().zip(&classes) {
            by_class.entry(c.clone()).or_default().push(v.clone());
        }
        let by_class: Vec<(String, Vec<Vec<f32>>)> = by_class.into_iter().collect();
        std::fs::write(
            dir.join("classes.svg"),
            class_overlays(&format!("{id} per class ({setting})"), &by_class)?,
        )?;
        std::fs::write(
            dir.join("top5.md"),
            format!(
                "# Top 5 of every query: {id} ({setting})\n\nBold: same class.\n\n{}",
                top_k_table(&names, &classes, &dist, 5)
            ),
        )?;
        runs.retain(|r| !(r["descriptor"] == json!(id) && r["setting"] == json!(setting)));
        runs.push(run);
    }
    all["runs"] = Value::Array(runs.clone());
    std::fs::write(&metrics_path, serde_json::to_vec_pretty(&all)?)?;
    write_summary(&out, &runs)?;
    write_plots(&out, &runs)?;
    eprintln!("wrote {} ({:.1} s)", metrics_path.display(), t0.elapsed().as_secs_f64());
    Ok(())
}

fn write_summary(out: &Path, runs: &[Value]) -> anyhow::Result<()> {
    let mut s = String::from(
        "| setting | descriptor | NN | FT | ST | E | DCG | mAP | FT train | FT held-out |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let f = |v: &Value| v.as_f64().map_or("-".to_string(), |x| format!("{x:.3}"));
    for r in runs {
        let m = &r["classes"]["all"]["mean"];
        s.push_str(&format!(
            "| {} | `{}` | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            r["setting"].as_str().unwrap_or("?"),
            r["descriptor"].as_str().unwrap_or("?"),
            f(&m["nn"]),
            f(&m["ft"]),
            f(&m["st"]),
            f(&m["e"]),
            f(&m["dcg"]),
            f(&m["map"]),
            f(&r["classes"]["train"]["mean"]["ft"]),
            f(&r["classes"]["heldout"]["mean"]["ft"]),
        ));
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
            if pts.iter().all(|(_, r)| r["classes"].get("heldout").is_some()) {
                series.push((
                    "FT held-out".into(),
                    pts.iter()
                        .map(|(t, r)| {
                            (*t, r["classes"]["heldout"]["mean"]["ft"].as_f64().unwrap_or(0.0))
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
