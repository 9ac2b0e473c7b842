#!/usr/bin/env python3
"""Screen candidate blocks: FT alone and inside the hybrid (TD n + 0.4 log-Weyl 24 + w * block),
grid chosen on train classes (every third sorted class of each set held out).
Needs /tmp/study/rs_*/vectors.jsonl (tdsearch eval -d hybrid) and feat_*.npz (features.py)."""
import json, sys, pickle, itertools
import numpy as np

def load_rs(path):
    out = {}
    for line in open(path):
        r = json.loads(line); out[(r["item"], r["noise"])] = (r["class"], np.array(r["values"]))
    return out

RS = {"psb_train": load_rs("/tmp/study/rs_psb/vectors.jsonl"),
      "shrec10": load_rs("/tmp/study/rs_shrec10/vectors.jsonl"),
      "tosca": load_rs("/tmp/study/rs_tosca/vectors.jsonl")}

def load_feat(set_):
    z = np.load(f"/tmp/study/feat_{set_}.npz")
    names = list(z["names"]); F = {k: z[k] for k in z.files if k != "names"}
    J = pickle.load(open(f"/tmp/study/joint_{set_}.pkl", "rb"))
    return names, F, J

SETS = {}
for s, fs in (("psb_train", [("psb_train_auto", 0.0)]), ("shrec10", [("shrec10", 0.0)]),
              ("tosca", [("tosca5k", 0.0), ("tosca_noisy", 0.008)])):
    keys, F, J = [], {}, {}
    for fset, noise in fs:
        names, f, j = load_feat(fset)
        keys += [(n if noise == 0 else f"{n}+nr{noise}", noise) for n in names]
        for k, v in f.items(): F.setdefault(k, []).append(v)
        for k, v in j.items(): J.setdefault(k, []).extend(v)
    F = {k: np.concatenate(v) for k, v in F.items()}
    rs = RS["tosca" if s == "tosca" else s]
    ok = [i for i, k in enumerate(keys) if k in rs]
    miss = [k for k in rs if k not in set(keys)]
    if miss: print(s, "missing in python features (ranked with zero block):", miss[:5], len(miss))
    allkeys = sorted(rs)
    idx = {k: i for i, k in enumerate(keys)}
    labels = np.array([rs[k][0] for k in allkeys])
    H = np.array([rs[k][1] for k in allkeys])
    Fa = {}
    for k, v in F.items():
        A = np.zeros((len(allkeys),) + v.shape[1:])
        for i, kk in enumerate(allkeys):
            if kk in idx: A[i] = v[idx[kk]]
        Fa[k] = A
    Ja = {k: [v[idx[kk]] if kk in idx else None for kk in allkeys] for k, v in J.items()}
    clean = np.array([k[1] == 0 for k in allkeys])
    SETS[s] = dict(keys=allkeys, labels=labels, H=H, F=Fa, J=Ja, clean=clean)

SCOPES = [("psb_train", "psb_train", None), ("shrec10", "shrec10", None),
          ("tosca_mix", "tosca", None), ("tosca_clean", "tosca", "clean")]
HELD = {s: set(sorted(set(SETS[s]["labels"]))[2::3]) for s in SETS}

def ft(X, labels, queries, database):
    D = ((X[:, None, :] - X[None, :, :]) ** 2).sum(-1)
    out = []
    for i in np.where(queries)[0]:
        cand = np.where(database)[0]; cand = cand[cand != i]
        c = (labels[cand] == labels[i]).sum()
        if c == 0: continue
        top = cand[np.argsort(D[i, cand], kind="stable")][:c]
        out.append((labels[top] == labels[i]).mean())
    return float(np.mean(out))

def evaluate(make):
    """make(setname) -> matrix; returns {scope: (all, train, held)}"""
    res = {}
    cache = {}
    for sc, s, sub in SCOPES:
        d = SETS[s]
        if s not in cache: cache[s] = make(s)
        X = cache[s]; lab = d["labels"]
        mask = d["clean"] if sub else np.ones(len(lab), bool)
        h = np.array([c in HELD[s] for c in lab])
        res[sc] = (ft(X, lab, mask, mask), ft(X, lab, mask & ~h, mask), ft(X, lab, mask & h, mask))
    return res

def td_of(s, n):
    q = SETS[s]["H"][:, :104] * np.sqrt(104)
    grid = (np.arange(n) + 0.5) / n
    return np.array([np.interp(grid, (np.arange(104) + 0.5) / 104, r) for r in q]) / np.sqrt(n)

def spec_of(s):
    return SETS[s]["H"][:, 104:]

def resample(B, n):
    """a quantile-function block (columns = increasing probabilities) resampled to n columns"""
    d = B.shape[1]
    if d == n: return B
    grid = (np.arange(n) + 0.5) / n
    return np.array([np.interp(grid, (np.arange(d) + 0.5) / d, r) for r in B])

# fixed edges of the joint histograms (constants; printed)
def soft_hist(x, y, w, nb, edges):
    """bilinear (tent) binning onto nb x nb bin centres over the fixed edges, values clamped"""
    H = np.zeros((nb, nb))
    def coord(v, e):
        u = (np.clip(v, e[0], e[1]) - e[0]) / (e[1] - e[0]) * nb - 0.5
        u = np.clip(u, 0, nb - 1); i0 = np.minimum(np.floor(u).astype(int), nb - 2); f = u - i0
        return i0, f
    i, fx = coord(x, edges[0]); j, fy = coord(y, edges[1])
    for di, wx in ((0, 1 - fx), (1, fx)):
        for dj, wy in ((0, 1 - fy), (1, fy)):
            np.add.at(H, (i + di, j + dj), w * wx * wy)
    return H

def joint_hist(s, name, nb, edges, soft=False):
    if soft:
        out = []
        for a in SETS[s]["J"][name]:
            if a is None: out.append(np.zeros(nb * nb)); continue
            h = soft_hist(a[:, 0].astype(float), a[:, 1].astype(float), a[:, 2].astype(float), nb, edges)
            out.append(np.sqrt(h.ravel() / h.sum()))
        return np.array(out)
    out = []
    for a in SETS[s]["J"][name]:
        if a is None: out.append(np.zeros(nb * nb)); continue
        x = np.clip(a[:, 0], edges[0][0], edges[0][1] - 1e-9); y = np.clip(a[:, 1], edges[1][0], edges[1][1] - 1e-9)
        h, _, _ = np.histogram2d(x, y, bins=nb, range=edges, weights=a[:, 2])
        out.append(np.sqrt(h.ravel() / h.sum()))
    return np.array(out)

JOINT_EDGES = {}
def joint_edges(name):
    if name not in JOINT_EDGES:
        vals = np.concatenate([np.concatenate([a[:, :2] for a in SETS[s]["J"][name] if a is not None]) for s in SETS])
        JOINT_EDGES[name] = [tuple(np.round(np.percentile(vals[:, c], [1, 99]), 2)) for c in (0, 1)]
    return JOINT_EDGES[name]

def block(s, name, n=None):
    """raw candidate block, quantile blocks resampled to n, divided by sqrt(dim)"""
    if name.startswith("sjoint"):
        _, rest = name.split(":")
        nb = int(rest.split("x")[0]); jn = rest.split("x")[1]
        B = joint_hist(s, "rawjoint" + jn, nb, joint_edges("rawjoint" + jn), soft=True)
    elif name.startswith("joint"):
        _, rest = name.split(":")
        nb = int(rest.split("x")[0]); jn = rest.split("x")[1]
        B = joint_hist(s, "rawjoint" + jn, nb, joint_edges("rawjoint" + jn))
    elif name.startswith("cnt:"):
        # cnt:f1,f2:cols  e.g. cnt:ecc,H0.1:123  (log counts of local maxima, radii 0.1,0.2,0.3,0.5 -> cols 0..3)
        _, fl, cols = name.split(":")
        B = np.hstack([SETS[s]["F"]["cnt_" + f][:, [int(c) for c in cols]] for f in fl.split(",")])
    elif name.startswith("sdgdm"):
        B = SETS[s]["F"][name][:, : (n or 32)]
    elif name.startswith("cond"):
        B = SETS[s]["F"][name]
    else:
        B = SETS[s]["F"][name]
        if n: B = resample(B, n)
    return B / np.sqrt(B.shape[1])

def median_scale(name, n=None):
    """pooled median inter-shape distance (mean over psb, shrec10, tosca clean of each set's median)"""
    meds = []
    for s in SETS:
        B = block(s, name, n)
        if s == "tosca": B = B[SETS[s]["clean"]]
        D = np.sqrt(((B[:, None] - B[None]) ** 2).sum(-1)); meds.append(np.median(D[np.triu_indices(len(B), 1)]))
    return float(np.mean(meds))

def fmt(res, col):
    v = [res[sc][col] for sc, *_ in SCOPES]
    return " | ".join(f"{x:.3f}" for x in v) + f" | {np.mean(v):.3f}"

if __name__ == "__main__":
    cands = sys.argv[1:] or None
    base = evaluate(lambda s: SETS[s]["H"])
    print("scopes:", [sc for sc, *_ in SCOPES]); print("held out:", {s: sorted(h) for s, h in HELD.items()})
    print(f"| hybrid (Rust vectors) | all {fmt(base,0)} | train {fmt(base,1)} | held {fmt(base,2)} |")
