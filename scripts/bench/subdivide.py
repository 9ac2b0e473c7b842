#!/usr/bin/env python3
"""Midpoint subdivision of an OFF mesh, for the huge-mesh benchmarks (docs/HUGE_MESHES.md).

Each pass splits every triangle into four at its edge midpoints (vertices: V + E, faces: 4 F),
so the surface, its area and its bounding box are unchanged and only the vertex density grows.
Writes ASCII OFF (default) or binary little-endian PLY. Output goes wherever you say (/tmp in
scripts/bench/huge_scans.sh); never write derived meshes of the academic data into the repo.

    subdivide.py IN.off OUT.{off,ply} [--passes N]
"""
import argparse
import sys

import numpy as np


def read_off(path):
    with open(path, "rb") as f:
        tokens = f.read().split()
    if not tokens[0].startswith(b"OFF"):
        sys.exit(f"{path}: not an OFF file")
    rest = tokens[0][3:]
    i = 1
    if rest:  # "OFF3514 3546 0"
        tokens = [rest] + tokens[1:]
        i = 0
    nv, nf = int(tokens[i]), int(tokens[i + 1])
    i += 3
    v = np.array(tokens[i:i + 3 * nv], dtype=np.float64).reshape(nv, 3)
    i += 3 * nv
    faces = []
    for _ in range(nf):
        n = int(tokens[i])
        idx = [int(t) for t in tokens[i + 1:i + 1 + n]]
        i += 1 + n
        for k in range(1, n - 1):
            faces.append((idx[0], idx[k], idx[k + 1]))
    return v, np.array(faces, dtype=np.int64)


def subdivide(v, f):
    """One midpoint pass: (V, F) -> (V + E, 4F), edge midpoints appended after the vertices."""
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])  # 3F x 2, per corner order
    e_sorted = np.sort(e, axis=1)
    uniq, inv = np.unique(e_sorted, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    mid = 0.5 * (v[uniq[:, 0]] + v[uniq[:, 1]])
    nv = len(v)
    nf = len(f)
    m01 = nv + inv[:nf]
    m12 = nv + inv[nf:2 * nf]
    m20 = nv + inv[2 * nf:]
    a, b, c = f[:, 0], f[:, 1], f[:, 2]
    nfaces = np.concatenate([
        np.stack([a, m01, m20], 1),
        np.stack([m01, b, m12], 1),
        np.stack([m20, m12, c], 1),
        np.stack([m01, m12, m20], 1),
    ])
    return np.concatenate([v, mid]), nfaces


def write_off(path, v, f):
    with open(path, "w") as out:
        out.write(f"OFF\n{len(v)} {len(f)} 0\n")
        np.savetxt(out, v, fmt="%.9g")
        np.savetxt(out, np.hstack([np.full((len(f), 1), 3), f]), fmt="%d")


def write_ply(path, v, f):
    with open(path, "wb") as out:
        out.write(
            (
                "ply\nformat binary_little_endian 1.0\n"
                f"element vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n"
                f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n"
            ).encode()
        )
        out.write(v.astype("<f4").tobytes())
        rec = np.zeros(len(f), dtype=[("n", "u1"), ("i", "<i4", (3,))])
        rec["n"] = 3
        rec["i"] = f
        out.write(rec.tobytes())


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("input")
    ap.add_argument("output")
    ap.add_argument("--passes", type=int, default=2)
    a = ap.parse_args()
    v, f = read_off(a.input)
    for _ in range(a.passes):
        v, f = subdivide(v, f)
    if a.output.endswith(".ply"):
        write_ply(a.output, v, f)
    else:
        write_off(a.output, v, f)
    print(f"{a.output}: {len(v)} vertices, {len(f)} faces")


if __name__ == "__main__":
    main()
