"""Run each `calm bench` beside its MuJoCo / PyTorch reference in one sitting and print the
ratios (calm ÷ reference; > 1 means calm is faster). Each pair runs `--rounds` times,
alternating calm and reference, so that a change in the machine's speed during the sitting
falls on both; the table shows the median of each side. Writes all raw results as JSON.
"""

import argparse
import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent


def run_json(cmd):
    out = subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True, text=True).stdout
    lines = [l for l in out.splitlines() if l.startswith("{")]
    return json.loads(lines[-1])


def pairs(calm, py, args):
    sim_s = str(args.sim_seconds)
    it = str(args.ppo_iterations)
    nb = str(args.batches)
    return [
        ("sim, quick, 1 thread (policy steps/s)",
         [calm, "bench", "sim", "--profile", "quick", "--envs", "16", "--seconds", sim_s,
          "--threads", "1", "--json"], "policy_steps_per_s",
         [py, str(HERE / "bench_mujoco.py"), "--config", "configs/quick.toml",
          "--envs", "16", "--seconds", sim_s], "policy_steps_per_s"),
        ("sim, quick, 2 threads ÷ calm 1 thread",
         [calm, "bench", "sim", "--profile", "quick", "--envs", "16", "--seconds", sim_s,
          "--threads", "2", "--json"], "policy_steps_per_s",
         [calm, "bench", "sim", "--profile", "quick", "--envs", "16", "--seconds", sim_s,
          "--threads", "1", "--json"], "policy_steps_per_s"),
        ("PPO update, paper (samples/s)",
         [calm, "bench", "ppo", "--profile", "paper", "--iterations", it, "--json"],
         "update_samples_per_s",
         [py, str(HERE / "bench_torch.py"), "ppo", "--config", "configs/paper.toml",
          "--iterations", it], "update_samples_per_s"),
        ("student BC, paper (sequences/s)",
         [calm, "bench", "student", "--profile", "paper", "--json"], "train_sequences_per_s",
         [py, str(HERE / "bench_torch.py"), "student", "--config", "configs/paper.toml",
          "--batches", nb], "train_sequences_per_s"),
        ("mapper Transformer, paper (samples/s)",
         [calm, "bench", "mapper", "--profile", "paper", "--models", "transformer",
          "--batches", nb, "--json"], "models.0.train_samples_per_s",
         [py, str(HERE / "bench_torch.py"), "mapper", "--config", "configs/paper.toml",
          "--batches", nb], "train_samples_per_s"),
    ]


def pick(obj, path):
    for k in path.split("."):
        obj = obj[int(k)] if isinstance(obj, list) else obj[k]
    return float(obj)


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--calm", default=str(ROOT / "target/release/calm"))
    ap.add_argument("--python", default=sys.executable)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--sim-seconds", type=float, default=4.0)
    ap.add_argument("--ppo-iterations", type=int, default=3)
    ap.add_argument("--batches", type=int, default=10)
    ap.add_argument("--only", default=None, help="run only rows whose name contains this")
    ap.add_argument("--out", default=str(ROOT / "runs/compare"))
    args = ap.parse_args()
    rows, raw = [], []
    for name, ccmd, ckey, rcmd, rkey in pairs(args.calm, args.python, args):
        if args.only and args.only not in name:
            continue
        cv, rv = [], []
        for _ in range(args.rounds):
            c = run_json(ccmd)
            r = run_json(rcmd)
            cv.append(pick(c, ckey))
            rv.append(pick(r, rkey))
            raw.append({"row": name, "calm": c, "reference": r})
        cm, rm = statistics.median(cv), statistics.median(rv)
        rows.append((name, cm, rm, cm / rm))
        print(f"{name:42s} calm {cm:12.1f}   ref {rm:12.1f}   ratio {cm / rm:5.2f}", flush=True)
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"compare-{stamp}.json"
    meta = {"utc": stamp, "machine": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(), "rounds": args.rounds}
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps({"meta": meta, "rows": [
        {"row": n, "calm": c, "reference": r, "ratio": q} for n, c, r, q in rows], "raw": raw},
        indent=1))
    tmp.rename(path)
    print("\n| row | calm | reference | ratio |\n|---|---|---|---|")
    for n, c, r, q in rows:
        print(f"| {n} | {c:,.0f} | {r:,.0f} | {q:.2f}× |")
    print(f"\nraw results: {path}")


if __name__ == "__main__":
    main()
