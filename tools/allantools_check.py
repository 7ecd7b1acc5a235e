#!/usr/bin/env python3
"""Cross-checks `gyrobridge allan` against allantools (PyPI) on the same data: the
overlapping Allan deviation (oadev), the modified deviation (mdev, and tdev from it) and the
total deviation (totdev) must agree within 1e-9 relative at every tau both report.

Usage: python3 tools/allantools_check.py [path/to/gyrobridge]
"""
import json
import os
import subprocess
import sys
import tempfile

import allantools
import numpy as np

TOL = 1e-9
exe = sys.argv[1] if len(sys.argv) > 1 else "target/release/gyrobridge"
rate = 100.0
n = 20_000
rng = np.random.default_rng(7)
white = rng.normal(0.0, 0.05, size=(n, 2))
walk = np.cumsum(rng.normal(0.0, 2e-4, size=(n, 2)), axis=0)
data = white + walk + np.array([0.01, -0.02])

with tempfile.TemporaryDirectory() as d:
    path = os.path.join(d, "rates.csv")
    with open(path, "w") as f:
        f.write("time_s,a,b\n")
        for k in range(n):
            f.write(f"{k / rate!r},{float(data[k, 0])!r},{float(data[k, 1])!r}\n")
    out = subprocess.run([exe, "allan", path, "--json"], check=True, capture_output=True, text=True)
ours = json.loads(out.stdout)

def compare(name, key, fn, pick=lambda p: True):
    """Our `key` on every curve point `pick` keeps against allantools' `fn` at the same taus."""
    worst, compared = 0.0, 0
    for i, g in enumerate(ours["gyros"]):
        pts = [p for p in g["curve"] if pick(p)]
        taus = np.array([p["tau_s"] for p in pts])
        ours_v = np.array([p[key] for p in pts])
        t2, v2, _, _ = fn(data[:, i], rate=rate, data_type="freq", taus=taus)
        for t, a in zip(t2, v2):
            j = int(np.argmin(np.abs(taus - t)))
            if abs(taus[j] - t) > 1e-9 * t:
                continue
            rel = abs(ours_v[j] - a) / a
            worst = max(worst, rel)
            compared += 1
            if rel > TOL:
                sys.exit(f"{name} gyro {g['name']} tau {t}: ours {ours_v[j]!r}, allantools {a!r} (relative {rel:.2e})")
    return worst, compared


worst, compared = compare("oadev", "adev_dps", allantools.oadev)
if compared < 20:
    sys.exit(f"only {compared} taus compared")
print(f"allantools agrees at {compared} taus (oadev): worst relative difference {worst:.2e} (tolerance {TOL:g})")

has_mdev = lambda p: p["mdev_dps"] is not None
w1, c1 = compare("mdev", "mdev_dps", allantools.mdev, has_mdev)
w2, c2 = compare("tdev", "tdev_deg", allantools.tdev, has_mdev)
worst, compared = max(w1, w2), c1 + c2
if compared < 20:
    sys.exit(f"only {compared} taus compared (mdev, tdev)")
print(f"allantools agrees at {compared} taus (mdev and tdev): worst relative difference {worst:.2e} (tolerance {TOL:g})")

has_tot = lambda p: p["totdev_dps"] is not None
worst, compared = compare("totdev", "totdev_dps", allantools.totdev, has_tot)
if compared < 20:
    sys.exit(f"only {compared} taus compared (totdev)")
print(f"allantools agrees at {compared} taus (totdev): worst relative difference {worst:.2e} (tolerance {TOL:g})")
