"""Is a trained policy's power split at its own optimum? Shift its targets' logits and see.

Evaluates a run's deterministic policy tanh(mu(s)) on E episodes (seeds SEED + i, as `maisac
evaluate` plays them), once as it is and once for each SHIFT added to the targets' power logits
(the first K_s of the entity logits under ``power_action="entity"``; clipped to the action's
bounds), everything else of the action unchanged. If a shift raises the return, the learned split
gives the targets too little power for the reward it is trained on (model.md §10).

    python benchmarks/power_shift.py runs/q0 --shifts 0 0.2 0.4 1 2 --episodes 100
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from maisac.train import agent_policy, evaluate, load_agent, make_env


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("run", help="a run folder of maisac train (or its checkpoint.pt)")
    p.add_argument("--shifts", type=float, nargs="+", default=[0.0, 0.2, 0.4, 1.0, 2.0])
    p.add_argument("--episodes", type=int, default=100, help="episodes (100)")
    p.add_argument("--seed", type=int, default=10_000, help="seed of the first episode")
    args = p.parse_args()
    torch.set_num_threads(1)
    agent, state, _ = load_agent(args.run)
    env = make_env(state["meta"]["env"])
    cfg = getattr(env.unwrapped, "config", None)
    if cfg is None or cfg.power_action != "entity":
        raise SystemExit("needs a maisac run with power_action='entity' (one logit per entity)")
    policy = agent_policy(agent, env.action_space)
    size = env.action_space.shape[0]
    first = size - (cfg.k_targets + cfg.k_users)  # the entity logits end the action
    targets = slice(first, first + cfg.k_targets)
    lo, hi = env.action_space.low[targets], env.action_space.high[targets]
    print(f"{args.run}: epoch {state['epoch']}, {args.episodes} episodes from seed {args.seed}")
    print(f"{'shift':>6} {'return':>9} {'sum rate':>9} {'sensing':>8}")
    for shift in args.shifts:

        def shifted(obs, e, shift=shift):
            a = np.array(policy(obs, e), copy=True)
            a[..., targets] = np.clip(a[..., targets] + shift, lo, hi)
            return a

        r = evaluate(env, shifted, episodes=args.episodes, seed=args.seed)
        print(
            f"{shift:+6.2f} {r['mean_return']:9.1f} {r['mean_sum_rate_mbps']:9.1f} "
            f"{100 * r['sensing_ok_frac']:7.1f}%",
            flush=True,
        )


if __name__ == "__main__":
    main()
