from tradeoff import *
W = (0.25, 0.35, 0.5, 0.75, 1.0)
for c, n in (("sdgdmW_log", 16), ("sdgdmW_log", 24), ("joint:6x0.1_eccB", None), ("joint:6x0.03_eccB", None), ("joint:4x0.03_0.3", None), ("joint:6x0.03_0.3", None)):
    run([[(c, n, w)] for w in W], "")
