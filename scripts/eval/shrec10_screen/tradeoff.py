#!/usr/bin/env python3
"""Trade-off curves: hybrid (TD 128-24-n + 0.4 log-Weyl 24) + w * block(s), w up to large values."""
import sys
import numpy as np
from score import *
TDMED = 0.30
def combo(parts, s):
    # parts: list of (name, n, w); n None for fixed-size blocks
    blocks = []
    for name, n, w in parts:
        B = block(s, name, n); blocks.append(w * TDMED / MEDS[(name, n)] * B)
    nn = sum(b.shape[1] for b in blocks)
    return np.hstack([td_of(s, 128 - 24 - nn), spec_of(s)] + blocks)
MEDS = {}
def run(parts_list, label):
    for parts in parts_list:
        for name, n, w in parts:
            if (name, n) not in MEDS: MEDS[(name, n)] = median_scale(name, n)
        r = evaluate(lambda s: combo(parts, s))
        tr = np.mean([r[sc][1] for sc, *_ in SCOPES]); ho = np.mean([r[sc][2] for sc, *_ in SCOPES])
        print(f"| {label} {[(a, b, c) for a, b, c in parts]} | all {fmt(r,0)} | train {fmt(r,1)} | held {fmt(r,2)} |", flush=True)
if __name__ == "__main__":
    W = (0.5, 1.0, 1.5, 2.0, 3.0)
    for c, n in (("sdgdm_log", 16), ("sdgdm_log", 32), ("joint:6x0.03_0.3", None), ("joint:6x0.03_0.1", None), ("cond0.03_0.1_G16", None), ("cond0.1_0.3_G16", None), ("tdq0.3", 24), ("eccD0.02_log", 16)):
        run([[(c, n, w)] for w in W], "")
    for w in (0.5, 1.0, 1.5):
        for w2 in (0.5, 1.0, 1.5):
            run([[("sdgdm_log", 16, w), ("joint:6x0.03_0.3", None, w2)]], "pair")
