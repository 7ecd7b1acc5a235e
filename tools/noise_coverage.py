#!/usr/bin/env python3
"""Coverage of `gyrobridge allan`'s 95 % intervals on records that our simulator did not
make: each record's noise comes from allantools' noise module (allantools.noise.white, unit
white sequences), combined here with numpy: white noise of angle random walk N and a rate
random walk K (the running sum of white increments), each mixed across the gyros by the
Cholesky factor of its correlation matrix; a flicker floor B from allantools'
Kasdin-Walter generator (allantools.noise_kasdin, b = -1) when --flicker is given.

For every gyro: is the true N, B and K inside the interval `allan --json` gives (with its
defaults: 20 bootstrap copies; each record's copies seeded on their own), and for every pair
the true white and drift correlations?
Prints the coverage of each parameter and the mean of each estimate over the truth; exits
non-zero when a parameter's coverage is below what 95 % intervals give but with probability
--alpha (default 0.01, one-sided, the exact binomial law of the count of covered intervals),
for any parameter: with the default 80 records (240 intervals) a count below 220 (91.7 %).
A fixed bar near 95 % fails good intervals often: at 93 % of 120 (the bar until 2026-12-24)
a calibrated method fails a parameter with probability 0.15, one of five about half the
time; the three gyros of a record share it, so the counts spread a little wider still.

Usage: python3 tools/noise_coverage.py target/release/gyrobridge [--records 80]
       [--seconds 3600] [--rate 100] [--flicker] [--alpha 0.01] [--seed 1]
"""
import argparse
import json
import math
import os
import subprocess
import sys
import tempfile

import allantools
import allantools.noise
import numpy as np

ap = argparse.ArgumentParser()
ap.add_argument("exe", nargs="?", default="target/release/gyrobridge")
ap.add_argument("--records", type=int, default=80)
ap.add_argument("--seconds", type=float, default=3600.0)
ap.add_argument("--rate", type=float, default=100.0)
ap.add_argument("--gyros", type=int, default=3)
ap.add_argument("--arw", type=float, default=0.3, help="N, deg/sqrt(h)")
ap.add_argument("--rrw", type=float, default=15.0, help="K, deg/h/sqrt(h)")
ap.add_argument("--flicker", type=float, default=0.0, help="B, deg/h (0: none)")
ap.add_argument("--white-rho", type=float, default=0.3)
ap.add_argument("--drift-rho", type=float, default=0.5)
ap.add_argument("--alpha", type=float, default=0.01,
                help="fail a count of covered intervals less likely than this for 95 %% intervals")
ap.add_argument("--seed", type=int, default=1)
ap.add_argument("--extra", default="", help="more allan arguments, space separated")
a = ap.parse_args()

n = int(round(a.seconds * a.rate))
dt = 1.0 / a.rate
g = a.gyros
N = a.arw / 60.0          # deg/sqrt(s)
K = a.rrw / 216_000.0     # deg/s/sqrt(s)
B = a.flicker / 3600.0    # deg/s


def equi(rho):
    return np.full((g, g), rho) + (1.0 - rho) * np.eye(g)


def unit_white(count):
    """`count` x g independent unit-variance white samples from allantools.noise.white
    (one-sided PSD b0 at fs = 1 has variance b0 / 2)."""
    return np.column_stack([allantools.noise.white(count, b0=2.0, fs=1.0) for _ in range(g)])


def flicker(count):
    """One unit flicker sequence (allantools' Kasdin-Walter generator, b = -1) per gyro,
    scaled so that its Allan variance's floor is (0.664 B)^2 in deg/s."""
    from allantools.noise_kasdin import Noise
    out = []
    for _ in range(g):
        x = Noise(count, 1.0, -1)
        x.generateNoise()
        y = np.asarray(x.time_series, dtype=float)
        out.append(y)
    y = np.column_stack(out)
    # The generator's own scale: its floor measured on a long unit sequence once (below).
    return y * (0.664 * B) / FLICKER_UNIT_FLOOR


FLICKER_UNIT_FLOOR = 1.0
if B > 0:
    from allantools.noise_kasdin import Noise
    np.random.seed(12345)
    x = Noise(2 ** 20, 1.0, -1)
    x.generateNoise()
    y = np.asarray(x.time_series, dtype=float)
    taus, ad, _, _ = allantools.oadev(y, rate=1.0, data_type="freq", taus=[64, 128, 256, 512, 1024])
    FLICKER_UNIT_FLOOR = float(np.mean(ad))

lw = np.linalg.cholesky(equi(a.white_rho))
ld = np.linalg.cholesky(equi(a.drift_rho))
names = [f"g{i}" for i in range(g)]
hits = {k: 0 for k in ["arw", "bias_instability", "rrw", "white_rho", "drift_rho"]}
counts = {k: 0 for k in hits}
ratio = {k: [] for k in ["arw", "bias_instability", "rrw"]}
# Per parameter: (estimate, its interval's half-width / 1.96) for the spread against the width.
spread = {k: [] for k in hits}
np.random.seed(a.seed)
with tempfile.TemporaryDirectory() as d:
    path = os.path.join(d, "rates.csv")
    for r in range(a.records):
        white = unit_white(n) @ lw.T * (N / np.sqrt(dt))
        walk = np.cumsum(unit_white(n) @ ld.T * (K * np.sqrt(dt)), axis=0)
        data = white + walk
        if B > 0:
            data = data + flicker(n) @ ld.T
        t = np.arange(n) * dt
        np.savetxt(path, np.column_stack([t, data]), delimiter=",", fmt="%.10g",
                   header="time_s," + ",".join(names), comments="")
        # Each record's bootstrap copies get seeds of their own: with allan's one default seed
        # every record would draw the same copy streams, and their coverage would not be
        # independent.
        cmd = [a.exe, "allan", path, "--json", "--seed", str(1 + 1000 * r)] + a.extra.split()
        out = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)
        for gy in out["gyros"]:
            for key, unit_key, truth in [("arw", "arw_dpsh", a.arw),
                                         ("bias_instability", "bias_instability_dph", a.flicker),
                                         ("rrw", "rrw_dphsh", a.rrw)]:
                lo, hi = gy[unit_key + "_ci95"]
                counts[key] += 1
                hits[key] += lo <= truth <= hi
                if truth > 0:
                    ratio[key].append(gy[unit_key] / truth)
                spread[key].append((gy[unit_key], (hi - lo) / (2 * 1.96)))
        for p in out["correlations"]:
            for key, k2, truth in [("white_rho", "white_ci95", a.white_rho),
                                   ("drift_rho", "drift_ci95", a.drift_rho)]:
                lo, hi = p[k2]
                counts[key] += 1
                hits[key] += lo <= truth <= hi
                spread[key].append((p[key.split("_")[0]], (hi - lo) / (2 * 1.96)))
        print(f"record {r + 1}/{a.records}: " + ", ".join(
            f"{k} {hits[k]}/{counts[k]}" for k in hits), file=sys.stderr, flush=True)



def below(covered, total, p=0.95):
    """P(X <= covered) for X ~ Binomial(total, p)."""
    return sum(math.comb(total, k) * p ** k * (1 - p) ** (total - k) for k in range(covered + 1))


bad = []
print(f"{a.records} records of {a.seconds:g} s at {a.rate:g} Hz, {g} gyros: N {a.arw} deg/sqrt(h), "
      f"B {a.flicker} deg/h, K {a.rrw} deg/h/sqrt(h), white rho {a.white_rho}, drift rho {a.drift_rho}")
for k in hits:
    cov = hits[k] / counts[k]
    mean = (f", estimate / truth {np.mean(ratio[k]):.3f}, fitted 0 in "
            f"{sum(r == 0 for r in ratio[k])} of {len(ratio[k])}") if ratio.get(k) else ""
    est = np.array([e for e, _ in spread[k]])
    width = np.mean([w for _, w in spread[k]])
    print(f"  {k}: {hits[k]}/{counts[k]} covered ({100 * cov:.1f} %){mean}; estimates' spread "
          f"{np.std(est, ddof=1):.4g}, the intervals' half-width / 1.96 {width:.4g}")
    if below(hits[k], counts[k]) < a.alpha:
        bad.append(f"{k} {hits[k]}/{counts[k]} (P = {below(hits[k], counts[k]):.2g})")
if bad:
    sys.exit(f"coverage less likely than {a.alpha:g} for 95 % intervals: " + ", ".join(bad))
