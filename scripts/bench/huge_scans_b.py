#!/usr/bin/env python3
"""Part (b) of scripts/bench/huge_scans.sh: how far simplification moves the descriptor.

Reads the eval caches the shell script wrote under B (one cache per mesh and budget, so each
holds one vector) and the tosca5k runs, and prints Markdown tables: the L2 distance between the
full-resolution and the simplified descriptor, against the typical inter-shape distances (all
pairs of tosca5k shapes at full resolution: the median, and the median nearest-neighbour
distance of a shape to its nearest other shape), and tosca5k retrieval at both budgets.
"""
import glob
import json
import sys

import numpy as np

B = sys.argv[1]
MESHES = ["centaur4", "horse6", "cat1", "victoria21", "michael11"]
BUDGETS = [20000, 10000, 5000]


def vector(cache):
    files = glob.glob(f"{cache}/*.json")
    assert len(files) == 1, (cache, files)
    return np.array(json.load(open(files[0]))["values"], dtype=np.float64)


# Typical distances: tosca5k at full resolution.
vecs = [np.array(json.load(open(f))["values"]) for f in sorted(glob.glob(f"{B}/tosca5k-cache-0/*.json"))]
V = np.array(vecs)
D = np.sqrt(((V[:, None, :] - V[None, :, :]) ** 2).sum(-1))
iu = np.triu_indices(len(V), 1)
median_all = float(np.median(D[iu]))
Dn = D + np.diag(np.full(len(V), np.inf))
median_nn = float(np.median(Dn.min(1)))
print(f"Typical td-ms distances on tosca5k ({len(V)} shapes, full resolution): median over all "
      f"pairs {median_all:.4f}, median nearest-neighbour distance {median_nn:.4f}.\n")

print("| mesh | vertices | " + " | ".join(f"L2 at {b // 1000}k (/ NN median)" for b in BUDGETS) + " |")
print("|---|---|" + "---|" * len(BUDGETS))
full = {}
for m in MESHES:
    v0 = vector(f"{B}/cache-{m}-0")
    full[m] = v0
    nv = open(f"{B}/ds-{m}/a.off").read(200).split()[1]
    cells = []
    for b in BUDGETS:
        d = float(np.linalg.norm(vector(f"{B}/cache-{m}-{b}") - v0))
        cells.append(f"{d:.4f} ({d / median_nn:.2f})")
    print(f"| {m} | {nv} | " + " | ".join(cells) + " |")
P = np.array([full[m] for m in MESHES])
Dp = np.sqrt(((P[:, None] - P[None]) ** 2).sum(-1))
print(f"\nBetween the five perf meshes at full resolution: smallest {Dp[np.triu_indices(5, 1)].min():.4f}, "
      f"median {np.median(Dp[np.triu_indices(5, 1)]):.4f}.\n")

print("| tosca5k, td-ms | NN | FT | ST | DCG | mAP |")
print("|---|---|---|---|---|---|")
for b in [0, 2500]:
    runs = json.load(open(f"{B}/tosca5k-{b}/metrics.json"))["runs"]
    r = [x for x in runs if x["setting"] == "clean"][0]
    m = r["classes"]["all"]["mean"]
    name = "full resolution (~5k)" if b == 0 else f"simplified to {b}"
    print(f"| {name} | " + " | ".join(f"{m[k]:.3f}" for k in ["nn", "ft", "st", "dcg", "map"]) + " |")
