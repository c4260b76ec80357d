#!/usr/bin/env python3
"""Summarises the output of `cargo run --release -p gleam-sim --example blend_variants`
(docs/results.md, "Tried at stop 36, not kept: other irradiances of several views").

    python3 docs/results/blend-variants.py OUT.txt [OUT2.txt ...] [--reference TURNS.json]

For the turns the blend was chosen on (146, 438) and the others apart, per capture: each variant's mean SH
irradiance error, how many configurations are above the plain unwrap, and, with --reference (the JSON rows of
`estimator-error --yaw-shifts`, e.g. docs/results/estimator-error-turns-all-stop36.json: stop 36's linear blend), how many are above the
reference composer and the largest ratio to it. Checks first that every row's `blend` equals `unwrap`'s own
figure.
"""
import json
import sys

TUNED = {146, 438}


def read(paths):
    header, rows = None, []
    for path in paths:
        with open(path) as f:
            for line in f:
                parts = line.split()
                if not parts:
                    continue
                if parts[0] == 'map':
                    header = parts
                    continue
                if header is None or len(parts) != len(header):
                    sys.exit(f'{path}: a line that is not a row of the table: {line.strip()!r}')
                row = dict(zip(header, parts))
                for k in header[4:]:
                    row[k] = float(row[k])
                row['turn'], row['views'] = int(row['turn']), int(row['views'])
                rows.append(row)
    return header, rows


def main():
    args = sys.argv[1:]
    ref = None
    if '--reference' in args:
        i = args.index('--reference')
        with open(args[i + 1]) as f:
            ref = {}
            for r in json.load(f):
                if r['method'] == 'reference':
                    ref[(r['map'], r['views'], r['capture'])] = r['error']['sh_max_rel']
        del args[i:i + 2]
    header, rows = read(args)
    bad = [r for r in rows if abs(r['blend'] - r['unwrap']) > 1e-12]
    print(f'{len(rows)} configurations; blend equal to unwrap\'s figure in {len(rows) - len(bad)}')
    if bad:
        sys.exit('the variants do not start from what unwrap computes')
    variants = header[5:-1]
    for cap in ['HDR', '8-bit']:
        for part, keep in [('turns 146, 438 (the blend chosen on)', lambda t: t in TUNED), ('the other turns', lambda t: t not in TUNED)]:
            sel = [r for r in rows if r['capture'] == cap and keep(r['turn'])]
            if not sel:
                continue
            print(f'\n{cap}, {part}: {len(sel)} configurations')
            cols = '| variant | mean SH error | above plain |' + (' above reference | largest ratio to it |' if ref else '')
            print(cols)
            print('|---' * (cols.count('|') - 1) + '|')
            for v in variants:
                vals = [r[v] for r in sel]
                line = f'| {v} | {sum(vals) / len(vals):.5f} | {sum(r[v] > r["plain"] for r in sel)} |'
                if ref:
                    key = lambda r: (r['map'] if r['turn'] == 0 else f"{r['map']}+{r['turn']}", r['views'], 'Hdr' if r['capture'] == 'HDR' else 'Ldr')
                    refs = [ref[key(r)] for r in sel]
                    line += f' {sum(r[v] > x for r, x in zip(sel, refs))} | {max(r[v] / x for r, x in zip(sel, refs)):.2f} |'
                print(line)


if __name__ == '__main__':
    main()
