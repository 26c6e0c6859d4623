"""PyTorch (CPU) references for `calm bench ppo`, `calm bench student` and `calm bench mapper`:
the same networks, shapes, losses and optimisers, read from the same calm TOML config, on
synthetic data, timed the same way (one warm-up, then forward + backward + optimiser steps).
Prints one JSON object per call.

  bench_torch.py ppo     --config configs/paper.toml   # PPO update samples/s (all epochs)
  bench_torch.py student --config configs/paper.toml   # BC sequences/s at the profile's batch
  bench_torch.py mapper  --config configs/paper.toml   # Transformer mapper samples/s
"""

import argparse
import json
import math
import time
import tomllib

import torch
import torch.nn as nn
import torch.nn.functional as F

OBS_D, HISTORY_K, X_DIM = 34, 30, 30  # the student's observation, its history, the mapper input


def row_width(m):
    """Values per mapper window row: x_m's 30 plus six per `[mapper] hysteresis_widths`."""
    return X_DIM + 6 * len(m.get("hysteresis_widths", []))


def mlp(sizes, act):
    layers = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        layers += [nn.Linear(a, b), act()]
    return layers


# ---------------------------------------------------------------- PPO
def bench_ppo(cfg, args):
    s = cfg["ppo"]
    act = {"elu": nn.ELU, "tanh": nn.Tanh, "relu": nn.ReLU}[s["activation"]]
    od, ad, hid = args.obs_dim, 6, s["hidden"]
    actor = nn.Sequential(*mlp([od] + hid, act), nn.Linear(hid[-1], ad))
    critic = nn.Sequential(*mlp([od] + hid, act), nn.Linear(hid[-1], 1))
    log_std = nn.Parameter(torch.full((ad,), s["init_log_std"]))
    params = list(actor.parameters()) + list(critic.parameters()) + [log_std]
    opt = torch.optim.Adam(params, lr=s["lr"])
    n = s["num_envs"] * s["steps_per_env"]
    mb = n // s["minibatches"]
    g = torch.Generator().manual_seed(args.seed)
    obs = torch.rand(n, od, generator=g) * 2 - 1
    actions = torch.randn(n, ad, generator=g)
    old_logp = torch.randn(n, generator=g)
    adv = torch.randn(n, generator=g)
    ret = torch.randn(n, generator=g)
    old_v = torch.randn(n, generator=g)

    def update():
        for _ in range(s["epochs"]):
            perm = torch.randperm(n, generator=g)
            for k in range(s["minibatches"]):
                i = perm[k * mb:(k + 1) * mb]
                mu = actor(obs[i])
                var = torch.exp(2 * log_std)
                logp = (-0.5 * ((actions[i] - mu) ** 2) / var - log_std
                        - 0.5 * math.log(2 * math.pi)).sum(1)
                ratio = torch.exp(logp - old_logp[i])
                a = adv[i]
                surr = -torch.min(ratio * a, ratio.clamp(1 - s["clip"], 1 + s["clip"]) * a).mean()
                v = critic(obs[i]).squeeze(1)
                v_clip = old_v[i] + (v - old_v[i]).clamp(-s["clip"], s["clip"])
                vl = torch.max((v - ret[i]) ** 2, (v_clip - ret[i]) ** 2).mean()
                entropy = (log_std + 0.5 * math.log(2 * math.pi * math.e)).sum()
                loss = surr + s["value_coef"] * vl - s["entropy_coef"] * entropy
                opt.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(params, s["max_grad_norm"])
                opt.step()
                with torch.no_grad():  # the approximate KL the trainer reads per minibatch
                    (old_logp[i] - logp).mean().item()

    update()  # warm-up
    t0 = time.perf_counter()
    for _ in range(args.iterations):
        update()
    el = time.perf_counter() - t0
    return {"update_samples_per_s": args.iterations * s["epochs"] * n / el,
            "samples_per_iteration": n, "minibatch": mb, "epochs": s["epochs"],
            "hidden": hid, "obs_dim": od}


# ---------------------------------------------------------------- student
class Student(nn.Module):
    def __init__(self, s):
        super().__init__()
        self.encoder = nn.Linear(OBS_D, s["encoder"])
        self.gru = nn.GRU(s["encoder"], s["hidden"], s["layers"], batch_first=True)
        self.act = nn.Sequential(*mlp([s["hidden"]] + s["action_head"], nn.ELU),
                                 nn.Linear(([s["hidden"]] + s["action_head"])[-1], 6))
        self.stage = nn.Sequential(*mlp([s["hidden"]] + s["stage_head"], nn.ELU),
                                   nn.Linear(([s["hidden"]] + s["stage_head"])[-1], 3))

    def forward(self, x):
        h, _ = self.gru(F.elu(self.encoder(x)))
        h = h[:, -1]
        return torch.tanh(self.act(h)), self.stage(h)


def bench_student(cfg, args):
    s = cfg["student"]
    net = Student(s)
    opt = torch.optim.AdamW(net.parameters(), lr=s["lr"], weight_decay=s["weight_decay"], eps=1e-8)
    b = s["batch"]
    g = torch.Generator().manual_seed(args.seed)
    x = torch.rand(b, HISTORY_K, OBS_D, generator=g) * 2 - 1
    y = torch.rand(b, 6, generator=g) - 0.5
    z = torch.randint(0, 3, (b,), generator=g)

    def step():
        a, logits = net(x)
        loss = ((a - y) ** 2).mean() + s["stage_loss_weight"] * F.cross_entropy(logits, z)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    step()
    t0 = time.perf_counter()
    for _ in range(args.batches):
        step()
    el = time.perf_counter() - t0
    return {"train_sequences_per_s": args.batches * b / el, "batch": b,
            "params": sum(p.numel() for p in net.parameters())}


# ---------------------------------------------------------------- mapper
class Block(nn.Module):
    def __init__(self, d, heads, d_ff):
        super().__init__()
        self.ln1, self.ln2 = nn.LayerNorm(d), nn.LayerNorm(d)
        self.qkv, self.out = nn.Linear(d, 3 * d), nn.Linear(d, d)
        self.ff1, self.ff2 = nn.Linear(d, d_ff), nn.Linear(d_ff, d)
        self.heads = heads

    def forward(self, x, queries):
        b, t, d = x.shape
        q, k, v = self.qkv(self.ln1(x)).chunk(3, dim=2)
        split = lambda z: z.reshape(b, z.shape[1], self.heads, d // self.heads).transpose(1, 2)
        if queries < t:  # the last block computes only the tokens the head reads
            q, x = q[:, t - queries:], x[:, t - queries:]
        att = F.scaled_dot_product_attention(split(q), split(k), split(v), is_causal=queries == t)
        x = x + self.out(att.transpose(1, 2).reshape(b, queries, d))
        return x + self.ff2(F.gelu(self.ff1(self.ln2(x))))


class Mapper(nn.Module):
    def __init__(self, h, f, t, width=X_DIM):
        super().__init__()
        d = t["d_model"]
        # Tokens of `patch` consecutive rows (calm's `[mapper.transformer] patch`, default 1).
        self.patch = t.get("patch", 1)
        self.embed, self.embed_ln = nn.Linear(width * self.patch, d), nn.LayerNorm(d)
        self.pos = nn.Parameter(torch.randn(h // self.patch, d) * t["pos_init_std"])
        self.blocks = nn.ModuleList(Block(d, t["heads"], t["d_ff"]) for _ in range(t["layers"]))
        self.ln_f, self.head = nn.LayerNorm(d), nn.Linear(d, f * 6)
        self.skip_gain = nn.Parameter(torch.ones(1, 1, 6))
        self.skip_bias = nn.Parameter(torch.zeros(1, 1, 6))
        self.f = f

    def forward(self, x):
        b, rows, c = x.shape
        t = rows // self.patch
        z = F.gelu(self.embed_ln(self.embed(x.reshape(b, t, c * self.patch)))) + self.pos[-t:]
        for i, blk in enumerate(self.blocks):
            z = blk(z, 1 if i + 1 == len(self.blocks) else t)
        out = self.head(self.ln_f(z[:, -1])).reshape(b, self.f, 6)
        return out + x[:, -1:, 24:30] * self.skip_gain + self.skip_bias


def alignment_loss(pred, target, m):
    d = m["huber_delta"]
    huber = lambda e: F.huber_loss(e, torch.zeros_like(e), delta=d)
    e = pred - target
    loss = huber(e) + m["first_step_weight"] * huber(e[:, :1])
    d1 = e[:, 1:] - e[:, :-1]
    d2 = d1[:, 1:] - d1[:, :-1]
    return loss + m["lambda_d1"] * huber(d1) + m["lambda_d2"] * huber(d2)


def bench_mapper(cfg, args):
    m = cfg["mapper"]
    t = m["transformer"]
    h, f, b = m["history"], m["horizon"], m["batch"]
    w = row_width(m)
    net = Mapper(h, f, t, w)
    opt = torch.optim.AdamW(net.parameters(), lr=t["lr"], weight_decay=0.0, eps=1e-8)
    g = torch.Generator().manual_seed(args.seed)

    def step():
        x = torch.rand(b, h, w, generator=g) * 2 - 1
        y = torch.rand(b, f, 6, generator=g) * 2 - 1
        t0 = time.perf_counter()
        loss = alignment_loss(net(x), y, m)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return time.perf_counter() - t0

    step()
    total = sum(step() for _ in range(args.batches))
    return {"train_samples_per_s": args.batches * b / total, "batch": b, "history": h,
            "horizon": f, "params": sum(p.numel() for p in net.parameters())}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", choices=["ppo", "student", "mapper"])
    ap.add_argument("--config", default="configs/paper.toml")
    ap.add_argument("--threads", type=int, default=0, help="0 = all cores")
    ap.add_argument("--iterations", type=int, default=3, help="PPO iterations")
    ap.add_argument("--batches", type=int, default=10, help="student / mapper batches")
    ap.add_argument("--obs-dim", type=int, default=53)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    with open(args.config, "rb") as fh:
        cfg = tomllib.load(fh)
    out = {"ppo": bench_ppo, "student": bench_student, "mapper": bench_mapper}[args.what](cfg, args)
    out.update({"engine": f"torch {torch.__version__}", "threads": torch.get_num_threads()})
    print(json.dumps(out))


if __name__ == "__main__":
    main()
