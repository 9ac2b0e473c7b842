from tradeoff import *
W = (0.25, 0.5, 1.0, 1.5)
for c in ("cnt:ecc:23", "cnt:ecc:3", "cnt:ecc,eccB:23", "cnt:ecc,H0.2:23"):
    run([[(c, None, w)] for w in W], "")
for w in (0.5, 1.0):
    for w2 in (0.35, 0.5, 0.75):
        run([[("cnt:ecc:23", None, w), ("joint:6x0.03_0.3", None, w2)]], "pair")
