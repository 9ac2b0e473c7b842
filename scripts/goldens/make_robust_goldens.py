#!/usr/bin/env python3
"""Goldens for crates/spectral/tests/robust.rs: robust_laplacian 1.1.0's L and M on small meshes
made here (no academic data).

Exact command (from the repository root; the venv has numpy, trimesh, robust_laplacian 1.1.0):
    /work/refvenv/bin/python scripts/goldens/make_robust_goldens.py crates/spectral/tests/data/robust

Each output file is JSON: {"name", "kind": "mesh"|"cloud", "mollify_factor", "n_neighbors"
(clouds), "V": [[x,y,z]...], "F": [[i,j,k]...] (meshes), "L": [[i,j,v]...] (upper triangle and
diagonal of the package's L, PSD, same sign as -igl.cotmatrix), "M": [m_0, ...] (diagonal)}.
Floats are written with repr (round-trip exact).
"""
import json
import sys
from pathlib import Path

import numpy as np
import robust_laplacian as rl
import trimesh
import scipy.sparse as sp


def icosphere(sub):
    m = trimesh.creation.icosphere(subdivisions=sub)
    return np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)


def grid(nx, ny, z=0.0):
    xs, ys = np.meshgrid(np.linspace(0, 1, nx + 1), np.linspace(0, 1, ny + 1), indexing="ij")
    V = np.stack([xs.ravel(), ys.ravel(), np.full(xs.size, z)], 1)
    F = []
    idx = lambda i, j: i * (ny + 1) + j
    for i in range(nx):
        for j in range(ny):
            F.append([idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)])
            F.append([idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)])
    return V, np.array(F, np.int64)


def meshes():
    rng = np.random.default_rng(20261216)
    out = []
    # 1. A jittered sphere (non-Delaunay: the intrinsic flips do work), 162 vertices.
    V, F = icosphere(2)
    V = V + rng.normal(scale=0.04, size=V.shape)
    out.append(("sphere_jitter", V, F))
    # 2. The book: three triangles sharing the edge (0, 1), at different angles.
    V = np.array([[0, 0, 0], [0, 0, 1], [1, 0, 0.3], [-0.4, 0.8, 0.6], [-0.3, -0.9, 0.5]], float)
    F = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]], np.int64)
    out.append(("book3", V, F))
    # 3. A bigger book: three jittered 6x6 grid pages glued along the line x = 0, plus one
    # page with flipped orientation (non-orientable fan around the spine).
    pages_V, pages_F = [], []
    spine = np.stack([np.zeros(7), np.linspace(0, 1, 7), np.zeros(7)], 1)
    base = 0
    allV = [spine]
    nv = 7
    for p, ang in enumerate([0.0, 2.1, 4.0]):
        gv, gf = grid(6, 6)
        # page p: x along direction ang in the xz plane, y along the spine
        jit = rng.normal(scale=0.03, size=gv.shape)
        jit[:7] = 0.0
        jit[:, 2] = 0.0
        g = gv + jit
        x = g[:, 0]
        pts = np.stack([x * np.cos(ang), g[:, 1], x * np.sin(ang)], 1)
        # first 7 grid vertices (i = 0) are the spine
        remap = np.empty(gv.shape[0], np.int64)
        remap[:7] = np.arange(7)
        remap[7:] = nv + np.arange(gv.shape[0] - 7)
        allV.append(pts[7:])
        nv += gv.shape[0] - 7
        f = remap[gf]
        if p == 2:
            f = f[:, [0, 2, 1]]
        pages_F.append(f)
    out.append(("book_pages", np.concatenate(allV), np.concatenate(pages_F)))
    # 4. Slivers: a jittered grid with a zero-area triangle, a needle and a near-duplicate vertex.
    V, F = grid(8, 8)
    V = V + np.concatenate([rng.normal(scale=0.01, size=(V.shape[0], 2)), np.zeros((V.shape[0], 1))], 1)
    n = V.shape[0]
    V = np.concatenate([V, [[0.5, 1.5, 0.0], [1.0, 1.5, 0.0], [1.5, 1.5, 0.0], [0.75, 1.5 + 1e-9, 0.0]]])
    F = np.concatenate([F, [[n, n + 1, n + 2], [n, n + 3, n + 1], [8 * 9 + 4, n, n + 1]]])
    out.append(("slivers", V, F))
    # 5. Two pieces: a sphere and a separate jittered grid.
    V1, F1 = icosphere(1)
    V2, F2 = grid(5, 5, z=3.0)
    V2 = V2 + rng.normal(scale=0.02, size=V2.shape)
    out.append(("two_pieces", np.concatenate([V1, V2]), np.concatenate([F1, F2 + V1.shape[0]])))
    return out


def upper(L):
    L = sp.coo_matrix(sp.triu(L))
    return [[int(i), int(j), float(v)] for i, j, v in zip(L.row, L.col, L.data)]


def main():
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    for name, V, F in meshes():
        L, M = rl.mesh_laplacian(V, F, mollify_factor=1e-5)
        doc = {"name": name, "kind": "mesh", "mollify_factor": 1e-5, "V": V.tolist(),
               "F": F.tolist(), "L": upper(L), "M": M.diagonal().tolist()}
        (out / f"{name}.json").write_text(json.dumps(doc))
    # A point cloud: 300 points on a jittered ellipsoid.
    rng = np.random.default_rng(7)
    P = rng.normal(size=(300, 3))
    P /= np.linalg.norm(P, axis=1, keepdims=True)
    P *= np.array([1.0, 0.8, 0.6])
    L, M = rl.point_cloud_laplacian(P, mollify_factor=1e-5, n_neighbors=30)
    doc = {"name": "cloud_ellipsoid", "kind": "cloud", "mollify_factor": 1e-5, "n_neighbors": 30,
           "V": P.tolist(), "L": upper(L), "M": M.diagonal().tolist()}
    (out / "cloud_ellipsoid.json").write_text(json.dumps(doc))


if __name__ == "__main__":
    main()
