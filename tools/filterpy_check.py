#!/usr/bin/env python3
"""Replays the `optimal` filter's trace (examples/filter_trace.rs) with filterpy's
KalmanFilter and checks that state and covariance agree after every update to 1e-9
relative: the max-abs difference over the max-abs value of filterpy's covariance at that
step, and of filterpy's state over the whole trace (the state starts at 0, where a per-step
relative difference would divide by nothing).

Usage: cargo run --release --example filter_trace > trace.json
       python3 tools/filterpy_check.py trace.json
"""
import json
import sys

import numpy as np
from filterpy.kalman import KalmanFilter

TOL = 1e-9

trace = json.load(open(sys.argv[1]))
F = np.array(trace["F"])
dim_x, dim_z = F.shape[0], np.array(trace["H"]).shape[0]
kf = KalmanFilter(dim_x=dim_x, dim_z=dim_z)
kf.F = F
kf.Q = np.array(trace["Q"])
kf.H = np.array(trace["H"])
kf.R = np.array(trace["R"])
kf.x = np.array(trace["x0"], dtype=float).reshape(dim_x, 1)
kf.P = np.array(trace["P0"])

xs, ps = [], []
for z in trace["z"]:
    kf.predict()
    kf.update(np.array(z).reshape(dim_z, 1))
    xs.append(kf.x.copy())
    ps.append(kf.P.copy())
x_scale = max(np.abs(x).max() for x in xs)
worst_x = worst_p = 0.0
for k, (x_fp, p_fp, x_ours, p_ours) in enumerate(zip(xs, ps, trace["x"], trace["P"])):
    x_ours = np.array(x_ours).reshape(dim_x, 1)
    p_ours = np.array(p_ours)
    ex = np.abs(x_ours - x_fp).max() / x_scale
    ep = np.abs(p_ours - p_fp).max() / max(np.abs(p_fp).max(), 1e-300)
    worst_x, worst_p = max(worst_x, ex), max(worst_p, ep)
    if ex > TOL or ep > TOL:
        sys.exit(f"step {k}: state differs by {ex:.3e}, covariance by {ep:.3e} (relative) from filterpy")
print(f"filterpy agrees over {len(trace['z'])} steps: worst relative difference "
      f"state {worst_x:.2e}, covariance {worst_p:.2e} (tolerance {TOL:g})")
