//! The `tdsearch` binary itself: help, version, and exit codes of usage errors. (Its presence
//! also makes `cargo test --workspace` build the real binary with the test build's features,
//! so the end-to-end tests find it without a second build.)

use std::process::Command;

fn tdsearch() -> Command {
    Command::new(env!("CARGO_BIN_EXE_tdsearch"))
}

#[test]
fn help_lists_every_subcommand() {
    let out = tdsearch().arg("--help").output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for cmd in ["serve", "ingest", "similar", "reindex", "eigen", "describe", "eval", "noise"] {
        assert!(text.contains(cmd), "--help lists `{cmd}`:\n{text}");
    }
}

#[test]
fn a_usage_error_exits_2() {
    let out = tdsearch().arg("no-such-subcommand").output().unwrap();
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn a_command_that_cannot_run_exits_1() {
    let out = tdsearch().args(["describe", "/no/such/mesh.off"]).output().unwrap();
    assert_eq!(out.status.code(), Some(1), "{}", String::from_utf8_lossy(&out.stderr));
}

/// `ingest` exits 0 when every file became a descriptor and 3 when some were rejected, so a
/// script notices a partial load.
#[test]
fn ingest_exits_3_when_files_are_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let meshes = dir.path().join("meshes");
    std::fs::create_dir(&meshes).unwrap();
    let sphere = tdsearch_mesh::write_off(&tdsearch_mesh::primitives::geodesic_sphere(6));
    std::fs::write(meshes.join("sphere.off"), sphere).unwrap();
    let ingest = |data: &str| {
        let out = tdsearch()
            .args(["ingest", "--data"])
            .arg(dir.path().join(data))
            .arg(&meshes)
            .env("TDSEARCH__WORKERS__COUNT", "1")
            .output()
            .unwrap();
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        (out.status.code(), text)
    };
    let (code, text) = ingest("good");
    assert_eq!(code, Some(0), "{text}");
    std::fs::write(meshes.join("broken.off"), "OFF\n3 1 0\n0 0 0\n1 0 0\n").unwrap();
    let (code, text) = ingest("mixed");
    assert_eq!(code, Some(3), "{text}");
    assert!(text.contains("1 of 2 files rejected"), "{text}");
}

#[test]
fn completions_cover_every_subcommand() {
    let out = tdsearch().args(["completions", "bash"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    for cmd in ["serve", "ingest", "eval", "openapi"] {
        assert!(text.contains(cmd), "bash completion lacks `{cmd}`");
    }
    let out = tdsearch().args(["completions", "no-such-shell"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2), "a usage error");
}
