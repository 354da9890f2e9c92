"""How much the trajectory is worth: the receding-horizon planner's flight against the hand-made
ones (beyond the paper; model.md §10, "The flight's upper reference").

For every seed block s (episodes seeded 10000 + E s + i, i < E), plays E whole episodes of
each flight with the heuristic's slot decisions and prints return, sum rate and sensing:

- ``heuristic``: the proposed scheme's heuristic flight (toward the clusters);
- ``scheme1``: scheme 1's own heuristic flight (nearest association, toward the served users);
- ``circle``: scheme 3, the fixed circle;
- ``ascent``: the proposed scheme's heuristic under ``flight_action='ascent'`` (the guidance
  command plus a step up the flight's one-step model, computed each slot); ``ascent S=k`` for
  each k of ``--ascent-starts`` above 1, with k starting commands (`flight_ascent_starts`);
- ``planner H=h``: the proposed scheme with the planner's flight (`maisac.planner`), horizon h,
  its imagined slots seeing what the current slot shows; with ``--knows-draws`` the rows are
  ``oracle H=h``: the imagined slots know the episode's future draws (attitudes, clutter,
  redrawn ground velocities), which no policy does.

    python examples/flight_reference.py --out flight.csv
    python examples/flight_reference.py --horizons 1 5 --seeds 0 --episodes 4 --slots 40 --out f.csv

Each finished row is appended to ``--out`` at once; a rerun with the same settings skips the
rows already there (so an interrupted table resumes where it stopped), and a file written
under other settings is refused.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from maisac.config import ScenarioConfig
from maisac.env import MAISACEnv
from maisac.evaluation import evaluate
from maisac.planner import PlannerSettings, play_planned

COLUMNS = (
    "flight",
    "seed",
    "episodes",
    "mean_return",
    "std_return",
    "mean_sum_rate_mbps",
    "sensing_ok_frac",
    "planner_s_per_slot",
    "settings",
)


def _heuristic(config: ScenarioConfig, episodes: int, seed: int) -> dict:
    rec = evaluate(MAISACEnv(config), lambda o, e: e.unwrapped.heuristic_action(), episodes, seed)
    rec["planner_s_per_slot"] = 0.0
    return rec


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    d = PlannerSettings()
    p.add_argument("--out", required=True, help="CSV file of the table's rows (resumed)")
    p.add_argument("--horizons", type=int, nargs="+", default=[1, 5, 20], help="H (1 5 20)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="seed blocks (0 1 2)")
    p.add_argument("--episodes", type=int, default=10, help="episodes per seed block (10)")
    p.add_argument("--slots", type=int, default=None, help="episode_slots (the default 200)")
    p.add_argument(
        "--ascent-starts",
        type=int,
        nargs="+",
        default=[1],
        help="flight_ascent_starts of the ascent rows (1)",
    )
    p.add_argument("--population", type=int, default=d.population)
    p.add_argument("--iterations", type=int, default=d.iterations)
    p.add_argument("--knots", type=int, default=d.knots)
    p.add_argument("--elites", type=int, default=d.elites)
    p.add_argument(
        "--imagined-antennas",
        default=d.imagined_antennas,
        help="antenna reading of the imagined slots ('none': the scenario's; default fixed)",
    )
    p.add_argument(
        "--knows-draws",
        action="store_true",
        help="the imagined slots know the episode's future draws (the oracle rows)",
    )
    args = p.parse_args()
    for k in args.ascent_starts:  # validate before any work
        try:
            ScenarioConfig(flight_action="ascent", flight_ascent_starts=k)
        except ValueError as exc:
            p.error(f"--ascent-starts: {exc}")
    torch.set_num_threads(1)
    over = {} if args.slots is None else {"episode_slots": args.slots}
    ant = None if args.imagined_antennas == "none" else args.imagined_antennas
    base = dict(
        population=args.population,
        iterations=args.iterations,
        knots=args.knots,
        elites=args.elites,
        imagined_antennas=ant,
        knows_draws=args.knows_draws,
    )
    PlannerSettings(**base)  # validate before any work
    out = Path(args.out)
    done: dict[tuple[str, int], dict] = {}
    if out.exists():
        with out.open(newline="") as f:
            for row in csv.DictReader(f):
                done[(row["flight"], int(row["seed"]))] = row
        for row in done.values():
            if int(row["episodes"]) != args.episodes or json.loads(row["settings"]).get(
                "episode_slots"
            ) != over.get("episode_slots"):
                sys.exit(f"{out}: rows written with other --episodes or --slots; use another --out")
            if row["flight"].startswith(("planner", "oracle")):
                saved = json.loads(row["settings"])
                if any(saved.get(k) != v for k, v in base.items()):
                    sys.exit(f"{out}: planner rows written with other settings; use another --out")
    else:
        with out.open("w", newline="") as f:
            csv.writer(f).writerow(COLUMNS)

    kind = "oracle" if args.knows_draws else "planner"
    starts = {("ascent" if k == 1 else f"ascent S={k}"): k for k in args.ascent_starts}
    flights = ["heuristic", "scheme1", "circle", *starts]
    flights += [f"{kind} H={h}" for h in args.horizons]
    for s in args.seeds:
        seed = 10_000 + args.episodes * s
        for name in flights:
            if (name, s) in done:
                continue
            t0 = time.perf_counter()
            if name == "heuristic":
                rec, settings = _heuristic(ScenarioConfig(**over), args.episodes, seed), {}
            elif name == "scheme1":
                cfg = ScenarioConfig(scheme="scheme1", **over)
                rec, settings = _heuristic(cfg, args.episodes, seed), {}
            elif name == "circle":
                cfg = ScenarioConfig(scheme="scheme3", **over)
                rec, settings = _heuristic(cfg, args.episodes, seed), {}
            elif name in starts:
                cfg = ScenarioConfig(
                    flight_action="ascent", flight_ascent_starts=starts[name], **over
                )
                rec, settings = _heuristic(cfg, args.episodes, seed), {}
            else:
                h = int(name.split("=")[1])

                def progress(t: int, T: int, name=name, t0=t0, s=s) -> None:
                    if t % 20 == 0 or t == T:
                        el = time.perf_counter() - t0
                        print(f"  {name} seed {s}: slot {t}/{T}, {el:.0f} s", file=sys.stderr)

                rec = play_planned(
                    ScenarioConfig(**over),
                    args.episodes,
                    seed,
                    PlannerSettings(horizon=h, **base),
                    progress=progress,
                )
                settings = rec["settings"]
            settings = dict(settings, **over)
            row = {k: rec.get(k, "") for k in COLUMNS[:-1]}
            row.update(flight=name, seed=s, episodes=args.episodes, settings=json.dumps(settings))
            with out.open("a", newline="") as f:
                csv.writer(f).writerow([row[k] for k in COLUMNS])
            done[(name, s)] = row
            print(
                f"{name:>14} seed {s}: return {rec['mean_return']:.1f}, sum rate "
                f"{rec['mean_sum_rate_mbps']:.1f} Mbit/s, sensing {rec['sensing_ok_frac']:.3f} "
                f"({time.perf_counter() - t0:.0f} s)",
                flush=True,
            )

    print(
        "\n| flight | return | sum rate (Mbit/s) | sensing | "
        f"planner s/slot ({args.episodes} episodes) |"
    )
    print("|---|---|---|---|---|")
    for name in flights:
        rows = [done[(name, s)] for s in args.seeds if (name, s) in done]
        if not rows:
            continue
        ret = [float(r["mean_return"]) for r in rows]
        rate = np.mean([float(r["mean_sum_rate_mbps"]) for r in rows])
        ok = np.mean([float(r["sensing_ok_frac"]) for r in rows])
        sps = np.mean([float(r["planner_s_per_slot"]) for r in rows])
        print(
            f"| {name} | {np.mean(ret):.1f} ± {np.std(ret):.1f} | {rate:.1f} | {100 * ok:.1f} % "
            f"| {sps:.2f} |"
        )


if __name__ == "__main__":
    main()
