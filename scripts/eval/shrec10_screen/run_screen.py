#!/usr/bin/env python3
"""Screen every candidate: alone, and in the hybrid with a train-class grid."""
import sys
import numpy as np
from score import *

CANDS = ["eccB_sqrt", "eccB_log", "eccC_sqrt", "eccC_log", "eccD0.02_log", "eccD0.05_log",
         "gpsB_sqrt", "gpsB_log", "gpsC_sqrt", "gpsC_log", "gpsD0.02_sqrt", "gpsD0.02_log", "gpsD0.05_sqrt", "gpsD0.05_log",
         "cond0.1_0.3_G16", "cond0.1_1.0_G16", "cond0.03_0.3_G16", "cond0.03_0.1_G16",
         "joint:6x0.1_0.3", "joint:6x0.1_1.0", "joint:6x0.03_0.3", "joint:6x0.03_0.1",
         "tdq0.3", "tdq1.0", "geoD2", "geoEcc", "geoEcc_log", "sdgdm_log", "sdgdm_rel"]
if len(sys.argv) > 1: CANDS = sys.argv[1:]
TDMED = 0.30
import os
W = tuple(float(x) for x in os.environ.get('W', '0.1,0.2,0.35,0.5,0.75,1.0,1.5').split(','))
base = evaluate(lambda s: SETS[s]["H"])
print("held out:", {s: sorted(h) for s, h in HELD.items()})
print("\n| candidate | alone all: psb | shrec10 | mix | clean | mean | hybrid best (n,w) | train psb | shrec10 | mix | clean | mean | held psb | shrec10 | mix | clean | mean | all-classes psb | shrec10 | mix | clean | mean |")
print(f"| hybrid today | {fmt(base,0)} | - | {fmt(base,1)} | {fmt(base,2)} | {fmt(base,0)} |")
summary = []
for c in CANDS:
    alone = evaluate(lambda s: block(s, c))
    best = None
    for n in (16, 24, 32):
        if (c.startswith("cond") or c.startswith("joint") or c.startswith("cnt") or c.startswith("pers")) and n != 16: continue
        try:
            med = median_scale(c, n if not (c.startswith("cond") or c.startswith("joint") or c.startswith("cnt") or c.startswith("pers")) else None)
        except Exception as e:
            print(c, n, e); continue
        nn = n
        for w in W:
            def make(s, n=n, w=w, med=med):
                B = block(s, c, n if not (c.startswith("cond") or c.startswith("joint") or c.startswith("cnt") or c.startswith("pers")) else None)
                return np.hstack([td_of(s, 128 - 24 - B.shape[1]), spec_of(s), w * TDMED / med * B])
            r = evaluate(make)
            tr = np.mean([r[sc][1] for sc, *_ in SCOPES])
            if best is None or tr > best[0]: best = (tr, n, w, r)
    tr, n, w, r = best
    print(f"| {c} | {fmt(alone,0)} | {n},{w} | {fmt(r,1)} | {fmt(r,2)} | {fmt(r,0)} |", flush=True)
    summary.append((tr, c, n, w))
print("\nby train mean:")
for tr, c, n, w in sorted(summary, reverse=True): print(f"  {tr:.4f} {c} n={n} w={w}")
print("joint edges:", JOINT_EDGES)
