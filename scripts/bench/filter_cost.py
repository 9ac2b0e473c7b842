#!/usr/bin/env python3
"""Issue 15: what a label-filtered `/similar?k=10` costs on each path, by the share of the
shapes the filter admits, so `index.exact_filter_fraction` (the share below which the exact
scan of the admitted shapes answers instead of the graph) is chosen from numbers.

On a store seeded by `ann_http.py` (100 classes: each `label=class-C` admits 1%) with its
saved graph, two restarts:
- `exact_filter_fraction = 0`: every filter goes to the HNSW graph (usearch's filtered search,
  the predicate asked at every node it visits);
- `exact_filter_fraction = 1`: every filter is answered exactly from the admitted shapes
  (`FlatIndex::search_tagged`: the labels' row lists).
For 1, 2, 4, 8, 16 and 32 labels (1% to 32% of the shapes): wrk with one connection (the
latency of one search, no queueing) and with 64 (throughput), and on the graph the recall@10
of `--recall-queries` random ids against `?exact=true`.

    python3 scripts/bench/filter_cost.py [--bin target/ci/tdsearch] [--shapes 100000]
        [--data /tmp/tds-ann-100000] [--duration 5] [--labels 1,2,4,8,16,32]
"""

import argparse
import os
import random
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import ann_http as A  # noqa: E402


def label_query(n):
    return "".join(f"&label=class-{c}" for c in range(n))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--bin")
    ap.add_argument("--shapes", type=int, default=100_000)
    ap.add_argument("--data")
    ap.add_argument("--duration", type=int, default=5)
    ap.add_argument("--labels", default="1,2,4,8,16,32")
    ap.add_argument("--recall-queries", type=int, default=100)
    ap.add_argument("--no-64", action="store_true",
                    help="one connection only (at 1M a 2% filter on the graph takes seconds, and "
                         "64 queued ones outlast the run)")
    ap.add_argument("--ef", type=int, help="a fixed search ef (default: the server's)")
    ap.add_argument("--graph-only", action="store_true", help="skip the exact restart")
    args = ap.parse_args()
    binary = A.H.find_binary(args.bin)
    data = args.data or f"/tmp/tds-ann-{args.shapes}"
    ids_file, _, did = A.L.seed(binary, data, args.shapes)
    if not os.path.isdir(os.path.join(data, "graphs")):
        raise SystemExit(f"no saved graph in {data}/graphs: run ann_http.py on it first")
    ids = [x.strip() for x in open(ids_file) if x.strip()]
    sample = random.Random(11).sample(ids, min(args.recall_queries, len(ids)))
    counts = [int(x) for x in args.labels.split(",") if x]
    rows = {}
    paths = ((0.0, "graph"),) if args.graph_only else ((0.0, "graph"), (1.0, "exact among"))
    for fraction, path in paths:
        srv, _ = A.serve(binary, data, did, 20000, f"filter-{path.replace(' ', '-')}",
                         ef=args.ef, index_lines=f"exact_filter_fraction = {fraction}\n")
        try:
            A.wait_graph(srv, ids[0])
            for n in counts:
                extra = label_query(n)
                answered = A.similar(srv.port, ids[0], extra)["search"]
                recall = None
                if path == "graph":
                    hit = tot = 0
                    for sid in sample:
                        a = A.similar(srv.port, sid, extra)
                        e = A.similar(srv.port, sid, extra + "&exact=true")
                        truth = {h["id"] for h in e["hits"]}
                        hit += sum(1 for h in a["hits"] if h["id"] in truth)
                        tot += len(e["hits"])
                    recall = hit / max(tot, 1)
                got = A.runs(srv.port, ids_file, [1] if args.no_64 else [1, 64], args.duration, extra)
                one, many = got[0], (got[1] if len(got) > 1 else {"rps": float("nan")})
                rows[(path, n)] = (answered, recall, one, many)
        finally:
            srv.stop(timeout=300)

    print(f"\n{A.simd()}\n")
    print(f"{args.shapes} seeded shapes in `{data}` (each label 1%), `/similar?k=10&label=...`:\n")
    print("| labels (share) | graph: ms a search (1 conn) | req/s (64) | recall@10 | exact among: ms (1 conn) | req/s (64) | faster |")
    print("|---|---|---|---|---|---|---|")
    for n in counts:
        g = rows.get(("graph", n))
        e = rows.get(("exact among", n))
        if g and not e:
            gms = 1e3 / max(g[2]["rps"], 1e-9)
            print(f"| {n} ({n}%) | {gms:.2f} ({g[0]}) | {g[3]['rps']:.0f} | {g[1]:.4f} | | | |")
        if not g or not e:
            continue
        gms, ems = 1e3 / max(g[2]["rps"], 1e-9), 1e3 / max(e[2]["rps"], 1e-9)
        faster = "graph" if gms < ems else "exact among"
        print(f"| {n} ({n}%) | {gms:.2f} ({g[0]}) | {g[3]['rps']:.0f} | {g[1]:.4f} | {ems:.2f} ({e[0]}) | "
              f"{e[3]['rps']:.0f} | {faster} |")


if __name__ == "__main__":
    sys.exit(main())
