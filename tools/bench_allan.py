#!/usr/bin/env python3
"""Side-by-side timing of gyrobridge's Allan deviation and allantools on the same data.

- octave taus over 1e7 samples (goal: gyrobridge <= 0.1 s single-threaded);
- dense taus over 1e6 samples: gyrobridge's 20-per-decade grid of distinct cluster sizes
  (goal <= 1 s), against allantools' same taus and, for scale, allantools taus="all"
  (every cluster size, O(n^2)) on 1e5 samples against gyrobridge's every cluster size
  (`allan --taus all`: also O(n^2), in one blocked pass).
Usage: python3 tools/bench_allan.py   (from the repository root; builds the example)
"""
import json
import os
import subprocess
import tempfile
import time

import allantools
import numpy as np

rng = np.random.default_rng(1)
y = rng.normal(0.0, 0.05, 10_000_000) + np.cumsum(rng.normal(0.0, 1e-5, 10_000_000))
subprocess.run(["cargo", "build", "--quiet", "--release", "--example", "allan_bench"], check=True)
with tempfile.TemporaryDirectory() as d:
    path = os.path.join(d, "y.f64")
    y.astype("<f8").tofile(path)
    ours = json.loads(subprocess.run(["target/release/examples/allan_bench", path],
                                     check=True, capture_output=True, text=True).stdout)


def best(f, k=2):
    t = float("inf")
    for _ in range(k):
        t0 = time.perf_counter()
        f()
        t = min(t, time.perf_counter() - t0)
    return t


at_oct = best(lambda: allantools.oadev(y, rate=100.0, data_type="freq", taus="octave"))
m = np.unique(np.round(10 ** (np.arange(0, 200) / 20)).astype(int))
m = m[m <= 500_000]
at_dense = best(lambda: allantools.oadev(y[:1_000_000], rate=100.0, data_type="freq", taus=m / 100.0))
at_all = best(lambda: allantools.oadev(y[:100_000], rate=100.0, data_type="freq", taus="all"), k=1)
print(f"octave, 1e7 samples : gyrobridge {ours['octave_s']:.3f} s, allantools {at_oct:.3f} s, ratio {at_oct / ours['octave_s']:.1f}x")
print(f"dense, 1e6 samples ({ours['dense_taus']} taus): gyrobridge {ours['dense_s']:.3f} s, allantools {at_dense:.3f} s, ratio {at_dense / ours['dense_s']:.1f}x")
print(f"every cluster size, 1e5 samples (50 000 taus): gyrobridge {ours['all_s']:.3f} s, allantools taus='all' {at_all:.2f} s, ratio {at_all / ours['all_s']:.1f}x")
