#!/usr/bin/env python3
"""Speed as users run it, each figure beside its peer in the same run, printed as ratios:

- `run --estimator optimal` (optimal behind the failing-gyro detector, each preset's
  noise model, from the first sample; examples/estimator_speed.rs over the library entry
  point `run` builds) at N = 3, 8, 16, 32, beside filterpy's KalmanFilter predict + update
  of the same joint model (N + 3 states, N measurements);
- `gyrobridge allan FILE --json` with its defaults (dense intervals, 20 bootstrap copies),
  and with `--bootstrap 0`, on a 1e7-sample, 3-gyro CSV, beside numpy's loadtxt plus
  allantools' oadev(taus="octave") of every column;
- the wavelet baseline beside PyWavelets (tools/wavelet_check.py);
- `adaptive` (`run`'s default, the IMM filter, its 12 default models; examples/estimator_speed.rs adaptive) at
  N = 3, 8, 16 and 32 beside filterpy's IMMEstimator over the same 12 joint models.

Usage: python3 tools/bench_cli.py [--samples 10000000] [--only run|allan|wavelet|adaptive]   (from the
repository root; a few minutes; needs tools/.venv with filterpy, numpy, allantools,
PyWavelets)
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import allantools
import numpy as np
from filterpy.kalman import IMMEstimator, KalmanFilter

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(ROOT, "target", "release", "gyrobridge")


def filterpy_ns(n, steps=3000):
    t = 1e-3
    kf = KalmanFilter(dim_x=n + 3, dim_z=n)
    f = np.eye(n + 3)
    f[0, 1], f[0, 2], f[1, 2] = t, t * t / 2, t
    kf.F = f
    kf.Q = np.eye(n + 3) * 1e-9
    h = np.zeros((n, n + 3))
    h[:, 1] = 1.0
    h[:, 3:] = np.eye(n)
    kf.H = h
    kf.R = np.eye(n) * 0.025
    zs = np.random.default_rng(1).normal(0.5, 0.16, (steps, n))
    t0 = time.perf_counter()
    for z in zs:
        kf.predict()
        kf.update(z)
    return (time.perf_counter() - t0) * 1e9 / steps


# The adaptive filter's default models (src/estimate/adaptive.rs DEFAULT_JERK_PSDS) and
# switch rate, 1/s.
IMM_PSDS = [0.0, 3.162e-2, 3.162e-1, 3.162, 3.162e1, 3.162e2, 3.162e3, 3.162e4, 1e6, 1e8,
            1e12, 1e16]
IMM_SWITCH_HZ = 0.01


def filterpy_imm_ns(n, steps=1000):
    """filterpy's IMMEstimator over the joint model under each PSD (mpu6000 white noise and
    RRW at 1 kHz), predict + update per sample."""
    t = 1e-3
    sigma = 0.30 / 60.0 / t ** 0.5
    k = 10.0 / 216000.0
    f = np.eye(n + 3)
    f[0, 1], f[0, 2], f[1, 2] = t, t * t / 2, t
    qm = np.array([[t**5 / 20, t**4 / 8, t**3 / 6], [t**4 / 8, t**3 / 3, t * t / 2],
                   [t**3 / 6, t * t / 2, t]])
    h = np.zeros((n, n + 3))
    h[:, 1] = 1.0
    h[:, 3:] = np.eye(n)
    filters = []
    for q in IMM_PSDS:
        kf = KalmanFilter(dim_x=n + 3, dim_z=n)
        kf.F = f
        kf.Q = np.zeros((n + 3, n + 3))
        kf.Q[:3, :3] = q * qm
        kf.Q[3:, 3:] = np.eye(n) * (k * k * t + 1e-18)
        kf.H = h
        kf.R = np.eye(n) * sigma * sigma
        kf.P = np.diag([1.0, 1e4, 1e6] + [1.0] * n)
        filters.append(kf)
    m = len(IMM_PSDS)
    leave = IMM_SWITCH_HZ * t
    trans = np.full((m, m), leave / (m - 1))
    np.fill_diagonal(trans, 1.0 - leave)
    imm = IMMEstimator(filters, np.full(m, 1.0 / m), trans)
    zs = np.random.default_rng(1).normal(0.5, sigma, (steps, n))
    t0 = time.perf_counter()
    for z in zs:
        imm.predict()
        imm.update(z)
    return (time.perf_counter() - t0) * 1e9 / steps


def best(f, k=1):
    out = float("inf")
    for _ in range(k):
        t0 = time.perf_counter()
        f()
        out = min(out, time.perf_counter() - t0)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--samples", type=int, default=10_000_000)
    ap.add_argument("--only", choices=["run", "allan", "wavelet", "adaptive"],
                    help="one part of the three (default: all)")
    a = ap.parse_args()
    os.chdir(ROOT)
    subprocess.run(["cargo", "build", "--quiet", "--release", "--examples", "--bins"], check=True)

    if a.only in (None, "run"):
        print("== run --estimator optimal, ns per sample from the first sample (filterpy same N)")
        rows = [json.loads(l) for l in subprocess.run(
            ["target/release/examples/estimator_speed"], check=True, capture_output=True,
            text=True).stdout.splitlines()]
        fp = {n: filterpy_ns(n) for n in (3, 8, 16, 32)}
        print(f"{'preset':<10}" + "".join(f"{'N=' + str(n):>22}" for n in (3, 8, 16, 32)))
        for preset in dict.fromkeys(r["preset"] for r in rows):
            cells = []
            for n in (3, 8, 16, 32):
                ns = next(r["ns_per_sample"] for r in rows if r["preset"] == preset and r["n"] == n)
                cells.append(f"{ns:7.0f} ns ({fp[n] / ns:6.0f}x)")
            print(f"{preset:<10}" + "".join(f"{c:>22}" for c in cells))
        print("filterpy  " + "".join(f"{fp[n] / 1000:19.1f} us" for n in (3, 8, 16, 32)))

    if a.only in (None, "adaptive"):
        print("\n== adaptive (run's default; IMM, 12 models), ns per sample (filterpy IMMEstimator, same models)")
        rows = [json.loads(l) for l in subprocess.run(
            ["target/release/examples/estimator_speed", "adaptive"], check=True,
            capture_output=True, text=True).stdout.splitlines()]
        for r in rows:
            peer = filterpy_imm_ns(r["n"], 1000 if r["n"] <= 8 else 200)
            print(f"N={r['n']:<3} {r['ns_per_sample'] / 1000:8.1f} us   filterpy {peer / 1000:8.1f} us"
                  f"   ({peer / r['ns_per_sample']:.0f}x)")

    if a.only in (None, "allan"):
        print(f"\n== allan on {a.samples} samples of 3 gyros (CSV)")
        with tempfile.TemporaryDirectory() as d:
            path = os.path.join(d, "rates.csv")
            rng = np.random.default_rng(1)
            n = a.samples
            cols = [np.arange(n) / 1000.0] + [
                rng.normal(0, 0.16, n) + np.cumsum(rng.normal(0, 1.5e-6, n)) for _ in range(3)]
            np.savetxt(path, np.column_stack(cols), delimiter=",", header="time_s,g0,g1,g2",
                       comments="", fmt="%.9g")
            mb = os.path.getsize(path) / 1e6

            def peer():
                data = np.loadtxt(path, delimiter=",", skiprows=1)
                for c in range(1, data.shape[1]):
                    allantools.oadev(data[:, c], rate=1000.0, data_type="freq", taus="octave")

            def ours(*extra):
                return lambda: subprocess.run([BIN, "allan", path, "--json", *extra], check=True,
                                              stdout=subprocess.DEVNULL)

            t_peer = best(peer)
            t_fast = best(ours("--bootstrap", "0"))
            t_default = best(ours())
            print(f"file {mb:.0f} MB; numpy loadtxt + allantools oadev(octave): {t_peer:.2f} s")
            print(f"gyrobridge allan --json --bootstrap 0: {t_fast:.2f} s ({t_peer / t_fast:.2f}x)")
            print(f"gyrobridge allan --json (defaults, 20 bootstrap copies): {t_default:.2f} s "
                  f"({t_peer / t_default:.2f}x)")

    if a.only in (None, "wavelet"):
        print("\n== wavelet baseline")
        subprocess.run([sys.executable, os.path.join(ROOT, "tools", "wavelet_check.py")], check=True)

if __name__ == "__main__":
    main()
