"""Does a trained critic know how the reward changes with the power split? (model.md §10)

At the states and deterministic actions of a trained run's policy (evaluation episodes, seeds
SEED + i, played together), compares the critics' gradient dQ/da with the environment's exact
gradient of the slot's reward dr/da (`ScenarioCore.reward_action_grad`) on the power logits,
where the two are equal in theory (the power split does not move the next state). Prints, for
the targets' and the users' logits, the mean cosine between the two (each centred over its
entities: a softmax ignores a common shift) and the fraction of entries where their signs agree.

    python benchmarks/critic_gradient.py runs/q0 --episodes 20 --slots 60

A critic that has learned the power split gives a cosine near 1; 0 and a sign agreement of 50 %
are chance.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from maisac.config import ScenarioConfig
from maisac.env import ScenarioCore
from maisac.train import load_agent


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("run", help="a maisac SAC run folder or checkpoint")
    p.add_argument("--episodes", type=int, default=20, help="episodes played together (20)")
    p.add_argument("--slots", type=int, default=60, help="slots of each episode (60)")
    p.add_argument("--seed", type=int, default=10_000, help="seed of the first episode")
    args = p.parse_args()
    torch.set_num_threads(1)
    agent, state, _ = load_agent(args.run)
    spec = state["meta"]["env"]
    if spec.get("id") != "maisac/MAISAC-v0" or not hasattr(agent, "critic"):
        raise SystemExit(f"{args.run}: needs a SAC run on maisac/MAISAC-v0")
    cfg = ScenarioConfig.from_saved(spec["scenario"])
    if cfg.power_action != "entity":
        raise SystemExit("needs power_action='entity' (one logit per entity)")
    core = ScenarioCore(cfg, args.episodes)
    core.reset([np.random.default_rng(args.seed + i) for i in range(args.episodes)])
    Ks, E = cfg.k_targets, cfg.k_targets + cfg.k_users
    cos: dict[str, list[np.ndarray]] = {"targets": [], "users": []}
    agree: dict[str, list[np.ndarray]] = {"targets": [], "users": []}
    for _ in range(min(args.slots, cfg.episode_slots)):
        obs = torch.as_tensor(core.observation())
        with torch.no_grad():
            act = agent.act_batch(obs, True)
        true = core.reward_action_grad(act.double())[:, -E:].float()
        a = act.clone().requires_grad_(True)
        q = agent.critic(obs, a)
        (dq,) = torch.autograd.grad(q[0].sum(), a)
        dq = dq[:, -E:]
        for name, part in (("targets", slice(0, Ks)), ("users", slice(Ks, E))):
            x, y = dq[:, part], true[:, part]
            xc, yc = x - x.mean(-1, keepdim=True), y - y.mean(-1, keepdim=True)
            c = torch.nn.functional.cosine_similarity(xc, yc, dim=-1)
            keep = yc.norm(dim=-1) > 1e-9  # the true gradient is not flat there
            cos[name].append(c[keep].numpy())
            agree[name].append((torch.sign(x) == torch.sign(y))[y.abs() > 1e-9].float().numpy())
        core.step(act.double())
    print(f"{args.run}: {args.episodes} episodes x {args.slots} slots")
    for name in ("targets", "users"):
        c, g = np.concatenate(cos[name]), np.concatenate(agree[name])
        print(f"  {name:8s} cosine {c.mean():+.3f}   sign agreement {100 * g.mean():.1f} %")


if __name__ == "__main__":
    main()
