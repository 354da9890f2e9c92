"""What a figure's runs cost: ``maisac reproduce ... --dry-run`` and the ETA of ``--backend ray``.

`plan` lists the runs that figures need (shared runs once), which are done, which have started
(epochs in their ``metrics.csv``) and which are pending, and estimates the CPU seconds left from a
per-epoch cost. That cost is, in this order of preference:

1. the run's own: its ``metrics.csv`` wall time per epoch, when it has started;
2. measured in the same runs folder: the median of that learner's finished or started runs there
   (same profile and variant, so the same networks and episode length);
3. the table `EPOCH_SECONDS`, measured on the development machine (below).

Each run also costs `RUN_SECONDS` (start-up, building the environment, the final evaluation on the
profile's episodes and, for fig4's runs, the trajectory episode); a heuristic run costs that only.
One run uses one CPU (one torch thread), so CPU seconds are the run's wall seconds. The estimate
knows a figure's scenario only through the profile: fig3's and fig6's larger M and K_c cost more
per epoch than the defaults that the table was measured at.
"""

from __future__ import annotations

import csv
import statistics
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from maisac.experiments import (
    PROFILES,
    Profile,
    RunSpec,
    check_overrides,
    figure_runs,
    is_done,
    run_hyperparameters,
    run_root,
    serving_run,
    variant_name,
)

__all__ = [
    "EPOCH_SECONDS",
    "EPISODE_SECONDS",
    "RUN_SECONDS",
    "PlannedRun",
    "plan",
    "format_plan",
    "seconds_left",
]

EPOCH_SECONDS: dict[str, dict[str, float]] = {
    "smoke": {"sac": 0.034, "ddpg": 0.028, "ppo": 0.036, "cmaes": 0.020},
    "quick30": {"sac": 14.2, "ddpg": 17.7, "ppo": 40.4, "cmaes": 40.3},
    "quick": {"sac": 14.2, "ddpg": 17.7, "ppo": 40.4, "cmaes": 40.3},
    "paper": {"sac": 14.2, "ddpg": 17.7, "ppo": 40.4, "cmaes": 40.3},
}
"""Seconds per training epoch, one torch thread, at each profile's settings and the default
scenario: ``python benchmarks/epoch_cost.py --profile paper`` (and ``smoke``) on the 2-core
development machine while two other paper-length training runs (nice 5) kept both cores busy;
quick and quick30 have the paper's networks and episodes (an epoch costs the same). SAC and
DDPG: mean of the epochs after the warm-up; CMA-ES: one whole generation of 40 episodes, its
tell included. The two paper-profile SAC runs of `maisac train` on that machine, each on one
core beside the other, took 5.6 and 6.0 s per epoch over their last 100 epochs: the table is a
lower bound there. SAC re-measured on the idle machine with the slot model of its task defaults
(`maisac.sac.SACConfig.reward_grad_source`): 5.30 s (it was 3.97 before, on the loaded machine,
with the critics' gradient alone); DDPG on the idle machine with the slot model that the task's
settings now give it: 3.46 s (2.66 before, loaded, without it). SAC re-measured 2026-12-22
under the WMMSE beams and candidate layouts (every step now runs the WMMSE iterations and
scores 16 layouts, and the slot model recomputes the beams): the `quick` runs of seeds 0-2,
three runs on the two cores, 35.4 s an epoch of four episodes (epochs 24-100, collection and
updates), less 3 x `EPISODE_SECONDS`; again after the first speed-ups of the same day (the
SLNR beams one solve a UAV, the observation's SINRs from the layout score): the `quick` runs of
seeds 0 and 1, two runs on the two cores (one core each), 18.4 and 18.7 s an epoch over all
100 epochs, less 3 x `EPISODE_SECONDS`; and after all of them, seed 0 alone on the idle
machine: 14.9 s (the table's 14.7 with the further episodes apart). DDPG, PPO and CMA-ES
re-measured 2026-12-22 under these readings: fig5's `quick30` runs of seeds 0-2 (metrics.csv's
`wall_time_s` over 30 epochs), each on one core beside a SAC run on the other: DDPG 12.9-13.5 s
an epoch of four episodes (13.0 with the further episodes apart), PPO 3.0-3.7 s, CMA-ES
3.1-3.3 s an episode (the paper's population of 40: scaled by the old table's 0.64 / 0.69).
Since 2026-12-23 (the default "ascent" flight; the maisac preset's ``epochs_per_wave=50``,
``reward_grad_batch=64`` and ``policy_delay=2`` from the same day's night): SAC measured, the
`quick` run of seed 0 on the idle machine, 1439.2 s of training over 100 epochs (its two waves
and its updates together; 1835.7 s with the policy at every update and 16 rows, 2249.1 s with
waves of 16 epochs and 64 rows), less 3 x `EPISODE_SECONDS`; at `quick30` its one wave of 120
copies costs a little more an epoch than `quick`'s two of 200 (not measured); DDPG derived from
it, not measured: SAC's of the evening (18.1 s, the policy at every update and 16 rows) less
the 1.7 s an epoch its updates cost less in the table before, plus the 1.3 s an epoch that 64
rows add to an update's slot model (6.4 ms an update for SAC; DDPG has no ``policy_delay``); PPO
measured, ``benchmarks/epoch_cost.py --profile quick30 --algos ppo --epochs 2`` beside the test
suite on the other core: 40.4 s an epoch (40.2 of them collecting one episode of one
environment); CMA-ES, whose epoch is one such episode, derived from PPO's collection, not
measured."""

EPISODE_SECONDS: dict[str, float] = {
    "smoke": 0.0002,
    "quick30": 0.07,
    "quick": 0.07,
    "paper": 0.07,
}
"""Seconds each further episode of an epoch adds (``episodes_per_epoch`` > 1, the maisac
preset of SAC and DDPG, whose EPOCH_SECONDS are of one episode), the epoch's episodes played at
once (`maisac.collect.Collector`): `benchmarks/epoch_cost.py --profile quick --algos sac`,
2026-12-18, beside two other runs on the two cores: the four episodes' collection took 3.04 s
at once against 10.71 s one by one (2.68 s an episode), so 0.12 s a further episode there,
scaled to one core by that run's 2.68 s an episode against 1.55 on one idle core."""

RUN_SECONDS: dict[str, float] = {"smoke": 1.0, "quick30": 222.0, "quick": 222.0, "paper": 222.0}
"""Seconds per run besides its epochs: starting the worker and building the environment, the
final evaluation (1 episode at smoke, 100 at quick and paper, played at once: 3.4 s measured by
benchmarks/epoch_cost.py under the SLNR reading and fixed arrays; 47.6 s a 100-episode
evaluation under the WMMSE beams and candidate layouts, the `quick` run of seed 0 of
2026-12-22, one core; 214.7 s under the default "ascent" flight, the `quick` run of seed 0 of
2026-12-23, the idle machine, so 222 s from that day) and the trajectory episode of fig4's
runs."""


@dataclass
class PlannedRun:
    figures: list[str]
    """The figures (of those planned) that need this run."""
    spec: RunSpec
    run_dir: Path
    status: str
    """"done", "started" (epochs in metrics.csv, not finished) or "pending"."""
    epochs: int
    """Epochs the run trains (0: heuristic)."""
    epochs_done: int
    epoch_seconds: float
    cost_source: str
    """Where `epoch_seconds` comes from: "run", "folder" or "table"."""
    run_seconds: float

    @property
    def seconds_left(self) -> float:
        if self.status == "done":
            return 0.0
        return (self.epochs - self.epochs_done) * self.epoch_seconds + self.run_seconds


def _profile(name: str, scenario: dict[str, Any], hyperparameters: dict[str, Any]) -> Profile:
    base = PROFILES[name]
    return Profile(
        base.epochs,
        base.eval_episodes,
        scenario=base.scenario + tuple(scenario.items()),
        hyperparameters=base.hyperparameters + tuple(hyperparameters.items()),
    )


def _metrics(run_dir: Path) -> tuple[int, float | None]:
    """(epochs in metrics.csv, measured seconds per epoch or None)."""
    path = run_dir / "metrics.csv"
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
    except OSError:
        return 0, None
    if not rows:
        return 0, None
    try:
        wall = float(rows[-1]["wall_time_s"])
        wall += sum(float(r.get("eval_s") or 0.0) for r in rows)  # periodic evaluation, if any
    except (KeyError, ValueError):
        return len(rows), None
    return len(rows), wall / len(rows)


def plan(
    figs: Iterable[str],
    profile: str,
    seeds: Iterable[int],
    out: str | Path,
    scenario: dict[str, Any] | None = None,
    hyperparameters: dict[str, Any] | None = None,
) -> list[PlannedRun]:
    """The distinct runs figures ``figs`` need under ``out`` with their state and cost left.
    Reads the run folders only; writes nothing. The arguments are checked as `reproduce` does."""
    scenario, hyperparameters = dict(scenario or {}), dict(hyperparameters or {})
    if profile not in PROFILES:
        raise ValueError(f"profile: must be one of {sorted(PROFILES)}, got {profile!r}")
    seeds = list(seeds)
    if not seeds or any(not isinstance(s, int) or s < 0 for s in seeds):
        raise ValueError(f"seeds: need one or more ints >= 0, got {seeds!r}")
    prof = _profile(profile, scenario, hyperparameters)
    runs_root = run_root(Path(out), profile, variant_name(scenario, hyperparameters))
    planned: dict[str, PlannedRun] = {}
    table: dict[str, float] = {}  # each run's table cost, its episodes per epoch counted
    for fig in figs:
        specs = figure_runs(fig, seeds)
        algos = sorted({s.algo for s in specs} - {"heuristic"})
        check_overrides(fig, scenario, hyperparameters, algos)
        for s in (serving_run(spec, prof) for spec in specs):  # scheme2 = scheme1 with FA
            if s.name in planned:
                planned[s.name].figures.append(fig)
                continue
            run_dir = runs_root / s.name
            hp = None if s.algo == "heuristic" else run_hyperparameters(s.algo, prof)
            epochs = 0 if hp is None else hp.epochs
            extra = (getattr(hp, "episodes_per_epoch", 1) - 1) * EPISODE_SECONDS[profile]
            done_epochs, rate = _metrics(run_dir)
            if is_done(run_dir, prof.eval_episodes):
                status, done_epochs = "done", epochs
            else:
                status = "started" if done_epochs else "pending"
            planned[s.name] = PlannedRun(
                [fig], s, run_dir, status, epochs, min(done_epochs, epochs),
                rate if rate is not None else float("nan"),
                "run" if rate is not None else "",
                RUN_SECONDS[profile],
            )  # fmt: skip
            table[s.name] = EPOCH_SECONDS[profile].get(s.algo, 0.0) + extra
    by_algo: dict[str, list[float]] = {}
    for p in planned.values():
        if p.cost_source == "run":
            by_algo.setdefault(p.spec.algo, []).append(p.epoch_seconds)
    for p in planned.values():
        if p.status == "started" and p.cost_source == "run":
            continue  # its own rate
        if p.spec.algo in by_algo:
            p.epoch_seconds, p.cost_source = statistics.median(by_algo[p.spec.algo]), "folder"
        elif p.spec.algo == "heuristic":
            p.epoch_seconds, p.cost_source = 0.0, "-"
        else:
            p.epoch_seconds, p.cost_source = table[p.spec.name], "table"
    return list(planned.values())


def seconds_left(p: PlannedRun) -> float:
    """`PlannedRun.seconds_left` read again from the run folder (for a progress ETA): epochs
    written since, at the run's own measured rate once it has one."""
    n, rate = _metrics(p.run_dir)
    if n:
        p.epochs_done = min(n, p.epochs)
        if rate is not None:
            p.epoch_seconds, p.cost_source = rate, "run"
    return p.seconds_left


def hms(seconds: float) -> str:
    s = int(round(seconds))
    if s >= 3600:
        return f"{s // 3600}h{s % 3600 // 60:02d}m"
    return f"{s // 60}m{s % 60:02d}s"


def format_plan(runs: list[PlannedRun], profile: str, seeds: Iterable[int]) -> str:
    """The dry-run report: one line per run, a total per figure and for all of them."""
    seeds = " ".join(str(s) for s in seeds)
    lines: list[str] = []
    figs = list(dict.fromkeys(f for p in runs for f in p.figures))
    for fig in figs:
        mine = [p for p in runs if fig in p.figures]
        count = {k: sum(p.status == k for p in mine) for k in ("done", "started", "pending")}
        hours = sum(p.seconds_left for p in mine) / 3600
        lines.append(
            f"{fig} (profile {profile}, seeds {seeds}): {len(mine)} runs, {count['done']} done, "
            f"{count['started']} started, {count['pending']} pending; "
            f"{hours:.2f} CPU hours left"
        )
        for p in mine:
            shared = [f for f in p.figures if f != fig]
            if p.status == "done":
                state = "done"
            elif p.status == "started":
                state = f"started {p.epochs_done}/{p.epochs}"
            else:
                state = "pending"
            cost = (
                f"{p.epochs - p.epochs_done} epochs x {p.epoch_seconds:.3g} s ({p.cost_source})"
                if p.epochs and p.status != "done"
                else ""
            )
            lines.append(
                f"  {p.spec.name:42s} {state:18s} {cost:36s} {p.seconds_left / 3600:7.3f} h"
                + (f"  (shared with {', '.join(shared)})" if shared else "")
            )
    total = sum(p.seconds_left for p in runs)
    longest = max((p.seconds_left for p in runs), default=0.0)
    left = sum(p.status != "done" for p in runs)
    lines.append(
        f"total: {len(runs)} distinct runs (a run shared by figures counted once), {left} to do: "
        f"{total / 3600:.2f} CPU hours (one CPU per run; the longest run {hms(longest)})"
    )
    return "\n".join(lines)
