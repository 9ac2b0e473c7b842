from tradeoff import *
W = (0.25, 0.5, 1.0, 1.5, 2.0)
for c in ("cnt:ecc:123", "cnt:ecc,H0.1:123", "cnt:eccB:123"):
    run([[(c, None, w)] for w in W], "")
for w in (0.5, 1.0):
    for w2 in (0.35, 0.5, 0.75):
        run([[("cnt:ecc:123", None, w), ("joint:6x0.03_0.3", None, w2)]], "pair")
        run([[("cnt:ecc:123", None, w), ("sdgdmW_log", 16, w2)]], "pair")
