# Writes openexr-reference.txt: what the reference implementation of OpenEXR
# decodes from gleam-peer/assets/default-env.exr (a DWAB-compressed map), for
# the test `decode_matches_openexr` in gleam-peer/tests/exr_reference.rs.
#
#   python3 -m venv /tmp/exrv && /tmp/exrv/bin/pip install OpenEXR==3.5.3 numpy
#   /tmp/exrv/bin/python gleam-peer/tests/data/make-openexr-reference.py > gleam-peer/tests/data/openexr-reference.txt
#
# Per row and channel: the sum and the sum of absolute values of the decoded
# half floats (in f64); then 1024 values at fixed positions and the 16 largest
# and 16 most negative values (where a lossy decoder's ringing shows), as
# half-float bits.
import sys
from pathlib import Path

import numpy as np
import OpenEXR

path = Path(__file__).resolve().parents[2] / "assets" / "default-env.exr"
f = OpenEXR.File(str(path))
a = f.channels()["RGB"].pixels  # (height, width, 3) float16, channels R, G, B
h, w, _ = a.shape
print(f"# OpenEXR {OpenEXR.__version__} (Python bindings) decode of gleam-peer/assets/default-env.exr")
print(f"# compression {f.header()['compression']}; written by make-openexr-reference.py beside this file")
print(f"size {w} {h}")
v = a.astype(np.float64)
for j in range(h):
    sums = " ".join(f"{v[j, :, c].sum():.17g} {np.abs(v[j, :, c]).sum():.17g}" for c in range(3))
    print(f"row {j} {sums}")
n = w * h * 3
bits = a.view(np.uint16).reshape(-1)
for k in range(1024):
    idx = (k * 7919 * 13 + 17) % n
    y, rest = divmod(idx, w * 3)
    x, c = divmod(rest, 3)
    print(f"value {x} {y} {c} {bits[idx]:04x}")
order = np.argsort(a.astype(np.float32).reshape(-1), kind="stable")
for idx in list(order[-16:]) + list(order[:16]):
    y, rest = divmod(int(idx), w * 3)
    x, c = divmod(rest, 3)
    print(f"value {x} {y} {c} {bits[idx]:04x}")
