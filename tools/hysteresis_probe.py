#!/usr/bin/env python3
"""How much the twin's current depends on the state of a play operator (the hysteresis channels
of docs/MAPPER.md, "Hysteresis channels"), seen with a per-joint least-squares probe.

    python3 tools/hysteresis_probe.py TRAIN.mcap VALIDATION.mcap

Both recordings must be training recordings (never the test set). For each joint the probe
fits the measured current on TRAIN from the simulated effort, velocity, two tanh-squashed
velocity signs and a constant, alone and with the play operators of each width set run over a
4.5 s dilated window of q^sim (the 60 newest samples, then every 8th, as `--history-step 8
--history-recent 60` lays the rows out) and their products with |τ^sim/k|, and prints the mean
absolute error on VALIDATION per joint. Needs numpy and mcap (`pip install numpy mcap`).
"""
import json
import sys

import numpy as np
from mcap.reader import make_reader

WIDTH_SETS = [
    (),
    (0.001,),
    (0.002,),
    (0.0005, 0.002),
    (0.0005, 0.002, 0.008),
    (0.001, 0.004, 0.016),
    (0.0005, 0.002, 0.008, 0.03),
    (0.0002, 0.0005, 0.001, 0.002, 0.004, 0.008),
]


def load(path):
    """q^sim, q̇^sim, τ^sim, the measured current and the drive gains of a paired recording."""
    sim, hw, k = [], [], None
    with open(path, "rb") as f:
        for _, ch, m in make_reader(f).iter_messages():
            if ch.topic == "/paired/info":
                k = np.array(json.loads(m.data)["k_drive"])
            elif ch.topic == "/sim/joint_state":
                d = json.loads(m.data)
                sim.append(d["q"] + d["qd"] + d["tau"])
            elif ch.topic == "/twin/joint_state":
                hw.append(json.loads(m.data)["current"])
    sim, hw = np.array(sim), np.array(hw)
    return sim[:, :6], sim[:, 6:12], sim[:, 12:18], hw, k


def window_lags(recent=60, rows=120, step=8):
    """Lags of a dilated window's rows, oldest first."""
    lags = [i if i < recent else i + (i + 1 - recent) * (step - 1) for i in range(rows)]
    return lags[::-1]


def play(q, width, lags):
    """(q − y)/(w/2) at every sample, y the play operator run over the window's rows."""
    n, half = len(q), width / 2
    idx = np.arange(n)
    y = q[np.clip(idx - lags[0], 0, None)].copy()
    for lag in lags[1:]:
        x = q[np.clip(idx - lag, 0, None)]
        y = np.clip(y, x - half, x + half)
    return (q - y) / half


def features(rec, widths, j, lags):
    q, qd, tau, _, k = rec
    base = tau[:, j] / k[j]
    cols = [base, qd[:, j], np.tanh(qd[:, j] / 1e-2), np.tanh(qd[:, j] / 1e-3), np.ones(len(q))]
    for w in widths:
        p = play(q[:, j : j + 1], w, lags)[:, 0]
        cols += [p, np.abs(base) * p]
    return np.stack(cols, 1)


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    train, val = load(sys.argv[1]), load(sys.argv[2])
    lags = window_lags()
    start = lags[0]  # the first full window
    print("widths (mrad)".ljust(28), " ".join(f"joint {j}" for j in range(6)), " mean")
    for widths in WIDTH_SETS:
        errs = []
        for j in range(6):
            xt = features(train, widths, j, lags)[start:]
            xv = features(val, widths, j, lags)[start:]
            w = np.linalg.lstsq(xt, train[3][start:, j], rcond=None)[0]
            errs.append(np.abs(xv @ w - val[3][start:, j]).mean())
        name = ", ".join(f"{1000 * w:g}" for w in widths) or "none"
        print(name.ljust(28), " ".join(f"{e:.4f} " for e in errs), f"{np.mean(errs):.4f}")


if __name__ == "__main__":
    main()
