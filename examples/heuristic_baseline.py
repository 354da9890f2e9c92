"""Reference points for every learner: the heuristic and the random policy on each scheme.

Prints, for the default scenario and each scheme of model.md §8, the mean return per episode, the
mean sum rate (Mbit/s) and the fraction of (slot, target) pairs that meet the sensing threshold
of three policies: the heuristic of the default reading (WMMSE and clutter-aware beams, the
best candidate layout, equal power, the ascent's flight), the maximum-ratio heuristic (the same
with ``beam_action='absolute'``, flying the heuristic's own flight: ``flight_action='residual'``)
and uniformly random actions. Every policy plays the same evaluation episodes (reset seeds
10000 + i, all at once in a vector environment), as ``maisac evaluate`` does.

    python examples/heuristic_baseline.py [--episodes 100] [--schemes proposed scheme2]
"""

from __future__ import annotations

import argparse

from maisac.config import SCHEMES, ScenarioConfig
from maisac.env import MAISACEnv
from maisac.evaluation import evaluate


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=10_000, help="seed of the first episode")
    p.add_argument("--schemes", nargs="+", default=list(SCHEMES), choices=SCHEMES)
    args = p.parse_args()
    print(f"default scenario, {args.episodes} episodes from seed {args.seed}")
    print(f"{'scheme':<10}{'policy':<14}{'return':>10}{'sum rate Mbit/s':>17}{'sensing met':>13}")
    policies = {
        "heuristic": (None, lambda obs, e: e.heuristic_action()),
        "heuristic MR": ("absolute", lambda obs, e: e.heuristic_action()),
        "random": (None, lambda obs, e: e.action_space.sample()),
    }
    for scheme in args.schemes:
        for name, (beams, policy) in policies.items():
            cfg = ScenarioConfig(scheme=scheme)
            if beams is not None:
                cfg = cfg.with_beams(beams)  # free beams fly the heuristic's flight
            r = evaluate(MAISACEnv(cfg), policy, args.episodes, args.seed)
            print(
                f"{scheme:<10}{name:<14}{r['mean_return']:>10.1f}"
                f"{r['mean_sum_rate_mbps']:>17.1f}{r['sensing_ok_frac']:>13.1%}"
            )


if __name__ == "__main__":
    main()
