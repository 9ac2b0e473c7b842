//! What `tdsearch eval` writes: `metrics.json` runs, `summary.md` and the SVG plots.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use anyhow::{anyhow, bail, Context};
use serde_json::{json, Value};
use tdsearch_descriptor::DescriptorSpec;
use tdsearch_eval::{line_chart, pr_chart, Evaluation, Metrics, Series};

use super::describe::str_hash;
use super::slug;

pub(super) fn metrics_json(m: &Metrics) -> Value {
    json!({ "nn": m.nn, "ft": m.ft, "st": m.st, "e": m.e, "dcg": m.dcg, "map": m.ap })
}

pub(super) fn eval_json(ev: &Evaluation) -> Value {
    json!({
        "queries": ev.queries,
        "mean": metrics_json(&ev.mean),
        "pr": ev.pr.iter().map(|(r, p)| json!([r, p])).collect::<Vec<_>>(),
    })
}

/// What each entry of a run's `classes` measures (written into `metrics.json` as `scopes`).
pub(super) const SCOPES: [(&str, &str); 5] = [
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
pub(super) const METRICS_VERSION: u64 = 2;

/// The runs of an existing `metrics.json`, or none when there is no such file. Anything else
/// (unreadable, not JSON, not `{"runs": [...]}`) is an error, so that earlier runs are never
/// silently replaced.
pub(super) fn read_runs(path: &Path) -> anyhow::Result<Vec<Value>> {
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

pub(super) fn write_summary(out: &Path, runs: &[Value]) -> anyhow::Result<()> {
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
pub(super) fn t_family(id: &str) -> Option<(String, f64)> {
    let spec = DescriptorSpec::parse(id).ok()?;
    let p = spec.params().td()?;
    if p.times.len() != 1 {
        return None;
    }
    let t = p.times[0];
    Some((id.replace(&format!("/t={t}/"), "/t=*/"), t))
}

pub(super) fn write_plots(out: &Path, runs: &[Value]) -> anyhow::Result<()> {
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
