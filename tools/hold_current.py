#!/usr/bin/env python3
"""How predictable is the twin's current during a long hold? (docs/MAPPER.md, "Where the test
error lies".)

For every long hold (all joints commanded still for >= 2.5 s) of the given paired recordings it
takes the hold's mean current after its first second, and fits it per joint by least squares on
(a) tau^sim alone and (b) tau^sim plus asinh-encoded exponential averages (0.25, 1, 4 s) of the
simulated joint velocity at the hold's start and one second into it, leaving out one recording
at a time. It prints the cross-validated rms error of each, and how far the current drifts in a
hold (the mean after the first second against the half-second before it).

Usage: python3 tools/hold_current.py runs/mapper-data/random-1[1-6].mcap runs/mapper-test/random-900[123].mcap
Needs: pip install mcap numpy
"""
import json
import sys

import numpy as np
from mcap.reader import make_reader

RATE = 120.0
STILL = 1e-6  # rad/s: commanded speed of a hold (the waypoint generator commands exact zeros)
MIN_HOLD = 300  # samples (2.5 s)
TAUS = (0.25, 1.0, 4.0)  # s, the velocity averages
VEL_SCALE = 0.0005  # rad/s, the mapper's velocity encoding


def load(path):
    cols = {k: [] for k in ("cqd", "sqd", "tau", "cur")}
    with open(path, "rb") as f:
        for _, ch, m in make_reader(f).iter_messages():
            d = json.loads(m.data)
            if ch.topic == "/cmd/joint_target":
                cols["cqd"].append(d["qd"])
            elif ch.topic == "/sim/joint_state":
                cols["sqd"].append(d["qd"])
                cols["tau"].append(d["tau"])
            elif ch.topic == "/twin/joint_state":
                cols["cur"].append(d["current"])
    n = min(len(v) for v in cols.values())
    return {k: np.asarray(v[:n]) for k, v in cols.items()}


def holds(still):
    out, i, n = [], 0, len(still)
    while i < n:
        if still[i]:
            k = i
            while k < n and still[k]:
                k += 1
            if k - i >= MIN_HOLD:
                out.append((i, k))
            i = k
        else:
            i += 1
    return out


def rows_of(rec_index, d):
    n = len(d["cqd"])
    ema = np.zeros((len(TAUS), n, 6))
    e = np.zeros((len(TAUS), 6))
    alpha = [1.0 - np.exp(-1.0 / (RATE * t)) for t in TAUS]
    for i in range(n):
        for k, a in enumerate(alpha):
            e[k] += a * (d["sqd"][i] - e[k])
            ema[k, i] = e[k]
    still = np.all(np.abs(d["cqd"]) < STILL, axis=1)
    rows = []
    for a, b in holds(still):
        one = a + int(RATE)
        for j in range(6):
            late = d["cur"][one:b, j].mean()
            early = d["cur"][a + int(RATE) // 2 : one, j].mean()
            rows.append(
                [rec_index, j, late, d["tau"][one:b, j].mean(), late - early]
                + [np.arcsinh(ema[k, a, j] / VEL_SCALE) for k in range(len(TAUS))]
                + [np.arcsinh(ema[k, one, j] / VEL_SCALE) for k in range(len(TAUS))]
            )
    return rows


def loro_rms(recs, y, x):
    """Leave-one-recording-out rms error of y ~ x + 1."""
    a = np.c_[x, np.ones(len(x))]
    err = []
    for r in np.unique(recs):
        tr, te = recs != r, recs == r
        c, *_ = np.linalg.lstsq(a[tr], y[tr], rcond=None)
        err.extend(y[te] - a[te] @ c)
    return float(np.sqrt(np.mean(np.square(err))))


def main(paths):
    rows = []
    for i, p in enumerate(paths):
        rows += rows_of(i, load(p))
    r = np.asarray(rows)
    print(f"{len(r) // 6} long holds (>= {MIN_HOLD / RATE:.1f} s) in {len(paths)} recordings")
    print("joint  rms: tau only   + velocity averages   mean |drift|  (A)")
    for j in range(6):
        s = r[r[:, 1] == j]
        recs, y, tau = s[:, 0], s[:, 2], s[:, 3:4]
        base = loro_rms(recs, y, tau)
        rich = loro_rms(recs, y, np.c_[tau, s[:, 5:]])
        print(f"{j:5d}  {base:14.3f}   {rich:19.3f}   {np.abs(s[:, 4]).mean():12.3f}")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
