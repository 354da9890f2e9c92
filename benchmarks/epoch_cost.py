"""Seconds per training epoch of each learner at a `maisac reproduce` profile, and seconds per
final evaluation: the numbers behind `maisac.plan.EPOCH_SECONDS` / `EVAL_SECONDS` (the estimate
of ``maisac reproduce --dry-run`` and the ETA of ``--backend ray``).

Each learner trains in memory (no checkpoint) at the profile's settings, exactly as `run_one`
builds them, on one torch thread; the per-epoch cost is the mean over the epochs after the
warm-up (SAC, DDPG: ``learning_starts`` steps without updates), over one whole period of waves
where ``epochs_per_wave`` > 1 (the maisac preset's 16: its first epoch plays them all, warm-up
included), and, for CMA-ES, over one whole generation (``popsize`` episodes, its ``tell``
included). The evaluation is `evaluate` on the
profile's ``eval_episodes`` (plus the fig4 trajectory episode for trained runs: one more).

    python benchmarks/epoch_cost.py --profile paper [--algos sac ddpg ppo cmaes] [--epochs 3]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import torch

from maisac.env import MAISACEnv
from maisac.evaluation import evaluate
from maisac.experiments import EVAL_SEED, PROFILES, RunSpec, run_hyperparameters
from maisac.train import RunConfig, train


def epoch_cost(algo: str, profile_name: str, measured: int) -> tuple[float, int, float, float]:
    """Seconds per epoch after the warm-up, the epochs measured, and their mean collect_s and
    update_s (metrics.csv's columns)."""
    profile = PROFILES[profile_name]
    scenario = RunSpec(algo, "proposed").scenario(profile)
    env = MAISACEnv(scenario)
    hp = run_hyperparameters(algo, profile)
    slots = scenario.episode_slots
    warm = -(-getattr(hp, "learning_starts", 0) // slots)  # epochs without updates
    if algo == "cmaes":
        measured = hp.popsize or 40  # one whole generation, its tell included
    wave = getattr(hp, "epochs_per_wave", 1)
    if wave > 1:
        # one whole period of waves: the first epoch plays the wave (the warm-up's steps among
        # its own), the other wave - 1 only update
        warm, measured = 0, wave
    total = warm + measured
    hp = dataclasses.replace(hp, epochs=total)
    result = train(env, hp, RunConfig(seed=0, threads=1), algorithm=algo)
    walls = [0.0] + [float(r["wall_time_s"]) for r in result.metrics]
    per = [walls[i + 1] - walls[i] for i in range(len(walls) - 1)][warm:]
    rows = result.metrics[warm:]
    collect = sum(float(r.get("collect_s", 0.0)) for r in rows) / len(rows)
    update = sum(float(r.get("update_s", 0.0)) for r in rows) / len(rows)
    return sum(per) / len(per), len(per), collect, update


def eval_cost(profile_name: str) -> float:
    profile = PROFILES[profile_name]
    env = MAISACEnv(RunSpec("heuristic", "proposed").scenario(profile))
    t0 = time.perf_counter()
    evaluate(env, lambda o, e: e.unwrapped.heuristic_action(), profile.eval_episodes, EVAL_SEED)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--profile", default="paper", choices=sorted(PROFILES))
    ap.add_argument("--algos", nargs="+", default=["sac", "ddpg", "ppo", "cmaes"])
    ap.add_argument("--epochs", type=int, default=3, help="measured epochs after the warm-up")
    args = ap.parse_args()
    torch.set_num_threads(1)
    out: dict[str, object] = {"profile": args.profile}
    for algo in args.algos:
        sec, n, collect, update = epoch_cost(algo, args.profile, args.epochs)
        out[algo] = round(sec, 4)
        print(
            f"{algo:6s} {sec:8.4f} s/epoch (mean of {n} epochs; collection {collect:.3f} s, "
            f"updates {update:.3f} s)",
            flush=True,
        )
    out["eval"] = round(eval_cost(args.profile), 3)
    print(f"eval   {out['eval']:8.3f} s ({PROFILES[args.profile].eval_episodes} episodes)")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
