"""MuJoCo reference for `calm bench sim`: the same scene (`mujoco_scene.py`), the same batch of
environments holding their home pose with the box resting, stepped the same way (a policy step =
`decimation` physics steps at 120 Hz, 30 warm-up policy steps, then about `--seconds` of wall
time), on one thread. Prints one JSON object.

The arm's servo target is set once per policy step and MuJoCo runs the policy step's physics in
one call (`nstep`): with zero actions the target does not move within it, so this is the same
motion as calm's per-physics-step interpolation, at the least Python overhead (which would only
count against MuJoCo).
"""

import argparse
import json
import time

import mujoco
import numpy as np

from mujoco_scene import load_config, scene_xml


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--config", default="configs/quick.toml")
    ap.add_argument("--envs", type=int, default=16)
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--iterations", type=int, default=None,
                    help="solver iterations (default: MuJoCo's own, Newton with early exit)")
    args = ap.parse_args()
    cfg = load_config(args.config)
    model = mujoco.MjModel.from_xml_string(scene_xml(cfg))
    if args.iterations is not None:
        model.opt.iterations = args.iterations
    decimation = round(cfg["sim"]["physics_hz"] / cfg["sim"]["policy_hz"]) * cfg["sim"]["pd_updates"]
    home = np.array(cfg["sim"]["home_q"])
    datas = []
    for _ in range(args.envs):
        d = mujoco.MjData(model)
        d.qpos[:6] = home
        d.ctrl[:] = home
        mujoco.mj_forward(model, d)
        datas.append(d)

    def policy_step():
        for d in datas:
            d.ctrl[:] = home
            mujoco.mj_step(model, d, nstep=decimation)

    for _ in range(30):
        policy_step()
    t0 = time.perf_counter()
    rounds = 0
    while time.perf_counter() - t0 < args.seconds or rounds == 0:
        policy_step()
        rounds += 1
    el = time.perf_counter() - t0
    policy = rounds * args.envs
    d = datas[0]
    drift = float(np.abs(d.qpos[:6] - home).max())
    box_z = float(d.qpos[6 + 2])
    print(json.dumps({
        "engine": f"mujoco {mujoco.__version__}",
        "envs": args.envs,
        "threads": 1,
        "seconds": el,
        "policy_steps": policy,
        "policy_steps_per_s": policy / el,
        "physics_steps_per_s": policy * decimation / el,
        "timestep": model.opt.timestep,
        "solver": ["PGS", "CG", "Newton"][model.opt.solver],
        "iterations": model.opt.iterations,
        "contacts_env0": int(d.ncon),
        "arm_drift_rad": drift,
        "box_centre_z": box_z,
    }))


if __name__ == "__main__":
    main()
