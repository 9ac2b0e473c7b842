#!/usr/bin/env python3
"""The study behind the hybrid default (docs/EVALUATION.md, "The hybrid descriptor").

Reads the `vectors.jsonl` that `scripts/eval/hybrid_study.sh` makes (td-ms at five heat
times, ShapeDNA n = 63 and D2 of every shape of tosca5k clean + NR 0.008, shrec10 and
psb_train, all from one gated eigensolve per mesh) and scores, with numpy only:
  1. each block alone (TD quantiles, the log-Weyl spectrum log(lambda_i A / (4 pi i)),
     sqrt-D2), then the blocks together;
  2. the grid over the spectrum block's size `dna` and weight `wdna`, scored on the
     training classes only (every third class of each set, in sorted order, held out),
     with the held-out classes' figures beside it.
FT is the first-tier of `tdsearch eval` (the query left out, every shape ranked).

usage: scripts/eval/hybrid_study.py DIR   (DIR holds psb/, shrec10/, tosca/ from the .sh)
"""
import json
import sys

import numpy as np

DIR = sys.argv[1] if len(sys.argv) > 1 else "eval-out/hybrid"
SETS = {"psb_train": "psb", "shrec10": "shrec10", "tosca_mix": "tosca"}


def load(sub):
    vec, cls = {}, {}
    for line in open(f"{DIR}/{sub}/vectors.jsonl"):
        r = json.loads(line)
        key = (r["item"], r["noise"])
        cls[key] = r["class"]
        parts = r["descriptor"].split("/")
        name = parts[0]
        if name == "td-ms":
            name = "td" + next(p for p in parts if p.startswith("t="))[2:]
        vec.setdefault(name, {})[key] = r.get("values")
    keys = sorted(cls)
    return (
        keys,
        np.array([cls[k] for k in keys]),
        {n: np.array([v[k] for k in keys], dtype=float) for n, v in vec.items()},
    )


DATA = {s: load(sub) for s, sub in SETS.items()}


def scopes():
    """(name, labels, vectors, mask of the ranked shapes)"""
    for s, (keys, labels, vec) in DATA.items():
        yield s, labels, vec, np.ones(len(keys), bool)
        if s == "tosca_mix":
            yield "tosca_clean", labels, vec, np.array([k[1] == 0 for k in keys])


def first_tier(X, labels, queries, database):
    D = np.sqrt(((X[:, None, :] - X[None, :, :]) ** 2).sum(-1))
    out = []
    for i in np.where(queries)[0]:
        cand = np.where(database)[0]
        cand = cand[cand != i]
        c = (labels[cand] == labels[i]).sum()
        if c == 0:
            continue
        top = cand[np.argsort(D[i, cand], kind="stable")][:c]
        out.append((labels[top] == labels[i]).mean())
    return float(np.mean(out))


def td_block(vec, t, n):
    q = vec["td" + t]
    grid = (np.arange(n) + 0.5) / n
    return np.array([np.interp(grid, (np.arange(128) + 0.5) / 128, r) for r in q]) / np.sqrt(n)


def dna_block(vec, m):
    # shapedna stores lambda_i A / i; the hybrid's block is log(lambda_i A / (4 pi i))
    g = np.log(np.maximum(vec["shapedna"][:, :m], 1e-300) / (4 * np.pi))
    return np.clip(g, -5, 5) / np.sqrt(m)


def d2_block(vec, n):
    return np.sqrt(vec["d2"].reshape(len(vec["d2"]), n, -1).sum(-1)) / np.sqrt(n)


def score(make, heldout=None):
    res = {}
    for s, labels, vec, mask in scopes():
        X = make(vec)
        if heldout is None:
            res[s] = first_tier(X, labels, mask, mask)
        else:
            h = np.array([c in heldout[s] for c in labels])
            res[s] = (first_tier(X, labels, mask & ~h, mask), first_tier(X, labels, mask & h, mask))
    return res


def row(label, res):
    vals = list(res.values())
    print(f"| {label} | " + " | ".join(f"{v:.3f}" for v in vals) + f" | {np.mean(vals):.3f} |")


names = [s for s, *_ in scopes()]
print("## 1. Blocks alone and together (all classes)\n")
print("| descriptor | " + " | ".join(names) + " | mean |")
print("|---" * (len(names) + 2) + "|")
row("td-ms t=0.1 (128 quantiles)", score(lambda v: td_block(v, "0.1", 128)))
row("td-ms t=0.05", score(lambda v: td_block(v, "0.05", 128)))
for m in (12, 24, 63):
    row(f"log-Weyl spectrum, {m} eigenvalues", score(lambda v, m=m: dna_block(v, m)))
row("shapedna (lambda_i A / i, 63)", score(lambda v: v["shapedna"][:, :63]))
row("sqrt-D2, 32 bins", score(lambda v: d2_block(v, 32)))
row("d2 (128 bins)", score(lambda v: v["d2"]))
for w in (0.25, 0.5, 1.0):
    row(
        f"hybrid + {w} sqrt-D2 32 (td-ms 72 + 0.4 log-Weyl 24 + D2)",
        score(lambda v, w=w: np.hstack([td_block(v, "0.1", 72), 0.4 * dna_block(v, 24), w * d2_block(v, 32)])),
    )
row("td-ms t=0.05 + t=0.2, 64 each", score(lambda v: np.hstack([td_block(v, "0.05", 64), td_block(v, "0.2", 64)])))
row("**hybrid: td-ms 104 + 0.4 log-Weyl 24**", score(lambda v: np.hstack([td_block(v, "0.1", 104), 0.4 * dna_block(v, 24)])))

heldout = {}
for s, labels, _, _ in scopes():
    heldout[s] = set(sorted(set(labels))[2::3])
print("\n## 2. Grid on the training classes (held out: "
      + "; ".join(f"{s}: {', '.join(sorted(h))}" for s, h in heldout.items() if s != "tosca_mix")
      + ")\n")
print("| dna | wdna | " + " | ".join(f"{n} train" for n in names) + " | train mean | held-out mean |")
print("|---" * (len(names) + 4) + "|")
grid = []
for m in (8, 16, 24, 32, 48):
    for w in (0.2, 0.3, 0.4, 0.5, 0.6, 0.8):
        res = score(lambda v, m=m, w=w: np.hstack([td_block(v, "0.1", 128 - m), w * dna_block(v, m)]), heldout)
        tr = np.mean([a for a, _ in res.values()])
        ho = np.mean([b for _, b in res.values()])
        print(f"| {m} | {w} | " + " | ".join(f"{a:.3f}" for a, _ in res.values()) + f" | {tr:.3f} | {ho:.3f} |")
        grid.append((tr, ho, m, w))
print("\nbest five on the training classes (train mean, held-out mean):")
for tr, ho, m, w in sorted(grid, reverse=True)[:5]:
    print(f"  dna={m} wdna={w}: {tr:.4f} {ho:.4f}")
