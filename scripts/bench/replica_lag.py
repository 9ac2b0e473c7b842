#!/usr/bin/env python3
"""How far a read replica trails its primary under sustained write load (docs/SCALING.md),
python3 standard library only.

One `nats-server -js`, a primary (`tdsearch serve --queue URL`, its own worker threads
computing the descriptors) and a replica (`tdsearch serve --follow URL`), each with a fresh
data directory, on this machine. For --seconds:
  - uploads arrive at --rate a second (distinct generated tori, ~2k vertices; the primary
    computes every one while the next arrive), and
  - one client edits (PATCH a label) a shape that is ready, then polls the replica every 5 ms
    until it shows the new label, and again, as fast as that loop goes.
Measured, as the user sees it:
  - upload lag: from the first poll that finds a shape `ready` on the primary to the first
    that finds it `ready` on the replica (both polled every 20 ms);
  - edit lag: from the PATCH's 200 on the primary to the replica answering the new label;
  - the replica's own /readyz `replica` fields (behind, lag_ms, last_apply_lag_ms), sampled
    every 0.5 s.
Every figure includes the polling interval (up to 20 ms for uploads, 5 ms for edits).

    NATS_SERVER_BIN=$(scripts/ci/nats.sh) python3 scripts/bench/replica_lag.py [--seconds 60] [--rate 2]
"""

import argparse
import json
import os
import sys
import tempfile
import threading
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "reliability"))
import harness as H  # noqa: E402
from scaling import start_nats  # noqa: E402


def pct(xs, q):
    if not xs:
        return float("nan")
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))]


def summary(xs):
    return {"n": len(xs), "p50_ms": pct(xs, 0.5), "p95_ms": pct(xs, 0.95), "p99_ms": pct(xs, 0.99),
            "max_ms": max(xs) if xs else float("nan")}


def status_of(port, sid):
    st, _, body, _ = H.request(port, "GET", f"/v1/shapes/{sid}", timeout=10)
    return body if st == 200 and isinstance(body, dict) else None


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--rate", type=float, default=2.0, help="uploads a second")
    ap.add_argument("--workers", type=int, default=2, help="the primary's worker threads")
    ap.add_argument("--binary")
    ap.add_argument("--json", help="write the figures here too")
    a = ap.parse_args()
    binary = H.find_binary(a.binary)
    nats_bin = os.environ.get("NATS_SERVER_BIN") or "nats-server"
    cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), "?")
    print(f"# {os.cpu_count()} cores, {cpu}; binary {binary}; {a.seconds:.0f} s, "
          f"{a.rate} uploads/s, {a.workers} worker threads on the primary")
    with tempfile.TemporaryDirectory() as tmp:
        nats, url = start_nats(nats_bin, tmp)
        primary = H.Server(binary, os.path.join(tmp, "primary"),
                           extra_args=["--queue", url, "--workers", str(a.workers)],
                           log_path=os.path.join(tmp, "primary.log"))
        replica = H.Server(binary, os.path.join(tmp, "replica"),
                           extra_args=["--follow", url], log_path=os.path.join(tmp, "replica.log"))
        try:
            pport = primary.start()
            primary.wait_ready()
            rport = replica.start()
            replica.wait_ready()
            result = measure(a, pport, rport)
        finally:
            replica.stop()
            primary.stop()
            nats.kill()
            nats.wait()
    print(json.dumps(result, indent=1))
    print()
    print("| lag (ms) | n | p50 | p95 | p99 | max |")
    print("|---|---|---|---|---|---|")
    for k in ("upload_lag", "edit_lag"):
        s = result[k]
        print(f"| {k.replace('_', ' ')} | {s['n']} | {s['p50_ms']:.0f} | {s['p95_ms']:.0f} "
              f"| {s['p99_ms']:.0f} | {s['max_ms']:.0f} |")
    r = result["readyz"]
    print(f"\nreplica /readyz over the run: behind max {r['behind_max']}, lag_ms max {r['lag_ms_max']}, "
          f"last_apply_lag_ms p50 {r['last_apply_lag_p50']} max {r['last_apply_lag_max']}; "
          f"uploads {result['uploads']} ({result['upload_rate']:.2f}/s), "
          f"ready on the primary {result['ready_primary']}, on the replica {result['ready_replica']}, "
          f"edits {result['edit_lag']['n']}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(result, f, indent=1)


def measure(a, pport, rport):
    lock = threading.Lock()
    uploaded = []          # shape ids, in upload order
    ready_p, ready_r = {}, {}
    edit_lags, readyz = [], []
    errors = []
    stop = threading.Event()
    t_end = time.time() + a.seconds

    def uploader():
        i = 0
        t0 = time.time()
        while time.time() < t_end:
            v, f = H.torus(40 + i % 23, 40 + i // 23 % 17, 1.0, 0.2 + 0.001 * i)
            st, _, body, _ = H.request(pport, "POST", "/v1/shapes", body=H.off_text(v, f),
                                       headers={"Content-Type": "application/octet-stream"})
            if st not in (200, 201, 202):
                errors.append(f"upload answered {st}: {body}")
            else:
                with lock:
                    uploaded.append(H.shape_id_of(body))
            i += 1
            time.sleep(max(0.0, t0 + i / a.rate - time.time()))

    def poller(port, ready):
        while not stop.is_set():
            with lock:
                pending = [s for s in uploaded if s not in ready]
            for sid in pending:
                b = status_of(port, sid)
                if b and b.get("status") == "ready":
                    ready[sid] = time.time()
            time.sleep(0.02)

    def editor():
        n = 0
        while time.time() < t_end:
            with lock:
                done = [s for s in ready_r]
            if not done:
                time.sleep(0.05)
                continue
            sid = done[n % len(done)]
            label = f"edit-{n}"
            st, _, body, _ = H.request(pport, "PATCH", f"/v1/shapes/{sid}",
                                       body=json.dumps({"label": label}),
                                       headers={"Content-Type": "application/merge-patch+json"})
            if st != 200:
                errors.append(f"PATCH answered {st}: {body}")
                continue
            t0 = time.time()
            while True:
                b = status_of(rport, sid)
                if b and b.get("label") == label:
                    edit_lags.append((time.time() - t0) * 1e3)
                    break
                if time.time() - t0 > 60:
                    errors.append(f"edit {label} of {sid} not on the replica after 60 s")
                    break
                time.sleep(0.005)
            n += 1

    def sampler():
        while not stop.is_set():
            st, _, body, _ = H.request(rport, "GET", "/readyz", timeout=10)
            if isinstance(body, dict) and isinstance(body.get("replica"), dict):
                readyz.append(body["replica"])
            time.sleep(0.5)

    threads = [threading.Thread(target=t, daemon=True) for t in (uploader, editor, sampler)]
    threads += [threading.Thread(target=poller, args=(pport, ready_p), daemon=True),
                threading.Thread(target=poller, args=(rport, ready_r), daemon=True)]
    t_start = time.time()
    for t in threads:
        t.start()
    threads[0].join()
    threads[1].join()
    # The load is over; let the queue drain so every upload's lag is measured.
    deadline = time.time() + 600
    while time.time() < deadline:
        with lock:
            if len(ready_r) == len(uploaded) and len(ready_p) == len(uploaded):
                break
        time.sleep(0.1)
    stop.set()
    for t in threads[2:]:
        t.join()
    if errors:
        print("\n".join(errors[:20]), file=sys.stderr)
    lags = [(ready_r[s] - ready_p[s]) * 1e3 for s in uploaded if s in ready_p and s in ready_r]
    applies = [r.get("last_apply_lag_ms") or 0 for r in readyz]
    return {
        "uploads": len(uploaded),
        "upload_rate": len(uploaded) / a.seconds,
        "ready_primary": len(ready_p),
        "ready_replica": len(ready_r),
        "errors": len(errors),
        "wall_s": time.time() - t_start,
        "upload_lag": summary(lags),
        "edit_lag": summary(edit_lags),
        "readyz": {
            "samples": len(readyz),
            "behind_max": max((r.get("behind") or 0 for r in readyz), default=None),
            "lag_ms_max": max((r.get("lag_ms") or 0 for r in readyz), default=None),
            "last_apply_lag_p50": pct(applies, 0.5),
            "last_apply_lag_max": max(applies, default=None),
        },
    }


if __name__ == "__main__":
    main()
