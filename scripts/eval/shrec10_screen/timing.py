"""Per-block Python cost on one 5k-vertex TOSCA mesh (one core)."""
import time, numpy as np, scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra
from features import wquant, persistence
z = np.load("/tmp/study/eig/tosca5k/cat0.npz"); lam = z["lam"]; phi = z["phi"].astype(float); m = z["m"]; D = z["D"].astype(float); fps = z["fps"]
P = phi[:, 1:32]; L = np.maximum(lam[1:32], 1.0)
def T(f, n=20):
    t = time.perf_counter()
    for _ in range(n): f()
    return (time.perf_counter() - t) / n * 1e3
print("N =", len(m))
print("tdq0.3 (H diag at a 2nd time + log + weighted quantiles): %.2f ms" % T(lambda: wquant(np.log10(4*np.pi*0.3*((P**2) @ np.exp(-L*0.3))), m, 24)))
def cond():
    a = np.log10(4*np.pi*0.1*((P**2) @ np.exp(-L*0.1))); b = np.log10(4*np.pi*0.3*((P**2) @ np.exp(-L*0.3)))
    o = np.argsort(a); c = np.cumsum(m[o]); c /= c[-1]; g = np.minimum((c*16).astype(int), 15)
    return np.bincount(g, m[o]*b[o], 16) / np.bincount(g, m[o], 16)
print("cond0.1_0.3 (16 conditional means): %.2f ms" % T(cond))
print("eccB quantiles: %.2f ms" % T(lambda: wquant(np.log((P**2) @ (1/L**2) + (1/L**2).sum()), m)))
def gps():
    rng = np.random.default_rng(0); S = rng.choice(len(m), 512, p=m/m.sum()); Y = P[S]/L
    g = (Y**2).sum(1); d = np.maximum(g[:, None]+g[None]-2*Y@Y.T, 0)[np.triu_indices(512, 1)]
    return wquant(np.sqrt(d), np.ones_like(d))
print("GPS biharmonic D2 (512 pts, 131k pairs): %.2f ms" % T(gps))
print("SD-GDM eigvalsh 200x200: %.2f ms" % T(lambda: np.linalg.eigvalsh(D[:, fps])))
Gs = D[:, fps]; ecc = (D * m).sum(1)
print("persistence (python union-find, 200 samples): %.2f ms" % T(lambda: persistence(ecc, Gs < 0.15), 5))
