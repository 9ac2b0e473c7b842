from tradeoff import *
W = (0.25, 0.5, 0.75, 1.0, 1.5)
for c in ("pers_ecc_0.15", "pers_ecc_0.25", "persb_ecc_0.15", "pers_eccB_0.15", "pers_H0.1_0.15"):
    run([[(c, None, w)] for w in W], "")
