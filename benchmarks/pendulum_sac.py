"""Learning check on a task nobody here wrote: SAC on gymnasium's Pendulum-v1.

Pass: the mean return of 10 evaluation episodes (deterministic policy tanh(mu), episode i reset
with seed 10000 + i) reaches -200 or more within 20,000 environment steps. Pendulum episodes are
200 steps, so one epoch of Algorithm 2 is one episode and K = 200 updates follow each; the
evaluation runs every ``--eval-every`` epochs on its own environment (it draws nothing from the
training RNGs, so it does not change the run).

Hyperparameters are SACConfig's defaults (the paper's: [256, 256], lr 1e-4, batch 256) unless
``--hp`` overrides them; ``--amp-bf16`` runs the bfloat16-autocast path for the learning-curve
comparison with float32.

    python benchmarks/pendulum_sac.py --seeds 0 1 2              # ~5 min per seed here
    python benchmarks/pendulum_sac.py --seeds 0 1 2 --amp-bf16
    python benchmarks/pendulum_sac.py --seeds 0 --hp lr=3e-4 --steps 10000

Writes benchmarks/results/pendulum_sac[-bf16].json and .csv (one row per evaluation).
"""

from __future__ import annotations

import argparse
import csv
import json
import platform
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from maisac.cli import parse_overrides
from maisac.sac import SACConfig
from maisac.train import RunConfig, agent_policy, evaluate, train

THRESHOLD = -200.0


def run_seed(seed: int, cfg: SACConfig, eval_every: int, eval_episodes: int) -> list[dict]:
    eval_env = gym.make("Pendulum-v1")
    curve: list[dict] = []
    t0 = time.perf_counter()

    def on_epoch(epoch, row, agent):
        if epoch % eval_every and epoch != cfg.epochs:
            return
        res = evaluate(eval_env, agent_policy(agent, eval_env.action_space), eval_episodes, 10_000)
        point = {
            "seed": seed,
            "epoch": epoch,
            "env_steps": row["env_steps"],
            "eval_mean_return": res["mean_return"],
            "eval_std_return": res["std_return"],
            "train_return": row["cumulative_reward"],
            "alpha": row["alpha"],
            "wall_s": time.perf_counter() - t0,
        }
        curve.append(point)
        print(
            f"seed {seed} steps {point['env_steps']:6d}  eval {point['eval_mean_return']:8.1f} "
            f"+- {point['eval_std_return']:6.1f}  train {point['train_return']:8.1f}  "
            f"alpha {point['alpha']:.3f}  {point['wall_s']:6.0f} s",
            flush=True,
        )

    train(gym.make("Pendulum-v1"), cfg, RunConfig(seed=seed, threads=1), callback=on_epoch)
    return curve


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    p.add_argument("--steps", type=int, default=20_000, help="environment steps per seed")
    p.add_argument("--eval-every", type=int, default=5, help="epochs (= episodes) between evals")
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument("--amp-bf16", action="store_true", help="bfloat16 autocast path")
    p.add_argument("--hp", action="append", metavar="KEY=VALUE", help="SACConfig override")
    p.add_argument("--out", help="output stem (default benchmarks/results/pendulum_sac[-bf16])")
    args = p.parse_args(argv)

    hp = parse_overrides(args.hp, "--hp")
    hp.setdefault("amp_bf16", args.amp_bf16)
    cfg = SACConfig(**{**hp, "epochs": args.steps // 200})
    stem = args.out or "benchmarks/results/pendulum_sac" + ("-bf16" if cfg.amp_bf16 else "")
    curves = {seed: run_seed(seed, cfg, args.eval_every, args.eval_episodes) for seed in args.seeds}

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
            f"seed {s['seed']}: first >= -200 at {s['first_steps_at_or_above_-200']} steps, "
            f"final {s['final_eval_mean_return']:.1f}, best {s['best_eval_mean_return']:.1f}"
        )
    print(
        f"final eval mean over seeds {np.mean(finals):.1f} +- {np.std(finals):.1f}; "
        f"{'PASS' if passed else 'FAIL'}: every seed reached {THRESHOLD} within {args.steps} steps"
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
        "threshold": THRESHOLD,
        "steps": args.steps,
        "eval_episodes": args.eval_episodes,
        "eval_seed": 10_000,
        "hyperparameters": cfg.to_dict(),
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
