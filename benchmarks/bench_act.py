"""Time to act a slot: the policy network plus every closed-form or unrolled computation of
the slot's decisions (the default reading's WMMSE beams and candidate layouts), at batch 1 and
batch 256 on one thread, beside the per-slot optimisers' seconds a slot.

    python benchmarks/bench_act.py [RUN] [--repeats 50] [--slots 10]

RUN: a run folder (its actor and scenario); without it, a freshly initialised SAC actor of the
default scenario (the time does not depend on the weights).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

from maisac.config import ScenarioConfig
from maisac.env import MAISACVectorEnv
from maisac.optimise import OptimiserSettings, optimise_slot, optimise_slots


def _ms(fn, repeats: int) -> float:
    fn()  # warm-up
    t0 = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - t0) / repeats * 1e3


def _time_batch(cfg: ScenarioConfig, actor, B: int, reps: int) -> None:
    """Print the policy's, the slot decisions' and the layout's milliseconds a slot at batch B."""
    env = MAISACVectorEnv(B, cfg)
    env.reset(seed=1)
    env.step(env.heuristic_action())
    obs = torch.as_tensor(env.step(env.heuristic_action())[0])
    core = env.core
    with torch.no_grad():
        act = actor.deterministic(obs).double()
    parts = core.layout.split(act)

    def policy():
        with torch.no_grad():
            actor.deterministic(obs)

    # in inference mode, as the environment computes them (`ScenarioCore.slot_layout`, `_slot`)
    def layout():
        with torch.inference_mode():
            return core.physics.antenna_positions(core.state, parts.antennas)

    def decisions():
        with torch.inference_mode():
            core.physics.evaluate(core.state, layout(), parts.beams, parts.logits)

    t_pol, t_dec, t_lay = _ms(policy, reps), _ms(decisions, reps), _ms(layout, reps)
    print(
        f"batch {B:>3}: policy {t_pol / B:7.3f} ms a slot, the slot's decisions "
        f"{t_dec / B:7.3f} (of which the layout {t_lay / B:7.3f}), act in all "
        f"{(t_pol + t_dec) / B:7.3f} ms a slot"
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("run", nargs="?", help="a run folder (default: a fresh actor)")
    p.add_argument("--repeats", type=int, default=50)
    p.add_argument("--slots", type=int, default=10, help="slots the optimisers are timed on")
    args = p.parse_args()
    torch.set_num_threads(1)
    if args.run:
        from maisac.evaluation import load_agent

        agent, state, _ = load_agent(args.run)
        cfg = ScenarioConfig.from_saved(state["meta"]["env"]["scenario"])
        actor = agent.actor
    else:
        from maisac.sac import SAC, SACConfig

        cfg = ScenarioConfig()
        probe = MAISACVectorEnv(1, cfg)
        actor = SAC(probe.single_observation_space.shape[0], probe.single_action_space.shape[0],
                    SACConfig(), seed=0).actor  # fmt: skip
    print(f"{cfg.beam_action} beams ({cfg.wmmse_iters} iterations), {cfg.antenna_action} antennas")
    print(f"one thread; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    for B in (1, 256):
        _time_batch(cfg, actor, B, max(2, args.repeats // (1 if B == 1 else 10)))
    # the optimisers on the heuristic's slots
    env = MAISACVectorEnv(1, cfg)
    env.reset(seed=10_000)
    models, acts, t_old = [], [], []
    for _ in range(args.slots):
        a = env.heuristic_action()
        t0 = time.perf_counter()
        optimise_slot(env.core, settings=OptimiserSettings())
        t_old.append(time.perf_counter() - t0)
        models.append(env.step(a)[4]["slot_model"][0])
        acts.append(a[0])
    models, acts = torch.as_tensor(np.stack(models)), torch.as_tensor(np.stack(acts))
    t0 = time.perf_counter()
    _, obj = optimise_slots(cfg, models, acts.double(), OptimiserSettings(iters=100, lr=0.05))
    t_new = (time.perf_counter() - t0) / args.slots
    print(
        f"optimise_slot (one slot at a time, 300 Adam steps): {np.mean(t_old):.2f} s a slot; "
        f"optimise_slots ({args.slots} slots at once, 100 steps): {t_new:.2f} s a slot"
    )


if __name__ == "__main__":
    main()
