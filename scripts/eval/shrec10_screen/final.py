#!/usr/bin/env python3
"""The recommended variant against today's hybrid, with the exact block scale factors."""
from tradeoff import *
for name, n in (("tdq0.3", 24), ("tdq0.3", 16), ("cond0.1_0.3_G16", None), ("cnt:ecc:23", None), ("joint:6x0.03_0.3", None), ("sjoint:6x0.03_0.3", None), ("sdgdmW_log", 16)):
    med = median_scale(name, n); print(f"{name} n={n}: pooled median distance of block/sqrt(dim) = {med:.4f}; factor at w=0.5: {0.5*TDMED/med:.4f}")
r = evaluate(lambda s: SETS[s]["H"]); print("| hybrid today |", fmt(r, 0), "| train", fmt(r, 1), "| held", fmt(r, 2))
MEDS.clear()
run([[("tdq0.3", 24, 0.5)]], "recommended TD80+spec24+tdq0.3(24) w0.5")
