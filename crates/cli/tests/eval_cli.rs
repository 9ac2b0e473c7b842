//! `tdsearch eval` and `tdsearch describe` as a user runs them: the real binary on a small
//! synthetic data set (spheres and tori we generate, one file that is not a mesh) in a tempdir.

use std::path::Path;
use std::process::{Command, Output};

use serde_json::Value;
use tdsearch_descriptor::DescriptorSpec;
use tdsearch_mesh::primitives::{geodesic_sphere, torus};
use tdsearch_mesh::TriMesh;

/// D2 is fast and exactly scale invariant under power-of-two scaling (the same samples, the
/// distances divided by their maximum), so scaled copies have equal vectors.
const D2: &str = "d2/pairs=4096";

fn tdsearch(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_tdsearch")).args(args).output().expect("running tdsearch")
}

/// ASCII OFF of `m` with every coordinate times `s`.
fn off(m: &TriMesh, s: f64) -> String {
    let mut t = format!("OFF\n{} {} 0\n", m.n_vertices(), m.n_faces());
    for p in m.positions() {
        t.push_str(&format!("{} {} {}\n", p[0] * s, p[1] * s, p[2] * s));
    }
    for f in m.faces() {
        t.push_str(&format!("3 {} {} {}\n", f[0], f[1], f[2]));
    }
    t
}

/// Spheres and tori at scales 1, 2, 4, and `broken.off` (class sphere) that references a
/// vertex it does not have.
fn dataset(dir: &Path) {
    let (sphere, ring) = (geodesic_sphere(2), torus(24, 12));
    let mut labels = String::from("file,class\n");
    for s in [1, 2, 4] {
        std::fs::write(dir.join(format!("s{s}.off")), off(&sphere, f64::from(s))).unwrap();
        std::fs::write(dir.join(format!("t{s}.off")), off(&ring, f64::from(s))).unwrap();
        labels.push_str(&format!("s{s}.off,sphere\nt{s}.off,torus\n"));
    }
    std::fs::write(dir.join("broken.off"), "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 99\n").unwrap();
    labels.push_str("broken.off,sphere\n");
    std::fs::write(dir.join("labels.csv"), labels).unwrap();
}

fn close(v: &Value, want: f64) {
    let got = v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"));
    assert!((got - want).abs() < 1e-9, "{got} != {want}");
}

#[test]
fn eval_lists_a_broken_mesh_and_scores_it_as_a_miss() {
    let tmp = tempfile::tempdir().unwrap();
    dataset(tmp.path());
    let out = tmp.path().join("out");
    let ds = tmp.path().to_str().unwrap();
    let o = tdsearch(&[
        "eval",
        "--dataset",
        ds,
        "-d",
        D2,
        "--heldout",
        "sphere",
        "--jobs",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "eval failed: {stderr}");
    assert!(stderr.contains("1 of 7 failed"), "{stderr}");
    let all: Value =
        serde_json::from_slice(&std::fs::read(out.join("metrics.json")).unwrap()).unwrap();
    let run = &all["runs"][0];
    assert_eq!(run["items"], 7);
    assert_eq!(run["described"], 6);
    assert_eq!(run["failed"], 1);
    let f = &run["failures"][0];
    assert_eq!(f["item"], "broken");
    assert_eq!(f["class"], "sphere");
    assert!(f["reason"].as_str().unwrap().contains("99"), "{f}");

    // Hand-computed. A described sphere has K = 3 (two described mates and `broken`): its
    // list is R R N N N R (the tori, then broken last). `broken` as a query finds nothing.
    // A torus (K = 2) is perfect.
    let m = &run["classes"]["all"]["mean"];
    close(&run["classes"]["all"]["queries"], 7.0);
    close(&m["nn"], 6.0 / 7.0);
    close(&m["ft"], (3.0 * 2.0 / 3.0 + 3.0) / 7.0);
    close(&m["st"], 6.0 / 7.0);
    let dcg_s = (2.0 + 1.0 / 6f64.log2()) / (2.0 + 1.0 / 3f64.log2());
    close(&m["dcg"], (3.0 * dcg_s + 3.0) / 7.0);
    close(&m["map"], (3.0 * 2.5 / 3.0 + 3.0) / 7.0);
    close(&m["e"], (3.0 * 6.0 / 35.0 + 3.0 * 4.0 / 34.0) / 7.0);
    // The described shapes alone are perfectly separated.
    let d = &run["classes"]["described"]["mean"];
    close(&d["nn"], 1.0);
    close(&d["ft"], 1.0);
    close(&run["classes"]["described"]["queries"], 6.0);
    // Held-out spheres as queries against all 7; the tori likewise.
    close(&run["classes"]["heldout_queries"]["mean"]["ft"], 2.0 / 4.0);
    close(&run["classes"]["heldout_queries"]["queries"], 4.0);
    close(&run["classes"]["train_queries"]["mean"]["ft"], 1.0);
    // Among the 4 spheres alone a described sphere's list is R R R: the smaller database
    // scores higher (0.75 against 0.5).
    close(&run["classes"]["heldout_alone"]["mean"]["ft"], 3.0 / 4.0);
    assert!(all["scopes"]["heldout_queries"].as_str().unwrap().contains("whole database"));

    // Six meshes were computed and timed; vectors.jsonl has one line per item, the broken
    // one with its error.
    assert_eq!(run["seconds"]["meshes"], 6, "{}", run["seconds"]);
    let (p50, p99) = (run["seconds"]["p50"].as_f64().unwrap(), run["seconds"]["p99"].as_f64());
    assert!(p50 > 0.0 && p99.unwrap() >= p50, "{}", run["seconds"]);
    let lines: Vec<Value> = std::fs::read_to_string(out.join("vectors.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 7);
    let broken = lines.iter().find(|l| l["item"] == "broken").unwrap();
    assert!(broken["error"].as_str().unwrap().contains("99") && broken["values"].is_null());
    let s1 = lines.iter().find(|l| l["item"] == "s1").unwrap();
    assert_eq!(
        (s1["class"].as_str(), s1["values"].as_array().map(Vec::len)),
        (Some("sphere"), Some(128))
    );
    // Scaled copies have equal D2 vectors (see D2).
    let s4 = lines.iter().find(|l| l["item"] == "s4").unwrap();
    assert_eq!(s1["values"], s4["values"]);
    assert!(s1["seconds"].as_f64().is_some_and(|x| x > 0.0), "{s1}");

    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(
        summary.contains("| clean | `d2/v1/pairs=4096/seed=0/b=128` | 7 | 1 | 0.857 | 0.714 |"),
        "{summary}"
    );
    assert!(summary.contains("## Failures"), "{summary}");
    assert!(summary.lines().any(|l| l.contains("| broken |") && l.contains("99")), "{summary}");
}

#[test]
fn eval_refuses_a_corrupt_metrics_json_before_computing() {
    let tmp = tempfile::tempdir().unwrap();
    dataset(tmp.path());
    let out = tmp.path().join("out");
    std::fs::create_dir_all(&out).unwrap();
    let metrics = out.join("metrics.json");
    std::fs::write(&metrics, "{\"runs\": [ truncated").unwrap();
    let o = tdsearch(&[
        "eval",
        "--dataset",
        tmp.path().to_str().unwrap(),
        "-d",
        D2,
        "--out",
        out.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(stderr.contains("metrics.json is not valid JSON"), "{stderr}");
    assert!(stderr.contains("move it away"), "{stderr}");
    assert_eq!(std::fs::read_to_string(&metrics).unwrap(), "{\"runs\": [ truncated");
    assert!(!out.join("cache").exists(), "nothing may be computed");
}

#[test]
fn eval_keeps_earlier_runs_and_rejects_unknown_heldout_classes() {
    let tmp = tempfile::tempdir().unwrap();
    dataset(tmp.path());
    let (ds, out) = (tmp.path().to_str().unwrap(), tmp.path().join("out"));
    let out_s = out.to_str().unwrap();
    assert!(tdsearch(&["eval", "--dataset", ds, "-d", D2, "--out", out_s]).status.success());
    let o = tdsearch(&["eval", "--dataset", ds, "-d", "d2/pairs=2048", "--out", out_s]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let all: Value =
        serde_json::from_slice(&std::fs::read(out.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(all["runs"].as_array().unwrap().len(), 2);
    let o = tdsearch(&["eval", "--dataset", ds, "-d", D2, "--heldout", "cube", "--out", out_s]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("\"cube\""));
}

#[test]
fn describe_computes_the_service_default_unless_told() {
    let tmp = tempfile::tempdir().unwrap();
    let mesh = tmp.path().join("t.off");
    std::fs::write(&mesh, off(&torus(24, 12), 1.0)).unwrap();
    let m = mesh.to_str().unwrap();
    let o = tdsearch(&["describe", m, "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["descriptor_id"], DescriptorSpec::default().id());
    assert_eq!(v["service_default"], true);
    assert_eq!(v["descriptor"].as_array().unwrap().len(), 128);

    let o = tdsearch(&["describe", m, "--json", "-d", "td", "--t", "0.05", "--k", "40"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["descriptor_id"], "td/v1/unit/t=0.05/k=40/b=128");
    assert_eq!(v["service_default"], false);

    let o = tdsearch(&["describe", m, "-d", "d2", "--k", "40"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("TD kinds"));
}

#[test]
fn describe_takes_a_point_cloud_and_says_which_laplacian_ran() {
    let tmp = tempfile::tempdir().unwrap();
    let sphere = geodesic_sphere(8); // 642 vertices
    let (mesh, cloud) = (tmp.path().join("s.off"), tmp.path().join("s-points.off"));
    std::fs::write(&mesh, off(&sphere, 1.0)).unwrap();
    let mut pts = format!("OFF\n{} 0 0\n", sphere.n_vertices());
    for p in sphere.positions() {
        pts.push_str(&format!("{} {} {}\n", p[0], p[1], p[2]));
    }
    std::fs::write(&cloud, pts).unwrap();
    let run = |path: &Path| -> Value {
        let o = tdsearch(&["describe", path.to_str().unwrap(), "--json"]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice(&o.stdout).unwrap()
    };
    let (m, c) = (run(&mesh), run(&cloud));
    assert_eq!((m["kind"].as_str(), m["laplacian"].as_str()), (Some("mesh"), Some("robust")));
    assert_eq!(m["spectral_vertices"], 642);
    assert_eq!((c["kind"].as_str(), c["laplacian"].as_str()), (Some("points"), Some("points")));
    assert_eq!((c["n_vertices"].as_u64(), c["n_faces"].as_u64()), (Some(642), Some(0)));
    assert_eq!(c["descriptor"].as_array().unwrap().len(), 128);
    // A field needs faces to be drawn on.
    let o = tdsearch(&["describe", cloud.to_str().unwrap(), "--field", "/dev/null"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("point cloud"));
}
