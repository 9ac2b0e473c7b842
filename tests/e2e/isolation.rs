//! `workers.isolate` (the default of `tdsearch serve`): every descriptor is computed in a
//! child process of the binary, so a crash of the numerical code is counted against its job
//! and the death of the service never is (RELIABILITY.md F2). Real binary, real SIGKILLs.

use std::time::{Duration, Instant};

use tdsearch_e2e::*;
use tdsearch_mesh::{primitives, TriMesh};

fn real_binary() {
    assert!(
        matches!(server_exe(), ServerExe::Binary(_)),
        "these tests need the up-to-date tdsearch binary (cargo build --profile ci -p tdsearch): \
         isolation runs its `__compute-job` children"
    );
}

/// A geodesic sphere of frequency `freq` (`10 freq^2 + 2` vertices), stretched by `a`, as OFF.
fn sphere(freq: usize, a: f64) -> Vec<u8> {
    let s = primitives::geodesic_sphere(freq);
    let p = s.positions().iter().map(|p| [p[0] * a, p[1], p[2]]).collect();
    to_off(&f32_exact(&TriMesh::from_raw(p, s.faces().to_vec()).unwrap()))
}

fn status(c: &reqwest::blocking::Client, base: &str, id: &str) -> String {
    get_json(c, &format!("{base}/v1/shapes/{id}")).1["status"].as_str().unwrap_or("").to_string()
}

/// The service SIGKILLed three times while its one worker computes the same job, 0.8 s into
/// it (the reproduction of F2, which failed that job: with `TDSEARCH__WORKERS__ISOLATE=false`
/// this test fails, since the job is then computed in the service and ends within the window
/// or with the service): with isolation the job is ready at the end.
#[test]
fn sigkill_three_times_during_one_job_does_not_fail_it() {
    real_binary();
    let dir = tempfile::tempdir().unwrap();
    // Every attempt waits 2.5 s in its compute process before computing (a test hook), so the
    // job is still running 0.8 s in on any machine: a fast one finished it within the window.
    let env = [("TDSEARCH__WORKERS__COUNT", "1"), ("TDSEARCH_TEST_COMPUTE_DELAY_MS", "2500")];
    let c = client();
    let mut server = ChildServer::spawn(dir.path(), &env);
    let (s, v) =
        upload(&c, &server.base, "?name=long", "application/octet-stream", sphere(40, 1.2));
    assert_eq!(s, 202, "{v}");
    let id = v["shape_id"].as_str().unwrap().to_string();
    for kill in 1..=3 {
        let deadline = Instant::now() + Duration::from_secs(60);
        while status(&c, &server.base, &id) != "running" {
            assert!(Instant::now() < deadline, "the job never ran (kill {kill})");
            std::thread::sleep(Duration::from_millis(10));
        }
        // Past sled's 500 ms write-back, so the claim (and its attempt) is on disk: what made
        // F2 fail the job without isolation.
        std::thread::sleep(Duration::from_millis(800));
        assert_eq!(status(&c, &server.base, &id), "running", "still computing at kill {kill}");
        server.kill9();
        server = ChildServer::spawn(dir.path(), &env);
    }
    let v = wait_done(&c, &server.base, &id, Duration::from_secs(120));
    assert_eq!(v["status"], "ready", "three kills of the service must not fail the job: {v}");
}

/// A mesh whose computation crashes (the test hook aborts its child) fails after 3 crashes
/// with that reason; the service stays up and computes the others.
#[test]
fn a_mesh_that_crashes_its_computation_fails_alone() {
    real_binary();
    let dir = tempfile::tempdir().unwrap();
    let env = [("TDSEARCH__WORKERS__COUNT", "1"), ("TDSEARCH_TEST_ABORT_ON_NAME", "poison")];
    let c = client();
    let server = ChildServer::spawn(dir.path(), &env);
    let mut ids = Vec::new();
    for (name, a) in [("a", 1.0), ("poison", 1.1), ("b", 1.2), ("c", 1.3)] {
        let (s, v) = upload(
            &c,
            &server.base,
            &format!("?name={name}"),
            "application/octet-stream",
            sphere(8, a),
        );
        assert_eq!(s, 202, "{v}");
        ids.push((name, v["shape_id"].as_str().unwrap().to_string()));
    }
    for (name, id) in &ids {
        let v = wait_done(&c, &server.base, id, Duration::from_secs(60));
        if *name == "poison" {
            assert_eq!(v["status"], "failed", "{v}");
            assert!(v.to_string().contains("crashed 3 times"), "{v}");
            assert!(v.to_string().contains("SIGABRT"), "{v}");
        } else {
            assert_eq!(v["status"], "ready", "{name}: {v}");
        }
    }
    assert_eq!(get_json(&c, &server.url("/healthz")).0, 200, "the service survived");
}
