#!/usr/bin/env python3
"""Markdown tables for docs/EVALUATION.md from the metrics.json files `tdsearch eval` writes
(plain json, no dependencies; nothing is recomputed here).

  tables.py [eval-out/metrics.json] [ID,ID,...]   the tosca5k table: every run of every test
  tables.py --shared eval-out/shared              FT / NN and failures of every descriptor on
                                                  every set (scripts/eval/shared_sets.sh)
  tables.py --ablation eval-out/ablation/metrics.json   the td-ms ablation (scripts/eval/ablation.sh)

FT train / FT held-out are the `train_queries` / `heldout_queries` scopes: those classes'
shapes as queries against the whole database. Metrics count a shape without a descriptor as
a miss (`all`); runs of metrics.json version 1 (held-out ranked among itself) show "-".
"""
import json, os, sys

ORDER = ["hybrid", "td-ms", "td", "td-paper", "shapedna", "d2", "evd"]
SETTINGS = ["clean", "mix-clean+0.001", "mix-clean+0.008", "mix-clean+0.001+0.008"]


def runs_of(path):
    with open(path) as fh:
        return json.load(fh)["runs"]


def f(x):
    return "-" if x is None else f"{x:.3f}"


def ft(run, scope="all", key="ft"):
    return run.get("classes", {}).get(scope, {}).get("mean", {}).get(key)


def main_table(path, want):
    runs = runs_of(path)
    n = {s: next((r["items"] for r in runs if r["setting"] == s), "?") for s in SETTINGS}
    title = {"clean": f"clean ({n['clean']})", "mix-clean+0.001": f"test 1: clean + NR 0.001 ({n['mix-clean+0.001']})",
             "mix-clean+0.008": f"test 2: clean + NR 0.008 ({n['mix-clean+0.008']})",
             "mix-clean+0.001+0.008": f"test 3: all three ({n['mix-clean+0.001+0.008']})"}
    order = {x: i for i, x in enumerate(ORDER)}
    print("| test | descriptor | NN | FT | ST | E | DCG | mAP | FT train queries | FT held-out queries |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for s in sorted({r["setting"] for r in runs}, key=lambda x: SETTINGS.index(x) if x in SETTINGS else 99):
        rs = [r for r in runs if r["setting"] == s and (want is None or r["descriptor"] in want)]
        rs.sort(key=lambda r: (order.get(r["name"], 99), r["descriptor"]))
        for r in rs:
            m = r["classes"]["all"]["mean"]
            name = f"**{r['name']}**" if r["name"] == "hybrid" else r["name"]
            print(f"| {title.get(s, s)} | {name} | {f(m['nn'])} | {f(m['ft'])} | {f(m['st'])} | {f(m['e'])} | "
                  f"{f(m['dcg'])} | {f(m['map'])} | {f(ft(r, 'train_queries'))} | {f(ft(r, 'heldout_queries'))} |")


def shared_table(root):
    cols = [("tosca5k", "clean", "tosca5k clean"), ("tosca5k", "mix-clean+0.008", "tosca5k + NR 0.008 mixed"),
            ("shrec10", "clean", "shrec10"), ("psb_train", "clean", "psb_train")]
    runs = {}
    for d, setting, _ in cols:
        p = os.path.join(root, d, "metrics.json")
        if not os.path.exists(p):
            sys.exit(f"no {p}: run scripts/eval/shared_sets.sh first")
        for r in runs_of(p):
            if r["setting"] == setting:
                runs[(d, setting, r["name"])] = r
    sizes = [next((r["items"] for (d2, s2, _), r in runs.items() if (d2, s2) == (d, s)), "?") for d, s, _ in cols]
    head = " | ".join(f"{t} ({n}) FT / NN / failed" for (_, _, t), n in zip(cols, sizes))
    print(f"| descriptor | {head} |")
    print("|---|" + "---|" * len(cols))
    for name in ORDER:
        cells = []
        for d, s, _ in cols:
            r = runs.get((d, s, name))
            if r is None:
                cells.append("-")
                continue
            cells.append(f"{f(ft(r))} / {f(ft(r, key='nn'))} / {r.get('failed', '-')}")
        print(f"| {name} | " + " | ".join(cells) + " |")
    print()
    print("Over the described shapes alone (FT):")
    print()
    print("| descriptor | " + " | ".join(t for _, _, t in cols) + " |")
    print("|---|" + "---|" * len(cols))
    for name in ORDER:
        cells = [f(ft(runs[(d, s, name)], "described")) if (d, s, name) in runs else "-" for d, s, _ in cols]
        print(f"| {name} | " + " | ".join(cells) + " |")


def ablation_table(path):
    runs = runs_of(path)
    by = {(r["descriptor"], r["setting"]): r for r in runs}
    ids = []
    for r in runs:
        if r["descriptor"] not in ids:
            ids.append(r["descriptor"])
    print("| descriptor id | clean NN | clean FT | FT train queries | FT held-out queries | mix .008 FT |")
    print("|---|---|---|---|---|---|")
    for i in ids:
        c, m = by.get((i, "clean")), by.get((i, "mix-clean+0.008"))
        get = lambda r, *a: None if r is None else ft(r, *a)
        print(f"| `{i}` | {f(get(c, 'all', 'nn'))} | {f(get(c))} | {f(get(c, 'train_queries'))} | "
              f"{f(get(c, 'heldout_queries'))} | {f(get(m))} |")


if __name__ == "__main__":
    a = sys.argv[1:]
    if a[:1] == ["--shared"]:
        shared_table(a[1] if len(a) > 1 else "eval-out/shared")
    elif a[:1] == ["--ablation"]:
        ablation_table(a[1] if len(a) > 1 else "eval-out/ablation/metrics.json")
    else:
        main_table(a[0] if a else "eval-out/metrics.json", a[1].split(",") if len(a) > 1 else None)
