import numpy as np
from score import *
from tradeoff import combo, MEDS
def pc(X, lab):
    D = ((X[:, None] - X[None]) ** 2).sum(-1); out = {}
    for i in range(len(lab)):
        c = (lab == lab[i]).sum() - 1; o = np.argsort(D[i], kind="stable"); o = o[o != i][:c]
        out.setdefault(lab[i], []).append((lab[o] == lab[i]).mean())
    return {k: round(float(np.mean(v)), 3) for k, v in out.items()}
for s in ("shrec10", "tosca"):
    lab = SETS[s]["labels"]; m = SETS[s]["clean"]
    print(s, "hybrid", pc(SETS[s]["H"][m], lab[m]))
    for parts in ([("joint:6x0.03_0.3", None, 0.5)], [("sdgdm_log", 16, 1.0)]):
        for name, n, w in parts: MEDS[(name, n)] = median_scale(name, n)
        print(s, parts, pc(combo(parts, s)[m], lab[m]))
