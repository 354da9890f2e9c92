"""A figure's raw numbers as files: its runs' records gathered into ``FIG.csv`` (one row per run),
``FIG_curves.csv`` (training metrics per epoch), ``FIG_trajectory.csv`` (fig4) and ``FIG.json``
(profile, seeds, every run's scenario and hyperparameters, package versions).

`maisac.plots` draws the figures from these files alone.
"""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path
from typing import Any

from maisac.figures import (
    EVAL_SEED,
    FIGURES,
    MA_TWIN,
    OPTIMUM_FIGURE,
    SWEEPS,
    RunSpec,
    default_value,
    run_root,
)
from maisac.metrics import csv_number, return_per_episode
from maisac.runfolder import LOCK_NAME, to_json, write_text_atomic

__all__ = [
    "NOT_MEASURED",
    "versions",
    "write_csv",
    "read_csv",
    "write_json",
    "figure_file_names",
    "check_output_folder",
    "collect",
    "series",
    "MA_PAIRS",
    "ma_gain_rows",
]

NOT_MEASURED = ("mean_sum_rate_mbps", "sensing_ok_frac", "sensing_all_ok_frac")
"""Evaluation metrics that are NaN where the environment does not report them (written as
null in JSON); any other non-finite number is refused (`maisac.runfolder.to_json`)."""


def versions() -> dict[str, str]:
    """The versions of Python, maisac and its dependencies, as a run records them."""
    from maisac.train import _versions

    return _versions()


def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    """``rows`` as a CSV file (the union of their keys, in order of appearance), atomically."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, path)


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def write_json(path: Path, data: Any) -> None:
    """Standard JSON, written atomically; NaN only where a metric is not measured (null)."""
    write_text_atomic(path, to_json(data, missing=NOT_MEASURED, indent=2, default=str) + "\n")


def figure_file_names(fig: str) -> tuple[str, ...]:
    """The names of the files `write_figure_files` and the figure's plot may write for ``fig``
    (and the temporary file of each)."""
    names = [f"{fig}.csv", f"{fig}.json", f"{fig}.png", f"{fig}_curves.csv"]
    names += [f"{fig}_trajectory.csv", f"{fig}_ma_gain.csv"]
    return (*names, *(f"{n}.tmp" for n in names))


def _is_reproduce_entry(name: str) -> bool:
    """Whether a name in a reproduce output folder is one reproduce writes: ``runs/``, a
    figure's files (any figure's: the figures share their runs and their folder), their
    temporary files (``.NAME.PID.tmp``), the folder's lock and a Ray storage probe."""
    ours = {"runs", LOCK_NAME}
    for fig in (*FIGURES, OPTIMUM_FIGURE):
        ours.update(figure_file_names(fig))
    ours.update(f"{OPTIMUM_FIGURE}_slots.csv{tmp}" for tmp in ("", ".tmp"))
    if name in ours or name.startswith(".maisac-storage-check-"):
        return True
    if name.startswith(".") and name.endswith(".tmp"):  # `write_text_atomic`'s
        stem, _, pid = name[1 : -len(".tmp")].rpartition(".")
        return pid.isdigit() and stem in ours
    return False


def check_output_folder(out: str | os.PathLike) -> None:
    """Refuse an output folder that holds files reproduce did not write (a run of ``maisac
    train``, a paper, anything): the figures' files would be mixed in among them. A folder that
    does not exist yet, is empty, or holds only reproduce's own files (a previous reproduce of
    any figure, which this one continues) is accepted. Nothing is deleted either way."""
    root = Path(out)
    if not root.is_dir():
        return
    foreign = sorted(p.name for p in root.iterdir() if not _is_reproduce_entry(p.name))
    if foreign:
        shown = ", ".join(foreign[:5]) + (
            f" and {len(foreign) - 5} more" if len(foreign) > 5 else ""
        )
        raise ValueError(
            f"out: {root} holds files that are not a reproduce's ({shown}); give an empty or new "
            "folder, or one that holds only a previous reproduce"
        )


def _run_row(fig: str, spec: RunSpec, rec: dict[str, Any], profile: str, variant: str, rel: str):
    """The figure's CSV row of one run: what it is, and its evaluation record ``rec``."""
    param, value = spec.param, spec.value
    if fig in SWEEPS and param is None:
        param, value = SWEEPS[fig][0], default_value(SWEEPS[fig][0])
    return {
        "figure": fig,
        "algo": spec.algo,
        "scheme": spec.scheme,
        "fixed_arrays": spec.fixed_arrays,
        "param": param or "",
        "value": value if value is not None else "",
        "seed": spec.seed,
        "profile": profile,
        "variant": variant,
        "epochs": rec["epochs"],
        "mean_sum_rate_mbps": rec["mean_sum_rate_mbps"],
        "sensing_ok_frac": rec["sensing_ok_frac"],
        "sensing_all_ok_frac": rec["sensing_all_ok_frac"],
        "mean_return": rec["mean_return"],
        "eval_episodes": rec["episodes"],
        "run_dir": rel,
    }


def series(row: dict[str, Any]) -> str:
    """The scheme a ``FIG.csv`` row belongs to as a figure names it: ``scheme2``, or ``proposed,
    arrays fixed`` for a run's fixed-array twin (`RunSpec.fixed_arrays`; a CSV of an older
    version has no such column)."""
    fixed = str(row.get("fixed_arrays", False)) == "True"
    return _twin_label(str(row["scheme"])) if fixed else str(row["scheme"])


def _twin_label(scheme: str) -> str:
    return f"{scheme}, arrays fixed"


MA_PAIRS = tuple((ma, _twin_label(ma)) for ma in ("proposed", *MA_TWIN.values())) + tuple(
    (ma, fa) for fa, ma in MA_TWIN.items()
)
"""The (movable-antenna, fixed-array) series that differ only in whether the antennas move:
each MA scheme and its `RunSpec.fixed_arrays` twin, and the paper's `MA_TWIN` pairs."""


def ma_gain_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """What movable antennas earn in a figure's rows (``FIG.csv``), paired: for each learner,
    `MA_PAIRS` pair, swept value and seed where both runs are there, MA's sum rate over FA's,
    and MA's return and sensing minus FA's (a difference: a return can be negative)."""
    key = lambda r: (r["algo"], series(r), str(r["value"]), str(r["seed"]))  # noqa: E731
    by = {key(r): r for r in rows if r["algo"] != "heuristic"}
    out = []
    for algo, ser, value, seed in by:
        for ma, fa in MA_PAIRS:
            if ser != ma or (algo, fa, value, seed) not in by:
                continue
            a, b = by[(algo, ma, value, seed)], by[(algo, fa, value, seed)]
            out.append(
                {
                    "algo": algo,
                    "ma": ma,
                    "fa": fa,
                    "param": a["param"],
                    "value": value,
                    "seed": seed,
                    "sum_rate_ratio": float(a["mean_sum_rate_mbps"])
                    / float(b["mean_sum_rate_mbps"]),
                    "return_gain": float(a["mean_return"]) - float(b["mean_return"]),
                    "sensing_gain": float(a["sensing_ok_frac"]) - float(b["sensing_ok_frac"]),
                }
            )
    return out


def _curve_rows(fig: str, spec: RunSpec, run_dir: Path) -> list[dict[str, Any]]:
    """One row per epoch of a run's metrics.csv that played episodes (`epochs_per_wave` > 1
    leaves some epochs without): its training metrics."""
    with open(run_dir / "metrics.csv", newline="", encoding="utf-8") as fh:
        rows = [
            {
                "figure": fig,
                "algo": spec.algo,
                "scheme": spec.scheme,
                "seed": spec.seed,
                "epoch": int(m["epoch"]),
                # per episode: SAC and DDPG play several an epoch on maisac
                "cumulative_reward": return_per_episode(m),
                "mean_sum_rate_mbps": csv_number(m["mean_sum_rate_mbps"]),
                "sensing_ok_frac": csv_number(m["sensing_ok_frac"]),
            }
            for m in csv.DictReader(fh)
        ]
    return [r for r in rows if not math.isnan(r["cumulative_reward"])]


def collect(
    fig: str,
    specs: list[RunSpec],
    profile: str,
    seeds: list[int],
    root: Path,
    variant: str = "",
    serving: dict[str, RunSpec] | None = None,
) -> dict[str, Path]:
    """Gather the runs' files into the figure's CSV and JSON files under ``root``; returns their
    paths, and that of the PNG, which `maisac.plots.plot_figure` draws from them. ``serving``:
    spec name -> the run that serves it (`maisac.figures.serving_run`; default: each its own)."""
    rows, curves, configs, trajectory = [], [], [], []
    overrides: dict[str, Any] = {}
    serving = serving or {}
    for s in specs:
        run_dir = run_root(root, profile, variant) / serving.get(s.name, s).name
        rec = json.loads((run_dir / "eval.json").read_text(encoding="utf-8"))
        rows.append(_run_row(fig, s, rec, profile, variant, str(run_dir.relative_to(root))))
        configs.append({k: rec[k] for k in ("run", "scenario", "hyperparameters", "versions")})
        overrides = rec.get("overrides", overrides)
        if fig in ("fig2", "fig5"):
            curves += _curve_rows(fig, s, run_dir)
        if fig == "fig4":
            trajectory += [{"seed": s.seed, **r} for r in read_csv(run_dir / "trajectory.csv")]
    paths = {"csv": root / f"{fig}.csv", "json": root / f"{fig}.json", "png": root / f"{fig}.png"}
    write_csv(paths["csv"], rows)
    gains = ma_gain_rows(rows)  # fig2's and fig3's pairs
    if gains:
        paths["ma_gain"] = root / f"{fig}_ma_gain.csv"
        write_csv(paths["ma_gain"], gains)
    if curves:
        paths["curves"] = root / f"{fig}_curves.csv"
        write_csv(paths["curves"], curves)
    if fig == "fig4":
        paths["trajectory"] = root / f"{fig}_trajectory.csv"
        write_csv(paths["trajectory"], trajectory)
    meta = {"figure": fig, "title": FIGURES[fig], "profile": profile, "overrides": overrides}
    meta.update(seeds=seeds, eval_seed=EVAL_SEED, runs=configs, versions=versions())
    write_json(paths["json"], meta)
    return paths
