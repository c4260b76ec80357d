#!/usr/bin/env python3
"""Counts of docs/results.md, "Ten maps, each turned eight ways", from the JSON rows of
`gleam-sim estimator-error --yaw-shifts ... --json FILE` (unrounded).

usage: python3 turns-counts.py estimator-error-turns-all.json
"""
import collections
import json
import sys

SIX = {"apartment", "bridge", "hall", "lab", "park", "warehouse"}


def main(path):
    cfg = collections.defaultdict(dict)
    for r in json.load(open(path)):
        cfg[(r["map"], r["views"], r["capture"])][r["method"]] = r["error"]
    base = lambda k: k[0].split("+")[0]
    turn = lambda k: int(k[0].split("+")[1]) if "+" in k[0] else 0
    above = lambda a, b, f: a[f] > b[f]
    worse = lambda c, m: above(c[m], c["plain"], "log_rmse") or above(c[m], c["plain"], "sh_max_rel")

    print("| turn (columns) | six maps: fast above plain | reference | four other maps: fast above plain | reference |")
    print("|---|---|---|---|---|")
    for t in sorted({turn(k) for k in cfg}):
        six = [c for k, c in cfg.items() if turn(k) == t and base(k) in SIX]
        other = [c for k, c in cfg.items() if turn(k) == t and base(k) not in SIX]
        print(f"| {t} | {sum(worse(c, 'fast') for c in six)} of {len(six)} | {sum(worse(c, 'reference') for c in six)} "
              f"| {sum(worse(c, 'fast') for c in other)} of {len(other)} | {sum(worse(c, 'reference') for c in other)} |")
    print()
    print("| map, capture | configurations | fast above plain: log | SH | either | reference above plain: either "
          "| fast above reference: log | SH |")
    print("|---|---|---|---|---|---|---|---|")
    total = collections.Counter()
    for m in sorted({base(k) for k in cfg}):
        for cap, name in (("Hdr", "HDR"), ("Ldr", "8-bit"), ("Mixed", "mixed")):
            sel = [c for k, c in cfg.items() if base(k) == m and k[2] == cap]
            if not sel:
                continue
            vals = [
                len(sel),
                sum(above(c["fast"], c["plain"], "log_rmse") for c in sel),
                sum(above(c["fast"], c["plain"], "sh_max_rel") for c in sel),
                sum(worse(c, "fast") for c in sel),
                sum(worse(c, "reference") for c in sel),
                sum(above(c["fast"], c["reference"], "log_rmse") for c in sel),
                sum(above(c["fast"], c["reference"], "sh_max_rel") for c in sel),
            ]
            for i, v in enumerate(vals):
                total[i] += v
            print(f"| {m}, {name} | " + " | ".join(map(str, vals)) + " |")
    print("| all | " + " | ".join(str(total[i]) for i in range(7)) + " |")
    print()
    excess = sorted(((c["fast"]["sh_max_rel"] / c["reference"]["sh_max_rel"] - 1, k, c["fast"]["sh_max_rel"],
                      c["reference"]["sh_max_rel"]) for k, c in cfg.items() if c["reference"]["sh_max_rel"] > 0))
    print("largest SH excess of fast over reference:")
    for e in excess[-6:]:
        print(f"  {e[1]}: {e[2]:.4f} against {e[3]:.4f} ({100 * e[0]:+.1f} %)")
    print("largest SH shortfall:")
    for e in excess[:3]:
        print(f"  {e[1]}: {e[2]:.4f} against {e[3]:.4f} ({100 * e[0]:+.1f} %)")


if __name__ == "__main__":
    main(sys.argv[1])
