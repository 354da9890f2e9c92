"""How far a policy is from the per-slot optimum at its own UAV positions (beyond the paper).

Replays one episode of a trained run (or the heuristic) with its flight unchanged and the beams,
power split and antenna positions of every slot replaced by `maisac.optimise.optimise_slot`'s
(a line search over antenna positions, then gradient ascent on beams and power through the
differentiable physics); prints both, their ratio and the optimiser's seconds per slot.

    python examples/upper_reference.py results/runs/quick30/sac-proposed-seed0 --slots 20
    python examples/upper_reference.py heuristic --slots 20 --search full

``--search full`` lets the optimiser choose free beams and antenna positions as well as the power
split (the run's own reading may leave it only the power split).
"""

from __future__ import annotations

import argparse
import time

import torch

from maisac.config import ScenarioConfig
from maisac.evaluation import agent_policy, load_agent
from maisac.optimise import OptimiserSettings, upper_reference
from maisac.tasks import make_env


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("run", help="a run folder / checkpoint, or 'heuristic'")
    p.add_argument("--slots", type=int, default=20, help="slots of the episode (default 20)")
    p.add_argument("--seed", type=int, default=10_000, help="episode seed (default 10000)")
    d = OptimiserSettings()
    p.add_argument("--restarts", type=int, default=d.restarts, help="random starts per layout")
    p.add_argument("--iters", type=int, default=d.iters, help="Adam steps per start")
    p.add_argument(
        "--layout-starts",
        type=int,
        default=d.layout_starts,
        help="random layouts the antenna line search starts from, besides the fixed one",
    )
    p.add_argument(
        "--search",
        choices=("own", "full"),
        default="own",
        help="own: the optimiser searches what the run's reading leaves to the action (with the "
        "defaults, the power split only); full: free beams (beam_action='absolute') and antenna "
        "positions as well, at the same UAV positions (default: own)",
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
    settings = OptimiserSettings(
        restarts=args.restarts, iters=args.iters, layout_starts=args.layout_starts
    )
    search = None
    if args.search == "full":
        search = config.replace(beam_action="absolute", antenna_action="positions")
    t0 = time.perf_counter()
    res = upper_reference(config, policy, args.seed, settings, slots=args.slots, search=search)
    wall = time.perf_counter() - t0
    pol, opt = res["policy_sum_rate_mbps"].mean(), res["optimised_sum_rate_mbps"].mean()
    ok_p, ok_o = res["policy_sensing_ok"].mean(), res["optimised_sensing_ok"].mean()
    rew_p, rew_o = res["policy_reward"].mean(), res["optimised_reward"].mean()
    print(f"{args.slots} slots, seed {args.seed}, scheme {config.scheme}, search {args.search}")
    print(f"  {name:<10} sum rate {pol:8.1f} Mbit/s, sensing met {ok_p:.0%}, reward {rew_p:7.2f}")
    print(f"  optimised  sum rate {opt:8.1f} Mbit/s, sensing met {ok_o:.0%}, reward {rew_o:7.2f}")
    print(f"  ratio optimised / {name}: sum rate {opt / pol:.2f}x")
    print(f"  {wall:.0f} s in all, {wall / len(res['optimised_reward']):.1f} s per slot")


if __name__ == "__main__":
    main()
