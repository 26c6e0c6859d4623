#!/usr/bin/env python3
"""How far the measured current drifts after the arm stops, while the simulated arm is still
(docs/MAPPER.md, "The twin's friction holds"): the twin's dry friction should hold a stopped
joint, so its current should stay where the stop left it.

    python3 tools/stop_drift.py REC.mcap [REC.mcap ...]

A stop is a sample where every joint's simulated speed falls below 1e-3 rad/s after some joint
moved faster than 0.05 rad/s, and stays below it for at least 3.5 s. For each joint the drift is
|I(stop + 3 s) − I(stop + 0.25 s)| of the measured (twin) current, minus the same of τ^sim/k
(which is constant while the simulated arm is still). Prints per recording and joint the number
of stops, the median and the largest drift (A). Needs numpy and mcap.
"""
import sys

import numpy as np
from hysteresis_probe import load as paired

HZ = 120


def load(path):
    """q̇^sim, τ^sim/k and the measured current of a paired recording."""
    _, qd, tau, hw, k = paired(path)
    return qd, tau / k, hw


def stops(qd):
    speed = np.abs(qd).max(1)
    out, moved, k = [], False, 0
    need = int(3.5 * HZ)
    while k < len(speed):
        if speed[k] > 0.05:
            moved = True
        elif moved and speed[k] < 1e-3:
            end = k
            while end < len(speed) and speed[end] < 1e-3:
                end += 1
            if end - k >= need:
                out.append(k)
            moved, k = False, end
            continue
        k += 1
    return out


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    a, b = int(0.25 * HZ), int(3.0 * HZ)
    for path in sys.argv[1:]:
        qd, base, cur = load(path)
        s = stops(qd)
        d = np.array([np.abs((cur[t + b] - cur[t + a]) - (base[t + b] - base[t + a])) for t in s])
        if len(d) == 0:
            print(f"{path}: no stops")
            continue
        med = " ".join(f"{x:.3f}" for x in np.median(d, 0))
        mx = " ".join(f"{x:.3f}" for x in d.max(0))
        print(f"{path}: {len(s)} stops; median drift per joint {med} A; largest {mx} A")


if __name__ == "__main__":
    main()
