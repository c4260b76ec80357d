#!/usr/bin/env python3
"""Figures of docs/results.md, "The irradiance of the blend of the views": stop 35's rows against stop 34's,
from the JSON rows of `gleam-sim estimator-error --yaw-shifts ... --json FILE` (unrounded).

usage: python3 blend-compare.py estimator-error-turns-all-stop34.json estimator-error-turns-all-stop36.json
"""
import collections
import json
import statistics
import sys

# The turns stop 35's choices were made on; the others are held out.
CHOSEN_ON = {146, 438}


def load(path):
    cfg = collections.defaultdict(dict)
    for r in json.load(open(path)):
        cfg[(r["map"], r["views"], r["capture"])][r["method"]] = r["error"]
    return cfg


def turn(k):
    return int(k[0].split("+")[1]) if "+" in k[0] else 0


def main(old_path, new_path):
    old, new = load(old_path), load(new_path)
    assert old.keys() == new.keys(), "the two runs must hold the same configurations"
    same = all(old[k]["plain"] == new[k]["plain"] and old[k]["reference"] == new[k]["reference"] for k in new)
    log_same = all(old[k]["fast"]["log_rmse"] == new[k]["fast"]["log_rmse"] for k in new)
    one_same = all(old[k]["fast"] == new[k]["fast"] for k in new if k[1] == 1)
    print(f"plain and reference rows unchanged: {same}; fast's log error unchanged: {log_same}; "
          f"fast's one-view rows unchanged: {one_same}")
    sh = lambda c, m: c[m]["sh_max_rel"]
    above = lambda c, m, f: c[m][f] > c["plain"][f]
    worse = lambda c, m: above(c, m, "log_rmse") or above(c, m, "sh_max_rel")
    held = [k for k in new if turn(k) not in CHOSEN_ON]
    multi = [k for k in new if k[1] > 1]
    one = [k for k in new if k[1] == 1]
    print("| | stop 34 | stop 35 |")
    print("|---|---|---|")
    for name, d in (("fast above plain, either", worse), ("of which SH", lambda c, m: above(c, m, "sh_max_rel"))):
        print(f"| {name} ({len(new)}) | {sum(d(old[k], 'fast') for k in new)} | {sum(d(new[k], 'fast') for k in new)} |")
        print(f"| {name}, held-out turns ({len(held)}) | {sum(d(old[k], 'fast') for k in held)} "
              f"| {sum(d(new[k], 'fast') for k in held)} |")
    print(f"| reference above plain ({len(new)}) | {sum(worse(old[k], 'reference') for k in new)} "
          f"| {sum(worse(new[k], 'reference') for k in new)} |")
    for name, ks in (("views 2 to 8", multi), ("one view", one)):
        print(f"| fast's SH above the reference's, {name} ({len(ks)}) "
              f"| {sum(sh(old[k], 'fast') > sh(old[k], 'reference') for k in ks)} "
              f"| {sum(sh(new[k], 'fast') > sh(new[k], 'reference') for k in ks)} |")
    print()
    print("| views | capture | plain | reference | fast, stop 34 | fast, stop 35 | stop 35 lower | higher |")
    print("|---|---|---|---|---|---|---|---|")
    for cap, cname in (("Hdr", "HDR"), ("Ldr", "8-bit")):
        for n in (1, 2, 4, 8):
            ks = [k for k in new if k[2] == cap and k[1] == n]
            if not ks:
                continue
            mean = lambda d, m: statistics.mean(sh(d[k], m) for k in ks)
            lower = sum(sh(new[k], "fast") < sh(old[k], "fast") for k in ks)
            higher = sum(sh(new[k], "fast") > sh(old[k], "fast") for k in ks)
            print(f"| {n} | {cname} | {mean(new, 'plain'):.4f} | {mean(new, 'reference'):.4f} | {mean(old, 'fast'):.4f} "
                  f"| {mean(new, 'fast'):.4f} | {lower} | {higher} |")
    print()
    print("SH above the plain unwrap, stop 35:")
    for k in sorted(new, key=lambda k: (k[1], k)):
        c = new[k]
        if above(c, "fast", "sh_max_rel"):
            print(f"  {k}: {sh(c, 'fast'):.4f} against {sh(c, 'plain'):.4f} ({100 * (sh(c, 'fast') / sh(c, 'plain') - 1):+.1f} %)")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
