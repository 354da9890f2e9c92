"""The UAVs' paths of one episode under several flights, side by side (fig4's picture for the
flight's question; issue 31, model.md §10 "The flight's upper reference").

Plays the episode reset with ``--seed`` (default 10000: the first of the evaluation's episodes)
once per flight and draws every UAV's path from above, one panel a flight, with the altitude
against the slot beneath:

- ``heuristic``: the default reading's heuristic (guidance flight, equal power);
- ``planner H=h``: the same slot decisions with the receding-horizon planner's flight
  (`maisac.planner`, the flight's upper reference), h = ``--horizon`` (0: not drawn);
- one panel for each ``--run RUN``: that run's deterministic policy, tanh(mu(s)), in its own
  scenario (a learned flight, or a computed one such as ``flight_action='ascent'``).

    python examples/flight_paths.py --out runs/paths
    python examples/flight_paths.py --run runs/q30-ascent --horizon 20 --record --out runs/paths
    python examples/flight_paths.py --slots 40 --horizon 1 --out /tmp/paths      # seconds

Writes ``paths.csv`` (flight, slot, kind, id, x, y, z: every UAV, user and target each slot),
``paths.json`` (each flight's return, mean sum rate and sensing satisfaction over the episode)
and ``paths.png`` to ``--out``; with ``--record`` also ``FLIGHT.rrd``, a Rerun recording of each
flight's episode (`maisac.record.record_episode`; view it with ``rerun FILE``).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from maisac.config import ScenarioConfig
from maisac.env import MAISACEnv
from maisac.evaluation import agent_policy, load_agent
from maisac.planner import FlightPlanner, PlannerSettings
from maisac.tasks import make_env

Policy = Callable[[np.ndarray, Any], np.ndarray]
Flight = Callable[[Any], Any] | None


def play(env, policy: Policy, flight: Flight, seed: int) -> tuple[list[dict], dict]:
    """One episode: the positions of every entity each slot (the final one included) and the
    episode's return, mean sum rate and fraction of target-slots at Gamma_thr."""
    obs, _ = env.reset(seed=seed)
    base = env.unwrapped
    core = base.core
    rows, ret, rates, ok = [], 0.0, [], []
    slot, done = 0, False
    while True:
        st = core.state
        for kind, pos in (("uav", st.uav_pos), ("user", st.user_pos), ("target", st.target_pos)):
            for i, p in enumerate(pos[0].tolist()):
                rows.append({"slot": slot, "kind": kind, "id": i, "x": p[0], "y": p[1], "z": p[2]})
        if done:
            break
        action = policy(np.asarray(obs, np.float32), env)
        if flight is None:
            obs, r, term, trunc, info = env.step(action)
        else:
            obs, r, term, trunc, info = base.step(action, uav_next=flight(core)[0])
        ret += float(r)
        rates.append(float(info["sum_rate_mbps"]))
        ok.extend(np.asarray(info["sensing_ok"], bool).tolist())
        done = bool(term or trunc)
        slot += 1
    summary = {
        "return": ret,
        "mean_sum_rate_mbps": float(np.mean(rates)),
        "sensing_ok_frac": float(np.mean(ok)) if ok else 1.0,
        "slots": slot,
    }
    return rows, summary


def planner_flight(horizon: int, seed: int) -> Callable[[Any], Any]:
    """The planner's flight for one episode of ``seed`` (reset at its first slot)."""
    planner = FlightPlanner(PlannerSettings(horizon=horizon))

    def flight(core):
        if core.t == 0:
            planner.reset(core, [seed])
        return planner.plan(core)

    return flight


def _track(rows: list[dict], kind: str, i: int, cols) -> np.ndarray:
    """[slots, len(cols)]: the columns ``cols`` of entity ``i`` of ``kind``, slot by slot."""
    return np.array([[r[c] for c in cols] for r in rows if (r["kind"], r["id"]) == (kind, i)])


def draw(rows: list[dict], summaries: dict[str, dict], path: Path, cfg: ScenarioConfig) -> None:
    """One top-view panel per flight (UAV paths over the ground entities' tracks) and the
    UAVs' altitude against the slot beneath."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(summaries)
    f, axes = plt.subplots(2, len(names), figsize=(4.2 * len(names), 7.6), squeeze=False)
    for c, name in enumerate(names):
        top, alt = axes[0, c], axes[1, c]
        mine = [r for r in rows if r["flight"] == name]
        for kind, color, style in (("user", "0.7", ":"), ("target", "tab:red", "--")):
            for i in sorted({r["id"] for r in mine if r["kind"] == kind}):
                pts = _track(mine, kind, i, "xy")
                top.plot(pts[:, 0], pts[:, 1], style, color=color, lw=0.8)
                top.scatter(*pts[-1], s=8, color=color, marker="^" if kind == "target" else ".")
        for i in sorted({r["id"] for r in mine if r["kind"] == "uav"}):
            pts = _track(mine, "uav", i, ("slot", "x", "y", "z"))
            (line,) = top.plot(pts[:, 1], pts[:, 2], "-", lw=1.4, label=f"UAV {i}")
            top.scatter(*pts[0, 1:3], s=18, color=line.get_color(), marker="o")
            alt.plot(pts[:, 0], pts[:, 3], "-", color=line.get_color(), label=f"UAV {i}")
        s = summaries[name]
        top.set_title(
            f"{name}\nreturn {s['return']:.0f}, {s['mean_sum_rate_mbps']:.0f} Mbit/s, "
            f"sensing {100 * s['sensing_ok_frac']:.0f} %",
            fontsize=9,
        )
        top.set_xlim(0, cfg.area_m)
        top.set_ylim(0, cfg.area_m)
        top.set_aspect("equal")
        top.set_xlabel("x (m)")
        top.set_ylabel("y (m)")
        alt.set_ylim(cfg.z_min_m - 5, cfg.z_max_m + 5)
        alt.set_xlabel("slot")
        alt.set_ylabel("altitude (m)")
    axes[0, 0].legend(fontsize=7, loc="upper right")
    f.suptitle("UAV paths of one episode (users grey, targets red; o: the start)", fontsize=10)
    f.tight_layout()
    f.savefig(path, dpi=120)
    plt.close(f)


def main(argv: list[str] | None = None) -> dict[str, dict]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--out", required=True, help="folder for paths.csv, paths.json, paths.png")
    p.add_argument("--run", action="append", default=[], help="a run folder (repeatable)")
    p.add_argument("--horizon", type=int, default=5, help="the planner's H (0: no planner)")
    p.add_argument("--seed", type=int, default=10_000, help="the episode's reset seed (10000)")
    p.add_argument("--slots", type=int, default=None, help="episode_slots (the default 200)")
    p.add_argument("--record", action="store_true", help="also a Rerun recording of each")
    args = p.parse_args(argv)
    if args.horizon < 0:
        p.error(f"--horizon: must be >= 0, got {args.horizon}")
    if args.slots is not None and args.slots < 1:
        p.error(f"--slots: must be >= 1, got {args.slots}")
    torch.set_num_threads(1)
    over = {} if args.slots is None else {"episode_slots": args.slots}
    cfg = ScenarioConfig(**over)
    heuristic: Policy = lambda obs, e: e.unwrapped.heuristic_action()  # noqa: E731
    flights: list[tuple[str, Any, Policy, Flight]] = [
        ("heuristic", MAISACEnv(cfg), heuristic, None)
    ]
    if args.horizon:
        name = f"planner H={args.horizon}"
        flights.append((name, MAISACEnv(cfg), heuristic, planner_flight(args.horizon, args.seed)))
    for run in args.run:
        agent, state, _ = load_agent(run)
        spec = dict(state["meta"]["env"])
        spec["scenario"] = {**spec.get("scenario", {}), **over}
        env = make_env(spec)
        if not isinstance(env.unwrapped, MAISACEnv):
            p.error(f"--run {run}: not a run of the maisac environment")
        flights.append((Path(run).name, env, agent_policy(agent, env.action_space), None))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []
    summaries: dict[str, dict] = {}
    for name, env, policy, flight in flights:
        got, summaries[name] = play(env, policy, flight, args.seed)
        rows += [{"flight": name, **r} for r in got]
        s = summaries[name]
        print(
            f"{name:>24}: return {s['return']:9.1f}  sum rate {s['mean_sum_rate_mbps']:7.1f} "
            f"Mbit/s  sensing {100 * s['sensing_ok_frac']:5.1f} %",
            file=sys.stderr,
        )
        if args.record:
            from maisac.record import record_episode

            path = out / (re.sub(r"[^A-Za-z0-9_.-]+", "_", name) + ".rrd")
            pol = lambda obs, policy=policy, env=env: policy(obs, env)  # noqa: E731
            fl = None if flight is None else planner_flight(args.horizon, args.seed)
            record_episode(env, pol, path, seed=args.seed, flight=fl)
    with (out / "paths.csv").open("w", encoding="utf-8") as fh:
        fh.write("flight,slot,kind,id,x,y,z\n")
        for r in rows:
            fh.write(
                f"{r['flight']},{r['slot']},{r['kind']},{r['id']},{r['x']},{r['y']},{r['z']}\n"
            )
    (out / "paths.json").write_text(json.dumps(summaries, indent=2) + "\n", encoding="utf-8")
    draw(rows, summaries, out / "paths.png", cfg)
    print(f"wrote {out / 'paths.csv'}, {out / 'paths.json'}, {out / 'paths.png'}", file=sys.stderr)
    return summaries


if __name__ == "__main__":
    main()
