#!/usr/bin/env python3
"""Replays the `adaptive` filter's trace (examples/imm_trace.rs, the textbook IMM: mixing
floor 0) with filterpy's IMMEstimator over the same joint models and checks, after every
sample, the fused rate and drifts (to 1e-8 of the trace's largest rate), the rate variance
(1e-8 relative) and the mode probabilities (1e-6 absolute: filterpy forms each model's
likelihood from the full innovation covariance, which for the 1e16 model is ill-conditioned;
seen here 1e-10, 3e-10 and 4e-8).

Usage: cargo run --release --example imm_trace [uniform] > trace.json
       python3 tools/imm_check.py trace.json
"""
import json
import sys

import numpy as np
from filterpy.kalman import IMMEstimator, KalmanFilter

TOL = 1e-8
TOL_MU = 1e-6

trace = json.load(open(sys.argv[1]))
filters = []
for m in trace["models"]:
    F = np.array(m["F"])
    dim_x, dim_z = F.shape[0], np.array(m["H"]).shape[0]
    kf = KalmanFilter(dim_x=dim_x, dim_z=dim_z)
    kf.F, kf.Q, kf.H, kf.R = F, np.array(m["Q"]), np.array(m["H"]), np.array(m["R"])
    kf.x = np.zeros((dim_x, 1))
    kf.P = np.array(trace["P0"])
    filters.append(kf)
imm = IMMEstimator(filters, np.array(trace["mu0"]), np.array(trace["trans"]))
n = dim_z
scale = max(abs(o["rate_dps"]) for o in trace["ours"])
worst = {"state": 0.0, "var": 0.0, "mu": 0.0}
for k, (z, o) in enumerate(zip(trace["z"], trace["ours"])):
    imm.predict()
    imm.update(np.array(z).reshape(n, 1))
    x = imm.x.ravel()
    e_state = max(abs(o["rate_dps"] - x[1]),
                  max(abs(a - b) for a, b in zip(o["drift_dps"], x[3:]))) / scale
    e_var = abs(o["rate_var_dps2"] - imm.P[1, 1]) / imm.P[1, 1]
    e_mu = float(np.abs(np.array(o["mu"]) - imm.mu).max())
    for key, v in (("state", e_state), ("var", e_var), ("mu", e_mu)):
        worst[key] = max(worst[key], v)
    if e_state > TOL or e_var > TOL or e_mu > TOL_MU:
        sys.exit(f"step {k}: rate/drifts differ by {e_state:.3e} (of the largest rate), rate "
                 f"variance by {e_var:.3e} (relative), mode probabilities by {e_mu:.3e} from "
                 f"filterpy's IMMEstimator")
top = int(np.argmax(imm.mu))
print(f"filterpy's IMMEstimator agrees over {len(trace['z'])} samples and "
      f"{len(trace['models'])} models: worst difference rate/drifts {worst['state']:.2e}, "
      f"rate variance {worst['var']:.2e}, mode probabilities {worst['mu']:.2e} "
      f"(tolerances {TOL:g}, {TOL:g}, {TOL_MU:g}); at the end model {top} (jerk PSD "
      f"{trace['models'][top]['jerk_psd']:g}) leads with {imm.mu[top]:.3f}")
