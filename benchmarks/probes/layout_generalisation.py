"""Does a trained power split generalise to fresh layouts? Its buffer's layouts against new ones.

Scores the power split of a run's deterministic policy tanh(mu(s)) by the slot's reward from the
environment's model of the slot (se - sensing penalty, `MAISACVectorEnv.slot_model_reward`;
the part of reward (20) that the power logits decide, model.md §10), beside the equal split (zero
logits) and the per-slot optimum of the bounded logits (Adam on tanh(z) from the equal split, the
best iterate kept), on two sets of slots:

- the run's replay buffer: the states and slot models of its own training episodes, whose layouts
  the policy was fitted to (the buffer's actions keep their flight; only the logits change);
- E fresh episodes (seeds SEED + i, as `maisac evaluate` plays them), flown by the policy.

A policy that fits its layouts and not the task scores near the optimum on the first and near the
equal split on the second. Needs a maisac run trained with the slot model in its buffer (SAC's
``reward_grad_source="model"``, the default).

    python benchmarks/probes/layout_generalisation.py runs/q0 --episodes 20
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from maisac.buffers import ReplayBuffer
from maisac.checkpoint import BufferFiles
from maisac.config import ScenarioConfig
from maisac.env import MAISACVectorEnv
from maisac.evaluation import load_agent


def scores(env, models, actions, policy_logits, iters: int) -> dict[str, float]:
    """Mean slot value per slot of the policy's logits, zero logits and the per-slot optimum,
    for slot models [n, S] and actions [n, A] (whose other entries stay) of the maisac
    environment ``env`` (its `power_entries` and `slot_model_reward`)."""
    known = env.power_entries()
    models, actions = models.double(), actions.double()

    def value(logits):
        a = actions.clone()
        a[:, known] = logits
        return env.slot_model_reward(models, a)

    with torch.no_grad():
        pol = value(policy_logits.double())
        zero = value(torch.zeros_like(policy_logits, dtype=torch.float64))
    z = zero.new_zeros(len(zero), int(known.sum()), requires_grad=True)
    opt = torch.optim.Adam([z], lr=0.1)
    best = torch.maximum(pol, zero)
    for _ in range(iters):
        v = value(torch.tanh(z))
        best = torch.maximum(best, v.detach())
        opt.zero_grad()
        (-v.sum()).backward()
        opt.step()
    return {"policy": pol.mean().item(), "equal": zero.mean().item(), "optimum": best.mean().item()}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("run", help="a run folder of maisac train (or its checkpoint.pt)")
    p.add_argument("--episodes", type=int, default=20, help="fresh episodes (20)")
    p.add_argument("--seed", type=int, default=10_000, help="seed of the first fresh episode")
    p.add_argument("--iters", type=int, default=40, help="Adam steps of the optimum (40)")
    args = p.parse_args()
    if args.episodes < 1:
        p.error(f"--episodes: must be >= 1 (got {args.episodes})")
    torch.set_num_threads(1)
    agent, state, ckpt_path = load_agent(args.run)
    spec = state["meta"]["env"]
    b = state["buffer"]
    if "rows" not in b:  # a format-2 checkpoint keeps them beside it
        b = {**b, "rows": BufferFiles(ckpt_path).read(b)}
    if spec.get("scenario") is None or not b.get("slot_model"):
        raise SystemExit("needs a maisac run whose buffer keeps the slot models")
    cfg = ScenarioConfig.from_saved(spec["scenario"])
    buf = ReplayBuffer(b["obs_dim"], b["act_dim"], b["capacity"], slot_model=b["slot_model"])
    buf.load_state_dict({**b, "reward_grads": False})
    rows = buf._split(buf.rows[: len(buf)])  # the filled rows (in any order)
    venv = MAISACVectorEnv(args.episodes, cfg)
    known = venv.power_entries()
    with torch.no_grad():
        mean = agent.actor.deterministic(rows.obs)[:, known]
    print(f"{args.run}: epoch {state['epoch']}; slot value (se - sensing penalty) per slot")
    res = scores(venv, rows.slot_models, rows.actions, mean, args.iters)
    print(f"  buffer ({len(buf)} slots of its training episodes): " + _fmt(res))
    obs, _ = venv.reset(seed=args.seed)
    tot = {"policy": 0.0, "equal": 0.0, "optimum": 0.0}
    for _ in range(cfg.episode_slots):
        with torch.no_grad():
            act = agent.actor.deterministic(torch.as_tensor(obs, dtype=torch.float32))
        obs, _, _, _, info = venv.step(act.numpy().astype(np.float64))
        s = scores(venv, torch.as_tensor(info["slot_model"]), act, act[:, known], args.iters)
        tot = {k: tot[k] + s[k] / cfg.episode_slots for k in tot}
    print(f"  fresh ({args.episodes} episodes from seed {args.seed}): " + _fmt(tot))


def _fmt(x: dict[str, float]) -> str:
    return f"policy {x['policy']:.3f}, equal split {x['equal']:.3f}, optimum {x['optimum']:.3f}"


if __name__ == "__main__":
    main()
