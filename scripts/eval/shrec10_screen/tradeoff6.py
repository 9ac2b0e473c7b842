from tradeoff import *
import itertools
best = []
for wc, wj, wt in itertools.product((0, 0.25, 0.5), (0, 0.25, 0.35, 0.5), (0, 0.5)):
    parts = []
    if wc: parts.append(("cnt:ecc:23", None, wc))
    if wj: parts.append(("joint:6x0.03_0.3", None, wj))
    if wt: parts.append(("tdq0.3", 16, wt))
    if not parts: continue
    run([parts], "combo")
