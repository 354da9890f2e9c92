"""The slot's objective under each beam and antenna reading, on the heuristic's own slots.

For E episodes (seeds 10000 + e), the heuristic of the default reading flies T slots; at every
slot each reading below is evaluated at the equal split (zero logits) on the same state: the
spectral efficiency se, the sensing penalty, their difference (the part of reward (20) the slot
decides) and the sum rate, with the milliseconds a slot of the reading's own computation at
batch E (one thread).

    python benchmarks/probes/slot_readings.py --episodes 4 --slots 20
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from maisac.config import ScenarioConfig
from maisac.env import ScenarioCore
from maisac.scenario import SlotPhysics

READINGS = {
    "slnr, fixed": dict(beam_action="slnr", antenna_action="fixed"),
    "wmmse x1, fixed": dict(wmmse_iters=1, antenna_action="fixed"),
    "wmmse x2, fixed": dict(wmmse_iters=2, antenna_action="fixed"),
    "wmmse x5, fixed": dict(antenna_action="fixed"),
    "wmmse x10, fixed": dict(wmmse_iters=10, antenna_action="fixed"),
    "wmmse x20, fixed": dict(wmmse_iters=20, antenna_action="fixed"),
    "wmmse x5, candidates 8": dict(antenna_candidates=8),
    "wmmse x5, candidates 16 (default)": dict(),
    "wmmse x5, candidates 16, 1 sweep": dict(antenna_sweeps=1),
    "wmmse x5, candidates 16 scored with slnr": dict(antenna_score_iters=0),
    "wmmse x5, candidates 16 scored with wmmse x1": dict(antenna_score_iters=1),
    "wmmse x5, candidates 16 scored with wmmse x2": dict(antenna_score_iters=2),
    "wmmse x5, candidates 8 scored with wmmse x1": dict(
        antenna_candidates=8, antenna_score_iters=1
    ),
}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--episodes", type=int, default=4)
    p.add_argument("--slots", type=int, default=20)
    args = p.parse_args()
    torch.set_num_threads(1)
    base = ScenarioConfig()
    E = args.episodes
    core = ScenarioCore(base, E)
    core.reset([np.random.default_rng(10_000 + e) for e in range(E)])
    states = []
    for _ in range(args.slots):
        states.append(core.state)
        core.step(core.heuristic_action())
    print(f"{E} episodes x {args.slots} slots of the default heuristic's flight, equal split")
    head = "| reading | se (bit/s/Hz) | sensing penalty | se - penalty | sum rate (Mbit/s) |"
    print(head + " ms a slot |")
    print("|---|---|---|---|---|---|")
    for name, kw in READINGS.items():
        ph = SlotPhysics(base.replace(**kw))
        rows, t = [], 0.0
        for st in states:
            zero = ph.layout.power.zero(E, ph.dtype)
            ant = torch.zeros(E, base.n_uav, 0, dtype=ph.dtype)
            t0 = time.perf_counter()
            r = ph.antenna_positions(st, ant)
            out = ph.evaluate(st, r, None, zero)
            t += time.perf_counter() - t0
            se, pen = ph.objective(out.user_sinr, out.sensing_sinr)
            rows.append((se.mean(), pen.mean(), out.user_rate.sum(-1).mean() / 1e6))
        se, pen, rate = (float(np.mean([float(r[i]) for r in rows])) for i in range(3))
        ms = t / (len(states) * E) * 1e3
        print(f"| {name} | {se:.2f} | {pen:.2f} | {se - pen:.2f} | {rate:.1f} | {ms:.1f} |")


if __name__ == "__main__":
    main()
