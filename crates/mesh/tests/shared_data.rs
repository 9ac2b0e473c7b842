//! Reads the academic-use meshes of `../shared/data` (next to the repository; never copied
//! into it): TOSCA against its published statistics, the perf meshes, and every PSB training
//! mesh through `read_geometry`. These tests are `#[ignore]`d (scripts/test.sh runs them with
//! `--ignored`) and a missing directory or file is a failure, never a silent pass.

use std::path::PathBuf;
use std::time::Instant;

use tdsearch_mesh::{read_geometry, read_mesh, Format, Geometry, Limits};

/// `<workspace root>/../shared/data/<rel>`, which must exist.
fn data(rel: &str) -> PathBuf {
    let d = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data")).join(rel);
    assert!(
        d.exists(),
        "{} is missing: these tests need the shared academic data next to the repository",
        d.display()
    );
    d
}

fn read(path: &std::path::Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
#[ignore = "reads ../shared/data (academic-use meshes); scripts/test.sh runs it"]
fn shared_data_tosca5k_meshes_match_their_published_statistics() {
    let dir = data("tosca5k");
    let stats = std::fs::read_to_string(dir.join("mesh_stats.csv")).unwrap();
    let mut n = 0;
    for line in stats.lines().skip(1) {
        let c: Vec<&str> = line.split(',').collect();
        let bytes = read(&dir.join(c[0]));
        let loaded = read_mesh(&bytes, Format::from_extension(c[0]), &Limits::default())
            .unwrap_or_else(|e| panic!("{}: {e}", c[0]));
        let m = &loaded.mesh;
        let num = |k: usize| c[k].parse::<f64>().unwrap();
        assert!(loaded.report.is_clean(), "{}: {:?}", c[0], loaded.report);
        assert_eq!(m.n_vertices() as f64, num(2), "{}", c[0]);
        assert_eq!(m.n_faces() as f64, num(3), "{}", c[0]);
        assert_eq!(m.boundary_edge_count() as f64, num(4), "{}", c[0]);
        assert_eq!(m.nonmanifold_edge_count() as f64, num(5), "{}", c[0]);
        assert!((m.surface_area() - num(6)).abs() <= 1e-9 * num(6), "{}", c[0]);
        assert!((m.bounding_box_diagonal() - num(7)).abs() <= 1e-9 * num(7), "{}", c[0]);
        n += 1;
    }
    assert!(n >= 80, "only {n} meshes listed");
}

#[test]
#[ignore = "reads ../shared/data (academic-use meshes); scripts/test.sh runs it"]
fn shared_data_perf_meshes_load() {
    let mut n = 0;
    for entry in std::fs::read_dir(data("perf")).unwrap() {
        let path = entry.unwrap().path();
        let bytes = read(&path);
        let start = Instant::now();
        let loaded = read_mesh(&bytes, None, &Limits::default())
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let took = start.elapsed();
        let c = loaded.mesh.connected_components();
        eprintln!(
            "{}: {} bytes, {} vertices, {} faces, {} components, read in {:.1} ms, {:?}",
            path.file_name().unwrap().to_string_lossy(),
            bytes.len(),
            loaded.mesh.n_vertices(),
            loaded.mesh.n_faces(),
            c.count,
            took.as_secs_f64() * 1e3,
            loaded.report
        );
        assert!(loaded.mesh.n_faces() > 10_000, "{}", path.display());
        n += 1;
    }
    assert!(n >= 5, "only {n} perf meshes");
}

/// Every PSB training mesh (messy web/CAD OFF files: polygons, degenerate faces, seams)
/// parses through `read_geometry` as a mesh, with the vertex count of its header before
/// welding and clean-up (`mesh_stats.csv`).
#[test]
#[ignore = "reads ../shared/data (academic-use meshes); scripts/test.sh runs it"]
fn shared_data_psb_train_every_mesh_parses() {
    let dir = data("psb_train");
    let stats = std::fs::read_to_string(dir.join("mesh_stats.csv")).unwrap();
    let mut header = stats.lines().next().unwrap().split(',');
    let col = |name: &str| {
        header.clone().position(|h| h == name).unwrap_or_else(|| panic!("no column {name}"))
    };
    let (file_col, v_col) = (col("file"), col("vertices"));
    let _ = header.next();
    let mut failures = Vec::new();
    let mut n = 0;
    for line in stats.lines().skip(1) {
        let c: Vec<&str> = line.split(',').collect();
        let bytes = read(&dir.join(c[file_col]));
        n += 1;
        match read_geometry(&bytes, Format::from_extension(c[file_col]), &Limits::default()) {
            Ok(g) => {
                let Geometry::Mesh(m) = &g.geometry else {
                    failures.push(format!("{}: read as {}", c[file_col], g.geometry.kind_str()));
                    continue;
                };
                let declared: usize = c[v_col].parse().unwrap();
                if g.report.input_vertices + g.report.welded_vertices != declared
                    || m.n_faces() == 0
                {
                    failures.push(format!(
                        "{}: {declared} declared vertices, {:?}",
                        c[file_col], g.report
                    ));
                }
            }
            Err(e) => failures.push(format!("{}: {}: {e}", c[file_col], e.kind())),
        }
    }
    eprintln!("psb_train: {n} meshes, {} failures", failures.len());
    assert_eq!(n, 151, "mesh_stats.csv lists {n} meshes");
    assert!(failures.is_empty(), "{} of {n} failed:\n{}", failures.len(), failures.join("\n"));
}
