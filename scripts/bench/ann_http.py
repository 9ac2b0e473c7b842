#!/usr/bin/env python3
"""Issue 15: `GET /v1/shapes/{id}/similar?k=10` over HTTP, the exact scan against the HNSW
graph, side by side on one seeded store (python3 standard library + Debian's `wrk`).

1. Seeds DIR with N synthetic ready shapes (`tdsearch seed`, reused when DIR is seeded; 100
   classes, so each `label=class-C` admits 1% of the shapes).
2. Exact runs: `tdsearch serve` with `index.approximate_min_vectors = 0`, once per value of
   `--exact-batch` (`index.exact_batch_max`: 1 = every search scans alone, 64 = the default,
   concurrent searches share a scan); wrk (random stored ids) for each connection count.
3. Approximate run: the default `[index]`, started without a saved graph (DIR/graphs is
   removed first: the old path, the graph built in the background at every start); waits
   until answers say `"search": "approximate"` (the build time is printed; the graph is then
   saved to DIR/graphs). Then a restart (SIGTERM, start again): the saved graph is loaded and
   reconciled with the store instead of built; the time to `/readyz` and to the first answer
   of the graph are printed beside the first start's. On the restarted server: recall@10 of
   1,000 random ids against `?exact=true`, unfiltered and with `label=class-7` (1%) and 6
   labels, then the wrk runs, the 1% filter's and `?exact=true`'s.
Prints markdown tables; also what `/readyz` took, the server's RSS, the CPU's SIMD flags and
the paths they select.

    python3 scripts/bench/ann_http.py [--bin target/ci/tdsearch] [--shapes 100000]
        [--data /tmp/tds-ann] [--duration 30] [--exact-batch 1,64] [--skip-graph]
        [--ef-sweep 96,192] [--threads-sweep 2,4,1024] [--vectors-sweep i8,f32]
        [--skip-filtered-recall]
"""

import argparse
import json
import os
import random
import re
import shutil
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "reliability"))
import harness as H  # noqa: E402
import load as L  # noqa: E402


def serve(binary, data, did, approximate_min, tag, batch_max=None, ef=None, threads=None,
          index_lines=""):
    cfg = os.path.join(data, f"ann-{tag}.toml")
    with open(cfg, "w") as f:
        f.write(f"[index]\napproximate_min_vectors = {approximate_min}\n")
        if batch_max is not None:
            f.write(f"exact_batch_max = {batch_max}\n")
        if ef is not None:
            # A sweep measures fixed values (the default grows ef above 100K shapes).
            f.write(f"hnsw_ef_search = {ef}\nhnsw_ef_grows = false\n")
        if threads is not None:
            f.write(f"search_threads = {threads}\n")
        f.write(index_lines)
        if did:
            f.write(f'[descriptor]\nspec = "{did}"\n')
    log = os.path.join(data, f"ann-{tag}.log")
    if os.path.exists(log):
        os.remove(log)
    # The engine's info lines (graph built, saved, loaded: their timings), nothing per request.
    srv = H.Server(binary, data, config=cfg, log_path=log,
                   env={"RUST_LOG": "warn,tdsearch_engine=info"})
    srv.t0 = time.time()
    srv.start(timeout=600)
    srv.wait_ready(timeout=600 - (time.time() - srv.t0))
    return srv, time.time() - srv.t0


def use_graphs(data, kind):
    """Makes DATA/graphs the saved graphs of `index.hnsw_vectors = kind`, stashing the others
    as DATA/graphs.KIND (a graph saved with other vectors is rebuilt, never served, so each
    kind keeps its own; DATA/graphs.kind says which one DATA/graphs holds)."""
    marker = os.path.join(data, "graphs.kind")
    cur = open(marker).read().strip() if os.path.exists(marker) else "i8"
    if cur != kind:
        g = os.path.join(data, "graphs")
        if os.path.isdir(g):
            os.rename(g, os.path.join(data, f"graphs.{cur}"))
        s = os.path.join(data, f"graphs.{kind}")
        if os.path.isdir(s):
            os.rename(s, g)
    with open(marker, "w") as f:
        f.write(kind)


def wait_graph(srv, sid, limit=3600):
    """Seconds from the server's start until an answer says `approximate`."""
    while similar(srv.port, sid)["search"] != "approximate":
        if time.time() - srv.t0 > limit:
            raise SystemExit("the graph did not answer within an hour")
        time.sleep(0.1)
    return time.time() - srv.t0


def log_fields(path, message):
    """The key=value fields of the last line of the server log holding `message`."""
    found = {}
    for line in open(path, errors="replace"):
        line = re.sub(r"\x1b\[[0-9;]*m", "", line)  # tracing's colours
        if message in line:
            found = dict(re.findall(r"(\w+)=([^\s]+)", line))
    return found


def simd():
    """What this CPU offers and which paths that selects (the exact scan: pulp's run-time
    dispatch; the graph: usearch built without numkong, so its C++ distance loops are compiled
    for the baseline x86-64, SSE2, whatever the CPU)."""
    flags = set()
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("flags"):
                flags = set(line.split(":", 1)[1].split())
                break
    except OSError:
        pass
    model = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo")
                  if l.startswith("model name")), "?")
    have = [f for f in ("avx512f", "avx2", "fma") if f in flags]
    exact = "AVX2+FMA (pulp x86-64-v3)" if {"avx2", "fma"} <= flags else "SSE (baseline)"
    return (f"CPU {model}, {os.cpu_count()} cores, flags {'+'.join(have) or 'none'}: exact scan "
            f"{exact}; graph distances usearch's baseline x86-64 build (no numkong); "
            f"transparent huge pages {thp()}")


def thp():
    """The kernel's transparent huge page mode (`always`, `madvise`, `never`). It matters
    here: the searches are random reads over tens to hundreds of MB, and with `madvise` (the
    common default) none of usearch's memory gets huge pages, so most reads also miss the
    TLB (docs/INDEX.md, "Huge pages")."""
    try:
        mode = open("/sys/kernel/mm/transparent_hugepage/enabled").read()
    except OSError:
        return "unknown"
    m = re.search(r"\[(\w+)\]", mode)
    return m.group(1) if m else mode.strip()


def similar(port, sid, extra=""):
    st, _, body, _ = H.request(port, "GET", f"/v1/shapes/{sid}/similar?k=10{extra}")
    if st != 200:
        raise SystemExit(f"/similar answered {st}: {body!r:.300}")
    return body if isinstance(body, dict) else json.loads(body)


def recall_of(port, sample, extra=""):
    """recall@10 of the default answers against `?exact=true` over the ids of `sample`."""
    hit = tot = 0
    for sid in sample:
        a = similar(port, sid, extra)
        e = similar(port, sid, extra + "&exact=true")
        truth = {h["id"] for h in e["hits"]}
        hit += sum(1 for h in a["hits"] if h["id"] in truth)
        tot += len(e["hits"])
    return hit / max(tot, 1)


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
    ap.add_argument("--keep-graph", action="store_true",
                    help="use the graph already saved in DATA/graphs: no first start that builds "
                         "it (at 1M that is 15 minutes), only the restart's measurements")
    ap.add_argument("--ef-sweep", default="",
                    help="after the runs, restart (loading the saved graph) with each of these "
                         "index.hnsw_ef_search values: unfiltered recall@10 and 64 connections")
    ap.add_argument("--threads-sweep", default="",
                    help="after the runs, restart (loading the saved graph) with each of these "
                         "index.search_threads values (1024: no bound, the old behaviour): 64 "
                         "connections, unfiltered and label=class-7")
    ap.add_argument("--vectors-sweep", default="",
                    help="after the runs, restart with each of these index.hnsw_vectors values "
                         "(i8, f32; each kind's graph kept in DATA/graphs.KIND, built at its "
                         "first start): unfiltered recall@10, 64 connections, RSS")
    ap.add_argument("--skip-filtered-recall", action="store_true",
                    help="recall of the unfiltered query only (the 6-label recall at 1M is "
                         "1,000 filtered full scans)")
    args = ap.parse_args()
    binary = H.find_binary(args.bin)
    data = args.data or f"/tmp/tds-ann-{args.shapes}"
    os.makedirs(data, exist_ok=True)
    ids_file, _, did = L.seed(binary, data, args.shapes)
    ids = [x.strip() for x in open(ids_file) if x.strip()]
    conns = [int(c) for c in args.connections.split(",")]
    rows = []
    exact_rss = None

    for b in [int(x) for x in args.exact_batch.split(",") if x]:
        srv, ready = serve(binary, data, did, 0, f"exact-{b}", b)
        try:
            print(f"exact (exact_batch_max {b}): /readyz after {ready:.1f} s, "
                  f"RSS {srv.rss_kb() / 1024:.0f} MB", file=sys.stderr)
            assert similar(srv.port, ids[0])["search"] == "exact"
            for r in runs(srv.port, ids_file, conns, args.duration):
                rows.append((f"exact scan, `exact_batch_max = {b}`", r))
            exact_rss = srv.rss_kb() / 1024
        finally:
            srv.stop(timeout=120)
    if args.skip_graph:
        print("\n| index | connections | req/s | p50 ms | p99 ms | p99.9 ms | statuses |")
        print("|---|---|---|---|---|---|---|")
        for name, r in rows:
            print(f"| {name} | {r['conns']} | {r['rps']:.0f} | {r['p50_ms']:.2f} | "
                  f"{r['p99_ms']:.2f} | {r['p999_ms']:.2f} | {json.dumps(r['statuses'])} |")
        return 0

    # The old path: no saved graph, so it is built in the background at this start.
    use_graphs(data, "i8")  # the default's graph
    graphs = os.path.join(data, "graphs")
    if args.keep_graph and not os.path.isdir(graphs):
        raise SystemExit(f"--keep-graph: no saved graph in {graphs}")
    if os.path.isdir(graphs) and not args.keep_graph:
        shutil.rmtree(graphs)
    first = None  # the first start's figures (not with --keep-graph)
    if not args.keep_graph:
        srv, ready = serve(binary, data, did, 20000, "approx")
        try:
            answering = wait_graph(srv, ids[0])
            build = answering - ready
            rss_built = srv.rss_kb() / 1024
            time.sleep(1)  # the save runs before the graph answers; its log line is written by then
            saved = log_fields(srv.log_path, "approximate index saved")
            print(f"approximate, first start: /readyz after {ready:.1f} s, graph answering "
                  f"{answering:.1f} s after the start (built in {build:.1f} s), RSS {rss_built:.0f} MB, "
                  f"saved {saved}", file=sys.stderr)
            first = (ready, answering, build, rss_built, saved)
        finally:
            srv.stop(timeout=300)

    # Restart: the saved graph is loaded and reconciled instead of built.
    srv, ready2 = serve(binary, data, did, 20000, "approx-restart")
    try:
        answering2 = wait_graph(srv, ids[0])
        rss = srv.rss_kb() / 1024
        loaded = log_fields(srv.log_path, "saved approximate index loaded")
        print(f"approximate, restart: /readyz after {ready2:.1f} s, graph answering "
              f"{answering2:.1f} s after the start, RSS {rss:.0f} MB, {loaded}", file=sys.stderr)
        if not loaded:
            raise SystemExit("the restart did not load the saved graph (see the log)")
        rng = random.Random(7)
        sample = [rng.choice(ids) for _ in range(args.recall_queries)]
        recall = {}
        filters = [("", "unfiltered"), ("&label=class-7", "label=class-7 (1%)"),
                   ("&label=class-7&label=class-8&label=class-9&label=class-10&label=class-11&label=class-12", "6 labels (6%)")]
        for extra, name in filters[:1] if args.skip_filtered_recall else filters:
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
            rows.append(("HNSW graph (loaded at the restart)", r))
        for r in runs(srv.port, ids_file, [64], args.duration, "&label=class-7"):
            rows.append(("label=class-7 (1%), exact scan of the admitted", r))
        for r in runs(srv.port, ids_file, [64], args.duration, "&exact=true"):
            rows.append(("`?exact=true` on the same server", r))
        hwm = srv.hwm_kb()
    finally:
        srv.stop(timeout=300)

    sweep = []
    for ef in [int(x) for x in args.ef_sweep.split(",") if x]:
        srv, ready_ef = serve(binary, data, did, 20000, f"ef{ef}", ef=ef)
        try:
            answering_ef = wait_graph(srv, ids[0])
            rec = recall_of(srv.port, sample)
            r = runs(srv.port, ids_file, [64], args.duration)[0]
            sweep.append((ef, ready_ef, answering_ef, rec, r))
            print(f"  ef {ef}: recall@10 {rec:.4f}", file=sys.stderr)
        finally:
            srv.stop(timeout=300)

    tsweep = []
    for t in [int(x) for x in args.threads_sweep.split(",") if x]:
        srv, _ = serve(binary, data, did, 20000, f"threads{t}", threads=t)
        try:
            wait_graph(srv, ids[0])
            r = runs(srv.port, ids_file, [64], args.duration)[0]
            f = runs(srv.port, ids_file, [64], args.duration, "&label=class-7")[0]
            tsweep.append((t, r, f))
        finally:
            srv.stop(timeout=300)

    vsweep = []
    for kind in [x for x in args.vectors_sweep.split(",") if x]:
        use_graphs(data, kind)
        srv, ready_v = serve(binary, data, did, 20000, f"vectors-{kind}",
                             index_lines=f'hnsw_vectors = "{kind}"\n')
        try:
            answering_v = wait_graph(srv, ids[0])
            rec = recall_of(srv.port, sample)
            r = runs(srv.port, ids_file, [64], args.duration)[0]
            one = runs(srv.port, ids_file, [1], args.duration)[0]
            vsweep.append((kind, ready_v, answering_v, rec, r, one, srv.rss_kb() / 1024))
            print(f"  vectors {kind}: recall@10 {rec:.4f}", file=sys.stderr)
        finally:
            srv.stop(timeout=300)
    use_graphs(data, "i8")

    print(f"\n{simd()}\n")
    print("| start | `/readyz` s | graph answering s (from the process start) | RSS MB |")
    print("|---|---|---|---|")
    if first:
        ready, answering, build, rss_built, saved = first
        print(f"| first, no saved graph (built: the old path) | {ready:.1f} | {answering:.1f} | {rss_built:.0f} |")
    print(f"| restart, saved graph loaded + reconciled | {ready2:.1f} | {answering2:.1f} | {rss:.0f} |")
    if exact_rss:
        print(f"\nRSS of the exact-only server (`approximate_min_vectors = 0`) after its runs: "
              f"{exact_rss:.0f} MB; raw vectors {args.shapes * 512 / 1e6:.0f} MB")
    if first:
        print(f"\nsave after the build: {saved.get('mb', '?')} MB in {saved.get('secs', '?')} s")
    print(f"\nload {loaded.get('load_secs', '?')} s, load + reconcile {loaded.get('secs', '?')} s "
          f"(removed {loaded.get('removed', '?')}, inserted {loaded.get('inserted', '?')}, "
          f"replaced {loaded.get('replaced', '?')})")
    built = (f"graph built in the background in {build:.1f} s after `/readyz` ({ready:.1f} s); "
             if first else "the saved graph kept (`--keep-graph`); ")
    print(f"\n{args.shapes} seeded shapes in `{data}`; {built}server RSS with both indexes "
          f"{rss:.0f} MB after the restart (VmHWM {(hwm or 0) / 1024:.0f} MB).\n")
    print("| recall@10 against `?exact=true` | value | answered by |")
    print("|---|---|---|")
    for name, (v, p) in recall.items():
        print(f"| {name}, {args.recall_queries} random ids | {v:.4f} | {', '.join(p)} |")
    print("\n| index | connections | req/s | p50 ms | p99 ms | p99.9 ms | statuses |")
    print("|---|---|---|---|---|---|---|")
    for name, r in rows:
        print(f"| {name} | {r['conns']} | {r['rps']:.0f} | {r['p50_ms']:.2f} | {r['p99_ms']:.2f} | "
              f"{r['p999_ms']:.2f} | {json.dumps(r['statuses'])} |")
    if vsweep:
        print("\n| `hnsw_vectors` | `/readyz` s | graph answering s | recall@10 | req/s (64) | p50 ms | p99 ms | req/s (1) | p50 ms (1) | RSS MB |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        for kind, rd, ans, rec, r, one, rs in vsweep:
            print(f"| {kind} | {rd:.1f} | {ans:.1f} | {rec:.4f} | {r['rps']:.0f} | {r['p50_ms']:.2f} | "
                  f"{r['p99_ms']:.2f} | {one['rps']:.0f} | {one['p50_ms']:.2f} | {rs:.0f} |")
    if sweep:
        print("\n| `hnsw_ef_search` | `/readyz` s | graph answering s | recall@10 | req/s (64) | p50 ms | p99 ms |")
        print("|---|---|---|---|---|---|---|")
        for ef, rd, ans, rec, r in sweep:
            print(f"| {ef} | {rd:.1f} | {ans:.1f} | {rec:.4f} | {r['rps']:.0f} | {r['p50_ms']:.2f} | "
                  f"{r['p99_ms']:.2f} |")


    if tsweep:
        print("\n| `search_threads` | graph req/s (64) | p50 ms | p99 ms | p99.9 ms | 1% label req/s | p50 ms | p99 ms |")
        print("|---|---|---|---|---|---|---|---|")
        for t, r, f in tsweep:
            print(f"| {t} | {r['rps']:.0f} | {r['p50_ms']:.2f} | {r['p99_ms']:.2f} | {r['p999_ms']:.2f} | "
                  f"{f['rps']:.0f} | {f['p50_ms']:.2f} | {f['p99_ms']:.2f} |")


if __name__ == "__main__":
    sys.exit(main())
