"""Draw the frames `examples/rep_sweep.rs` prints for one reposition episode (`FRAME {json}`
lines): each chosen frame from above (x–y) and from the side (x–z), the box outline and every
collision shape of the arm (wrist 3 red, upper arm green, the other links blue), titled with the
step, the unintended-contact body mask and the contact forces. Needs matplotlib.

    cargo run --release --example rep_sweep -- configs/wide-home.toml 9 5 8 1 > frames.txt
    python3 tools/rep_frames.py frames.txt frames.png 100,120,126,128,132
"""

import json
import math
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    frames = [json.loads(l[6:]) for l in open(sys.argv[1]) if l.startswith("FRAME ")]
    if len(sys.argv) > 3:
        want = {int(s) for s in sys.argv[3].split(",")}
        frames = [f for f in frames if f["step"] in want]
    if not frames:
        sys.exit("no FRAME lines (or none at the chosen steps)")
    n = len(frames)
    fig, axs = plt.subplots(2, n, figsize=(3.2 * n, 6.4), squeeze=False)
    for k, f in enumerate(frames):
        bx, by, bz, yaw = f["box"]
        sx, sy, sz = f["size"]
        c, s = math.cos(yaw), math.sin(yaw)
        corners = [(bx + c * dx - s * dy, by + s * dx + c * dy)
                   for dx, dy in [(-sx / 2, -sy / 2), (sx / 2, -sy / 2), (sx / 2, sy / 2),
                                  (-sx / 2, sy / 2), (-sx / 2, -sy / 2)]]
        top, side = axs[0, k], axs[1, k]
        top.plot(*zip(*corners), "k-")
        side.add_patch(plt.Rectangle((bx - sx / 2, bz - sz / 2), sx, sz, fill=False))
        for sh in f["shapes"]:
            name, shape, p, z = sh["name"], sh["shape"], sh["p"], sh["z"]
            colour = "r" if "wrist_3" in name or "flange" in name else ("g" if "upper" in name else "b")
            for ax, (i, j) in ((top, (0, 1)), (side, (0, 2))):
                if shape["type"] in ("cylinder", "capsule"):
                    h = shape["length"] / 2
                    a = [p[m] - z[m] * h for m in range(3)]
                    b = [p[m] + z[m] * h for m in range(3)]
                    ax.plot([a[i], b[i]], [a[j], b[j]], colour + "-", alpha=0.5,
                            lw=max(1.0, shape["radius"] * 200), solid_capstyle="round")
                elif shape["type"] == "sphere":
                    ax.add_patch(plt.Circle((p[i], p[j]), shape["radius"], color=colour, alpha=0.4))
                else:
                    ax.plot(p[i], p[j], colour + "s")
        top.set_title(f"step {f['step']}  unintended {f['unintended']:07b}\n"
                      f"F wrist3 {f['f_wrist3']:.0f} upper {f['f_upper']:.0f} other {f['f_other']:.0f} N",
                      fontsize=8)
        for ax in (top, side):
            ax.set_aspect("equal")
            ax.grid(alpha=0.3)
            ax.set_xlim(-0.1, 1.0)
        top.set_ylim(-0.6, 0.3)
        side.set_ylim(-0.05, 1.1)
    axs[0, 0].set_ylabel("y (m), from above")
    axs[1, 0].set_ylabel("z (m), from the side")
    plt.tight_layout()
    plt.savefig(sys.argv[2], dpi=70)


if __name__ == "__main__":
    main()
