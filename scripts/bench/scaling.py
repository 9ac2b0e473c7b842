#!/usr/bin/env python3
"""Descriptor throughput of the distributed mode (docs/SCALING.md), side by side with the
embedded queue, in one run on this machine (python3 standard library only).

For each configuration a fresh data directory and (for NATS) a fresh `nats-server -js`:
  - embedded, 1 and 2 worker threads (`tdsearch serve --workers N`);
  - NATS, an API node that computes nothing (`workers.enabled = false`) and 1 or 2
    `tdsearch worker --threads 1` processes.
The same meshes are uploaded first with no worker running (so every configuration starts
from a full queue), then the workers start and the clock runs until every shape is ready.
Reported: wall seconds, jobs/s, the mean compute time the shapes report (`compute_ms`), and
the queue's per-job overhead = (workers x wall / jobs) - mean compute (ms), i.e. the time
a worker spends per job on anything but computing.

Meshes: the first --count files of ../shared/data/tosca5k (5k vertices, what users upload),
else generated tori of about 2k vertices.

    NATS_SERVER_BIN=$(scripts/ci/nats.sh) python3 scripts/bench/scaling.py [--count 40]
"""

import argparse
import glob
import json
import os
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "reliability"))
import harness as H  # noqa: E402


def meshes(count):
    shared = os.path.join(H.REPO, "..", "shared", "data", "tosca5k")
    files = sorted(glob.glob(os.path.join(shared, "meshes", "*.off")))[:count]
    if len(files) == count:
        return "tosca5k", [open(f, "rb").read() for f in files]
    out = []
    for i in range(count):
        v, f = H.torus(48 + i, 40, 1.0, 0.25 + 0.005 * i)
        out.append(H.off_text(v, f))
    return "generated tori", out


def start_nats(binary, workdir):
    port = H.free_port()
    store = os.path.join(workdir, "js")
    proc = subprocess.Popen([binary, "-js", "-a", "127.0.0.1", "-p", str(port), "-sd", store],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 20
    import socket
    while time.time() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return proc, f"nats://127.0.0.1:{port}"
        except OSError:
            time.sleep(0.05)
    proc.kill()
    raise SystemExit("nats-server did not start")


def upload_all(port, bodies):
    ids = []
    for b in bodies:
        st, _, body, _ = H.request(port, "POST", "/v1/shapes", body=b,
                                   headers={"Content-Type": "application/octet-stream"})
        if st not in (200, 201, 202):
            raise SystemExit(f"upload answered {st}: {body}")
        ids.append(H.shape_id_of(body))
    return ids


def wait_all(port, ids, timeout=1800):
    deadline = time.time() + timeout
    pending = list(ids)
    compute = []
    while pending:
        if time.time() > deadline:
            raise SystemExit(f"{len(pending)} shapes not ready after {timeout}s")
        still = []
        for i in pending:
            st, _, body, _ = H.request(port, "GET", f"/v1/shapes/{i}")
            s = body.get("status") if isinstance(body, dict) else None
            if s == "ready":
                compute.append(float((body.get("descriptor") or {}).get("compute_ms") or 0.0))
            elif s == "failed":
                raise SystemExit(f"shape {i} failed: {body}")
            else:
                still.append(i)
        pending = still
        if pending:
            time.sleep(0.05)
    return compute


def run(binary, nats_bin, bodies, mode, workers):
    with tempfile.TemporaryDirectory() as tmp:
        data = os.path.join(tmp, "data")
        env = {"TDSEARCH__WORKERS__ENABLED": "false"}
        procs, nats = [], None
        if mode == "nats":
            nats, url = start_nats(nats_bin, tmp)
            env["TDSEARCH__QUEUE__URL"] = url
        server = H.Server(binary, data, env=env, log_path=os.path.join(tmp, "server.log"))
        port = server.start()
        try:
            ids = upload_all(port, bodies)
            t0 = time.time()
            if mode == "nats":
                for _ in range(workers):
                    procs.append(subprocess.Popen(
                        [binary, "worker", "--queue", url, "--threads", "1"],
                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                        env=dict(os.environ, RUST_LOG="warn")))
            else:
                # The embedded queue: restart the same data directory with N workers.
                server.stop()
                server = H.Server(binary, data, extra_args=["--workers", str(workers)],
                                  log_path=os.path.join(tmp, "server.log"))
                t0 = time.time()
                port = server.start()
            compute = wait_all(port, ids)
            wall = time.time() - t0
        finally:
            for p in procs:
                p.terminate()
                p.wait()
            server.stop()
            if nats:
                nats.kill()
                nats.wait()
    n = len(bodies)
    mean_ms = sum(compute) / len(compute)
    overhead = workers * wall * 1e3 / n - mean_ms
    return {"mode": mode, "workers": workers, "jobs": n, "wall_s": wall, "jobs_per_s": n / wall,
            "mean_compute_ms": mean_ms, "overhead_ms_per_job": overhead}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--count", type=int, default=40)
    ap.add_argument("--binary")
    ap.add_argument("--json", help="write the rows here too")
    a = ap.parse_args()
    binary = H.find_binary(a.binary)
    nats_bin = os.environ.get("NATS_SERVER_BIN") or "nats-server"
    name, bodies = meshes(a.count)
    cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), "?")
    print(f"# {len(bodies)} meshes ({name}); {os.cpu_count()} cores, {cpu}; binary {binary}")
    rows = []
    for mode, w in [("embedded", 1), ("nats", 1), ("embedded", 2), ("nats", 2)]:
        r = run(binary, nats_bin, bodies, mode, w)
        rows.append(r)
        print(json.dumps(r), file=sys.stderr)
    print("| queue | workers | jobs | wall s | jobs/s | mean compute ms | other ms per job |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['mode']} | {r['workers']} | {r['jobs']} | {r['wall_s']:.1f} | {r['jobs_per_s']:.2f} "
              f"| {r['mean_compute_ms']:.0f} | {r['overhead_ms_per_job']:.0f} |")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
