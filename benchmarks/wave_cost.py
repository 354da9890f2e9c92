"""What a wave of E copies costs: milliseconds a step of `maisac.env.MAISACVectorEnv` (E copies
at once, the zero action) for each E given, a step and an env-step, under scenario overrides.

A training epoch plays its episodes as one wave (`maisac.collect.Collector`), and
``epochs_per_wave`` k plays k epochs' episodes at once: k E copies. This prints what that
buys: the collection seconds of a ``quick`` run (100 epochs of 4 episodes of 200 slots) if
every wave were of that size, next to the copies' ms an env-step.

    python benchmarks/wave_cost.py --copies 4 16 64
    python benchmarks/wave_cost.py --copies 4 64 --set flight_action=ascent \\
        --set flight_ascent_starts=2
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from maisac.allocator import keep_freed_memory
from maisac.cli import parse_overrides
from maisac.config import ScenarioConfig
from maisac.env import MAISACVectorEnv

QUICK_ENV_STEPS = 100 * 4 * 200
"""A ``quick`` SAC run's environment steps (100 epochs, the maisac preset's 4 episodes)."""


def step_ms(cfg: ScenarioConfig, copies: int, steps: int) -> float:
    """Milliseconds a step of ``copies`` copies (after 3 untimed steps), the zero action."""
    env = MAISACVectorEnv(copies, cfg)
    env.reset(seed=list(range(copies)))
    a = np.zeros((copies, env.single_action_space.shape[0]), np.float32)
    for _ in range(3):
        env.step(a)
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(a)
    return 1e3 * (time.perf_counter() - t0) / steps


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--copies", type=int, nargs="+", default=[4, 16, 64], help="E (4 16 64)")
    p.add_argument("--steps", type=int, default=12, help="timed steps per measurement (12)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="a ScenarioConfig field")
    p.add_argument("--threads", type=int, default=1, help="torch threads (1)")
    args = p.parse_args()
    if any(e < 1 for e in args.copies):
        p.error(f"--copies: each must be >= 1 (got {args.copies})")
    if args.steps < 1:
        p.error(f"--steps: must be >= 1 (got {args.steps})")
    try:
        cfg = ScenarioConfig(**parse_overrides(args.set, "--set"))
    except (TypeError, ValueError) as exc:
        p.error(f"--set: {exc}")
    torch.set_num_threads(args.threads)
    keep_freed_memory()
    print(f"{'copies':>6} | ms a step | ms an env-step | quick's collection at this wave (min)")
    for e in args.copies:
        ms = step_ms(cfg, e, args.steps)
        minutes = QUICK_ENV_STEPS * ms / e / 6e4
        print(f"{e:6d} | {ms:9.1f} | {ms / e:14.2f} | {minutes:.1f}", flush=True)


if __name__ == "__main__":
    main()
