//! A full disk and a read-only data directory give clear typed errors and corrupt nothing
//! (issue 5). Each test mounts a small tmpfs, which needs root (CI runs as root): where
//! mounting is not permitted the test fails and says why (skip it by name with
//! `cargo test -- --skip disk` on such a machine).

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use tdsearch_store::{ContentHash, ShapeId, Store, Submitted};

struct Tmpfs {
    path: PathBuf,
    _dir: tempfile::TempDir,
}

impl Tmpfs {
    fn mount(size: &str) -> Tmpfs {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("mnt");
        std::fs::create_dir(&path).unwrap();
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(&path)
            .status()
            .is_ok_and(|s| s.success());
        assert!(ok, "cannot mount a tmpfs here (needs root); skip with `--skip disk`");
        Tmpfs { path, _dir: dir }
    }

    fn remount(&self, opts: &str) {
        let s = Command::new("mount")
            .args(["-o", &format!("remount,{opts}")])
            .arg(&self.path)
            .status()
            .unwrap();
        assert!(s.success(), "remount {opts}");
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.path).status();
    }
}

fn data(t: &Tmpfs) -> PathBuf {
    t.path.join("data")
}

/// Submits shapes with `meta_bytes` of metadata until something fails; returns the acknowledged
/// ids (submitted + flushed) and the error.
fn fill(
    store: &Store,
    meta_bytes: usize,
    start: u64,
) -> (Vec<ShapeId>, tdsearch_store::StoreError) {
    let mut acked = Vec::new();
    for n in start.. {
        let r = (|| {
            let mut rec = common::shape(store, n, None);
            rec.metadata.insert("pad".into(), "x".repeat(meta_bytes).into());
            let Submitted::Enqueued { shape_id, .. } = store.submit(rec)? else { panic!("dup") };
            store.flush()?;
            Ok(shape_id)
        })();
        match r {
            Ok(id) => acked.push(id),
            Err(e) => return (acked, e),
        }
        assert!(n < start + 100_000, "the disk never filled");
    }
    unreachable!()
}

/// Opens the store, retrying while sled's background threads of a dropped store still hold the
/// directory lock (they can outlive the `Store` after an I/O error), for at most 20 s.
fn reopen(dir: &Path) -> Store {
    let start = std::time::Instant::now();
    loop {
        match Store::open(dir) {
            Ok(s) => return s,
            Err(e) if e.is_locked() && start.elapsed().as_secs() < 20 => {
                std::thread::sleep(std::time::Duration::from_millis(100));
            }
            Err(e) => panic!("reopen failed: {e}"),
        }
    }
}

fn check_all_there(dir: &Path, acked: &[ShapeId]) -> Store {
    let store = reopen(dir);
    for id in acked {
        let s = store.shape(*id).unwrap().unwrap_or_else(|| panic!("acknowledged {id} lost"));
        store.mesh_blob(&s.mesh_hash).unwrap();
    }
    let bad = store.check_consistency().unwrap();
    assert!(bad.is_empty(), "{}", bad.join("\n"));
    store
}

// Ignored by default: after ENOSPC, sled 0.34.7's I/O threads sometimes deadlock in the
// process that hit it (seen here: every sled thread parked on a futex, the test hung for
// minutes), so in CI this test could hang rather than fail. Run it on purpose with
// `cargo test -p tdsearch-store --test disk -- --ignored`; scripts/reliability/fsfail.py checks
// the same over HTTP with a process per step. The server answers 507 and must be restarted
// after a full disk (docs/RELIABILITY.md).
#[test]
#[ignore = "sled may deadlock after ENOSPC; run explicitly"]
fn full_disk_is_a_clear_error_and_loses_nothing() {
    let t = Tmpfs::mount("3m");
    let dir = data(&t);
    let mut acked = Vec::new();
    {
        let store = Store::open(&dir).unwrap();
        // Large blobs: the blob write hits ENOSPC.
        let mut n = 0u64;
        let err = loop {
            let bytes = {
                let mut b = common::mesh_bytes(n);
                b.extend(std::iter::repeat_n(b'#', 200_000));
                b
            };
            let hash = ContentHash::of(&bytes);
            if let Err(e) = store.put_mesh_blob(&hash, &bytes) {
                break e;
            }
            n += 1;
            assert!(n < 1000, "the disk never filled");
        };
        eprintln!("blob write on a full disk: {err}");
        assert!(err.is_full_disk(), "{err:?}");
        // The temporary file of the failed write was removed, not left half-written.
        assert_eq!(std::fs::read_dir(dir.join("meshes/tmp")).unwrap().count(), 0);
    }
    // Free the space taken by orphan blobs, then fill the database itself with big records.
    std::fs::remove_dir_all(dir.join("meshes")).unwrap();
    {
        let store = reopen(&dir);
        let (ids, err) = fill(&store, 20_000, 10_000);
        eprintln!("{} shapes acknowledged, then: {err}", ids.len());
        assert!(err.is_full_disk(), "{err:?}");
        acked.extend(ids);
        // With space again, the same open store either works or keeps failing with a typed
        // error (sled remembers a failed flush); it never panics. Either way, nothing
        // acknowledged is lost (checked after reopening below).
        t.remount("size=64m");
        let again = (|| {
            let rec = common::shape(&store, 77_777, None);
            store.submit(rec)?;
            store.flush()
        })();
        match &again {
            Ok(()) => eprintln!("the same store works again once space is freed"),
            Err(e) => eprintln!("the same store keeps failing after the disk filled: {e}"),
        }
    }
    let store = check_all_there(&dir, &acked);
    let (more, _) = {
        let rec = common::shape(&store, 99_999, None);
        let r = store.submit(rec).unwrap();
        store.flush().unwrap();
        (r, ())
    };
    assert!(matches!(more, Submitted::Enqueued { .. }));
}

#[test]
fn read_only_data_directory_is_a_clear_error() {
    let t = Tmpfs::mount("16m");
    let dir = data(&t);
    let mut acked = Vec::new();
    {
        let store = Store::open(&dir).unwrap();
        for n in 0..5 {
            let Submitted::Enqueued { shape_id, .. } =
                store.submit(common::shape(&store, n, None)).unwrap()
            else {
                panic!()
            };
            acked.push(shape_id);
        }
        store.flush().unwrap();
    }
    t.remount("ro");
    let err = Store::open(&dir).unwrap_err();
    eprintln!("open on a read-only file system: {err}");
    assert!(err.is_read_only(), "{err:?}");
    t.remount("rw");
    check_all_there(&dir, &acked);
}
