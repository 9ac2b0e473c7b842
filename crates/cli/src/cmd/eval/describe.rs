//! Describing every item of an evaluation: a per-descriptor cache keyed by mesh hash and
//! descriptor id, one eigensolve shared by descriptors that agree on it, panics and errors
//! caught per item.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde_json::{json, Value};
use tdsearch_descriptor::{compute_geometry, ComputeOptions, Descriptor, DescriptorSpec};
use tdsearch_eval::{add_noise, noise_seed};
use tdsearch_mesh::Geometry;

use crate::cmd::eigen::load_geometry;
use crate::cmd::noise::seed_name;

use super::Item;

pub(super) fn mesh_hash(m: &Geometry) -> u64 {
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

pub(super) fn str_hash(s: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in s.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

pub(super) fn cache_path(cache: &Path, mesh: u64, id: &str) -> PathBuf {
    cache.join(format!("{mesh:016x}-{:016x}.json", str_hash(id)))
}

pub(super) fn cache_get(path: &Path, id: &str) -> Option<Vec<f32>> {
    let v: Value = serde_json::from_slice(&std::fs::read(path).ok()?).ok()?;
    if v.get("id")?.as_str()? != id {
        return None;
    }
    v.get("values")?.as_array()?.iter().map(|x| x.as_f64().map(|f| f as f32)).collect()
}

pub(super) fn cache_put(path: &Path, id: &str, values: &[f32]) -> anyhow::Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, serde_json::to_vec(&json!({ "id": id, "values": values }))?)?;
    std::fs::rename(&tmp, path)?;
    Ok(())
}

/// Per spec, `(item index, seconds)` of each item it was computed for (not cached; summed
/// over its stages, a shared eigensolve counting for every spec that used it).
pub(super) type Timing = Vec<Vec<(usize, f64)>>;

/// `seconds` summarised: count, mean, median, 95th and 99th percentile (nearest rank), max.
pub(super) fn timing_summary(seconds: &[f64]) -> Value {
    if seconds.is_empty() {
        return Value::Null;
    }
    let mut v = seconds.to_vec();
    v.sort_by(f64::total_cmp);
    let rank = |q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
    json!({
        "meshes": v.len(),
        "mean": v.iter().sum::<f64>() / v.len() as f64,
        "p50": rank(0.5),
        "p95": rank(0.95),
        "p99": rank(0.99),
        "max": v[v.len() - 1],
    })
}

/// Every spec's vector for one item, or why it could not be computed.
pub(super) type ItemVectors = Vec<Result<Vec<f32>, String>>;

/// The text of a panic payload.
pub(super) fn panic_text(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| (*s).to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

/// `compute_geometry`, with a panic turned into an error (a bug, but one bad mesh must not stop
/// an evaluation of hundreds).
pub(super) fn compute_caught(
    mesh: &Geometry,
    specs: &[DescriptorSpec],
    opts: &ComputeOptions,
) -> Result<Vec<Descriptor>, String> {
    let run = || compute_geometry(mesh, specs, opts);
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(run)) {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(e.to_string()),
        Err(p) => Err(format!("panicked: {}", panic_text(p.as_ref()))),
    }
}

/// Every spec of `specs` for `mesh`: all together (shared eigensolves), and when that fails,
/// each eigensolve group and every other spec on its own, so a failed spectrum does not take
/// D2 or EVD with it and each failure carries its own reason. The groups are those
/// `compute_many` forms, so a spec's vector is the same either way.
pub(super) fn compute_each(
    mesh: &Geometry,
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
    // The groups `compute_many` forms (`DescriptorSpec::spectrum_key`).
    let keys: Vec<_> = specs.iter().map(DescriptorSpec::spectrum_key).collect();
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

/// The mesh or point cloud of one item: read, then perturbed for a noisy copy (noise moves
/// vertices along their normals, so a point cloud has no noisy copy).
pub(super) fn item_mesh(item: &Item) -> anyhow::Result<Geometry> {
    let clean = load_geometry(&item.file)?;
    if item.nr <= 0.0 {
        return Ok(clean);
    }
    match clean {
        Geometry::Mesh(m) => {
            let seed = noise_seed(&seed_name(&item.file), item.nr);
            Ok(Geometry::Mesh(add_noise(&m, item.nr, seed)?))
        }
        Geometry::Points(_) => {
            anyhow::bail!("a point cloud has no normals to add noise along (--noise needs meshes)")
        }
    }
}

/// Every spec's vector for every item (or why it failed), computing only what the cache lacks.
/// Failures are not cached: they are computed again by the next run.
pub(super) fn describe_all(
    items: &[Item],
    specs: &[DescriptorSpec],
    cache: &Path,
    opts: &ComputeOptions,
) -> anyhow::Result<(Vec<ItemVectors>, Timing)> {
    let timing = std::sync::Mutex::new(vec![Vec::<(usize, f64)>::new(); specs.len()]);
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
    let out: anyhow::Result<Vec<ItemVectors>> = items
        .par_iter()
        .enumerate()
        .map(|(index, item)| {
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
                let got = compute_each(&mesh, &todo, opts);
                for (&i, d) in missing.iter().zip(got) {
                    match d {
                        Ok(d) => {
                            if let Ok(mut t) = timing.lock() {
                                t[i].push((index, d.timings.iter().map(|x| x.1).sum::<f64>()));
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
