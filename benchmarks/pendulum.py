"""Learning check on gymnasium's Pendulum-v1, a task nobody here wrote: SAC, DDPG, PPO (CMA-ES).

The mean return of 10 evaluation episodes of the deterministic policy (SAC: tanh(mu(s)); DDPG:
mu(s); PPO: clip(mu(s))), episode i reset with seed 10000 + i, must reach -200 or more. SAC's and
DDPG's budget is 20,000 environment steps (issue 5); PPO usually needs more, so ``--steps`` sets
it. Training goes through `maisac.train.train` (one epoch = one rollout of T steps: 200 = one
Pendulum episode unless ``--hp rollout_steps=...``); the evaluation runs every ``--eval-every``
epochs on its own environment and draws nothing from the training RNGs.

Hyperparameters are the configs' defaults (the paper's common settings: [256, 256], lr 1e-4,
batch / minibatch 256) unless ``--hp`` overrides them.

    python benchmarks/pendulum.py --algo sac --seeds 0 1 2
    python benchmarks/pendulum.py --algo ddpg --seeds 0 1 2
    python benchmarks/pendulum.py --algo ppo --seeds 0 --steps 200000 --eval-every 25

Writes benchmarks/results/pendulum_<algo>.json and .csv (one row per evaluation) unless --out.
"""

from __future__ import annotations

import argparse
import csv
import json
import platform
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from maisac.cli import parse_overrides
from maisac.evaluation import agent_policy, evaluate
from maisac.presets import ALGORITHMS
from maisac.train import RunConfig, epoch_steps, train

THRESHOLD = -200.0
BUDGETS = {"sac": 20_000, "ddpg": 20_000, "ppo": 200_000}
"""Default environment steps per seed."""


def run_seed(algo: str, seed: int, cfg, eval_every: int, eval_episodes: int) -> list[dict]:
    eval_env = gym.make("Pendulum-v1")
    curve: list[dict] = []
    t0 = time.perf_counter()

    def on_epoch(epoch, row, agent):
        if epoch % eval_every and epoch != cfg.epochs:
            return
        res = evaluate(eval_env, agent_policy(agent, eval_env.action_space), eval_episodes, 10_000)
        point = {
            "algo": algo,
            "seed": seed,
            "epoch": epoch,
            "env_steps": row["env_steps"],
            "eval_mean_return": res["mean_return"],
            "eval_std_return": res["std_return"],
            "train_return": row["cumulative_reward"],
            "alpha": row.get("alpha"),
            "actor_loss": row.get("actor_loss"),
            "critic_loss": row.get("critic_loss"),
            "wall_s": time.perf_counter() - t0,
        }
        curve.append(point)
        print(
            f"{algo} seed {seed} steps {point['env_steps']:7d}  eval "
            f"{point['eval_mean_return']:8.1f} +- {point['eval_std_return']:6.1f}  train "
            f"{point['train_return']:8.1f}  {point['wall_s']:6.0f} s",
            flush=True,
        )

    train(
        gym.make("Pendulum-v1"),
        cfg,
        RunConfig(seed=seed, threads=1),
        algorithm=algo,
        callback=on_epoch,
    )
    return curve


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--algo", choices=sorted(BUDGETS), required=True)
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    p.add_argument("--steps", type=int, help="environment steps per seed (ddpg 20k, ppo 200k)")
    p.add_argument("--eval-every", type=int, default=5, help="epochs between evaluations")
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument("--hp", action="append", metavar="KEY=VALUE", help="config override")
    p.add_argument("--out", help="output stem (default benchmarks/results/pendulum_<algo>)")
    args = p.parse_args(argv)

    torch.set_num_threads(1)
    config_cls = ALGORITHMS[args.algo][0]
    hp = parse_overrides(args.hp, "--hp")
    steps = args.steps if args.steps is not None else BUDGETS[args.algo]
    per_epoch = epoch_steps(config_cls(**hp), gym.make("Pendulum-v1"))
    cfg = config_cls(**{**hp, "epochs": max(1, steps // per_epoch)})
    stem = args.out or f"benchmarks/results/pendulum_{args.algo}"
    curves = {
        seed: run_seed(args.algo, seed, cfg, args.eval_every, args.eval_episodes)
        for seed in args.seeds
    }

    summary = []
    for seed, curve in curves.items():
        reached = next((c["env_steps"] for c in curve if c["eval_mean_return"] >= THRESHOLD), None)
        summary.append(
            {
                "seed": seed,
                "first_steps_at_or_above_-200": reached,
                "final_eval_mean_return": curve[-1]["eval_mean_return"],
                "best_eval_mean_return": max(c["eval_mean_return"] for c in curve),
                "wall_s": curve[-1]["wall_s"],
            }
        )
    finals = [s["final_eval_mean_return"] for s in summary]
    passed = all(s["first_steps_at_or_above_-200"] is not None for s in summary)
    for s in summary:
        print(
            f"{args.algo} seed {s['seed']}: first >= -200 at {s['first_steps_at_or_above_-200']} "
            f"steps, final {s['final_eval_mean_return']:.1f}, best {s['best_eval_mean_return']:.1f}"
        )
    print(
        f"{args.algo} final eval mean over seeds {np.mean(finals):.1f} +- {np.std(finals):.1f}; "
        f"{'PASS' if passed else 'FAIL'}: every seed reached {THRESHOLD} within "
        f"{cfg.epochs * per_epoch} steps"
    )

    out = Path(stem)
    out.parent.mkdir(parents=True, exist_ok=True)
    rows = [c for curve in curves.values() for c in curve]
    with open(out.with_suffix(".csv"), "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    payload = {
        "task": "Pendulum-v1",
        "algorithm": args.algo,
        "threshold": THRESHOLD,
        "steps": cfg.epochs * per_epoch,
        "eval_every_epochs": args.eval_every,
        "eval_episodes": args.eval_episodes,
        "eval_seed": 10_000,
        "hyperparameters": cfg.to_dict(),
        "command": ["python", *sys.argv],
        "versions": {
            "python": platform.python_version(),
            "torch": torch.__version__,
            "gymnasium": gym.__version__,
        },
        "summary": summary,
        "passed": passed,
        "curve": rows,
    }
    out.with_suffix(".json").write_text(json.dumps(payload, indent=2) + "\n")
    print(f"wrote {out.with_suffix('.json')} and {out.with_suffix('.csv')}")


if __name__ == "__main__":
    main()
