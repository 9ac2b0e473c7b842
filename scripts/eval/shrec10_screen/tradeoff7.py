from tradeoff import *
W = (0.25, 0.35, 0.5, 0.75, 1.0)
for c in ("sjoint:6x0.03_0.3", "sjoint:5x0.03_0.3", "sjoint:8x0.03_0.3", "sjoint:6x0.1_0.3"):
    print("alone", c, fmt(evaluate(lambda s: block(s, c)), 0))
    run([[(c, None, w)] for w in W], "")
