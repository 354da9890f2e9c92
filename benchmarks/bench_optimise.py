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
    python benchmarks/bench_optimise.py --antennas 4 --slots 20 --cases own      # issue 32's bar

``--cases own`` times the one-slot optimiser on the default reading's own search only (the
search the batched ``own`` row repeats), and the last line then says when the batched one's
mean objective first reaches the one-slot optimiser's on the same slots, and how many times
fewer seconds a slot that took.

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
    p.add_argument(
        "--cases",
        choices=["all", "own"],
        default="all",
        help="the one-slot optimiser's cases: the MA and FA full searches and the default "
        "reading's own (all, the default), or the last alone",
    )
    p.add_argument(
        "--batch-iters", type=int, default=100, help="the batched optimiser's Adam steps (100)"
    )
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
        if args.cases == "own":
            cases = {k: v for k, v in cases.items() if "own" in k}
        one_slot = None  # the default reading's: (seconds a slot, mean objective)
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
            if "own" in name:
                one_slot = (sum(times) / len(times), sum(objs) / len(objs))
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
        steps = args.batch_iters
        batch = OptimiserSettings(iters=steps, lr=0.05)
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
            marks = {0, 10, 25, 50, 100, steps}
            n = len(models)
            curve = ", ".join(f"{s / n:.2f} s: {o:.2f}" for i, s, o in trace if i in marks)
            print(
                f"M={M} optimise_slots {name:<5} ({len(models)} slots at once, {steps} steps) "
                f"{sec:6.2f} s per slot, objective {float(obj.mean()):7.2f}; per slot against "
                f"time: {curve}"
            )
            if name == "own" and one_slot is not None:
                sec1, obj1 = one_slot
                hit = next(((i, s / n) for i, s, o in trace if o >= obj1), None)
                print(
                    f"M={M} equal objective: the one-slot optimiser's {obj1:.2f} in {sec1:.2f} s "
                    "a slot; "
                    + (
                        f"the batched one's after {hit[0]} steps, {hit[1]:.3f} s a slot "
                        f"({sec1 / hit[1]:.1f}x fewer seconds)"
                        if hit
                        else f"the batched one's never within {steps} steps (it ends at "
                        f"{trace[-1][2]:.2f})"
                    )
                )


if __name__ == "__main__":
    main()
