#!/usr/bin/env python3
"""Candidate blocks from the cached eigenpairs / FPS Dijkstra distances (cache_eig.py).
Writes /tmp/study/feat_SET.npz: name -> (n_shapes, dim) raw block, plus 'names'.
usage: features.py SET [SET...]"""
import os, sys, glob, csv, time
os.environ.setdefault("OMP_NUM_THREADS", "1")
import numpy as np

NQ = 32          # quantile probabilities per distribution block
TRIM = 0.02
KB = 32          # eigenpairs used (the Rust solve has k = 32)
LFLOOR = 1.0     # eigenvalue floor (unit area) against loose pieces' near-zero eigenvalues
TIMES = {}

def tic(name, t0):
    TIMES.setdefault(name, []).append(time.perf_counter() - t0)

def wquant(x, w, n=NQ, trim=TRIM):
    """area-weighted quantile function at p_j = trim + (1-2 trim)(j+0.5)/n"""
    o = np.argsort(x); x = x[o]; w = w[o]
    c = np.cumsum(w); c = (c - 0.5 * w) / c[-1]
    p = trim + (1 - 2 * trim) * (np.arange(n) + 0.5) / n
    return np.interp(p, c, x)

def nz(lam, ncomp):
    """nonzero eigenvalues (skip the ncomp constant modes), floored"""
    # skip the (piecewise-)constant modes: eigenvalues below 0.01 on the unit-area shape,
    # but keep at least 8 modes (floored) for meshes in very many pieces
    s = max(1, int((lam < 0.01).sum()))
    s = min(s, max(1, min(KB, len(lam)) - 8))
    return s, np.maximum(lam, LFLOOR)

def persistence(f, adj):
    """0-dim superlevel persistence of f on a graph (adj boolean matrix). Returns persistence
    (f(max) - f(merge)) of every local max, the global max getting f(max) - min(f), and births."""
    n = len(f); order = np.argsort(-f); parent = -np.ones(n, int); top = np.zeros(n)
    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]; a = parent[a]
        return a
    pers, births = [], []
    for v in order:
        parent[v] = v; top[v] = f[v]
        for u in np.where(adj[v])[0]:
            if parent[u] < 0 or u == v: continue
            a, b = find(u), find(v)
            if a == b: continue
            # the root with the lower maximum dies at f[v]
            if top[a] < top[b]: a, b = b, a
            pers.append(top[b] - f[v]); births.append(top[b]); parent[b] = a
    roots = {find(v) for v in range(n)}
    for r in roots: pers.append(top[r] - f.min()); births.append(top[r])
    pers = np.array(pers); births = np.array(births); keep = pers > 0
    return pers[keep], births[keep]

def feats(z, rng_seed=0):
    lam = z["lam"].astype(float); phi = z["phi"].astype(float); m = z["m"].astype(float)
    ncomp = int(z["ncomp"]); D = z["D"].astype(float); fps = z["fps"]
    N = len(m); out = {}
    s, lamf = nz(lam, ncomp)
    kb = min(KB, len(lam))
    P = phi[:, s:kb]; L = lamf[s:kb]
    # ---- (e) eccentricities from the eigenpairs, exact, O(N k) ----
    t0 = time.perf_counter()
    for name, w in (("eccB", 1 / L ** 2), ("eccC", 1 / L)):
        E = (P ** 2) @ w + w.sum() + 1e-12   # mean over y of d(x,y)^2 (unit area)
        out[name + "_sqrt"] = wquant(np.sqrt(E), m)
        out[name + "_log"] = wquant(np.log(E), m)
    tic("ecc (both)", t0)
    # diffusion-distance eccentricity at t
    for t in (0.02, 0.05):
        w = np.exp(-2 * L * t); E = (P ** 2) @ w + w.sum()
        out[f"eccD{t}_log"] = wquant(np.log(E), m)
    # ---- (a) GPS D2 family over sampled point pairs ----
    t0 = time.perf_counter()
    rng = np.random.default_rng(rng_seed)
    S = rng.choice(N, size=min(512, N), p=m / m.sum(), replace=True)
    iu = np.triu_indices(len(S), 1)
    for name, w in (("gpsB", 1 / L ** 2), ("gpsC", 1 / L), ("gpsD0.02", np.exp(-2 * L * 0.02)),
                    ("gpsD0.05", np.exp(-2 * L * 0.05))):
        Y = P[S] * np.sqrt(w)
        g = (Y ** 2).sum(1); d2 = np.maximum(g[:, None] + g[None, :] - 2 * Y @ Y.T, 0)[iu]
        ww = np.ones_like(d2)
        out[name + "_sqrt"] = wquant(np.sqrt(d2), ww)
        out[name + "_log"] = wquant(0.5 * np.log(d2 + 1e-12), ww)
        if name == "gpsB": tic("gpsB (512 pts)", t0)
    # ---- (b) heat kernel diagonal / deficit at several times ----
    t0 = time.perf_counter()
    kk = len(lam); Pall = phi[:, s:kk]; Lall = lamf[s:kk]
    logD = {}
    for t in (0.03, 0.1, 0.3, 1.0):
        Hd = (Pall ** 2) @ np.exp(-Lall * t)
        logD[t] = np.log10(np.maximum(4 * np.pi * t * Hd, 1e-12))
    tic("td 4 times", t0)
    for t1, t2 in ((0.1, 0.3), (0.1, 1.0), (0.03, 0.3), (0.03, 0.1)):
        # conditional means: area-split the shape by rank of D_t1 into G groups, mean log D_t2 per group
        for G in (16, 32):
            o = np.argsort(logD[t1]); c = np.cumsum(m[o]); c = c / c[-1]
            gi = np.minimum((c * G).astype(int), G - 1)
            num = np.bincount(gi, weights=m[o] * logD[t2][o], minlength=G)
            den = np.bincount(gi, weights=m[o], minlength=G) + 1e-300
            out[f"cond{t1}_{t2}_G{G}"] = num / den
        out[f"rawjoint{t1}_{t2}"] = np.stack([logD[t1], logD[t2], m], 1).astype(np.float32)  # placeholder: histogram later (needs fixed edges)
    for t in (0.3, 1.0):
        out[f"tdq{t}"] = wquant(logD[t], m)
    EB = np.log((P ** 2) @ (1 / L ** 2) + (1 / L ** 2).sum() + 1e-12)
    for t1 in (0.03, 0.1):
        out[f"rawjoint{t1}_eccB"] = np.stack([logD[t1], EB, m], 1).astype(np.float32)
    # ---- (c) geodesics from the FPS sources ----
    t0 = time.perf_counter()
    fin = np.isfinite(D)
    Dz = np.where(fin, D, 0.0)
    near = np.argmin(np.where(fin, D, np.inf), axis=0)           # Voronoi cell of each vertex
    cell = np.bincount(near, weights=m, minlength=len(fps))      # area of each source's cell
    W = fin * m[None, :]
    # geodesic D2: pairs (source, vertex), weight cell(source) * m(vertex)
    Wp = W * cell[:, None]
    sel = Wp > 0
    out["geoD2"] = wquant(Dz[sel], Wp[sel])
    ecc = (Dz * W).sum(1) / np.maximum(W.sum(1), 1e-300)          # mean geodesic distance from source
    out["geoEcc"] = wquant(ecc, np.maximum(cell, 1e-12))
    out["geoEcc_log"] = wquant(np.log(np.maximum(ecc, 1e-9)), np.maximum(cell, 1e-12))
    tic("geo dist+ecc", t0)
    t0 = time.perf_counter()
    G = D[:, fps]; G = np.where(np.isfinite(G), G, np.nan)
    mx = np.nanmax(G); G = np.nan_to_num(G, nan=2 * mx); G = 0.5 * (G + G.T)
    mu = np.linalg.eigvalsh(G / len(fps))
    mu = mu[np.argsort(-np.abs(mu))]
    if len(mu) < 32: mu = np.pad(mu, (0, 32 - len(mu)))
    out["sdgdm_log"] = np.log(np.abs(mu[:32]) + 1e-9)
    out["sdgdm_rel"] = mu[:32] / mu[0]
    # area-weighted GDM operator: eigenvalues of C^1/2 G C^1/2, C = Voronoi cell areas (sum 1)
    c = np.sqrt(cell / cell.sum())
    mw = np.linalg.eigvalsh(c[:, None] * G * c[None, :]); mw = mw[np.argsort(-np.abs(mw))]
    if len(mw) < 32: mw = np.pad(mw, (0, 32 - len(mw)))
    out["sdgdmW_log"] = np.log(np.abs(mw[:32]) + 1e-9)
    out["sdgdmW_pos"] = np.concatenate([[np.log(abs(mw[0]) + 1e-9)], np.log(np.abs(mw[1:32]) + 1e-9)])
    tic("sdgdm eig 200", t0)
    # ---- (d) extremity counts: local maxima, among the FPS samples, of f within geodesic radius r ----
    t0 = time.perf_counter()
    Gs = D[:, fps]; Gs = np.where(np.isfinite(Gs), Gs, np.inf)
    fs = {}
    for t in (0.05, 0.1, 0.2, 0.5):
        fs[f"H{t}"] = (phi[fps, s:kb] ** 2) @ np.exp(-L * t)
    fs["ecc"] = ecc; fs["eccB"] = (P[fps] ** 2) @ (1 / L ** 2)
    for fname, f in fs.items():
        cnt = []
        for r in (0.1, 0.2, 0.3, 0.5):
            nb = Gs < r
            fm = np.where(nb, f[None, :], -np.inf).max(1)
            cnt.append(np.sum(f >= fm - 1e-15))
        out[f"cnt_{fname}"] = np.log(np.array(cnt, float))
    tic("counts", t0)
    # ---- (d2) 0-dim persistence of superlevel sets of f on the FPS-sample graph (edges: geodesic < RG) ----
    t0 = time.perf_counter()
    for fname in ("ecc", "eccB", "H0.1"):
        f = fs[fname]
        for RG in (0.15, 0.25):
            pers, births = persistence(f, Gs < RG)
            k = 12
            p = np.sort(pers)[::-1][:k]; p = np.pad(p, (0, k - len(p)))
            out[f"pers_{fname}_{RG}"] = p
            # birth value (f at the maximum) of the k most persistent, ordered by persistence
            o = np.argsort(pers)[::-1][:k]; b = births[o]; b = np.pad(b, (0, k - len(b)), constant_values=np.median(f))
            out[f"persb_{fname}_{RG}"] = b
    tic("persistence", t0)
    out["lam"] = lam[:64] if len(lam) >= 64 else np.pad(lam, (0, 64 - len(lam)), constant_values=lam[-1])
    return out

if __name__ == "__main__":
    for set_ in sys.argv[1:]:
        files = sorted(glob.glob(f"/tmp/study/eig/{set_}/*.npz"))
        res = {}
        names = []
        for f in files:
            z = np.load(f); o = feats(z)
            names.append(os.path.basename(f)[:-4])
            for k, v in o.items(): res.setdefault(k, []).append(v)
        joint = {k: res.pop(k) for k in list(res) if k.startswith("rawjoint")}
        arr = {k: np.array(v) for k, v in res.items()}
        # joint histograms: fixed edges (quantiles of the pooled values of this set are NOT used;
        # fixed constants, same for every set: log10 D in [-2.0, 0.2] for t<=0.1, [-1.5, 0.5] otherwise)
        np.savez(f"/tmp/study/feat_{set_}.npz", names=np.array(names), **arr)
        import pickle; pickle.dump(joint, open(f"/tmp/study/joint_{set_}.pkl", "wb"))
        print(set_, len(names), {k: round(float(np.median(v)) * 1e3, 2) for k, v in TIMES.items()}, "ms median")
