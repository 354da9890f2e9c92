"""Can the planner's flight be learned from the observation? Behaviour cloning and DAgger.

The receding-horizon planner (`maisac.planner`) flies far better than the heuristic
(docs/results.md, "The flight's upper reference"), but it searches imagined copies of the
episode's future each slot. This probe asks whether a network that sees only the observation
(18) can fly as it does:

1. round 0: the planner plays ``--train-episodes`` episodes (seeds 0, 1, ...; the evaluation's
   are 10000 and up) and every slot's (observation, planned displacement / V) is kept;
2. an MLP (256 x 256, tanh output, the flight map clips its norm to V) is fitted to all the
   pairs so far by mean squared error;
3. rounds 1.. (DAgger): the network flies the training episodes, the planner labels the states
   it visits, the pairs are added, and the network is refitted;

after each fit the network flies the ``--episodes`` evaluation episodes (seeds 10000 + i) with
the heuristic's slot decisions. Prints return, sum rate and sensing beside the heuristic's and
the planner's own on the same evaluation episodes, and the share of the planner's gain over the
heuristic the network captures.

    python benchmarks/probes/flight_bc.py --horizon 1 --rounds 3 [--knows-draws]
"""

from __future__ import annotations

import argparse
import time

import torch

from maisac.config import ScenarioConfig
from maisac.env import MAISACEnv
from maisac.evaluation import evaluate
from maisac.flight import fly
from maisac.nets import mlp
from maisac.planner import FlightPlanner, PlannerSettings, play_flight, play_planned


def _fly_to(core, u: torch.Tensor) -> torch.Tensor:
    cfg = core.cfg
    return fly(
        core.state.uav_pos,
        u.to(core.dtype).view_as(core.state.uav_pos),
        torch.zeros_like(core.state.uav_pos),
        v_max=cfg.v_max_m,
        guidance_gain=0.0,
        area=cfg.area_m,
        z_min=cfg.z_min_m,
        z_max=cfg.z_max_m,
    )


def collect(cfg, settings, episodes, seed, net=None):
    """(observations, planner labels) of ``episodes`` episodes flown by the planner (``net``
    None) or by the network with the planner labelling each visited state."""
    planner = FlightPlanner(settings)
    obs_rows, lab_rows = [], []

    def flight(core):
        if core.t == 0:
            planner.reset(core, [seed + i for i in range(episodes)])
        obs = torch.as_tensor(core.observation())
        new = planner.plan(core)
        lab = (new - core.state.uav_pos) / core.cfg.v_max_m
        obs_rows.append(obs)
        lab_rows.append(lab.reshape(core.B, -1).float())
        if net is None:
            return new
        with torch.no_grad():
            return _fly_to(core, torch.tanh(net(obs)))

    rec = play_flight(cfg, flight, episodes, seed)
    return torch.cat(obs_rows), torch.cat(lab_rows), rec


def fit(obs, lab, steps, seed):
    torch.manual_seed(seed)
    net = mlp(obs.shape[1], (256, 256), lab.shape[1])
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    n = obs.shape[0]
    g = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        idx = torch.randint(0, n, (256,), generator=g)
        loss = (torch.tanh(net(obs[idx])) - lab[idx]).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        full = (torch.tanh(net(obs)) - lab).pow(2).mean().item()
    return net, full


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--horizon", type=int, default=1, help="the planner's H (1)")
    p.add_argument("--rounds", type=int, default=3, help="DAgger rounds after round 0 (3)")
    p.add_argument("--train-episodes", type=int, default=10, help="episodes a round (10)")
    p.add_argument("--episodes", type=int, default=10, help="evaluation episodes (10)")
    p.add_argument("--steps", type=int, default=3000, help="Adam steps a fit (3000)")
    p.add_argument("--slots", type=int, default=None, help="episode_slots (the default 200)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--knows-draws", action="store_true", help="the oracle planner as the teacher")
    args = p.parse_args()
    torch.set_num_threads(1)
    cfg = ScenarioConfig(**({} if args.slots is None else {"episode_slots": args.slots}))
    settings = PlannerSettings(horizon=args.horizon, knows_draws=args.knows_draws)
    heur = evaluate(MAISACEnv(cfg), lambda o, e: e.unwrapped.heuristic_action(), args.episodes)
    plan = play_planned(cfg, args.episodes, 10_000, settings)
    gain = plan["mean_return"] - heur["mean_return"]
    print(f"{'flight':>22} | return | sum rate | sensing | captured")
    for name, rec in (("heuristic", heur), (f"planner H={args.horizon}", plan)):
        print(
            f"{name:>22} | {rec['mean_return']:.1f} | {rec['mean_sum_rate_mbps']:.1f} | "
            f"{100 * rec['sensing_ok_frac']:.1f} % |",
            flush=True,
        )
    net = None
    obs_all, lab_all = [], []
    for rnd in range(args.rounds + 1):
        t0 = time.perf_counter()
        obs, lab, _ = collect(
            cfg, settings, args.train_episodes, args.seed * 1000 + rnd * args.train_episodes, net
        )
        obs_all.append(obs)
        lab_all.append(lab)
        net, mse = fit(torch.cat(obs_all), torch.cat(lab_all), args.steps, args.seed + rnd)
        net.eval()

        def flight(core, net=net):
            with torch.no_grad():
                return _fly_to(core, torch.tanh(net(torch.as_tensor(core.observation()))))

        rec = play_flight(cfg, flight, args.episodes, 10_000)
        share = (rec["mean_return"] - heur["mean_return"]) / gain if gain else float("nan")
        print(
            f"{'BC' if rnd == 0 else f'DAgger {rnd}':>22} | {rec['mean_return']:.1f} | "
            f"{rec['mean_sum_rate_mbps']:.1f} | {100 * rec['sensing_ok_frac']:.1f} % | "
            f"{100 * share:.0f} % (pairs {sum(o.shape[0] for o in obs_all)}, fit mse {mse:.3f}, "
            f"{time.perf_counter() - t0:.0f} s)",
            flush=True,
        )


if __name__ == "__main__":
    main()
