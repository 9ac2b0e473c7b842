#!/usr/bin/env python3
"""Shapes we make ourselves: re-triangulated, decimated, refined, rotated and rescaled copies.

For every SOURCE-th mesh of ../shared/data/tosca5k (relative to the repository root), writes
into OUT (default eval-out/variants, outside git: these are derived from TOSCA, academic use)
the original and five copies, and two label files:
  labels.csv        class = the source mesh (copies must find each other),
  labels-class.csv  class = the source's TOSCA class.
Copies: rot (random rotation, scale x 0.01 .. 100, shift; same triangulation), dec50 and dec25
(igl.decimate, shortest-edge collapse, to 50% / 25% of the faces), loop (one Loop subdivision:
4x the faces, smoothed), remesh (one midpoint upsample, then decimated back to the original
face count: the same surface with another triangulation of the same density), and a PLY
instead of OFF for the rotated copy (the reader is part of what is tested).
"""
import argparse, csv, os, sys
import numpy as np
import igl

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def rotation(rng):
    q = rng.standard_normal(4); q /= np.linalg.norm(q)
    a, b, c, d = q
    return np.array([[a*a+b*b-c*c-d*d, 2*(b*c-a*d), 2*(b*d+a*c)],
                     [2*(b*c+a*d), a*a-b*b+c*c-d*d, 2*(c*d-a*b)],
                     [2*(b*d-a*c), 2*(c*d+a*b), a*a-b*b-c*c+d*d]])


def decimate(V, F, m):
    U, G, _, _ = igl.decimate(np.asfortranarray(V), np.asfortranarray(F, dtype=np.int32), int(m))
    return np.asarray(U), np.asarray(G)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dataset", default=os.path.join(ROOT, "..", "shared", "data", "tosca5k"))
    ap.add_argument("--out", default=os.path.join(ROOT, "eval-out", "variants"))
    ap.add_argument("--every", type=int, default=4)
    a = ap.parse_args()
    os.makedirs(os.path.join(a.out, "meshes"), exist_ok=True)
    rows = list(csv.DictReader(open(os.path.join(a.dataset, "labels.csv"))))[:: a.every]
    lab, labc = [], []
    for r in rows:
        name = os.path.splitext(os.path.basename(r["file"]))[0]
        V, F = igl.read_triangle_mesh(os.path.join(a.dataset, r["file"]))
        rng = np.random.default_rng(abs(hash(name)) % (2**32))
        Vu, Fu = igl.upsample(V, F)
        variants = {
            "orig.off": (V, F),
            "rot.ply": ((V - V.mean(0)) @ rotation(rng).T * 10 ** rng.uniform(-2, 2) + rng.uniform(-50, 50, 3), F),
            "dec50.off": decimate(V, F, len(F) * 0.5),
            "dec25.off": decimate(V, F, len(F) * 0.25),
            "loop.off": igl.loop(V, F),
            "remesh.off": decimate(Vu, Fu, len(F)),
        }
        for suffix, (U, G) in variants.items():
            f = f"meshes/{name}-{suffix}"
            igl.write_triangle_mesh(os.path.join(a.out, f), np.asarray(U, np.float64), np.asarray(G, np.int64))
            lab.append((f, name)); labc.append((f, r["class"]))
        print(name, {k: len(v[1]) for k, v in variants.items()}, flush=True)
    for fn, rows_ in (("labels.csv", lab), ("labels-class.csv", labc)):
        with open(os.path.join(a.out, fn), "w") as fh:
            fh.write("file,class\n" + "".join(f"{x},{y}\n" for x, y in rows_))


if __name__ == "__main__":
    main()
