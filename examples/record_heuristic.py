"""Write a Rerun recording of the heuristic policy on the default scenario (issue 4).

    python examples/record_heuristic.py                       # runs/heuristic.rrd, 200 slots
    python examples/record_heuristic.py runs/s4.rrd --scheme scheme4 --slots 50 --seed 1
    python examples/record_heuristic.py runs/planned.rrd --planner 5   # the planner's flight
    rerun runs/heuristic.rrd                                  # view it (needs a display)

The heuristic (`MAISACEnv.heuristic_action`) of the default readings: weighted-MMSE beams toward
the users and clutter-aware beams toward the targets (``beam_action='wmmse'``), equal power, the
best of the candidate antenna layouts (the fixed array under scheme 2 and 4), flight along the
clustering guidance while descending. The recording holds the 3-D scene per slot and the time
series listed in `maisac.record`. Writing it needs no viewer; ``--spawn`` also streams it to a
new viewer. ``--planner H`` flies the UAVs by the receding-horizon planner of horizon H instead
(`maisac.planner`, the flight's upper reference), with the same slot decisions.
"""

from __future__ import annotations

import argparse

from maisac.config import SCHEMES, ScenarioConfig
from maisac.env import MAISACEnv
from maisac.planner import FlightPlanner, PlannerSettings
from maisac.record import record_episode


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "path", nargs="?", default="runs/heuristic.rrd", help="output .rrd (default: %(default)s)"
    )
    parser.add_argument(
        "--slots", type=int, default=None, help="slots to record (default: the whole episode, T)"
    )
    parser.add_argument("--scheme", choices=SCHEMES, default="proposed", help="model.md §8 scheme")
    parser.add_argument("--seed", type=int, default=0, help="reset seed (default: %(default)s)")
    parser.add_argument("--spawn", action="store_true", help="also open a Rerun viewer")
    parser.add_argument(
        "--planner", type=int, default=None, metavar="H", help="fly by the planner of horizon H"
    )
    args = parser.parse_args(argv)

    env = MAISACEnv(ScenarioConfig(scheme=args.scheme))
    flight, name = None, "heuristic policy"
    if args.planner is not None:
        planner = FlightPlanner(PlannerSettings(horizon=args.planner))

        def flight(core):
            if core.t == 0:
                planner.reset(core, [args.seed])
            return planner.plan(core)

        name = f"heuristic slot decisions, planner flight (H = {args.planner})"
    summary = record_episode(
        env,
        "heuristic",
        args.path,
        seed=args.seed,
        max_slots=args.slots,
        spawn=args.spawn,
        flight=flight,
    )
    print(f"{name}, scheme {summary['scheme']}, seed {summary['seed']}: {summary['slots']} slots")
    print(f"  mean sum rate          {summary['mean_sum_rate_mbps']:.2f} Mbit/s")
    print(f"  sensing satisfaction   {summary['sensing_satisfaction']:.3f} (target-slots >= thr)")
    print(f"  mean reward            {summary['mean_reward']:.3f}")
    print(f"  collisions             {summary['collisions']}")
    print(f"wrote {summary['path']}")
    print(f"view it with: rerun {summary['path']}")
    return summary


if __name__ == "__main__":
    main()
