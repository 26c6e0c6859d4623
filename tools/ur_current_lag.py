#!/usr/bin/env python3
"""How far a UR's reported current (RTDE actual_current) trails the controller's own
target_current, from an RTDE record.py CSV with both columns (scratch check, not CI).

Usage: python3 tools/ur_current_lag.py RECORDING.csv [JOINT]

Prints the cross-correlation peak (samples and ms; positive: actual later) and, for a grid of
first-order lags, the MAE of actual ≈ a·lag(target, τ) + c. This is the evidence behind the
plausible range of `current_lag` in src/gap/plausible.rs.
"""
import sys

import numpy as np

path = sys.argv[1]
j = int(sys.argv[2]) if len(sys.argv) > 2 else 1
d = np.genfromtxt(path, names=True)
dt = float(np.median(np.diff(d["timestamp"])))
a = d[f"actual_current_{j}"]
tc = d[f"target_current_{j}"]


def xcorr_peak(x, y, max_lag=25):
    x, y = x - x.mean(), y - y.mean()
    best = None
    for lag in range(-max_lag, max_lag + 1):
        c = np.dot(x[lag:], y[: len(y) - lag]) if lag >= 0 else np.dot(x[:lag], y[-lag:])
        if best is None or c > best[0]:
            best = (c, lag)
    return best[1]


def first_order(x, tau):
    if tau <= 0:
        return x.copy()
    y = np.empty_like(x)
    y[0] = x[0]
    k = dt / (tau + dt)
    for i in range(1, len(x)):
        y[i] = y[i - 1] + k * (x[i] - y[i - 1])
    return y


peak = xcorr_peak(a, tc)
print(f"joint {j}: {len(a)} samples at {1 / dt:.0f} Hz")
print(f"actual_current trails target_current by {peak} samples ({1000 * peak * dt:.0f} ms)")
for tau in [0.0, 0.005, 0.01, 0.02, 0.03, 0.04, 0.05, 0.06]:
    x = np.c_[first_order(tc, tau), np.ones_like(tc)]
    th, *_ = np.linalg.lstsq(x, a, rcond=None)
    print(f"  lag {1000 * tau:4.0f} ms: MAE {np.abs(a - x @ th).mean():.4f} A (a = {th[0]:.3f})")
