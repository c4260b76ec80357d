#!/usr/bin/env python3
"""Figures of docs/results.md, "The log blend where views overlap": stop 37's rows (the fast composer's log blend
where two views or more are composed together) against stop 36's (linear everywhere), from the JSON rows of
`gleam-sim estimator-error --yaw-shifts ... --json FILE` (unrounded).

usage: python3 overlap-compare.py estimator-error-turns-all-stop36.json estimator-error-turns-all.json
"""
import importlib.util
import pathlib
import statistics
import sys

# The JSON loading and the turn of a configuration, shared with blend-compare.py (stop 35's comparison).
_spec = importlib.util.spec_from_file_location("blend_compare", pathlib.Path(__file__).with_name("blend-compare.py"))
_blend_compare = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_blend_compare)
load, turn, CHOSEN_ON = _blend_compare.load, _blend_compare.turn, _blend_compare.CHOSEN_ON

# The six maps as stored are turn 0, where the log blend was first measured.
SIX = {"apartment", "bridge", "hall", "lab", "park", "warehouse"}
LOG, SH = "log_rmse", "sh_max_rel"


def main(old_path, new_path):
    old, new = load(old_path), load(new_path)
    assert old.keys() == new.keys(), "the two runs must hold the same configurations"
    same = all(old[k]["plain"] == new[k]["plain"] and old[k]["reference"] == new[k]["reference"] for k in new)
    one_same = all(old[k]["fast"] == new[k]["fast"] for k in new if k[1] == 1)
    print(f"plain and reference rows unchanged: {same}; fast's one-view rows unchanged: {one_same}")
    above = lambda c, f: c["fast"][f] > c["plain"][f]
    either = lambda c: above(c, LOG) or above(c, SH)
    over_ref = lambda c, f: c["fast"][f] > c["reference"][f]
    slices = (
        ("all", list(new)),
        ("two views or more", [k for k in new if k[1] > 1]),
        ("turns other than 0, 146, 438", [k for k in new if turn(k) not in CHOSEN_ON | {0}]),
        ("six maps as stored", [k for k in new if turn(k) == 0 and k[0] in SIX]),
    )
    print("| configurations | stop 36: fast above plain (log, SH) | stop 37 | stop 36: fast above reference, log / SH "
          "| stop 37 |")
    print("|---|---|---|---|---|")
    for name, ks in slices:
        cell = lambda d: (f"{sum(either(d[k]) for k in ks)} ({sum(above(d[k], LOG) for k in ks)}, "
                          f"{sum(above(d[k], SH) for k in ks)})")
        ref = lambda d: f"{sum(over_ref(d[k], LOG) for k in ks)} / {sum(over_ref(d[k], SH) for k in ks)}"
        print(f"| {name} ({len(ks)}) | {cell(old)} | {cell(new)} | {ref(old)} | {ref(new)} |")
    print()
    print("| views | capture | plain: log, SH | reference | fast, stop 36 | fast, stop 37 | log lower / higher "
          "| SH lower / higher |")
    print("|---|---|---|---|---|---|---|---|")
    for cap, cname in (("Hdr", "HDR"), ("Ldr", "8-bit")):
        for n in (2, 4, 8):
            ks = [k for k in new if k[2] == cap and k[1] == n]
            if not ks:
                continue
            m = lambda d, meth, f: statistics.mean(d[k][meth][f] for k in ks)
            pair = lambda d, meth: f"{m(d, meth, LOG):.4f}, {m(d, meth, SH):.4f}"
            cmp = lambda f: (f"{sum(new[k]['fast'][f] < old[k]['fast'][f] for k in ks)} / "
                             f"{sum(new[k]['fast'][f] > old[k]['fast'][f] for k in ks)}")
            print(f"| {n} | {cname} | {pair(new, 'plain')} | {pair(new, 'reference')} | {pair(old, 'fast')} "
                  f"| {pair(new, 'fast')} | {cmp(LOG)} | {cmp(SH)} |")
    print()
    multi = [k for k in new if k[1] > 1]
    for f, fname in ((LOG, "log error"), (SH, "SH error")):
        r = sorted(multi, key=lambda k: new[k]["fast"][f] / old[k]["fast"][f])
        print(f"{fname}, stop 37 against stop 36, two views or more: largest rises")
        for k in r[-4:][::-1]:
            print(f"  {k}: {old[k]['fast'][f]:.4f} to {new[k]['fast'][f]:.4f} (plain {new[k]['plain'][f]:.4f}, "
                  f"reference {new[k]['reference'][f]:.4f})")
        print(f"  largest falls: " + "; ".join(f"{k}: {old[k]['fast'][f]:.4f} to {new[k]['fast'][f]:.4f}" for k in r[:3]))
    print()
    for name, fn in (("no longer above the plain unwrap", lambda k: either(old[k]) and not either(new[k])),
                     ("newly above it", lambda k: either(new[k]) and not either(old[k]))):
        ks = sorted(k for k in new if fn(k))
        print(f"{name} ({len(ks)}): " + "; ".join(f"{k[0]} {k[1]} {k[2]}" for k in ks))
    print()
    for f, fname in ((LOG, "log"), (SH, "SH")):
        rel = [new[k]["fast"][f] / new[k]["reference"][f] - 1 for k in new]
        sd = statistics.stdev(rel) / len(rel) ** 0.5
        print(f"fast against reference, {fname} error, mean of the relative difference: {100 * statistics.mean(rel):+.2f} % "
              f"± {200 * sd:.2f} % (two standard errors); stop 36: "
              f"{100 * statistics.mean(old[k]['fast'][f] / old[k]['reference'][f] - 1 for k in old):+.2f} %")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
