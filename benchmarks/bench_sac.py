"""Gradient updates per second of our SAC against Stable-Baselines3's SAC, in the same run.

Both learners get the same networks ([256, 256] policy and twin Q-networks), batch 256, Adam at
1e-4, automatic entropy, a replay buffer pre-filled with random transitions; we time the
gradient steps only (SB3: ``model.train(gradient_steps=n)``; ours: ``agent.update`` on a sampled
batch, sampling included), at every requested thread count. Ours is its one path: float32, the
twin critics fused (one batched matmul per layer). Measurements are interleaved in rounds (each
learner timed once per round) and medians are reported; the ratio to SB3 is the median of the
per-round ratios, because this machine's 2 cores are shared and their speed drifts.
(`benchmarks/results/bench_sac*.json` from before 2026-12-22 also hold the removed variants:
two separate critics, ``fp32``, and bfloat16 autocast, ``bf16`` and ``bf16-fused``.)

Sizes: ``current`` (the default environment's own observation and action, read from
``MAISACEnv()`` when the benchmark runs, so the yardstick follows the defaults; ours is timed
twice, plain and ``ours+slot``: with the default preset's slot-model loss, the slot's reward
evaluated through the environment's model on the preset's rows of a batch (``reward_grad_batch``,
read from `maisac.presets`: 64), over a buffer of real transitions),
``default`` (obs 300, act 80, the issue's yardstick), ``maisac`` (the scenario's 385 / 183 before
the WMMSE beams and candidate layouts), ``pendulum`` (3 / 1, on Pendulum-v1 for SB3).

    python benchmarks/bench_sac.py                       # everything, ~10 min on 2 busy cores
    python benchmarks/bench_sac.py --sizes pendulum --threads 1 --rounds 3
    python benchmarks/bench_sac.py --sizes current --threads 1 --rounds 5
    python benchmarks/bench_sac.py --sizes current --device cuda --rounds 5   # on a GPU

``--device`` puts both learners' networks, batches and buffers there (and the slot model's
environment for ``ours+slot``); every timing then waits for the device (`sync`).

Each row also gives the floor of the update: its matrix products' real FLOPs (forward and
backward, `bench_env.product_flops`) over this machine's measured rate on the
update's largest product (`matmul_rate`), i.e. the most updates a second that the products
alone allow; the ratio of two learners' floors bounds what any rewrite of the same arithmetic
can gain.

Stable-Baselines3 is a benchmark-only extra: pip install stable-baselines3 -c constraints.txt
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from bench_env import product_flops  # this folder's script (on sys.path when run)

from maisac.buffers import ReplayBuffer
from maisac.env import MAISACEnv, MAISACVectorEnv
from maisac.presets import preset_settings
from maisac.sac import SAC, SACConfig
from maisac.tasks import SlotReward

SIZES = {"current": None, "default": (300, 80), "maisac": (385, 183), "pendulum": (3, 1)}
"""obs / act sizes; ``current``: the default environment's, read when the benchmark runs."""
BATCH, FILL = 256, 5000
OURS = dict(hidden=(256, 256), lr=1e-4, batch_size=BATCH, autotune_alpha=True)
"""Our SAC's settings here, SB3's below: given, not taken from the defaults, so that the two
learners keep the same networks, optimiser and entropy tuning whatever the defaults become."""


class BoxEnv(gym.Env):
    """Spaces only (SB3 needs an env to build its networks); never stepped."""

    def __init__(self, obs_dim: int, act_dim: int):
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (obs_dim,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (act_dim,), np.float32)


def random_transitions(obs_dim, act_dim, n, seed=0):
    rng = np.random.default_rng(seed)
    return (
        rng.uniform(-1, 1, (n, obs_dim)).astype(np.float32),
        rng.uniform(-1, 1, (n, act_dim)).astype(np.float32),
        rng.normal(size=n).astype(np.float32),
        rng.uniform(-1, 1, (n, obs_dim)).astype(np.float32),
    )


def sync(device) -> None:
    """Wait for the work queued on ``device`` (a CUDA device runs asynchronously)."""
    if torch.device(device).type == "cuda":
        torch.cuda.synchronize(device)


class Ours:
    def __init__(self, obs_dim, act_dim, device="cpu"):
        self.agent = SAC(obs_dim, act_dim, SACConfig(**OURS), seed=0, device=device)
        self.buffer = ReplayBuffer(obs_dim, act_dim, FILL, device=device)
        o, a, r, o2 = random_transitions(obs_dim, act_dim, FILL)
        self.buffer.add(o, a, r, o2, np.zeros(FILL))

    def run(self, n):
        for _ in range(n):
            self.agent.update(self.buffer.sample(BATCH, self.agent.generator))


def current_sizes() -> tuple[int, int]:
    """The default environment's observation and action sizes."""
    env = MAISACEnv()
    return int(env.observation_space.shape[0]), int(env.action_space.shape[0])


class OursSlot(Ours):
    """Ours with the default preset's slot-model loss (its ``reward_grad_*`` settings, read
    from `maisac.presets`: on, a 1 dB step, 64 rows), over FILL real transitions of the default
    environment at random actions (their slot models are the slots' geometry, which the loss
    evaluates). The policy steps at every update, as SB3's does (the preset's ``policy_delay``
    of 2 is not applied: the comparison is per update of both networks)."""

    def __init__(self, obs_dim, act_dim, device="cpu", fill=FILL):
        preset = {
            k: v for k, v in preset_settings("sac", "maisac").items() if k.startswith("reward_grad")
        }
        env = MAISACEnv(device=device)
        slot = SlotReward(env, step_db=preset["reward_grad_step_db"])
        cfg = SACConfig(**OURS, **preset)
        self.agent = SAC(obs_dim, act_dim, cfg, seed=0, device=device, slot_reward=slot)
        self.buffer = ReplayBuffer(obs_dim, act_dim, fill, device=device, slot_model=slot.size)
        vec = MAISACVectorEnv(100, env.config, device=device)
        rng = np.random.default_rng(0)
        obs, _ = vec.reset(seed=0)
        while self.buffer.size < fill:
            a = rng.uniform(-1, 1, (100, act_dim)).astype(np.float32)
            nxt, r, term, _, info = vec.step(a)
            self.buffer.add(obs, a, r, nxt, term, info["slot_model"])
            obs = nxt


class SB3:
    def __init__(self, obs_dim, act_dim, size, device="cpu"):
        from stable_baselines3 import SAC as SB3SAC
        from stable_baselines3.common.logger import configure

        env = gym.make("Pendulum-v1") if size == "pendulum" else BoxEnv(obs_dim, act_dim)
        self.model = SB3SAC(
            "MlpPolicy",
            env,
            learning_rate=1e-4,
            batch_size=BATCH,
            buffer_size=FILL,
            learning_starts=0,
            policy_kwargs=dict(net_arch=[256, 256]),
            device=device,
            seed=0,
        )
        self.model.set_logger(configure(None, []))
        rb = self.model.replay_buffer
        o, a, r, o2 = random_transitions(obs_dim, act_dim, FILL)
        rb.observations[:, 0] = o
        rb.actions[:, 0] = a
        rb.rewards[:, 0] = r
        rb.next_observations[:, 0] = o2
        rb.dones[:] = 0
        rb.full, rb.pos = True, 0

    def run(self, n):
        self.model.train(gradient_steps=n, batch_size=BATCH)


def update_flops(learner) -> float:
    """Real FLOPs of one update of ``learner``'s matrix products, forward and backward
    (`bench_env.product_flops`: a complex product, in the slot-model loss, counts 4 real ones;
    the elementwise operations, the optimiser and any Python count nothing)."""
    return product_flops(lambda: learner.run(1))[0]


def matmul_rate(obs_dim: int, act_dim: int, reps: int = 50, device="cpu") -> float:
    """FLOP/s of this machine at the threads set, on the update's largest product: both
    critics' first layer at once, [2, BATCH, obs + act] x [2, obs + act, 256] plus the bias (the
    best of three timings of ``reps`` products)."""
    a = torch.randn(2, BATCH, obs_dim + act_dim, device=device)
    w = torch.randn(2, obs_dim + act_dim, 256, device=device)
    bias = torch.randn(2, 1, 256, device=device)
    best = float("inf")
    for _ in range(3):
        sync(device)
        start = time.perf_counter()
        for _ in range(reps):
            torch.baddbmm(bias, a, w)
        sync(device)
        best = min(best, (time.perf_counter() - start) / reps)
    return 2 * 2 * BATCH * (obs_dim + act_dim) * 256 / best


def bench(sizes, threads, n_updates, rounds, with_sb3, device="cpu", fill=FILL):
    results = []
    for size in sizes:
        obs_dim, act_dim = SIZES[size] or current_sizes()
        learners = {"ours": Ours(obs_dim, act_dim, device)}
        if size == "current":
            learners["ours+slot"] = OursSlot(obs_dim, act_dim, device, fill)
        if with_sb3:
            learners["sb3"] = SB3(obs_dim, act_dim, size, device)
        for t in threads:
            torch.set_num_threads(t)
            rates = {name: [] for name in learners}
            for learner in learners.values():  # warm up (allocator, oneDNN kernels)
                learner.run(5)
            flops = {name: update_flops(learner) for name, learner in learners.items()}
            peak = matmul_rate(obs_dim, act_dim, device=device)
            for _ in range(rounds):
                for name, learner in learners.items():
                    sync(device)
                    start = time.perf_counter()
                    learner.run(n_updates)
                    sync(device)
                    rates[name].append(n_updates / (time.perf_counter() - start))
            for name, r in rates.items():
                row = {
                    "size": size,
                    "device": str(device),
                    "obs_dim": obs_dim,
                    "act_dim": act_dim,
                    "threads": t,
                    "learner": name,
                    "updates_per_s": statistics.median(r),
                    "rounds": r,
                    "gflop_per_update": flops[name] / 1e9,
                    "matmul_gflop_per_s": peak / 1e9,
                    # the most updates a second the matrix products alone allow at that rate
                    "floor_updates_per_s": peak / flops[name],
                }
                results.append(row)
                print(
                    f"{size:9s} obs {obs_dim:3d} act {act_dim:3d} threads {t}  {name:10s} "
                    f"{row['updates_per_s']:7.1f} upd/s  (rounds {[round(x, 1) for x in r]}); "
                    f"{row['gflop_per_update']:.3f} GFLOP an update: at most "
                    f"{row['floor_updates_per_s']:.1f} upd/s at {row['matmul_gflop_per_s']:.1f} "
                    "GFLOP/s",
                    flush=True,
                )
    return results


def ratios(results):
    """Ours / SB3, paired round by round (the two were timed seconds apart, so a load change on
    the shared machine hits both), then the median over rounds; same size, same threads."""
    sb3 = {(r["size"], r["threads"]): r["rounds"] for r in results if r["learner"] == "sb3"}
    out = []
    for r in results:
        key = (r["size"], r["threads"])
        if r["learner"] == "sb3" or key not in sb3:
            continue
        paired = [ours / theirs for ours, theirs in zip(r["rounds"], sb3[key], strict=True)]
        out.append(
            {
                "size": r["size"],
                "threads": r["threads"],
                "learner": r["learner"],
                "ratio_vs_sb3": statistics.median(paired),
                "ratio_rounds": [round(x, 2) for x in paired],
            }
        )
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--sizes", nargs="+", default=list(SIZES), choices=list(SIZES))
    p.add_argument("--threads", nargs="+", type=int, default=[1, 2])
    p.add_argument("--updates", type=int, default=30, help="updates per timed round")
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--no-sb3", action="store_true", help="skip Stable-Baselines3")
    p.add_argument("--device", default="cpu", help="torch device of both learners (default cpu)")
    p.add_argument(
        "--fill",
        type=int,
        default=FILL,
        help=f"real transitions in ours+slot's buffer (default {FILL}; at least {BATCH})",
    )
    p.add_argument("--out", default="benchmarks/results/bench_sac.json")
    args = p.parse_args(argv)
    if args.fill < BATCH:
        p.error(f"--fill: must be at least the batch, {BATCH}, got {args.fill}")

    results = bench(
        args.sizes, args.threads, args.updates, args.rounds, not args.no_sb3, args.device, args.fill
    )
    rel = ratios(results)
    for r in rel:
        print(
            f"{r['size']:9s} threads {r['threads']}  {r['learner']:10s} "
            f"x{r['ratio_vs_sb3']:.2f} vs SB3 (median of per-round ratios {r['ratio_rounds']})"
        )
    versions = {"python": platform.python_version(), "torch": torch.__version__}
    try:
        import stable_baselines3

        versions["stable_baselines3"] = stable_baselines3.__version__
    except ImportError:
        pass
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "settings": vars(args),
        "batch": BATCH,
        "hidden": [256, 256],
        "cpu": platform.processor() or platform.machine(),
        "versions": versions,
        "results": results,
        "ratios": rel,
    }
    out.write_text(json.dumps(payload, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
