"""How far a policy is from the per-slot optimum at its own UAV positions (beyond the paper).

Replays one episode of a trained run (or the heuristic) with its flight unchanged and the beams,
power split and antenna positions of every slot replaced by `maisac.optimise.optimise_slots`'
(gradient ascent through each slot's model, every slot of the episode at once); prints both,
their ratio, the optimiser's seconds per slot and its objective against time.

    python examples/upper_reference.py results/runs/quick30/sac-proposed-seed0 --slots 20
    python examples/upper_reference.py heuristic --slots 20 --search full

``--search own`` searches what the run's reading leaves to the action (at the defaults the
power logits, through the WMMSE beams, at the chosen layout); ``full`` the WMMSE beams iterated
``--wmmse-iters`` times with the power logits and every antenna's position free
(`maisac.optimise.full_search`); ``paper`` the paper's action: free beams and antenna positions,
with the power split of bounded logits.
"""

from __future__ import annotations

import argparse

import torch

from maisac.config import ScenarioConfig
from maisac.evaluation import agent_policy, load_agent
from maisac.optimise import OptimiserSettings, full_search, paper_search, upper_reference
from maisac.tasks import make_env


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("run", help="a run folder / checkpoint, or 'heuristic'")
    p.add_argument("--slots", type=int, default=20, help="slots of the episode (default 20)")
    p.add_argument("--seed", type=int, default=10_000, help="episode seed (default 10000)")
    d = OptimiserSettings()
    p.add_argument("--restarts", type=int, default=d.restarts, help="random starts per slot")
    p.add_argument("--iters", type=int, default=d.iters, help="Adam steps")
    p.add_argument("--lr", type=float, default=0.05, help="Adam's learning rate (default 0.05)")
    p.add_argument(
        "--wmmse-iters", type=int, default=20, help="WMMSE iterations of --search full (20)"
    )
    p.add_argument(
        "--search",
        choices=("own", "full", "paper"),
        default="own",
        help="own: what the run's reading leaves to the action; full: WMMSE beams, power logits "
        "and antenna positions; paper: free beams and antenna positions (default: own)",
    )
    args = p.parse_args()
    torch.set_num_threads(1)
    if args.run == "heuristic":
        config, policy, name = ScenarioConfig(), "heuristic", "heuristic"
    else:
        agent, state, _ = load_agent(args.run)
        spec = state["meta"]["env"]
        env = make_env(spec)
        config = ScenarioConfig.from_saved(spec["scenario"])
        act = agent_policy(agent, env.action_space)
        policy, name = (lambda obs: act(obs, env)), state["meta"]["algorithm"]
    settings = OptimiserSettings(restarts=args.restarts, iters=args.iters, lr=args.lr)
    search = {
        "own": config,
        "full": full_search(config, args.wmmse_iters),
        "paper": paper_search(config),
    }[args.search]
    trace: list = []
    res = upper_reference(
        config, policy, args.seed, settings, slots=args.slots, search=search, trace=trace
    )
    wall = float(res["seconds"])
    pol, opt = res["policy_sum_rate_mbps"].mean(), res["optimised_sum_rate_mbps"].mean()
    ok_p, ok_o = res["policy_sensing_ok"].mean(), res["optimised_sensing_ok"].mean()
    rew_p, rew_o = res["policy_reward"].mean(), res["optimised_reward"].mean()
    print(f"{args.slots} slots, seed {args.seed}, scheme {config.scheme}, search {args.search}")
    print(f"  {name:<10} sum rate {pol:8.1f} Mbit/s, sensing met {ok_p:.0%}, reward {rew_p:7.2f}")
    print(f"  optimised  sum rate {opt:8.1f} Mbit/s, sensing met {ok_o:.0%}, reward {rew_o:7.2f}")
    print(f"  ratio optimised / {name}: sum rate {opt / pol:.2f}x ({name}: {pol / opt:.0%} of it)")
    n = len(res["optimised_reward"])
    print(f"  optimiser: {wall:.0f} s for the {n} slots at once, {wall / n:.2f} s per slot")
    marks = sorted({0, 10, 25, 50, 100, 200, len(trace) - 1} & set(range(len(trace))))
    curve = ", ".join(f"{trace[i][1]:.1f} s: {trace[i][2]:.2f}" for i in marks)
    print(f"  objective per slot against the optimiser's time: {curve}")


if __name__ == "__main__":
    main()
