#!/usr/bin/env python3
"""Runs `tdsearch eigen` and `ref_td.py` side by side (see bench_eigen.sh) and prints a
markdown table: N, k, our eigensolve seconds, the reference's, their ratio, peak RSS of
both, largest relative residual of both, and the fitted exponent of cost versus N over the
perf spheres. Eigensolve = factorization + iteration (+ our residual verification) on both
sides; assembly, file loading and descriptors are excluded (both report them separately)."""
import argparse
import json
import math
import os
import re
import shutil
import subprocess
import sys
import time

SPHERES = {"5k": 22, "25k": 50, "50k": 71, "100k": 100, "200k": 141}
TOSCA = ["centaur4", "horse6", "cat1", "victoria21", "michael11"]


def timed(cmd):
    """Run cmd under /usr/bin/time -v; return (stdout, peak RSS MB, wall s)."""
    t0 = time.time()
    p = subprocess.run(["/usr/bin/time", "-v"] + cmd, capture_output=True, text=True)
    wall = time.time() - t0
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{p.stderr[-2000:]}")
    m = re.search(r"Maximum resident set size \(kbytes\): (\d+)", p.stderr)
    return p.stdout, (int(m.group(1)) / 1024.0 if m else float("nan")), wall


def fit_exponent(points):
    """Least-squares slope of log(cost) against log(N)."""
    if len(points) < 2:
        return float("nan")
    xs = [math.log(n) for n, _ in points]
    ys = [math.log(c) for _, c in points]
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    sxx = sum((x - mx) ** 2 for x in xs)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sxx if sxx > 0 else float("nan")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--root", required=True)
    ap.add_argument("--shared", required=True)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    ks = [int(k) for k in os.environ.get("KS", "50 100 200").split()]
    tosca = os.environ.get("MESHES", " ".join(TOSCA)).split()
    spheres = os.environ.get("SPHERES", " ".join(SPHERES)).split()
    repeat = max(1, int(os.environ.get("REPEAT", "1")))
    binary = os.environ.get("BIN") or os.path.join(a.root, "target", "release", "tdsearch")
    ref = os.path.join(a.shared, "reference", "ref_td.py")
    meshes = []
    perf = os.path.join(a.shared, "data", "perf")
    if os.path.isdir(perf):
        meshes += [(m, os.path.join(perf, m + ".off"), False) for m in tosca
                   if os.path.exists(os.path.join(perf, m + ".off"))]
    else:
        print(f"note: {perf} is absent; TOSCA meshes skipped", file=sys.stderr)
    if spheres and spheres != [""]:
        gen = os.path.join(a.out, "meshes")
        want = [f"perf_sphere_{s}" for s in spheres]
        if not all(os.path.exists(os.path.join(gen, w + ".ply")) for w in want):
            # make_meshes.py writes into meshes/ next to itself: run a copy inside bench-out.
            shutil.copy(os.path.join(a.shared, "reference", "make_meshes.py"), a.out)
            subprocess.run([sys.executable, os.path.join(a.out, "make_meshes.py"), "perf"], check=True,
                           stdout=subprocess.DEVNULL)
        meshes += [(w, os.path.join(gen, w + ".ply"), True) for w in want]
    results = []
    log = open(os.path.join(a.out, "results.jsonl"), "a")
    for name, path, is_sphere in meshes:
        for k in ks:
            # REPEAT runs of each, interleaved (ours, ref, ours, ref, ...); the fastest of each
            # is kept, which removes most of the noise of a shared machine from the ratio.
            ours = theirs = None
            for _ in range(repeat):
                out, rss_i, wall_i = timed([binary, "eigen", path, "--k", str(k), "--json"])
                o = json.loads(out)
                if ours is None or o["timings"]["eigensolve_s"] < ours["timings"]["eigensolve_s"]:
                    ours, rss, wall = o, rss_i, wall_i
                out, rrss_i, rwall_i = timed([sys.executable, ref, path, "--k", str(k), "--no-hks", "--t", "0.1"])
                t = json.loads(out)
                tt = lambda d: d["timings"]["factorize_s"] + d["timings"]["eigsolve_s"]
                if theirs is None or tt(t) < tt(theirs):
                    theirs, rrss, rwall = t, rrss_i, rwall_i
            row = {
                "mesh": name, "sphere": is_sphere, "n": ours["n_vertices"], "k": k,
                "ours_s": ours["timings"]["eigensolve_s"],
                "ref_s": theirs["timings"]["factorize_s"] + theirs["timings"]["eigsolve_s"],
                "ours_rss_mb": rss, "ref_rss_mb": rrss,
                "ours_res": ours["max_rel_residual"], "ref_res": theirs["max_rel_residual"],
                "ours_wall_s": wall, "ref_wall_s": rwall,
                "ours_solver": ours["solver"], "repeat": repeat,
                "max_eig_rel_diff": max(abs(x - y) / abs(y) for x, y in
                                        zip(ours["eigenvalues"][1:], theirs["eigenvalues"][1:])),
            }
            results.append(row)
            log.write(json.dumps(row) + "\n")
            log.flush()
            print(f"{name} k={k}: ours {row['ours_s']:.2f} s, ref {row['ref_s']:.2f} s", file=sys.stderr)
    print("| mesh | N | k | ours eigensolve s | ref eigensolve s | ref/ours | ours RSS MB | ref RSS MB "
          "| ours max res | ref max res | max eig rel diff |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        print(f"| {r['mesh']} | {r['n']} | {r['k']} | {r['ours_s']:.2f} | {r['ref_s']:.2f} | "
              f"{r['ref_s'] / r['ours_s']:.1f}x | {r['ours_rss_mb']:.0f} | {r['ref_rss_mb']:.0f} | "
              f"{r['ours_res']:.1e} | {r['ref_res']:.1e} | {r['max_eig_rel_diff']:.1e} |")
    print()
    print("| k | fitted exponent of eigensolve cost vs N over the perf spheres (ours) | (ref) |")
    print("|---|---|---|")
    for k in ks:
        pts = [(r["n"], r["ours_s"]) for r in results if r["sphere"] and r["k"] == k]
        rpts = [(r["n"], r["ref_s"]) for r in results if r["sphere"] and r["k"] == k]
        print(f"| {k} | {fit_exponent(pts):.2f} | {fit_exponent(rpts):.2f} |")


if __name__ == "__main__":
    main()
