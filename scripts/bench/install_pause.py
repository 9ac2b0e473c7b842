#!/usr/bin/env python3
"""The searches' pause when a graph goes in while uploads arrive, side by side for binaries.

For each `--bin`: copies the seeded store `--data` (`tdsearch seed`, e.g. the 100K store of
`ann_http.py`) without its saved graphs, starts `tdsearch serve` on the copy (so the graph is
built at start-up), uploads meshes from `--uploaders` threads (their descriptors are indexed,
and logged while the graph is built), and asks `/similar` of random stored ids on one
connection throughout. When the server logs "approximate index answering" it prints, per
binary: the changes caught up outside the lock and replayed under it (`caught_up`, `replayed`,
`install_ms`: new fields; an older binary logs only `replayed`), uploads accepted, and the
slowest `/similar` within 2 s of the graph going in against the p99 of the exact phase before.

    python3 scripts/bench/install_pause.py --data /tmp/tds-ann-100000 \
        --bin target/ci/tdsearch --bin OLD_BINARY [--uploaders 4]
"""
import argparse
import os
import random
import re
import shutil
import sys
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "reliability"))
import harness as H  # noqa: E402
import load as L  # noqa: E402


def fields(line):
    return dict(re.findall(r"(\w+)=([^\s]+)", re.sub(r"\x1b\[[0-9;]*m", "", line)))


def one(binary, data, uploaders, ids, did):
    copy = data.rstrip("/") + ".pause"
    shutil.rmtree(copy, ignore_errors=True)
    shutil.copytree(data, copy, ignore=shutil.ignore_patterns("graphs", "graphs.*", "*.log"))
    cfg = os.path.join(copy, "pause.toml")
    with open(cfg, "w") as f:
        f.write("[index]\napproximate_min_vectors = 20000\n")
        if did:
            f.write(f'[descriptor]\nspec = "{did}"\n')
    log = os.path.join(copy, "pause.log")
    srv = H.Server(binary, copy, config=cfg, log_path=log,
                   env={"RUST_LOG": "warn,tdsearch_engine=info"})
    srv.start(timeout=600)
    srv.wait_ready(timeout=600)
    lat = []  # (time, seconds, search path)
    stop = threading.Event()

    def ask():
        while not stop.is_set():
            sid = random.choice(ids)
            t0 = time.time()
            st, _, body, dt = H.request(srv.port, "GET", f"/v1/shapes/{sid}/similar?k=10")
            lat.append((t0, dt, "approximate" if b'"approximate"' in body else "exact"))

    asker = threading.Thread(target=ask, daemon=True)
    with L.Uploaders(srv.port, uploaders) as up:
        asker.start()
        answering = None
        deadline = time.time() + 1800
        while answering is None and time.time() < deadline:
            time.sleep(0.2)
            for line in open(log, errors="replace"):
                if "approximate index answering" in line:
                    answering = fields(line)
        t_in = time.time()
        time.sleep(3)
        stop.set()
        asker.join()
    srv.stop()
    shutil.rmtree(copy, ignore_errors=True)
    first_graph = next((t for t, _, p in lat if p == "approximate"), t_in)
    before = sorted(dt for t, dt, p in lat if p == "exact" and t < first_graph - 2)
    near = [dt for t, dt, _ in lat if abs(t - first_graph) <= 2]
    p99 = before[int(0.99 * (len(before) - 1))] if before else float("nan")
    accepted = sum(n for st, n in up.counts.items() if st in (200, 201, 202))
    return answering or {}, accepted, p99, max(near) if near else float("nan"), len(lat)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--bin", action="append", required=True)
    ap.add_argument("--uploaders", type=int, default=4)
    a = ap.parse_args()
    ids = [x.strip() for x in open(os.path.join(a.data, "ids.txt")) if x.strip()]
    did_file = os.path.join(a.data, "ids.txt.descriptor-id")
    did = open(did_file).read().strip() if os.path.exists(did_file) else ""
    print("| binary | uploads accepted | caught up outside the lock | replayed under it | "
          "install ms | /similar p99 before, ms | slowest /similar within 2 s of the switch, ms |")
    print("|---|---|---|---|---|---|---|")
    for b in a.bin:
        f, accepted, p99, worst, n = one(b, a.data, a.uploaders, ids, did)
        print(f"| `{b}` | {accepted} | {f.get('caught_up', '-')} | {f.get('replayed', '?')} | "
              f"{f.get('install_ms', '-')} | {p99 * 1e3:.1f} | {worst * 1e3:.1f} |", flush=True)


if __name__ == "__main__":
    main()
