#!/usr/bin/env python3
"""tdsearch's gated Taubin denoising (crates/descriptor/src/smooth.rs: umbrella weights,
lambda 0.5, mu -0.53, start 5%, stop 0.5%, <= 100 pairs, area floor 2%) applied to the
NR 0.008 copies in /tmp/study/noisy -> /tmp/study/noisy_dn (the gate angle passes for all of them)."""
import os, glob
import numpy as np, scipy.sparse as sp, trimesh
os.makedirs("/tmp/study/noisy_dn", exist_ok=True)
def area(V, F):
    return 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1).sum()
for f in sorted(glob.glob("/tmp/study/noisy/*.off")):
    m = trimesh.load(f, process=False); V = np.asarray(m.vertices, float); F = np.asarray(m.faces)
    E = np.vstack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]); E = np.vstack([E, E[:, ::-1]])
    A = sp.coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(len(V),) * 2).tocsr(); A.data[:] = 1
    deg = np.asarray(A.sum(1)).ravel(); deg[deg == 0] = 1
    step = lambda P, w: P + w * (A @ P / deg[:, None] - P)
    a = area(V, F); floor = 0.02 * a; used = 0; P = V
    while used < 100:
        Q = step(step(P, 0.5), -0.53); b = area(Q, F)
        eps = 0.05 if used == 0 else 0.005
        if not (np.isfinite(b) and b < (1 - eps) * a) or b < floor: break
        P, a, used = Q, b, used + 1
    trimesh.Trimesh(P, F, process=False).export(f.replace("/noisy/", "/noisy_dn/"))
    print(os.path.basename(f), used)
