#!/usr/bin/env python3
"""Issue 15: `GET /v1/shapes/{id}/similar?k=10` over HTTP, the exact scan against the HNSW
graph, side by side on one seeded store (python3 standard library + Debian's `wrk`).

1. Seeds DIR with N synthetic ready shapes (`tdsearch seed`, reused when DIR is seeded; 100
   classes, so each `label=class-C` admits 1% of the shapes).
2. Exact runs: `tdsearch serve` with `index.approximate_min_vectors = 0`, once per value of
   `--exact-batch` (`index.exact_batch_max`: 1 = every search scans alone, 64 = the default,
   concurrent searches share a scan); wrk (random stored ids) for each connection count.
3. Approximate run: the default `[index]`; waits until answers say `"search": "approximate"`
   (the graph is built in the background; the build time is printed), then the same wrk runs,
   then recall@10 of 1,000 random ids against `?exact=true` on the same server, unfiltered and
   with `label=class-7` (1%), and the wrk run of that filter.
Prints markdown tables; also what `/readyz` took and the server's RSS.

    python3 scripts/bench/ann_http.py [--shapes 100000] [--data /tmp/tds-ann] [--duration 30]
        [--exact-batch 1,64] [--skip-graph]
"""

import argparse
import json
import os
import random
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "reliability"))
import harness as H  # noqa: E402
import load as L  # noqa: E402


def serve(binary, data, did, approximate_min, tag, batch_max=None):
    cfg = os.path.join(data, f"ann-{tag}.toml")
    with open(cfg, "w") as f:
        f.write(f"[index]\napproximate_min_vectors = {approximate_min}\n")
        if batch_max is not None:
            f.write(f"exact_batch_max = {batch_max}\n")
        if did:
            f.write(f'[descriptor]\nspec = "{did}"\n')
    srv = H.Server(binary, data, config=cfg, log_path=os.path.join(data, f"ann-{tag}.log"))
    t0 = time.time()
    srv.start(timeout=600)
    srv.wait_ready(timeout=600 - (time.time() - t0))
    return srv, time.time() - t0


def similar(port, sid, extra=""):
    st, _, body, _ = H.request(port, "GET", f"/v1/shapes/{sid}/similar?k=10{extra}")
    if st != 200:
        raise SystemExit(f"/similar answered {st}: {body!r:.300}")
    return body if isinstance(body, dict) else json.loads(body)


def runs(port, ids_file, conns, duration, extra=""):
    out = []
    os.environ["TDS_EXTRA"] = extra
    for c in conns:
        r = L.wrk(port, ids_file, min(2, c), c, duration)
        r["conns"] = c
        out.append(r)
        print(f"  {c} conn{extra}: {r['rps']:.0f} req/s p50 {r['p50_ms']:.2f} p99 {r['p99_ms']:.2f} "
              f"{r['statuses']}", file=sys.stderr)
    os.environ["TDS_EXTRA"] = ""
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--bin")
    ap.add_argument("--shapes", type=int, default=100_000)
    ap.add_argument("--data")
    ap.add_argument("--duration", type=int, default=30)
    ap.add_argument("--connections", default="1,64")
    ap.add_argument("--recall-queries", type=int, default=1000)
    ap.add_argument("--exact-batch", default="1,64",
                    help="index.exact_batch_max values of the exact runs (comma-separated)")
    ap.add_argument("--skip-graph", action="store_true", help="exact runs only")
    args = ap.parse_args()
    binary = H.find_binary(args.bin)
    data = args.data or f"/tmp/tds-ann-{args.shapes}"
    os.makedirs(data, exist_ok=True)
    ids_file, _, did = L.seed(binary, data, args.shapes)
    ids = [x.strip() for x in open(ids_file) if x.strip()]
    conns = [int(c) for c in args.connections.split(",")]
    rows = []

    for b in [int(x) for x in args.exact_batch.split(",") if x]:
        srv, ready = serve(binary, data, did, 0, f"exact-{b}", b)
        try:
            print(f"exact (exact_batch_max {b}): /readyz after {ready:.1f} s, "
                  f"RSS {srv.rss_kb() / 1024:.0f} MB", file=sys.stderr)
            assert similar(srv.port, ids[0])["search"] == "exact"
            for r in runs(srv.port, ids_file, conns, args.duration):
                rows.append((f"exact scan, `exact_batch_max = {b}`", r))
        finally:
            srv.stop(timeout=120)
    if args.skip_graph:
        print("\n| index | connections | req/s | p50 ms | p99 ms | p99.9 ms | statuses |")
        print("|---|---|---|---|---|---|---|")
        for name, r in rows:
            print(f"| {name} | {r['conns']} | {r['rps']:.0f} | {r['p50_ms']:.2f} | "
                  f"{r['p99_ms']:.2f} | {r['p999_ms']:.2f} | {json.dumps(r['statuses'])} |")
        return 0

    srv, ready = serve(binary, data, did, 20000, "approx")
    try:
        t0 = time.time()
        while similar(srv.port, ids[0])["search"] != "approximate":
            if time.time() - t0 > 3600:
                raise SystemExit("the graph was not built within an hour")
            time.sleep(0.5)
        build = time.time() - t0
        rss = srv.rss_kb() / 1024
        print(f"approximate: /readyz after {ready:.1f} s, graph answering {build:.1f} s later, "
              f"RSS {rss:.0f} MB", file=sys.stderr)
        rng = random.Random(7)
        sample = [rng.choice(ids) for _ in range(args.recall_queries)]
        recall = {}
        for extra, name in [("", "unfiltered"), ("&label=class-7", "label=class-7 (1%)"),
                            ("&label=class-7&label=class-8&label=class-9&label=class-10&label=class-11&label=class-12", "6 labels (6%)")]:
            hit = tot = 0
            paths = set()
            for sid in sample:
                a = similar(srv.port, sid, extra)
                e = similar(srv.port, sid, extra + "&exact=true")
                paths.add(a["search"])
                truth = {h["id"] for h in e["hits"]}
                hit += sum(1 for h in a["hits"] if h["id"] in truth)
                tot += len(e["hits"])
            recall[name] = (hit / max(tot, 1), sorted(paths))
            print(f"  recall@10 {name}: {hit / max(tot, 1):.4f} via {sorted(paths)}", file=sys.stderr)
        for r in runs(srv.port, ids_file, conns, args.duration):
            rows.append(("HNSW graph", r))
        for r in runs(srv.port, ids_file, [64], args.duration, "&label=class-7"):
            rows.append(("label=class-7 (1%), exact scan of the admitted", r))
        for r in runs(srv.port, ids_file, [64], args.duration, "&exact=true"):
            rows.append(("`?exact=true` on the same server", r))
        hwm = srv.hwm_kb()
    finally:
        srv.stop(timeout=120)

    print(f"\n{args.shapes} seeded shapes in `{data}`; graph built in the background in "
          f"{build:.1f} s after `/readyz` ({ready:.1f} s); server RSS with both indexes {rss:.0f} MB "
          f"(VmHWM {(hwm or 0) / 1024:.0f} MB).\n")
    print("| recall@10 against `?exact=true` | value | answered by |")
    print("|---|---|---|")
    for name, (v, p) in recall.items():
        print(f"| {name}, {args.recall_queries} random ids | {v:.4f} | {', '.join(p)} |")
    print("\n| index | connections | req/s | p50 ms | p99 ms | p99.9 ms | statuses |")
    print("|---|---|---|---|---|---|---|")
    for name, r in rows:
        print(f"| {name} | {r['conns']} | {r['rps']:.0f} | {r['p50_ms']:.2f} | {r['p99_ms']:.2f} | "
              f"{r['p999_ms']:.2f} | {json.dumps(r['statuses'])} |")


if __name__ == "__main__":
    sys.exit(main())
