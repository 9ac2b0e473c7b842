#!/usr/bin/env python3
"""Runs our eigensolver (the `eigen_json` example, or BIN: `tdsearch eigen --json` takes the
same arguments) and `ref_td.py` side by side (see bench/eigen.sh) and prints the CPU model,
then one markdown table per vector level (TDSEARCH_SIMD): N, k, our eigensolve seconds, the
reference's, their ratio, peak RSS of both, largest relative residual of both, the largest
relative eigenvalue difference, the vector level that ran, and the fitted exponent of cost
versus N over the perf spheres. Eigensolve = factorization + iteration (+ our residual
verification) on both sides; assembly, file loading and descriptors are excluded (both report
them separately)."""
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


def cpu_model():
    """The CPU's model name and the vector extensions that matter here."""
    model, flags = "unknown CPU", set()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name") and model == "unknown CPU":
                    model = line.split(":", 1)[1].strip()
                elif line.startswith("flags") and not flags:
                    flags = set(line.split(":", 1)[1].split())
    except OSError:
        pass
    ext = [x for x in ("avx2", "fma", "avx512f") if x in flags]
    return f"{model}, {os.cpu_count()} logical CPUs, {' '.join(ext) or 'no AVX2'}"


def timed(cmd, env=None):
    """Run cmd under /usr/bin/time -v; return (stdout, peak RSS MB, wall s)."""
    t0 = time.time()
    p = subprocess.run(["/usr/bin/time", "-v"] + cmd, capture_output=True, text=True, env=env)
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
    # RUNS="michael11:200 cat1:64" names (mesh, k) pairs instead of MESHES x KS.
    runs = [r.split(":") for r in os.environ.get("RUNS", "").split()]
    if runs:
        tosca, spheres = sorted({m for m, _ in runs}), []
    # SIMD_LEVELS="avx2 avx512": each level is run (as TDSEARCH_SIMD) against one shared
    # reference run per repeat; empty: the best level the CPU has.
    levels = os.environ.get("SIMD_LEVELS", "").split() or [None]
    target = os.environ.get("CARGO_TARGET_DIR") or os.path.join(a.root, "target")
    binary = os.environ.get("BIN") or os.path.join(target, "ci", "examples", "eigen_json")
    # BASE_BIN: an earlier build of the same example, run in the same rounds (interleaved),
    # so a before/after comparison shares the machine's state; its rows are labelled "base".
    variants = [(lv, binary) for lv in levels]
    if os.environ.get("BASE_BIN"):
        variants += [("base:" + (lv or ""), os.environ["BASE_BIN"]) for lv in levels]
    print(f"CPU: {cpu_model()}; load average at the start {os.getloadavg()[0]:.1f}")
    print()
    ref = os.path.join(a.shared, "reference", "ref_td.py")
    meshes = []
    perf = os.path.join(a.shared, "data", "perf")
    # The 5k-vertex TOSCA remeshes (data/tosca5k, e.g. cat0) are looked up after the perf set.
    small = os.path.join(a.shared, "data", "tosca5k", "meshes")
    if os.path.isdir(perf):
        for m in tosca:
            for d in (perf, small):
                if os.path.exists(os.path.join(d, m + ".off")):
                    meshes.append((m, os.path.join(d, m + ".off"), False))
                    break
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
    jobs = [(name, path, is_sphere, k) for name, path, is_sphere in meshes for k in ks]
    if runs:
        paths = {name: path for name, path, _ in meshes}
        jobs = [(m, paths[m], False, int(k)) for m, k in runs if m in paths]
    tt = lambda d: d["timings"]["factorize_s"] + d["timings"]["eigsolve_s"]
    for name, path, is_sphere, k in jobs:
        # REPEAT rounds, interleaved (each level, then the reference, then again); the fastest
        # of each is kept, which removes most of the noise of a shared machine from the ratio.
        ours = {lv: None for lv, _ in variants}
        theirs = None
        for _ in range(repeat):
            for lv, exe in variants:
                env = dict(os.environ)
                level = lv.split(":", 1)[1] if lv and lv.startswith("base:") else lv
                if level:
                    env["TDSEARCH_SIMD"] = level
                cmd = [exe, path, "--k", str(k)]
                if os.path.basename(exe) == "tdsearch":
                    cmd = [exe, "eigen", path, "--k", str(k), "--json"]
                out, rss_i, wall_i = timed(cmd, env)
                o = json.loads(out)
                best = ours[lv]
                if best is None or o["timings"]["eigensolve_s"] < best[0]["timings"]["eigensolve_s"]:
                    ours[lv] = (o, rss_i, wall_i)
            out, rrss_i, rwall_i = timed([sys.executable, ref, path, "--k", str(k), "--no-hks", "--t", "0.1"])
            t = json.loads(out)
            if theirs is None or tt(t) < tt(theirs[0]):
                theirs = (t, rrss_i, rwall_i)
        t, rrss, rwall = theirs
        for lv, _ in variants:
            o, rss, wall = ours[lv]
            row = {
                "mesh": name, "sphere": is_sphere, "n": o["n_vertices"], "k": k,
                "simd_asked": lv, "simd": o.get("simd", "?"),
                "ours_s": o["timings"]["eigensolve_s"], "ref_s": tt(t),
                "ours_rss_mb": rss, "ref_rss_mb": rrss,
                "ours_res": o["max_rel_residual"], "ref_res": t["max_rel_residual"],
                "ours_wall_s": wall, "ref_wall_s": rwall,
                "ours_timings": o["timings"], "ours_solver": o["solver"], "repeat": repeat,
                "max_eig_rel_diff": max(abs(x - y) / abs(y) for x, y in
                                        zip(o["eigenvalues"][1:], t["eigenvalues"][1:])),
            }
            results.append(row)
            log.write(json.dumps(row) + "\n")
            log.flush()
            row["load1"] = os.getloadavg()[0]
            print(f"{name} k={k} [{row['simd']}]: ours {row['ours_s']:.3f} s, ref {row['ref_s']:.3f} s, "
                  f"load {row['load1']:.2f}", file=sys.stderr)
    print(f"load average at the end {os.getloadavg()[0]:.1f} (a loaded machine slows the "
          "reference more than us: quote only quiet-machine ratios)")
    print()
    for lv, exe in variants:
        rows = [r for r in results if r["simd_asked"] == lv]
        ran = sorted({r["simd"] for r in rows})
        print(f"### {exe}, vector level {lv or 'default'} (ran: {', '.join(ran)}), best of {repeat}")
        print()
        print("| mesh | N | k | ours eigensolve s | ref eigensolve s | ref/ours | ours RSS MB | ref RSS MB "
              "| ours max res | ref max res | max eig rel diff | ours orth s | column solves | level |")
        print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['mesh']} | {r['n']} | {r['k']} | {r['ours_s']:.3f} | {r['ref_s']:.3f} | "
                  f"{r['ref_s'] / r['ours_s']:.2f}x | {r['ours_rss_mb']:.0f} | {r['ref_rss_mb']:.0f} | "
                  f"{r['ours_res']:.1e} | {r['ref_res']:.1e} | {r['max_eig_rel_diff']:.1e} | "
                  f"{r['ours_timings'].get('orth_s', float('nan')):.2f} | "
                  f"{r['ours_solver'].get('column_solves', '?')} | {r['simd']} |")
        print()
        if any(r["sphere"] for r in rows):
            print("| k | fitted exponent of eigensolve cost vs N over the perf spheres (ours) | (ref) |")
            print("|---|---|---|")
            for k in ks:
                pts = [(r["n"], r["ours_s"]) for r in rows if r["sphere"] and r["k"] == k]
                rpts = [(r["n"], r["ref_s"]) for r in rows if r["sphere"] and r["k"] == k]
                print(f"| {k} | {fit_exponent(pts):.2f} | {fit_exponent(rpts):.2f} |")
            print()


if __name__ == "__main__":
    main()
