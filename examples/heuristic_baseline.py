"""Reference points for every learner: the heuristic and the random policy on each scheme.

Prints, for the default scenario and each scheme of model.md §8, the mean sum rate (Mbit/s), the
fraction of (slot, target) pairs that meet the sensing threshold, and the mean reward per slot,
averaged over a few seeds (one full episode of T = 200 slots each).

    python examples/heuristic_baseline.py [--seeds 0 1 2] [--schemes proposed scheme2]
"""

from __future__ import annotations

import argparse

import numpy as np

from maisac.config import SCHEMES, ScenarioConfig
from maisac.env import MAISACEnv


def episode(env: MAISACEnv, policy: str, seed: int) -> tuple[float, float, float]:
    env.reset(seed=seed)
    env.action_space.seed(seed)
    rates, ok, rewards = [], [], []
    truncated = False
    while not truncated:
        a = env.heuristic_action() if policy == "heuristic" else env.action_space.sample()
        _, r, _, truncated, info = env.step(a)
        rates.append(info["sum_rate_mbps"])
        ok.extend(info["sensing_ok"].tolist())
        rewards.append(r)
    return float(np.mean(rates)), float(np.mean(ok)) if ok else 1.0, float(np.mean(rewards))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--schemes", nargs="+", default=list(SCHEMES), choices=SCHEMES)
    args = p.parse_args()
    print(f"default scenario, seeds {args.seeds}, T = {ScenarioConfig().episode_slots} slots")
    print(f"{'scheme':<10}{'policy':<11}{'sum rate Mbit/s':>18}{'sensing met':>13}{'reward':>9}")
    for scheme in args.schemes:
        env = MAISACEnv(ScenarioConfig(scheme=scheme))
        for policy in ("heuristic", "random"):
            res = np.array([episode(env, policy, s) for s in args.seeds])
            m, sd = res.mean(0), res.std(0)
            print(f"{scheme:<10}{policy:<11}{m[0]:>10.1f} ± {sd[0]:<5.1f}{m[1]:>13.1%}{m[2]:>9.2f}")


if __name__ == "__main__":
    main()
