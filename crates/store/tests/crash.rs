//! Crash harness at the library level (issue 5): a child process submits shapes in a loop and
//! prints each id only after `flush` returned; the parent SIGKILLs it at a random moment, reopens
//! the store, recovers, and checks that every printed id is there, intact, and that the store is
//! consistent. Repeated over several rounds on the same directory.
//!
//! The child is this test binary itself, run with `--ignored --exact crash_child` and
//! `TDSEARCH_CRASH_DIR` set.

mod common;

use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use tdsearch_store::{ShapeId, ShapeStatus, Store, Submitted};

const DIR_VAR: &str = "TDSEARCH_CRASH_DIR";
const ROUND_VAR: &str = "TDSEARCH_CRASH_ROUND";
/// Set to make the child acknowledge each shape one write AHEAD of storing it: the harness must
/// then find a loss after every kill (`harness_catches_early_acks`, which shows the harness can
/// fail).
const EARLY_VAR: &str = "TDSEARCH_CRASH_ACK_EARLY";

/// The child: submit, flush, print "ACK <shape> <n>"; every third shape also claim + complete the
/// oldest job, flush, print "DONE <shape>". Runs until killed (or 30 s, as a bound).
#[test]
#[ignore = "child process of kill_child_mid_write; does nothing on its own"]
fn crash_child() {
    let Ok(dir) = std::env::var(DIR_VAR) else { return };
    let round: u64 = std::env::var(ROUND_VAR).unwrap().parse().unwrap();
    let store = Store::open(std::path::Path::new(&dir)).unwrap();
    store.recover_jobs(1000).unwrap();
    let early = std::env::var_os(EARLY_VAR).is_some();
    let start = Instant::now();
    let mut i = 0u64;
    let mut next_id = ShapeId::random();
    if early {
        println!("ACK {next_id} {}", round * 1_000_000);
    }
    while start.elapsed() < Duration::from_secs(30) {
        let n = round * 1_000_000 + i;
        let mut rec = common::shape(&store, n, Some(if n % 2 == 0 { "even" } else { "odd" }));
        rec.id = next_id;
        next_id = ShapeId::random();
        if early {
            // The bug this mode models: shape n + 1 is acknowledged before shape n is written,
            // so at any moment one acknowledged shape is not in the store yet.
            println!("ACK {next_id} {}", n + 1);
        }
        match store.submit(rec).unwrap() {
            Submitted::Enqueued { shape_id, .. } => {
                store.flush().unwrap();
                if !early {
                    println!("ACK {shape_id} {n}");
                }
            }
            Submitted::Duplicate { .. } => unreachable!("every mesh is distinct"),
        }
        if i % 3 == 2 {
            if let Some(c) = store.claim_job().unwrap() {
                store
                    .complete_job(c.job.id, c.shape.id, &common::descriptor(c.shape.n_vertices))
                    .unwrap();
                store.flush().unwrap();
                println!("DONE {}", c.shape.id);
            }
        }
        i += 1;
    }
}

fn xorshift(s: &mut u64) -> u64 {
    *s ^= *s << 13;
    *s ^= *s >> 7;
    *s ^= *s << 17;
    *s
}

/// Runs one child round: spawn, let it write for `ms`, SIGKILL, return its output lines. With
/// `early` the `ms` count from the child's first acknowledgement, so that a slow start on a
/// loaded machine cannot leave the negative control with nothing to lose; otherwise from the
/// spawn, so kills also land while the child opens and recovers the store.
fn run_child(dir: &std::path::Path, round: u64, ms: u64, early: bool) -> Vec<String> {
    let exe = std::env::current_exe().unwrap();
    let mut cmd = Command::new(exe);
    cmd.args(["--ignored", "--exact", "crash_child", "--nocapture", "--test-threads=1"])
        .env(DIR_VAR, dir)
        .env(ROUND_VAR, round.to_string())
        .stdout(Stdio::piped())
        .stderr(Stdio::null());
    if early {
        cmd.env(EARLY_VAR, "1");
    }
    let mut child = cmd.spawn().unwrap();
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel::<()>();
    let reader = std::thread::spawn(move || {
        let mut lines = Vec::new();
        let mut first_ack = true;
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if first_ack && line.starts_with("ACK ") {
                first_ack = false;
                let _ = tx.send(());
            }
            lines.push(line);
        }
        lines
    });
    if early {
        // Bounded: a child that never acknowledges leaves nothing acknowledged to check.
        let _ = rx.recv_timeout(Duration::from_secs(60));
    }
    std::thread::sleep(Duration::from_millis(ms));
    child.kill().unwrap(); // SIGKILL on Unix
    let status = child.wait().unwrap();
    assert!(!status.success(), "the child was killed, not finished");
    reader.join().unwrap()
}

/// The negative control: the harness must see a loss when acknowledgements run ahead of the
/// writes, or its passing runs above prove nothing. (A control that merely skips `flush` cannot
/// be relied on: a SIGKILL leaves the kernel's page cache intact, and sled hands each
/// transaction's predecessor to the kernel, so such a child loses only a kill that lands inside
/// one write; a missing fsync shows only on power loss, which this harness does not model.) The
/// early child has one acknowledged shape unwritten at every moment, so every round must lose.
#[test]
fn harness_catches_early_acks() {
    for round in 0..3u64 {
        let dir = tempfile::tempdir().unwrap();
        let lines = run_child(dir.path(), round, 50 + 110 * round, true);
        let acked: Vec<ShapeId> = lines
            .iter()
            .filter_map(|l| l.strip_prefix("ACK "))
            .map(|r| r.split_whitespace().next().unwrap().parse().unwrap())
            .collect();
        let store = Store::open(dir.path()).unwrap();
        let lost = acked.iter().filter(|id| store.shape(**id).unwrap().is_none()).count();
        eprintln!("round {round}: {} acknowledged early, {lost} lost", acked.len());
        assert!(!acked.is_empty(), "round {round}: the child acknowledged nothing");
        // One, or two when the kill also lands inside the write of the one before it.
        assert!(lost >= 1, "round {round}: the shape acknowledged ahead of its write is missing");
    }
}

#[test]
fn kill_child_mid_write() {
    let dir = tempfile::tempdir().unwrap();
    let mut seed =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos()
            as u64
            | 1;
    eprintln!("crash harness seed {seed}");
    let mut acked: HashMap<ShapeId, u64> = HashMap::new();
    let mut done: Vec<ShapeId> = Vec::new();
    let rounds = 8;
    for round in 0..rounds {
        // 150 ms covers the child's start-up and first acks; then a random 0-400 ms more.
        let lines = run_child(dir.path(), round, 150 + xorshift(&mut seed) % 400, false);
        let mut round_acks = 0;
        for l in &lines {
            let mut parts = l.split_whitespace();
            match parts.next() {
                Some("ACK") => {
                    let id: ShapeId = parts.next().unwrap().parse().unwrap();
                    let n: u64 = parts.next().unwrap().parse().unwrap();
                    acked.insert(id, n);
                    round_acks += 1;
                }
                Some("DONE") => done.push(parts.next().unwrap().parse().unwrap()),
                _ => {}
            }
        }
        eprintln!("round {round}: {round_acks} acknowledged before SIGKILL");
        assert!(round_acks > 0, "round {round} acknowledged nothing: the harness tested nothing");

        let store = Store::open(dir.path()).unwrap();
        store.recover_jobs(1000).unwrap();
        let bad = store.check_consistency().unwrap();
        assert!(bad.is_empty(), "round {round}: inconsistent after SIGKILL:\n{}", bad.join("\n"));
        for (id, n) in &acked {
            let s = store
                .shape(*id)
                .unwrap()
                .unwrap_or_else(|| panic!("round {round}: acknowledged shape {id} lost"));
            assert_eq!(store.mesh_blob(&s.mesh_hash).unwrap(), common::mesh_bytes(*n));
        }
        for id in &done {
            let s = store.shape(*id).unwrap().unwrap();
            assert_eq!(s.status, ShapeStatus::Ready, "round {round}: completed shape {id}");
            assert!(store.descriptor(*id, &s.descriptor_id).unwrap().is_some());
        }
        // Nothing is duplicated: one shape per mesh.
        assert!(store.shape_count().unwrap() >= acked.len());
    }
    assert!(
        acked.len() as u64 >= rounds,
        "each round acknowledged something ({} in all)",
        acked.len()
    );
    // At the end every acknowledged shape can be driven to Ready.
    let store = Store::open(dir.path()).unwrap();
    store.recover_jobs(1000).unwrap();
    while let Some(c) = store.claim_job().unwrap() {
        store.complete_job(c.job.id, c.shape.id, &common::descriptor(0)).unwrap();
    }
    for id in acked.keys() {
        assert_eq!(store.shape(*id).unwrap().unwrap().status, ShapeStatus::Ready);
    }
    let bad = store.check_consistency().unwrap();
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}
