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
