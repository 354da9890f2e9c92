"""Which part of a trained policy earns what? Replace one part of its action and see.

Evaluates a run's deterministic policy tanh(mu(s)) on E episodes (seeds SEED + i, as `maisac
evaluate` plays them), once as it is and once with each part of its action replaced, everything
else of the action unchanged:

- ``heuristic flight``: the velocity entries are the heuristic's (the reading's zero action
  flies along the guidance, model.md §7);
- ``random flight``: the velocity entries uniform in [-1, 1] (one draw per entry and slot);
- ``equal power``: the power logits are the heuristic's (equal power);
- ``users' mean``: every user's logit is the mean of the users' logits, the targets' kept (what
  the split among the users adds);
- ``guidance flight`` (runs of ``flight_action='ascent'`` only): the same actions in the same
  scenario under ``flight_action='residual'`` with the velocity entries zero, so the UAVs fly
  the default reading's heuristic command instead of the ascent's computed one and the
  policy's correction (what the policy's whole flight earns against the default one);

and the heuristic itself for reference. If heuristic or random flight earns more than the
policy's own, the flight was not learned (docs/results.md). ``--parts`` plays a subset.

    python benchmarks/probes/policy_parts.py runs/q0 --episodes 100
    python benchmarks/probes/policy_parts.py runs/q0-ascent --parts policy "guidance flight"
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np
import torch

from maisac.env import MAISACEnv
from maisac.evaluation import agent_policy, evaluate, load_agent
from maisac.readings import ActionLayout, EntityPower
from maisac.tasks import make_env

PARTS = (
    "policy",
    "heuristic flight",
    "random flight",
    "equal power",
    "users' mean",
    "guidance flight",
    "heuristic",
)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("run", help="a run folder of maisac train (or its checkpoint.pt)")
    p.add_argument("--episodes", type=int, default=100, help="episodes (100)")
    p.add_argument("--seed", type=int, default=10_000, help="seed of the first episode")
    p.add_argument("--parts", nargs="+", default=None, metavar="PART", help=f"a subset of {PARTS}")
    args = p.parse_args()
    for part in args.parts or ():
        if part not in PARTS:
            p.error(f"--parts: {part!r} is not one of {PARTS}")
    torch.set_num_threads(1)
    agent, state, _ = load_agent(args.run)
    env = make_env(state["meta"]["env"])
    cfg = getattr(env.unwrapped, "config", None)
    layout = None if cfg is None else ActionLayout.of(cfg)
    if layout is None or not isinstance(layout.power, EntityPower):
        raise SystemExit("needs a maisac run with power_action='entity' (one logit per entity)")
    size = layout.size
    vel = np.zeros(size, dtype=bool)
    vel[: layout.n_uav * layout.per_uav] = np.tile(
        np.arange(layout.per_uav) < 3, layout.n_uav
    )  # the first three entries of each UAV's block
    logits = layout.logit_entries().numpy()
    users = logits.copy()
    users[np.flatnonzero(logits)[: cfg.k_targets]] = False  # entity logits: targets first
    policy = agent_policy(agent, env.action_space)
    rng = np.random.default_rng(args.seed)

    def variant(part: str):
        def act(obs, e):
            if part == "heuristic":
                return np.asarray(e.heuristic_action())
            a = np.array(policy(obs, e), copy=True)
            if part == "heuristic flight":
                a[..., vel] = np.asarray(e.heuristic_action())[..., vel]
            elif part == "random flight":
                a[..., vel] = rng.uniform(-1.0, 1.0, size=a[..., vel].shape)
            elif part == "equal power":
                a[..., logits] = np.asarray(e.heuristic_action())[..., logits]
            elif part == "users' mean":
                a[..., users] = a[..., users].mean(-1, keepdims=True)
            return a

        return act

    print(f"{args.run}: epoch {state['epoch']}, {args.episodes} episodes from seed {args.seed}")
    print(f"{'action':>17} {'return':>9} {'sum rate':>9} {'sensing':>8}")
    ascent = cfg.flight_action == "ascent"
    parts = [q for q in (args.parts or PARTS) if ascent or q != "guidance flight"]
    for part in parts:
        if part == "guidance flight":  # the policy's actions, the default reading's flight
            guided = MAISACEnv(dataclasses.replace(cfg, flight_action="residual"))
            r = evaluate(guided, variant("heuristic flight"), args.episodes, args.seed)
        else:
            r = evaluate(env, variant(part), episodes=args.episodes, seed=args.seed)
        print(
            f"{part:>17} {r['mean_return']:9.1f} {r['mean_sum_rate_mbps']:9.1f} "
            f"{100 * r['sensing_ok_frac']:7.1f}%",
            flush=True,
        )


if __name__ == "__main__":
    main()
