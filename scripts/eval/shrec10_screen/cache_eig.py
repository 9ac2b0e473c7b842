#!/usr/bin/env python3
"""Per-mesh cache: robust Laplacian of the unit-area mesh, k=64 smallest eigenpairs
(eigsh shift-invert, sigma=-0.01), lumped mass, and Dijkstra (mesh-edge graph) distances
from 200 farthest-point samples to every vertex.  usage: cache_eig.py SET [SET...]
SET in shrec10, tosca5k, tosca_noisy, psb_train.  Output /tmp/study/eig/SET/NAME.npz"""
import os, sys, time, csv
os.environ.setdefault("OMP_NUM_THREADS", "1")
import numpy as np, scipy.sparse as sp, scipy.sparse.linalg as sla
from scipy.sparse.csgraph import dijkstra, connected_components
import trimesh, robust_laplacian, igl

DATA = "/work/shared/data"
K = 64
NS = 200
MAXV = 20000
AUTO = os.environ.get("AUTO", "0") == "1"

def read(path):
    m = trimesh.load(path, process=False, force="mesh")
    V = np.asarray(m.vertices, float); F = np.asarray(m.faces, np.int64)
    # drop degenerate faces and unreferenced vertices
    good = (F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 0] != F[:, 2])
    F = F[good]
    used = np.unique(F); remap = -np.ones(len(V), np.int64); remap[used] = np.arange(len(used))
    return V[used], remap[F]

def fps(V, adj, n, w):
    # farthest point sampling by graph distance, start at the vertex nearest the area centroid
    c = (V * w[:, None]).sum(0) / w.sum()
    start = int(np.argmin(((V - c) ** 2).sum(1)))
    d0 = dijkstra(adj, indices=start)
    d0[~np.isfinite(d0)] = 1e30
    idx = [int(np.argmax(d0))]
    dmin = np.full(len(V), np.inf); rows = []
    for _ in range(n):
        r = dijkstra(adj, indices=idx[-1]); rows.append(r)
        dmin = np.minimum(dmin, np.where(np.isfinite(r), r, 1e30))
        if len(idx) < n: idx.append(int(np.argmax(dmin)))
    return np.array(idx), np.array(rows)

def run(path, out):
    t0 = time.time()
    V, F = read(path)
    note = ""
    auto_points = False
    if F is not None and AUTO:
        tm = trimesh.Trimesh(V, F, process=False)
        from scipy.sparse.csgraph import connected_components as cc
        E0 = np.vstack([F[:, [0, 1]], F[:, [1, 2]]])
        g = sp.coo_matrix((np.ones(len(E0)), (E0[:, 0], E0[:, 1])), shape=(len(V), len(V)))
        nc, lab = cc(g, directed=False)
        fa = np.bincount(lab[F[:, 0]], weights=tm.area_faces, minlength=nc)
        if fa.max() < 0.95 * fa.sum():
            # tdsearch L=auto: largest piece < 95% of the area -> point-cloud Laplacian of 4096 area-uniform samples
            P, _ = trimesh.sample.sample_surface(tm, 4096, seed=0)
            V = np.asarray(P, float); F = None; note = "auto-points"; auto_points = True
    if len(V) > MAXV and not auto_points:
        try:
            ok, V2, F2, _, _ = igl.decimate(V, F, 2 * MAXV)
            if ok and len(V2) > 100:
                V, F = np.asarray(V2, float), np.asarray(F2, np.int64); note = "decimated"
            else: raise RuntimeError
        except Exception:
            rng = np.random.default_rng(0); keep = np.sort(rng.choice(len(V), MAXV, replace=False))
            V = V[keep]; F = None; note = "pointcloud-subsample"
    if auto_points:
        A = None
    elif F is not None:
        A = trimesh.Trimesh(V, F, process=False).area
    else:
        A = None
    t1 = time.time()
    try:
        if F is None: raise RuntimeError("no faces")
        V = V / np.sqrt(A)
        L, M = robust_laplacian.mesh_laplacian(V, F)
    except Exception as e:
        if F is not None and not note: note = "pointcloud(" + str(e)[:40] + ")"
        if A is None:
            L, M = robust_laplacian.point_cloud_laplacian(V)
            a = M.diagonal().sum(); V = V / np.sqrt(a)
        L, M = robust_laplacian.point_cloud_laplacian(V)
    m = M.diagonal().copy()
    s = m.sum(); V = V / np.sqrt(s); L = L; M = M / s; m = m / s  # exact unit area of the lumped mass
    # robust Laplacian scales as length^0 (cotan), mass as length^2
    t2 = time.time()
    k = min(K, len(V) - 2)
    lam, phi = sla.eigsh(L.tocsc(), k=k, M=M.tocsc(), sigma=-0.01, which="LM", tol=1e-8)
    o = np.argsort(lam); lam, phi = lam[o], phi[:, o]
    t3 = time.time()
    # graph for Dijkstra: mesh edges, or the Laplacian's sparsity pattern for point clouds
    if F is not None and "pointcloud" not in note:
        E = np.vstack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    else:
        Lc = L.tocoo(); E = np.vstack([Lc.row, Lc.col]).T; E = E[E[:, 0] != E[:, 1]]
    w = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1) + 1e-12
    adj = sp.coo_matrix((w, (E[:, 0], E[:, 1])), shape=(len(V), len(V))).tocsr()
    adj = adj.maximum(adj.T)
    ncomp, comp = connected_components(adj, directed=False)
    idx, D = fps(V, adj, min(NS, len(V)), m)
    t4 = time.time()
    np.savez_compressed(out, lam=lam, phi=phi.astype(np.float32), m=m, fps=idx, D=D.astype(np.float16),
                        ncomp=ncomp, comp=comp.astype(np.int32), nv=len(V), note=note,
                        times=np.array([t1 - t0, t2 - t1, t3 - t2, t4 - t3]))
    return len(V), note, t3 - t2, t4 - t3

def meshes(set_):
    if set_ == "tosca_noisy":
        base = f"{DATA}/tosca5k"; rows = list(csv.DictReader(open(f"{base}/labels.csv")))
        for r in rows:
            name = os.path.splitext(os.path.basename(r["file"]))[0]
            p = f"/tmp/study/noisy_dn/{name}.off"
            if not os.path.exists(p):  # made by denoise_noisy.py from /tmp/study/noisy
                os.system(f"/work/main/target/ci/tdsearch noise --nr 0.008 --out {p} {base}/{r['file']} >/dev/null")
            yield name, p
    else:
        base = f"{DATA}/{set_}"
        for r in csv.DictReader(open(f"{base}/labels.csv")):
            yield os.path.splitext(os.path.basename(r["file"]))[0], f"{base}/{r['file']}"

for set_ in sys.argv[1:]:
    SUF = "_auto" if AUTO else ""; os.makedirs(f"/tmp/study/eig/{set_}{SUF}", exist_ok=True)
    for name, p in meshes(set_):
        out = f"/tmp/study/eig/{set_}{SUF}/{name}.npz"
        if os.path.exists(out): continue
        try:
            nv, note, te, td = run(p, out)
            print(set_, name, nv, note, f"eig {te:.2f}s dijkstra {td:.2f}s", flush=True)
        except Exception as e:
            print(set_, name, "FAILED", repr(e)[:200], flush=True)
