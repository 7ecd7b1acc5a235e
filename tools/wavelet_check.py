#!/usr/bin/env python3
"""The wavelet baseline against PyWavelets: the same signal denoised by
`estimate::wavelet::denoise` (examples/wavelet_denoise.rs) and by pywt (db4, 6 levels,
periodization on the signal extended symmetrically to a multiple of 2^6, soft universal
threshold sigma sqrt(2 ln n) with sigma = median(|d1|) / 0.6745 of the finest details),
outputs equal to 1e-9 (deg/s), and the time per sample of each (best of 5, same run).

Usage: python3 tools/wavelet_check.py [SAMPLES]   (from the repository root)
"""
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import pywt

LEVELS = 6
n = int(sys.argv[1]) if len(sys.argv) > 1 else 1_000_003
rng = np.random.default_rng(3)
t = np.arange(n) / 1000.0
x = 0.5 * np.sin(2 * np.pi * 1.3 * t) + rng.normal(0.0, 0.16, n)


def pywt_denoise(x):
    block = 1 << LEVELS
    padded = -(-len(x) // block) * block
    # Our extension: x[n-1], x[n-2], ... appended (cycling through the record).
    k = np.arange(padded - len(x))
    s = np.concatenate([x, x[len(x) - 1 - (k % len(x))]])
    coeffs = pywt.wavedec(s, "db4", mode="periodization", level=LEVELS)
    # The upper median in O(n), as ours finds it (a full sort would slow the peer down).
    mid = len(coeffs[-1]) // 2
    sigma = np.partition(np.abs(coeffs[-1]), mid)[mid] / 0.6745
    lam = sigma * np.sqrt(2.0 * np.log(padded))
    coeffs = [coeffs[0]] + [pywt.threshold(d, lam, mode="soft") for d in coeffs[1:]]
    return pywt.waverec(coeffs, "db4", mode="periodization")[: len(x)]


subprocess.run(["cargo", "build", "--quiet", "--release", "--example", "wavelet_denoise"], check=True)
with tempfile.TemporaryDirectory() as d:
    src, dst = os.path.join(d, "x.f64"), os.path.join(d, "y.f64")
    x.astype("<f8").tofile(src)
    run = subprocess.run(["target/release/examples/wavelet_denoise", src, dst, "5"],
                         check=True, capture_output=True, text=True)
    ours_ns = json.loads(run.stderr.strip().splitlines()[-1])["ns_per_sample"]
    ours = np.fromfile(dst, dtype="<f8")
best = float("inf")
for _ in range(5):
    t0 = time.perf_counter()
    want = pywt_denoise(x)
    best = min(best, time.perf_counter() - t0)
pywt_ns = best * 1e9 / n
worst = float(np.max(np.abs(ours - want)))
print(f"wavelet db4 {LEVELS} levels, {n} samples: worst difference {worst:.2e} deg/s; "
      f"gyrobridge {ours_ns:.1f} ns/sample, pywt {pywt_ns:.1f} ns/sample, ratio {pywt_ns / ours_ns:.2f}x")
if not worst < 1e-9:
    sys.exit(f"outputs differ by {worst}")
