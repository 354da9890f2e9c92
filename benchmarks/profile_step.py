"""Where an environment step's time goes, at the defaults: a cProfile of `MAISACVectorEnv.step`
at batch B (one torch thread), the step's stages and the computations inside them as shares of
the step.

Stages (disjoint, they add up to the step): the slot's layout choice (the candidate layouts'
score: each candidate's beams and SINRs at the equal split; it also gives the observation's
equal-split SINRs), the slot itself (beams and SINRs at the chosen layout with the action's
power), the association (Algorithm 1, with HDBSCAN every T_c slots), the observation's
assembly, the heuristic's action (which the observation reads), the flight and ground motion,
and the rest (Python and tensor bookkeeping). Computations (across stages): the WMMSE
iterations, the SLNR beams, the sensing (bistatic scene, clutter-aware beams, the targets'
gains), HDBSCAN.

    python benchmarks/profile_step.py [--batch 1 4 100 256] [--steps 20]
"""

from __future__ import annotations

import argparse
import cProfile
import pstats

import numpy as np
import torch

from maisac.config import ScenarioConfig
from maisac.env import MAISACVectorEnv

STAGES = {
    "layout choice (16 candidates scored)": ("scenario.py", "_score_layouts"),
    "the slot at the chosen layout": ("env.py", "_slot"),
    "association (Algorithm 1)": ("assoc.py", "step"),
    "observation assembly": ("observation.py", "observe"),
    "heuristic action": ("env.py", "heuristic_action"),
    "flight": ("env.py", "_fly"),
    "ground motion": ("scenario.py", "move_ground"),
}
COMPUTATIONS = {
    "WMMSE iterations": ("channel.py", "wmmse_beams"),
    "SLNR beams": ("channel.py", "slnr_beams"),
    "bistatic scene": ("sensing.py", "bistatic_scene"),
    "clutter-aware beams": ("sensing.py", "clutter_aware_beam"),
    "targets' gains": ("sensing.py", "target_sensing_gains"),
    "HDBSCAN (re-clustering)": ("assoc.py", "recluster"),
}


def cumulative(stats: pstats.Stats, file: str, name: str) -> float:
    """Seconds of the function ``name`` of ``file`` with everything it calls (outermost calls)."""
    total = 0.0
    for (path, _line, fn), (_cc, _nc, _tt, ct, _callers) in stats.stats.items():
        if fn == name and path.endswith(file):
            total += ct
    return total


def profile(B: int, steps: int) -> tuple[float, dict[str, float], dict[str, float]]:
    env = MAISACVectorEnv(B, ScenarioConfig())
    env.reset(seed=0)
    a = np.zeros(env.action_space.shape, np.float32)
    for _ in range(3):
        env.step(a)
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(steps):
        env.step(a)
    prof.disable()
    stats = pstats.Stats(prof)
    step = cumulative(stats, "env.py", "step") / 2  # the vector env's step and the core's
    stages = {k: cumulative(stats, *v) for k, v in STAGES.items()}
    stages["the rest (Python, bookkeeping)"] = step - sum(stages.values())
    comps = {k: cumulative(stats, *v) for k, v in COMPUTATIONS.items()}
    return step / steps, stages, comps


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--batch", type=int, nargs="+", default=[1, 4, 100, 256])
    p.add_argument("--steps", type=int, default=20)
    args = p.parse_args()
    torch.set_num_threads(1)
    print(f"torch {torch.__version__}, one thread, default scenario (cProfile adds overhead)")
    for B in args.batch:
        per_step, stages, comps = profile(B, args.steps)
        total = per_step * args.steps
        print(f"\nB = {B}: {per_step * 1e3:.1f} ms a step, {per_step / B * 1e6:.0f} us an env-step")
        print("| stage | share of the step |")
        print("|---|---|")
        for k, v in stages.items():
            print(f"| {k} | {100 * v / total:.1f} % |")
        print("| computation (across stages) | share of the step |")
        print("|---|---|")
        for k, v in comps.items():
            print(f"| {k} | {100 * v / total:.1f} % |")


if __name__ == "__main__":
    main()
