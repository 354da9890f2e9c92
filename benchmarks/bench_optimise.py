"""Seconds per slot of the per-slot optimisers, and the objective each reaches.

For M in --antennas, on the same slots of the heuristic's flight: `maisac.optimise.optimise_slot`
(one slot at a time: a line search over antenna positions, then Adam through the physics) for
the MA search (scheme1, free beams, antenna positions), the FA solve (scheme2) and the `own`
search of the default reading (the power logits through the WMMSE beams); then
`maisac.optimise.optimise_slots` (every slot at once through its slot model) for the default
reading's own search and its full search (`full_search`: WMMSE beams x 20, logits and antenna
positions free), with its objective against time.

    python benchmarks/bench_optimise.py --antennas 4 --slots 3
    python benchmarks/bench_optimise.py --antennas 4 --slots 3 --device cuda   # on a GPU

``--device`` puts the environments and the optimisers' tensors there; every timing ends with
numbers read back (a float or an argmax), so it has waited for the device.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

from maisac.config import ScenarioConfig
from maisac.env import MAISACEnv
from maisac.optimise import OptimiserSettings, full_search, optimise_slot, optimise_slots
from maisac.readings import ActionLayout


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--antennas", type=int, nargs="+", default=[4])
    p.add_argument("--slots", type=int, default=3, help="slots timed per case (every 10th)")
    p.add_argument("--seed", type=int, default=10_000)
    p.add_argument("--device", default="cpu", help="torch device (default cpu)")
    args = p.parse_args()
    dev = args.device
    torch.set_num_threads(1)
    settings = OptimiserSettings()
    print(
        f"{settings}\none thread; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} "
        f"CPUs; device {dev}"
    )

    def free(scheme, M):  # the paper's free beams and antenna positions
        return ScenarioConfig(scheme=scheme, n_antennas=M, antenna_action="positions").with_beams(
            "absolute"
        )

    for M in args.antennas:
        cases = {
            "MA (scheme1, full)": free("scheme1", M),
            "FA (scheme2, full)": free("scheme2", M),
            "default reading (own)": ScenarioConfig(n_antennas=M),
        }
        for name, cfg in cases.items():
            env = MAISACEnv(cfg, device=dev)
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
        cfg = ScenarioConfig(n_antennas=M)
        env = MAISACEnv(cfg, device=dev)
        env.reset(seed=args.seed)
        models, acts = [], []
        for t in range(10 * (args.slots - 1) + 1):
            a = env.heuristic_action()
            info = env.step(a)[4]
            if t % 10 == 0:
                models.append(info["slot_model"])
                acts.append(a)
        models = torch.as_tensor(np.stack(models), device=dev)
        acts = torch.as_tensor(np.stack(acts), dtype=torch.float64, device=dev)
        batch = OptimiserSettings(iters=100, lr=0.05)
        own = ActionLayout.of(cfg).split(acts)
        for name, search in (("own", cfg), ("full", full_search(cfg))):
            # the heuristic's actions in the search's layout: its velocity and power logits,
            # zero antenna entries (a search that moves the antennas starts from the slot's own
            # layout, which its slot model holds, whatever these entries say)
            lay = ActionLayout.of(search)
            ant = own.velocity.new_zeros(*own.velocity.shape[:-1], lay.antennas.per_uav)
            start = lay.join(own.velocity, ant, None, own.logits)
            trace: list = []
            t0 = time.perf_counter()
            _, obj = optimise_slots(search, models, start, batch, trace=trace)
            sec = (time.perf_counter() - t0) / len(models)
            marks = (0, 10, 25, 50, 100)
            n = len(models)
            curve = ", ".join(f"{s / n:.2f} s: {o:.2f}" for i, s, o in trace if i in marks)
            print(
                f"M={M} optimise_slots {name:<5} ({len(models)} slots at once, 100 steps) "
                f"{sec:6.2f} s per slot, objective {float(obj.mean()):7.2f}; per slot against "
                f"time: {curve}"
            )


if __name__ == "__main__":
    main()
