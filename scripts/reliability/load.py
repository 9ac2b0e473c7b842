#!/usr/bin/env python3
"""Load test of `GET /v1/shapes/{id}/similar` with N stored descriptors, and a mixed
upload-and-query run (python3 standard library + Debian's `wrk`).

1. `tdsearch seed --data DIR --count N --ids-out DIR/ids.txt` (skipped when DIR/ids.txt already
   lists N ids: reuse a seeded directory with --data).
2. Starts `tdsearch serve` on DIR (port 0), waits for /readyz (index loaded), records the RSS.
3. Query runs: `wrk -t T -c C -d D --latency -s scripts/reliability/wrk/similar.lua` for each
   connection count in --connections (random stored ids, k=10): throughput, p50/p90/p99/p99.9,
   wrk's socket errors and the status counts.
4. Mixed run: the same wrk query load plus --uploaders python threads POSTing unique small
   meshes (UV spheres, ~270 vertices) as fast as they can, against a queue bounded at
   --queue-depth, so uploads overload it: every upload answer must be 202 or 503 with a
   Retry-After header; every query must still be 200.
Peak RSS is sampled every 50 ms over the whole run. Prints markdown tables.

    python3 scripts/reliability/load.py [--shapes 100000] [--data /tmp/tds-load] [--duration 30]
"""

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import harness as H  # noqa: E402

LUA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "wrk", "similar.lua")


def seed(binary, data, n):
    """Seeds `data` (unless already seeded); returns (ids file, seconds or None, descriptor id)."""
    ids = os.path.join(data, "ids.txt")
    did_file = ids + ".descriptor-id"
    if os.path.exists(ids) and os.path.exists(did_file):
        with open(ids) as f:
            have = sum(1 for line in f if line.strip())
        if have >= n:
            print(f"# reusing {data}: {have} seeded ids", file=sys.stderr)
            return ids, None, open(did_file).read().strip()
    t0 = time.time()
    r = subprocess.run([binary, "seed", "--data", data, "--count", str(n), "--ids-out", ids],
                       capture_output=True, text=True)
    dt = time.time() - t0
    sys.stderr.write(r.stderr)
    if r.returncode:
        raise SystemExit(f"tdsearch seed failed ({r.returncode})")
    m = re.search(r"with descriptor id (\S+)", r.stderr)
    did = m.group(1) if m else ""
    with open(did_file, "w") as f:
        f.write(did + "\n")
    return ids, dt, did


def wrk(port, ids, threads, conns, duration, k=10):
    env = dict(os.environ, TDS_IDS=ids, TDS_K=str(k))
    cmd = ["wrk", "-t", str(threads), "-c", str(conns), "-d", f"{duration}s", "--latency",
           "--timeout", "10s", "-s", LUA, f"http://127.0.0.1:{port}"]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    for line in r.stdout.splitlines():
        if line.startswith("WRK_JSON "):
            out = json.loads(line[len("WRK_JSON "):])
            out["rps"] = out["requests"] / (out["duration_us"] / 1e6)
            out["cmd"] = " ".join(cmd)
            return out
    raise RuntimeError(f"wrk gave no result: {r.stdout}\n{r.stderr}")


class Uploaders:
    def __init__(self, port, n_threads, seed=None):
        self.port = port
        self.n = n_threads
        self.stop = threading.Event()
        self.lock = threading.Lock()
        self.counts = {}
        self.retry_after_missing = 0
        self.latencies = []
        # fresh meshes every run (a reused data dir already holds the previous run's uploads)
        self.seed = seed if seed is not None else int.from_bytes(os.urandom(6), "little")

    def worker(self, k):
        rng = H.seeded_rng(self.seed * 1000 + k)
        i = 0
        while not self.stop.is_set():
            i += 1
            v, f = H.uv_sphere(12, 24, rng.uniform(0.5, 2.0),
                               (rng.uniform(0.5, 1.5), rng.uniform(0.5, 1.5), rng.uniform(0.5, 1.5)))
            body = H.off_text(v, f)
            try:
                st, hd, _, dt = H.request(self.port, "POST",
                                          f"/v1/shapes?format=off&name=load{k}-{i}", body=body,
                                          timeout=30)
            except OSError as e:
                st, hd, dt = f"transport:{e.__class__.__name__}", {}, 0.0
            with self.lock:
                self.counts[st] = self.counts.get(st, 0) + 1
                self.latencies.append(dt)
                if st == 503 and "retry-after" not in hd:
                    self.retry_after_missing += 1

    def __enter__(self):
        self.threads = [threading.Thread(target=self.worker, args=(k,), daemon=True)
                        for k in range(self.n)]
        for t in self.threads:
            t.start()
        return self

    def __exit__(self, *a):
        self.stop.set()
        for t in self.threads:
            t.join()


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--bin")
    ap.add_argument("--shapes", type=int, default=100_000)
    ap.add_argument("--data", help="data dir (kept; reused when already seeded)")
    ap.add_argument("--duration", type=int, default=30)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--connections", default="1,4,16,64")
    ap.add_argument("--uploaders", type=int, default=4)
    ap.add_argument("--queue-depth", type=int, default=32)
    ap.add_argument("--workers", type=int, default=0, help="server worker threads (0 = cores)")
    ap.add_argument("--no-wait-graph", dest="wait_graph", action="store_false",
                    help="measure at once after /readyz (by default, with at least 20,000 "
                         "shapes, the runs wait until the approximate index answers)")
    args = ap.parse_args()
    if args.shapes < 20_000:  # below the default approximate_min_vectors: exact only
        args.wait_graph = False
    binary = H.find_binary(args.bin)
    data = args.data or tempfile.mkdtemp(prefix="tds-load-")
    os.makedirs(data, exist_ok=True)
    ids, seed_s, did = seed(binary, data, args.shapes)
    cfg = os.path.join(data, "load-config.toml")
    with open(cfg, "w") as f:
        f.write(f"[workers]\ncount = {args.workers}\nmax_queue_depth = {args.queue_depth}\n"
                f"retry_after_secs = 2\n")
        if did:  # serve the descriptor the seeded shapes carry, whatever today's default is
            f.write(f'[descriptor]\nspec = "{did}"\n')
    srv = H.Server(binary, data, config=cfg,
                   log_path=os.path.join(data, "load-server.log"))
    t0 = time.time()
    srv.start(timeout=600)
    srv.wait_ready(timeout=600 - (time.time() - t0))
    t_ready = time.time() - t0
    rss_idle = srv.rss_kb()
    sampler = H.RssSampler(srv)
    sampler.start()
    try:
        return run_all(args, srv, sampler, ids, data, seed_s, t_ready, rss_idle)
    finally:
        if srv.alive():
            srv.stop(timeout=120)


def run_all(args, srv, sampler, ids, data, seed_s, t_ready, rss_idle):
    with open(ids) as f:
        first = f.readline().strip()
    st, _, body, dt = H.request(srv.port, "GET", f"/v1/shapes/{first}/similar?k=10")
    if st != 200:
        raise SystemExit(f"/similar answered {st}: {body!r:.300}")
    # From `index.approximate_min_vectors` (default 20,000) shapes the service builds its graph
    # in the background after /readyz: measuring before it answers would mix the exact scan
    # (slowed by the build) with the graph. Wait until the answers say which path they take.
    graph_s = None
    if args.wait_graph:
        t_graph = time.time()
        while not (isinstance(body, dict) and body.get("search") == "approximate"):
            if time.time() - t_graph > 600:
                raise SystemExit("the approximate index was not answering after 600 s")
            time.sleep(0.5)
            st, _, body, _ = H.request(srv.port, "GET", f"/v1/shapes/{first}/similar?k=10")
        graph_s = time.time() - t_graph
        print(f"graph answering {graph_s:.1f} s after /readyz", file=sys.stderr)
    serial = []
    for line in open(ids).readlines()[:200]:
        st, _, _, dt = H.request(srv.port, "GET", f"/v1/shapes/{line.strip()}/similar?k=10")
        serial.append(dt * 1000)
    serial.sort()

    runs = []
    for c in [int(x) for x in args.connections.split(",")]:
        r = wrk(srv.port, ids, min(args.threads, c), c, args.duration)
        r["label"] = f"query only, {c} connection{'s' if c > 1 else ''}"
        runs.append(r)
        print(f"{r['label']}: {r['rps']:.0f} req/s p50 {r['p50_ms']:.2f} p99 {r['p99_ms']:.2f} "
              f"p99.9 {r['p999_ms']:.2f} {r['statuses']} {r['errors']}", file=sys.stderr)

    c_mixed = 16
    with Uploaders(srv.port, args.uploaders) as up:
        r = wrk(srv.port, ids, args.threads, c_mixed, args.duration)
    r["label"] = f"mixed: queries ({c_mixed} conn.) + {args.uploaders} upload threads"
    runs.append(r)
    sampler.stop()
    hwm = srv.hwm_kb()
    depth_metric = None
    try:
        _, _, m, _ = H.request(srv.port, "GET", "/metrics")
        text = m.decode() if isinstance(m, bytes) else str(m)
        depth_metric = [ln for ln in text.splitlines() if "queue" in ln and not ln.startswith("#")][:6]
    except OSError:
        pass
    srv.stop(timeout=120)

    print(f"\nStore: {args.shapes} seeded shapes in `{data}`"
          + (f" (seeded in {seed_s:.0f} s)" if seed_s else "") +
          f"; server ready (index loaded) {t_ready:.1f} s after start; RSS idle "
          f"{(rss_idle or 0) / 1024:.0f} MB, peak sampled {sampler.peak_kb / 1024:.0f} MB, "
          f"VmHWM {(hwm or 0) / 1024:.0f} MB.")
    print(f"Serial python client (one connection, new TCP connection per request, 200 requests): "
          f"p50 {serial[len(serial) // 2]:.2f} ms, p99 {serial[int(len(serial) * 0.99) - 1]:.2f} ms.\n")
    print("| run | req/s | p50 ms | p90 ms | p99 ms | p99.9 ms | max ms | statuses | socket errors |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in runs:
        e = r["errors"]
        errs = ", ".join(f"{k} {v}" for k, v in e.items() if v) or "none"
        print(f"| {r['label']} | {r['rps']:.0f} | {r['p50_ms']:.2f} | {r['p90_ms']:.2f} | "
              f"{r['p99_ms']:.2f} | {r['p999_ms']:.2f} | {r['max_ms']:.1f} | "
              f"{json.dumps(r['statuses'])} | {errs} |")
    print(f"\nUploads during the mixed run: {up.counts} (503 without Retry-After: "
          f"{up.retry_after_missing}); upload latency p50 "
          f"{sorted(up.latencies)[len(up.latencies) // 2] * 1000:.1f} ms.")
    if depth_metric:
        print("Queue metrics after the run: `" + "`, `".join(depth_metric) + "`")
    print(f"\nwrk command (per run): `{runs[0]['cmd']}` with TDS_IDS={ids}")
    bad_up = {k: v for k, v in up.counts.items() if k not in (200, 202, 503)}
    bad_q = any(set(r["statuses"]) - {"200"} for r in runs)
    ok = not bad_up and not bad_q and up.retry_after_missing == 0
    print(f"\n{'passed' if ok else 'FAILED'}: unexpected upload statuses {bad_up or 'none'}; "
          f"non-200 queries: {bad_q}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
