#!/usr/bin/env python3
"""The largest square inside a reposition placement region (issue 17 asks for at least 30 x 30 cm).

The region is the set of box centres the start draws: the grasp region's centre C (world, base at
the origin) plus (dx, dy) in the region's axes, turned about the base by a bearing in
[-B, B] (`task.start_dx`, `task.start_dy`, `task.start_bearing`). It is a curved band, so a
square fits less than its depth. Bisection on the side over a grid of square positions and turns.

  python3 tools/placement_square.py [DX_LO DX_HI] [--centre X Y] [--dy LO HI] [--bearing B]

Defaults: configs/table-home.toml's large box (centre 0.58, -0.23; dx -0.14..0.18; dy -0.03..0.01;
bearing 0.4).
"""
import argparse
import math


def inside(px, py, c, dx, dy, bmax):
    rho, th = math.hypot(px, py), math.atan2(py, px)
    for k in range(17):
        yp = c[1] + dy[0] + k * (dy[1] - dy[0]) / 16
        if abs(yp) > rho:
            continue
        xp = math.sqrt(rho * rho - yp * yp)
        if abs(th - math.atan2(yp, xp)) <= bmax and c[0] + dx[0] - 1e-9 <= xp <= c[0] + dx[1] + 1e-9:
            return True
    return False


def fits(side, c, dx, dy, bmax):
    samples = [i / 5 for i in range(6)]
    for r0 in (0.3 + 0.002 * i for i in range(200)):
        for ang in (-bmax + 0.025 * j for j in range(int(2 * bmax / 0.025) + 1)):
            for rot in (0.05 * k - 0.3 for k in range(13)):
                ux, uy = math.cos(ang + rot), math.sin(ang + rot)
                ox, oy = r0 * math.cos(ang), r0 * math.sin(ang)
                if all(
                    inside(ox + ux * a * side - uy * (b - 0.5) * side, oy + uy * a * side + ux * (b - 0.5) * side, c, dx, dy, bmax)
                    for a in samples
                    for b in samples
                ):
                    return True
    return False


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("dx", nargs="*", type=float, default=[-0.14, 0.18])
    p.add_argument("--centre", nargs=2, type=float, default=[0.58, -0.23])
    p.add_argument("--dy", nargs=2, type=float, default=[-0.03, 0.01])
    p.add_argument("--bearing", type=float, default=0.4)
    a = p.parse_args()
    lo, hi = 0.0, a.dx[1] - a.dx[0]
    for _ in range(8):
        m = (lo + hi) / 2
        lo, hi = (m, hi) if fits(m, a.centre, a.dx, a.dy, a.bearing) else (lo, m)
    print(f"dx {a.dx[0]:+.3f}..{a.dx[1]:+.3f} m: largest square inside ≈ {lo:.3f} m")


if __name__ == "__main__":
    main()
