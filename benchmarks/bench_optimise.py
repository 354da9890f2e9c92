"""Seconds per slot of the per-slot optimiser (`maisac.optimise.optimise_slot`) at its defaults.

For M in --antennas: the MA search (scheme1, free beams, antenna positions) and the FA solve
(scheme2) on the same slots of the heuristic's flight, and the `own` search of the default
reading (the power split only), with the objective each reaches.

    python benchmarks/bench_optimise.py --antennas 4 --slots 3
"""

from __future__ import annotations

import argparse
import os
import time

import torch

from maisac.config import ScenarioConfig
from maisac.env import MAISACEnv
from maisac.optimise import OptimiserSettings, optimise_slot


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--antennas", type=int, nargs="+", default=[4])
    p.add_argument("--slots", type=int, default=3, help="slots timed per case (every 10th)")
    p.add_argument("--seed", type=int, default=10_000)
    args = p.parse_args()
    torch.set_num_threads(1)
    settings = OptimiserSettings()
    print(f"{settings}\none thread; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    free = dict(beam_action="absolute", antenna_action="positions")
    for M in args.antennas:
        cases = {
            "MA (scheme1, full)": ScenarioConfig(scheme="scheme1", n_antennas=M, **free),
            "FA (scheme2, full)": ScenarioConfig(scheme="scheme2", n_antennas=M, **free),
            "default reading (own)": ScenarioConfig(n_antennas=M),
        }
        for name, cfg in cases.items():
            env = MAISACEnv(cfg)
            env.reset(seed=args.seed)
            times, objs = [], []
            for t in range(10 * (args.slots - 1) + 1):
                if t % 10 == 0:
                    t0 = time.perf_counter()
                    _, obj = optimise_slot(env.core, settings=settings)
                    times.append(time.perf_counter() - t0)
                    objs.append(float(obj[0]))
                env.step(env.heuristic_action())
            print(
                f"M={M} {name:<22} {sum(times) / len(times):6.2f} s per slot, "
                f"objective {sum(objs) / len(objs):7.2f} bit/s/Hz ({len(times)} slots)"
            )


if __name__ == "__main__":
    main()
