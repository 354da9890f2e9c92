"""The flight's one-step model (`SlotPhysics.flight_reward`): per slot, and amortised by a network.

1. ``ascent``: the heuristic of ``flight_action='ascent'`` (each slot, ``--steps`` Adam steps at
   ``--lr`` on the one-step model from ``--starts`` starting commands;
   `ScenarioCore.ascent_velocity`) against the default heuristic, on E evaluation episodes
   (seeds 10000 + i, played at once), for every pair of the ``--starts`` and ``--steps`` given,
   with the milliseconds a slot of each (the E episodes' slot, divided by E).
2. ``amortise``: can a policy network learn that flight offline? The heuristic flies
   ``--train-episodes`` episodes (seeds 0, 1, ...) under ``flight_model_weight=1`` and
   ``flight_residual_scale=1``; an MLP (256 x 256, tanh) from the observation (and, in the
   second fit, the model's gradient at the heuristic's flight, normalised per UAV, as 3N more
   inputs) to the velocity entries is trained by Adam to maximise the stored one-step model
   (``--fit-steps`` steps of 64 rows), then flies the E evaluation episodes.

    python benchmarks/probes/flight_model.py ascent --steps 10 --lr 0.2
    python benchmarks/probes/flight_model.py ascent --starts 1 2 8 --steps 0 3 10
    python benchmarks/probes/flight_model.py ascent --starts 32 --steps 0 --rounds 1 3 5
    python benchmarks/probes/flight_model.py amortise --train-episodes 20 --fit-steps 3000
"""

from __future__ import annotations

import argparse
import time

import torch

from maisac.config import ScenarioConfig
from maisac.env import MAISACEnv, MAISACVectorEnv
from maisac.evaluation import evaluate
from maisac.flight import fly
from maisac.nets import mlp
from maisac.planner import play_flight
from maisac.scenario import SlotGeometry


def _line(name: str, rec: dict, t0: float) -> None:
    print(
        f"{name:>38} | {rec['mean_return']:.1f} | {rec['mean_sum_rate_mbps']:.1f} Mbit/s | "
        f"{100 * rec['sensing_ok_frac']:.1f} % | {time.perf_counter() - t0:.0f} s",
        flush=True,
    )


def _heuristic(cfg: ScenarioConfig, episodes: int) -> dict:
    return evaluate(MAISACEnv(cfg), lambda o, e: e.unwrapped.heuristic_action(), episodes)


def _nominal(core):
    """(here, next, offset) of the core's slot: the next slot as the current one shows it, at
    the heuristic's next positions (as `ScenarioCore.ascent_velocity` builds it)."""
    cfg, st = core.cfg, core.state
    g = cfg.guidance_gain if cfg.guided else 0.0
    h = core.heuristic_velocity()
    img = core.imagine(1, knows_draws=False)
    kw = dict(area=cfg.area_m, z_min=cfg.z_min_m, z_max=cfg.z_max_m)
    img.advance(fly(st.uav_pos, h, st.assoc.guidance, v_max=cfg.v_max_m, guidance_gain=g, **kw),
                st.r)  # fmt: skip
    return st.geometry(), img.state.geometry(), cfg.v_max_m * (g * st.assoc.guidance + h)


def _gradient(core, here, nxt, offset) -> torch.Tensor:
    vel = torch.zeros(core.B, core.cfg.n_uav, 3, dtype=torch.float64, requires_grad=True)
    (g,) = torch.autograd.grad(core.physics.flight_reward(here, nxt, offset, vel, 1.0).sum(), vel)
    return (g / (1 + g.norm(dim=-1, keepdim=True))).reshape(core.B, -1).float()


def amortise(args) -> None:
    cfg = ScenarioConfig(flight_residual_scale=1.0, flight_model_weight=1.0)
    t0 = time.perf_counter()
    _line("heuristic", _heuristic(cfg, args.episodes), t0)
    env = MAISACVectorEnv(args.train_episodes, cfg)
    obs, _ = env.reset(seed=0)
    core = env.core
    O, F, M = [], [], []
    for _ in range(cfg.episode_slots):
        F.append(_gradient(core, *_nominal(core)))
        O.append(torch.as_tensor(obs))
        obs, _, _, trunc, info = env.step(env.heuristic_action())
        M.append(torch.as_tensor(info["slot_model"]))
        if trunc.all():
            break
    O, F, M = torch.cat(O), torch.cat(F), torch.cat(M)
    phys, N = core.physics, cfg.n_uav
    G = phys.geometry_size

    def value(rows, vel):
        here = SlotGeometry.unflat(rows[:, :G], cfg)
        nxt = SlotGeometry.unflat(rows[:, G : 2 * G], cfg)
        off = rows[:, 2 * G : 2 * G + 3 * N].reshape(-1, N, 3)
        return phys.flight_reward(here, nxt, off, vel, 1.0) * rows[:, -1]

    for with_grad in (False, True):
        torch.manual_seed(0)
        X = torch.cat([O, F], -1) if with_grad else O
        net = mlp(X.shape[1], (256, 256), 3 * N)
        opt = torch.optim.Adam(net.parameters(), lr=3e-4)
        gen = torch.Generator().manual_seed(0)
        for _ in range(args.fit_steps):
            idx = torch.randint(0, X.shape[0], (64,), generator=gen)
            loss = -value(M[idx], torch.tanh(net(X[idx])).double().view(-1, N, 3)).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        net.eval()

        def flight(core, net=net, with_grad=with_grad):
            here, nxt, offset = _nominal(core)
            x = torch.as_tensor(core.observation())
            if with_grad:
                x = torch.cat([x, _gradient(core, here, nxt, offset)], -1)
            with torch.no_grad():
                vel = torch.tanh(net(x)).double().view(-1, N, 3)
            c = core.cfg
            return fly(core.state.uav_pos, offset / c.v_max_m + vel, torch.zeros_like(vel),
                       v_max=c.v_max_m, guidance_gain=0.0, area=c.area_m, z_min=c.z_min_m,
                       z_max=c.z_max_m)  # fmt: skip

        rec = play_flight(cfg, flight, args.episodes, 10_000)
        name = "network, observation + gradient" if with_grad else "network, observation"
        _line(f"{name} ({X.shape[0]} states)", rec, t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("mode", choices=("ascent", "amortise"))
    p.add_argument("--episodes", type=int, default=10, help="evaluation episodes (10)")
    p.add_argument(
        "--steps", type=int, nargs="+", default=[10], help="ascent: Adam steps a slot (10)"
    )
    p.add_argument(
        "--starts", type=int, nargs="+", default=[1], help="ascent: starting commands (1)"
    )
    p.add_argument(
        "--rounds", type=int, nargs="+", default=[1], help="ascent: rounds of the design (1)"
    )
    p.add_argument("--lr", type=float, default=0.2, help="ascent: Adam's learning rate (0.2)")
    p.add_argument("--train-episodes", type=int, default=20, help="amortise: episodes (20)")
    p.add_argument("--fit-steps", type=int, default=3000, help="amortise: Adam steps (3000)")
    args = p.parse_args()
    torch.set_num_threads(1)
    print(f"{'flight':>38} | return | sum rate | sensing | elapsed")
    if args.mode == "ascent":
        t0 = time.perf_counter()
        _line("heuristic", _heuristic(ScenarioConfig(), args.episodes), t0)
        cfgs = {
            (k, n, r): ScenarioConfig(
                flight_action="ascent",
                flight_ascent_steps=n,
                flight_ascent_lr=args.lr,
                flight_ascent_starts=k,
                flight_ascent_rounds=r,
            )
            for k in args.starts
            for n in args.steps
            for r in args.rounds
        }  # every setting validated before any is played
        for (k, n, r), cfg in cfgs.items():
            t1 = time.perf_counter()
            rec = _heuristic(cfg, args.episodes)
            ms = 1e3 * (time.perf_counter() - t1) / (args.episodes * cfg.episode_slots)
            label = f"{k} starts, {n} steps" + (f", {r} rounds" if r > 1 else "")
            _line(f"ascent, {label} ({ms:.1f} ms)", rec, t0)
    else:
        amortise(args)


if __name__ == "__main__":
    main()
