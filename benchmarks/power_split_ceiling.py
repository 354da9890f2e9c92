"""How much the power split alone can earn under the heuristic's flight and beams (model.md §10).

Plays E evaluation episodes (seeds SEED + i) together with the heuristic's action, and at every
slot also scores, on the same state, (a) the per-slot optimum of the bounded power logits: Adam
on the logits tanh(z) through the differentiable reward (20), from the equal split, keeping the
best iterate (never below the equal split); (b) a hand rule on the equal-power SINRs that
`observation_features="sinr"` puts in the observation: targets' logits +1, users' logits
tanh(c (SINR_dB / 10 - mean over users)). The power split moves nothing of the next state, so
the sum of the slot scores is the return of that power policy with the heuristic's flight.

    python benchmarks/power_split_ceiling.py --episodes 20 --iters 30
    python benchmarks/power_split_ceiling.py --set power_logit_scale=3
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from maisac.cli import parse_overrides
from maisac.config import ScenarioConfig
from maisac.env import ScenarioCore


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--episodes", type=int, default=20, help="episodes played together (20)")
    p.add_argument("--iters", type=int, default=30, help="Adam steps per slot (30)")
    p.add_argument("--rule-c", type=float, default=4.0, help="c of the hand rule (4)")
    p.add_argument("--seed", type=int, default=10_000, help="seed of the first episode")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = p.parse_args()
    torch.set_num_threads(1)
    cfg = ScenarioConfig.from_dict(parse_overrides(args.set, "--set"))
    if cfg.power_action != "entity":
        raise SystemExit("needs power_action='entity' (one logit per entity)")
    E, Ks = args.episodes, cfg.k_targets
    core = ScenarioCore(cfg, E)
    core.reset([np.random.default_rng(args.seed + i) for i in range(E)])
    n = core.layout.n_entities
    tot = {k: np.zeros((E, 3)) for k in ("heuristic", "optimum", "rule")}

    def score(out, se, pen):
        return np.stack(
            [
                (se - pen).detach().numpy(),
                (out["user_rate"].sum(-1) / 1e6).detach().numpy(),
                (out["sensing_sinr"] >= cfg.gamma_thr).double().mean(-1).detach().numpy(),
            ],
            axis=-1,
        )

    for _ in range(cfg.episode_slots):
        act = core.heuristic_action()
        _, ant, beams, zero = core.layout.split(act)
        r = core.ma_or_fixed(ant)
        st = core.steering(r)
        with torch.no_grad():
            out = core.evaluate(r, beams, zero, st)
            base = core.slot_objective(out)
        tot["heuristic"] += score(out, *base)
        # (b) the hand rule on the equal-power SINRs
        users = torch.log10(out["user_sinr"].clamp_min(1e-6))
        logits = torch.cat(
            [
                torch.ones(E, Ks, dtype=core.dtype),
                torch.tanh(args.rule_c * (users - users.mean(-1, keepdim=True))),
            ],
            dim=-1,
        )
        with torch.no_grad():
            o = core.evaluate(r, beams, logits, st)
            tot["rule"] += score(o, *core.slot_objective(o))
        # (a) the per-slot optimum, from the equal split
        z = torch.zeros(E, n, dtype=core.dtype, requires_grad=True)
        opt = torch.optim.Adam([z], lr=0.1)
        best, best_lg = (base[0] - base[1]).clone(), torch.zeros(E, n, dtype=core.dtype)
        for _ in range(args.iters):
            lg = torch.tanh(z)
            se, pen = core.slot_objective(core.evaluate(r, beams, lg, st))
            obj = se - pen
            with torch.no_grad():
                better = obj > best
                best = torch.where(better, obj, best)
                best_lg[better] = lg[better]
            opt.zero_grad()
            (-obj.sum()).backward()
            opt.step()
        with torch.no_grad():
            o = core.evaluate(r, beams, best_lg, st)
            tot["optimum"] += score(o, *core.slot_objective(o))
        core.step(act)
    T = cfg.episode_slots
    print(f"{E} episodes from seed {args.seed}, power_logit_scale {cfg.power_logit_scale}")
    for name, x in tot.items():
        ret, rate, ok = x[:, 0].mean(), x[:, 1].mean() / T, 100 * x[:, 2].mean() / T
        print(f"  {name:9s} return {ret:8.1f}   sum rate {rate:6.1f} Mbit/s   sensing {ok:5.1f} %")


if __name__ == "__main__":
    main()
