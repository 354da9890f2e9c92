"""fig3 at the per-slot optimum (``maisac reproduce fig3-optimum``): the MA gain against M as the
paper's fig. 3 asks it, measured without a learner by the per-slot optimiser
(`maisac.optimise.ma_gain_episode`, model.md §9), with its raw numbers, summary and plot."""

from __future__ import annotations

import csv
import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from maisac.config import ScenarioConfig
from maisac.figures import EVAL_SEED, OPTIMUM_FIGURE, OPTIMUM_TITLE
from maisac.pool import log, task_results
from maisac.profiles import PROFILES
from maisac.results import check_output_folder, read_csv, versions, write_csv, write_json
from maisac.runfolder import make_folder, run_folder_lock

__all__ = [
    "OPTIMUM_FIGURE",
    "OPTIMUM_TITLE",
    "OPTIMUM_M",
    "OptimumProfile",
    "OPTIMUM_PROFILES",
    "reproduce_optimum",
    "summarise_optimum",
    "plot_optimum",
]

OPTIMUM_M = (2, 4, 6, 8)


@dataclass(frozen=True)
class OptimumProfile:
    """How many slots `reproduce_optimum` measures and with which optimiser settings."""

    episodes: int
    """Episodes per M (reset seeds 10 000 + i)."""
    slots: tuple[int, ...]
    """Slots measured in each episode (the heuristic flies the others)."""
    settings: tuple[tuple[str, Any], ...] = ()
    """`OptimiserSettings` overrides."""
    scenario: tuple[tuple[str, Any], ...] = ()
    antennas: tuple[int, ...] = OPTIMUM_M


OPTIMUM_PROFILES: dict[str, OptimumProfile] = {
    # Seconds: a tiny search on one slot; checks the plumbing, not the optimum.
    "smoke": OptimumProfile(
        episodes=1,
        slots=(0,),
        settings=(("iters", 10), ("grid", 8), ("sweeps", 1), ("layout_starts", 1)),
        scenario=(("episode_slots", 6),),
        antennas=(2, 4),
    ),
    # Minutes: 12 slots per M, spread over 3 episodes, at the optimiser's defaults. The figure
    # trains nothing, so the two minutes-long profiles (`maisac.profiles`) measure the same.
    "quick30": OptimumProfile(episodes=3, slots=(0, 50, 100, 150)),
    "quick": OptimumProfile(episodes=3, slots=(0, 50, 100, 150)),
    # 100 slots per M (10 episodes, every 20th slot).
    "paper": OptimumProfile(episodes=10, slots=tuple(range(0, 200, 20))),
}
"""What each profile of `maisac.profiles.PROFILES` (the one table of names; tested to have the
same names) measures here, where no learner trains: the profile's epochs mean nothing to this
figure, its slots and optimiser settings do."""

_SLOT_FIELDS = (
    "n_antennas", "episode", "slot", "arrangement", "objective", "reward", "sum_rate_mbps",
    "sensing_ok", "seconds",
)  # fmt: skip


def _optimum_task(config: dict[str, Any], seed: int, slots: list[int], settings: dict[str, Any]):
    """One (M, episode) of `reproduce_optimum` (a picklable worker entry point)."""
    import torch

    from maisac.optimise import OptimiserSettings, ma_gain_episode

    torch.set_num_threads(1)
    return ma_gain_episode(
        ScenarioConfig.from_dict(config), seed, slots, OptimiserSettings(**settings)
    )


def reproduce_optimum(
    profile: str = "smoke",
    out: str | os.PathLike = "results",
    jobs: int | None = None,
    scenario: dict[str, Any] | None = None,
) -> dict[str, Path]:
    """Measure the MA gain at the per-slot optimum against M, as the paper's fig. 3 asks it,
    without a learner (`maisac.optimise.ma_gain_episode`): for each M in the profile's list, on
    the same slots, the optimiser with movable antennas (scheme1) and with the fixed array
    (scheme2), the fixed array with as many Adam starts as MA's search, and the FA heuristic.

    Writes under ``out``: ``fig3-optimum_slots.csv`` (one row per slot and arrangement, the raw
    numbers; appended one (M, episode) at a time, so an interrupted measurement resumes where it
    stopped), ``fig3-optimum.csv`` (mean and s.d. over the slots per M and arrangement, and the
    fraction of slots where MA's reward is not below FA's), ``fig3-optimum.json`` (profile,
    scenario, optimiser settings, versions) and ``fig3-optimum.png``. ``scenario`` overrides
    ScenarioConfig fields other than the scheme, M and the action readings.
    """
    from maisac.optimise import OptimiserSettings

    if profile not in OPTIMUM_PROFILES or profile not in PROFILES:
        raise ValueError(f"profile: must be one of {sorted(OPTIMUM_PROFILES)}, got {profile!r}")
    prof = OPTIMUM_PROFILES[profile]
    if jobs is not None and (not isinstance(jobs, int) or jobs < 1):
        raise ValueError(f"jobs: must be an int >= 1, got {jobs!r}")
    scenario = dict(scenario or {})
    fixed = {"scheme", "n_antennas", "beam_action", "antenna_action", "flight_action"}
    if set(scenario) & fixed:
        raise ValueError(f"--set: {sorted(set(scenario) & fixed)} is set by {OPTIMUM_FIGURE}")
    base = ScenarioConfig().replace(**dict(prof.scenario)).replace(**scenario)
    settings = asdict(OptimiserSettings(**dict(prof.settings)))
    check_output_folder(out)
    root = make_folder(out, "out")
    with run_folder_lock(root):  # one measurement per folder (a second is refused)
        return _measure_optimum(root, profile, prof, base, settings, jobs)


def _tasks_done(meta_path: Path, raw_path: Path, meta: dict[str, Any], prof: OptimumProfile):
    """The (M, episode) tasks already measured in ``raw_path``, whose rows are kept; a torn last
    write is dropped. A measurement of other slots, scenario or settings is refused."""
    done: set[tuple[int, int]] = set()
    if not raw_path.exists():
        return done
    old = json.loads(meta_path.read_text(encoding="utf-8")) if meta_path.exists() else {}
    keys = ("scenario", "settings", "antennas", "episodes", "slots")
    if not all(old.get(k) == meta[k] for k in keys):
        raise ValueError(
            f"{raw_path}: holds a measurement of other slots, scenario or optimiser settings "
            f"(see {meta_path}); give this one its own --out"
        )
    rows = read_csv(raw_path)
    for n_ant, ep in {(int(r["n_antennas"]), int(r["episode"])) for r in rows}:
        got = [r for r in rows if int(r["n_antennas"]) == n_ant and int(r["episode"]) == ep]
        if len(got) == len(prof.slots) * 4:
            done.add((n_ant, ep))
    kept = [r for r in rows if (int(r["n_antennas"]), int(r["episode"])) in done]
    if len(kept) < len(rows):  # a task is appended whole: only a torn last write is dropped
        if kept:
            write_csv(raw_path, kept)
        else:
            raw_path.unlink()
    return done


def _append_rows(raw_path: Path, rows: list[dict[str, Any]]) -> None:
    """Append one task's rows to the raw CSV (its header first if the file is new or empty)."""
    new = not raw_path.exists() or raw_path.stat().st_size == 0
    with open(raw_path, "a", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=_SLOT_FIELDS)
        if new:
            w.writeheader()
        w.writerows(rows)


def _measure_optimum(
    root: Path, profile: str, prof: OptimumProfile, base, settings: dict, jobs: int | None
):
    meta_path = root / f"{OPTIMUM_FIGURE}.json"
    raw_path = root / f"{OPTIMUM_FIGURE}_slots.csv"
    meta = {
        "figure": OPTIMUM_FIGURE,
        "title": OPTIMUM_TITLE,
        "profile": profile,
        "scenario": base.to_dict(),
        "settings": settings,
        "antennas": list(prof.antennas),
        "episodes": [EVAL_SEED + i for i in range(prof.episodes)],
        "slots": list(prof.slots),
        "versions": versions(),
    }
    done = _tasks_done(meta_path, raw_path, meta, prof)
    write_json(meta_path, meta)
    tasks = [(m, ep) for m in prof.antennas for ep in meta["episodes"] if (m, ep) not in done]
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(tasks) or 1))
    total = len(prof.antennas) * prof.episodes
    log(
        f"{OPTIMUM_FIGURE}: {total} (M, episode) tasks of {len(prof.slots)} slots, "
        f"{total - len(tasks)} already done, {jobs} process(es)"
    )
    t0 = time.perf_counter()
    args = [(base.replace(n_antennas=m).to_dict(), ep, list(prof.slots), settings)
            for m, ep in tasks]  # fmt: skip
    with task_results(_optimum_task, args, jobs) as results:
        for i, (k, rows) in enumerate(results, 1):
            _append_rows(raw_path, rows)
            m, ep = tasks[k]
            log(f"  [{i}/{len(tasks)}] M={m} episode {ep} ({time.perf_counter() - t0:.0f} s)")
    return summarise_optimum(root)


def _summary_rows(at_m: list[dict[str, str]], m: int) -> list[dict[str, Any]]:
    """The rows of ``fig3-optimum.csv`` at one M: per arrangement, the mean and s.d. over the
    slots, the paired ratio of its sum rate to FA's, and the fraction where MA >= FA."""
    from maisac.optimise import ARRANGEMENTS

    key = lambda r: (r["episode"], r["slot"])  # noqa: E731
    by = {a: {key(r): r for r in at_m if r["arrangement"] == a} for a in ARRANGEMENTS}
    slots = sorted(by["ma"])
    ma_ge_fa = np.mean(
        [float(by["ma"][k]["reward"]) >= float(by["fa"][k]["reward"]) - 1e-9 for k in slots]
    )
    table = []
    for a in ARRANGEMENTS:
        rec: dict[str, Any] = {"n_antennas": m, "arrangement": a, "slots": len(slots)}
        for col in ("sum_rate_mbps", "sensing_ok", "reward", "objective", "seconds"):
            v = np.array([float(by[a][k][col]) for k in slots])
            rec[f"{col}_mean"] = float(v.mean())
            rec[f"{col}_sd"] = float(v.std(ddof=1)) if len(v) > 1 else 0.0
        # paired, slot by slot: this arrangement's sum rate over FA's on the same slot
        ratio = np.array(
            [float(by[a][k]["sum_rate_mbps"]) / float(by["fa"][k]["sum_rate_mbps"]) for k in slots]
        )
        rec["sum_rate_over_fa_mean"] = float(ratio.mean())
        rec["sum_rate_over_fa_sd"] = float(ratio.std(ddof=1)) if len(ratio) > 1 else 0.0
        rec["ma_reward_ge_fa_frac"] = float(ma_ge_fa)
        table.append(rec)
    return table


def summarise_optimum(root: str | os.PathLike) -> dict[str, Path]:
    """``fig3-optimum.csv`` and ``.png`` from ``fig3-optimum_slots.csv`` alone."""
    root = Path(root)
    rows = read_csv(root / f"{OPTIMUM_FIGURE}_slots.csv")
    table = []
    for m in sorted({int(r["n_antennas"]) for r in rows}):
        table += _summary_rows([r for r in rows if int(r["n_antennas"]) == m], m)
    paths = {
        "csv": root / f"{OPTIMUM_FIGURE}.csv",
        "slots": root / f"{OPTIMUM_FIGURE}_slots.csv",
        "json": root / f"{OPTIMUM_FIGURE}.json",
        "png": root / f"{OPTIMUM_FIGURE}.png",
    }
    write_csv(paths["csv"], table)
    plot_optimum(root)
    return paths


def plot_optimum(root: str | os.PathLike) -> Path:
    """Draw ``fig3-optimum.png`` from ``fig3-optimum.csv``: sum rate and sensing against M."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    root = Path(root)
    rows = read_csv(root / f"{OPTIMUM_FIGURE}.csv")
    labels = {
        "ma": "MA, optimised (scheme1)",
        "fa": "FA, optimised (scheme2)",
        "fa_matched": "FA, optimised, as many starts as MA",
        "heuristic": "FA heuristic (MR beams, equal power)",
    }
    f, axes = plt.subplots(1, 2, figsize=(9.6, 4.2))
    for a, label in labels.items():
        sub = [r for r in rows if r["arrangement"] == a]
        xs = [int(r["n_antennas"]) for r in sub]
        for ax, col in zip(axes, ("sum_rate_mbps", "sensing_ok"), strict=True):
            m = [float(r[f"{col}_mean"]) for r in sub]
            sd = [float(r[f"{col}_sd"]) for r in sub]
            ax.errorbar(xs, m, yerr=sd, marker="o", capsize=3, label=label)
    axes[0].set_ylabel("sum rate per slot (Mbit/s), mean +- s.d. over slots")
    axes[1].set_ylabel("fraction of targets meeting Gamma_thr")
    for ax in axes:
        ax.set_xlabel("antennas M")
    axes[0].legend(fontsize=7)
    meta = json.loads((root / f"{OPTIMUM_FIGURE}.json").read_text(encoding="utf-8"))
    n = int(rows[0]["slots"]) if rows else 0
    f.suptitle(
        f"{OPTIMUM_FIGURE}: {OPTIMUM_TITLE}\n(profile {meta['profile']}, {n} slots per M, "
        "heuristic flight, free beams)",
        fontsize=9,
    )
    f.tight_layout()
    path = root / f"{OPTIMUM_FIGURE}.png"
    f.savefig(path, dpi=120)
    plt.close(f)
    return path
