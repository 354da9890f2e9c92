"""A learned value of the flight: does the ``"ascent"`` flight gain by looking past the next slot?

The default flight (``flight_action='ascent'``, model.md §7) climbs the flight's one-step model:
each slot it picks the command that maximises the *next* slot's reward. The flight planner at
H = 20 earns about 600 more of return than at H = 1 (docs/results.md, "The flight's upper
reference"), so what comes after the next slot is worth something. This probe learns it.

A value network W of the next slot's geometry, a sum over (UAV, entity) pairs of one small
network (64 x 64, SiLU) of the pair's features (the entity's offset and distances from the UAV,
its velocity and its speed toward the UAV, the association, whether it is a target the UAV
transmits to or receives from, t / T: `next_features`), is fitted by least squares to the
discounted return that follows a slot, sum_{j >= 1} gamma^(j-1) r_{s+j}, on
``--train-episodes`` training episodes (seeds S, S + 1, ..., S = ``--train-seed``, 0 by
default; ``--explore`` J jitters their flights by up to J metres a slot, so that the
positions vary apart from the state). The ascent then
climbs r_model(u) + weight * gamma * W(next slot at u) through `ScenarioCore.flight_value`, from
the same starts with the same Adam steps. Each round of approximate policy iteration
(``--rounds``) refits W on fresh episodes flown by the last round's flight (``--aggregate``: on
all the rounds' episodes so far). Every flight plays the heuristic's slot decisions (the
reading's zero action) on E evaluation episodes (seeds 10000 + i, at once), beside the plain
ascent. ``--policy RUN`` then plays a trained run's deterministic policy (its power split and
SAC's correction) on the ``--final-episodes``, with the last round's W in its ascent and without.

    python benchmarks/probes/flight_value.py --train-episodes 20 --gamma 0.9 --weight 1 0.5
    python benchmarks/probes/flight_value.py --train-episodes 20 --gamma 0.8 --rounds 2
    python benchmarks/probes/flight_value.py --train-episodes 20 --gamma 0.8 --rounds 4 --aggregate
    python benchmarks/probes/flight_value.py --train-episodes 20 --gamma 0.8 --explore 2
    python benchmarks/probes/flight_value.py --gamma 0.8 --weight 0.5 --rounds 2 --aggregate \
        --final-episodes 30 --policy runs/q0
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch
from torch import nn

from maisac.config import ScenarioConfig
from maisac.env import MAISACEnv, MAISACVectorEnv
from maisac.evaluation import agent_policy, evaluate, load_agent
from maisac.flight import fly
from maisac.planner import play_flight
from maisac.scenario import SlotGeometry


def next_features(cfg: ScenarioConfig, pos, geom: SlotGeometry, ground_vel, t: int):
    """[B, N, E, 13] float32 features of each (UAV, entity) pair of a slot with the UAVs at
    ``pos`` [B, N, 3] (differentiable in ``pos``), the rest of the slot from ``geom``;
    ``ground_vel`` [B, E, 2] m/s (targets then users), ``t`` the slot. Per pair: the entity's
    offset / 100 m, its 3-D and horizontal distances / 100 m, its velocity / 10 m/s, its speed
    toward the UAV, the association, whether it is a target, whether the UAV transmits to it and
    receives its echo, and t / T."""
    B, N, _ = pos.shape
    Ks = geom.target_pos.shape[1]
    ents = torch.cat([geom.target_pos, geom.user_pos], 1)
    E = ents.shape[1]
    rel = (ents[:, None] - pos[:, :, None]) / 100.0
    d3 = rel.norm(dim=-1, keepdim=True)
    dh = rel[..., :2].norm(dim=-1, keepdim=True)
    vel = (ground_vel.to(pos.dtype) / 10.0)[:, None].expand(B, N, E, 2)
    toward = -(vel * rel[..., :2]).sum(-1, keepdim=True) / dh.clamp_min(1e-3)
    tx = torch.nn.functional.one_hot(geom.tx, N).to(pos.dtype).transpose(1, 2)
    rx = torch.nn.functional.one_hot(geom.rx, N).to(pos.dtype).transpose(1, 2)
    pad = torch.zeros(B, N, E - Ks, dtype=pos.dtype, device=pos.device)
    flags = torch.stack(
        [
            geom.alpha.to(pos.dtype),
            torch.cat([torch.ones_like(tx), pad], -1),
            torch.cat([tx, pad], -1),
            torch.cat([rx, pad], -1),
            torch.full_like(pad[..., :1].expand(B, N, E), t / cfg.episode_slots),
        ],
        -1,
    )
    return torch.cat([rel, d3, dh, vel, toward, flags], -1).float()


class Value(nn.Module):
    """W: the sum over (UAV, entity) pairs of one small network of the pair's features, in
    units of reward (the discounted return that follows the slot)."""

    def __init__(self, x: torch.Tensor, y: torch.Tensor, width: int = 64):
        super().__init__()
        self.y_mu, self.y_sd = float(y.mean()), float(y.std()) + 1e-6
        self.body = nn.Sequential(
            nn.Linear(x.shape[-1], width), nn.SiLU(), nn.Linear(width, width), nn.SiLU(),
            nn.Linear(width, 1),
        )  # fmt: skip

    def forward(self, x):
        return self.body(x).squeeze(-1).sum((-1, -2)) * self.y_sd + self.y_mu


def collect(cfg, episodes: int, seed: int, hook=None, explore: float = 0.0):
    """Features [T, B, N, E, F] of every slot of ``episodes`` episodes (seeds ``seed`` + i)
    flown by the ascent (with the value ``hook(core)`` if given), and the rewards [T, B]. With
    ``explore`` J > 0 every flown displacement gets a uniform draw in [-J, J] metres a UAV and
    axis (then the flight map's V and box), so that the positions vary apart from the state."""
    venv = MAISACVectorEnv(episodes, cfg)
    venv.reset(seed=seed)
    core = venv.core
    gen = torch.Generator().manual_seed(seed)
    box = dict(v_max=cfg.v_max_m, guidance_gain=0.0, area=cfg.area_m, z_min=cfg.z_min_m,
               z_max=cfg.z_max_m)  # fmt: skip
    X, R = [], []
    for _ in range(cfg.episode_slots):
        st = core.state
        X.append(next_features(cfg, st.uav_pos, st.geometry(), st.ground_vel, core.t))
        core.flight_value = hook(core) if hook is not None else None
        new = core._fly(torch.zeros(core.B, cfg.n_uav, 3, dtype=core.dtype))
        if explore > 0:
            noise = (2 * torch.rand(new.shape, generator=gen, dtype=new.dtype) - 1) * explore
            step = (new - st.uav_pos + noise) / cfg.v_max_m
            new = fly(st.uav_pos, step, torch.zeros_like(step), **box)
        _, r, trunc, _ = core.step(core.heuristic_action(), uav_next=new)
        R.append(np.asarray(r, dtype=np.float64))
        if np.all(trunc):
            break
    return torch.stack(X), torch.as_tensor(np.stack(R))


def targets(R: torch.Tensor, gamma: float) -> torch.Tensor:
    """[T, B]: G_s = sum_{j >= 1} gamma^(j-1) r_{s+j} (0 at the last slot)."""
    G = torch.zeros_like(R)
    for s in range(R.shape[0] - 2, -1, -1):
        G[s] = R[s + 1] + gamma * G[s + 1]
    return G


def fit(X, G, steps: int, seed: int):
    """W fitted to (X, G) [T, B, N, E, F], [T, B], the last fifth of the episodes held out; returns
    (W, held-out R^2)."""
    torch.manual_seed(seed)
    B = X.shape[1]
    hold = max(1, B // 5)
    xs, ys = X[:, :-hold].flatten(0, 1), G[:, :-hold].flatten().float()
    xh, yh = X[:, -hold:].flatten(0, 1), G[:, -hold:].flatten().float()  # [n, N, E, F]
    net = Value(xs, ys)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    gen = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        i = torch.randint(0, xs.shape[0], (256,), generator=gen)
        loss = ((net(xs[i]) - ys[i]) / net.y_sd).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        r2 = 1 - float((net(xh) - yh).pow(2).mean() / yh.var())
    for p in net.parameters():
        p.requires_grad_(False)
    return net, r2


def value_hook(cfg, net, weight: float, gamma: float):
    """``hook(core)``: the `ScenarioCore.flight_value` of this slot, weight * gamma * W."""

    def hook(core):
        vel, t, B = core.state.ground_vel, core.t + 1, core.B

        def value(pos, geom):
            v = vel.repeat(pos.shape[0] // B, 1, 1)
            return weight * gamma * net(next_features(cfg, pos, geom, v, t)).to(pos.dtype)

        return value

    return hook


def evaluate_flight(cfg, episodes: int, hook=None) -> dict:
    def flight(core):
        core.flight_value = hook(core) if hook is not None else None
        return core._fly(torch.zeros(core.B, cfg.n_uav, 3, dtype=core.dtype))

    return play_flight(cfg, flight, episodes, 10_000)


def evaluate_policy(run: str, episodes: int, hook=None) -> dict:
    """A trained run's deterministic policy on ``episodes`` evaluation episodes at once, the
    ascent of its flight climbing ``hook``'s value too if given."""
    agent, _, path = load_agent(run)
    with open(path.parent / "scenario.json", encoding="utf-8") as fh:
        cfg = ScenarioConfig(**json.load(fh))
    env = MAISACEnv(cfg)
    act = agent_policy(agent, env.action_space)

    def policy(obs, venv):  # venv: the `MAISACVectorEnv` of the episodes
        venv.core.flight_value = hook(venv.core) if hook is not None else None
        return act(obs, venv)

    return evaluate(env, policy, episodes, seed=10_000, batched=True)


def _line(name: str, rec: dict, t0: float) -> None:
    print(
        f"{name:>44} | {rec['mean_return']:.1f} | {rec['mean_sum_rate_mbps']:.1f} Mbit/s | "
        f"{100 * rec['sensing_ok_frac']:.1f} % | {time.perf_counter() - t0:.0f} s",
        flush=True,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=10, help="evaluation episodes")
    ap.add_argument("--train-episodes", type=int, default=20)
    ap.add_argument(
        "--train-seed", type=int, default=0, help="round k trains on seeds S + 1000 k + i"
    )
    ap.add_argument("--gamma", type=float, nargs="+", default=[0.9])
    ap.add_argument("--weight", type=float, nargs="+", default=[1.0])
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument(
        "--final-episodes",
        type=int,
        default=0,
        help="then play the last round's flight and the plain ascent on this many episodes",
    )
    ap.add_argument("--fit-steps", type=int, default=3000)
    ap.add_argument(
        "--explore",
        type=float,
        default=0.0,
        help="metres of uniform jitter in the training flights",
    )
    ap.add_argument(
        "--aggregate", action="store_true", help="refit on every round's episodes so far"
    )
    ap.add_argument(
        "--policy",
        metavar="RUN",
        help="then play RUN's policy on the --final-episodes, with the last W and without",
    )
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cfg = ScenarioConfig()
    t0 = time.perf_counter()
    _line("ascent (one-step model)", evaluate_flight(cfg, args.episodes), t0)
    X, R = collect(cfg, args.train_episodes, args.train_seed, explore=args.explore)
    print(f"collected {X.shape[0] * X.shape[1]} slots, {time.perf_counter() - t0:.0f} s")
    for gamma in args.gamma:
        for weight in args.weight:
            data = (X, R)
            for rnd in range(args.rounds):
                net, r2 = fit(data[0], targets(data[1], gamma), args.fit_steps, rnd)
                hook = value_hook(cfg, net, weight, gamma)
                rec = evaluate_flight(cfg, args.episodes, hook)
                _line(f"gamma {gamma} weight {weight} round {rnd} (R^2 {r2:.2f})", rec, t0)
                if rnd + 1 < args.rounds:
                    seed = args.train_seed + 1000 * (rnd + 1)
                    new = collect(cfg, args.train_episodes, seed, hook, args.explore)
                    if args.aggregate:  # the newest episodes last: the fit holds them out
                        new = tuple(torch.cat([a, b], 1) for a, b in zip(data, new, strict=True))
                    data = new
            if args.final_episodes:
                n = args.final_episodes
                _line(f"{n} episodes: the last round", evaluate_flight(cfg, n, hook), t0)
    if args.final_episodes:
        n = args.final_episodes
        _line(f"{n} episodes: ascent", evaluate_flight(cfg, n), t0)
        if args.policy:
            for name, h in (("RUN's policy", None), ("RUN's policy with the last W", hook)):
                _line(f"{n} episodes: {name}", evaluate_policy(args.policy, n, h), t0)


if __name__ == "__main__":
    main()
