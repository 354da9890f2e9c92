"""The figures drawn from their files alone (``FIG.csv``, ``FIG_curves.csv``,
``FIG_trajectory.csv``, ``FIG.json``; `maisac.results` writes them): the mean over seeds with a
band or bars of one standard deviation."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from maisac.config import ScenarioConfig
from maisac.figures import FIGURES, MA_TWIN, OPTIMUM_FIGURE, SWEEPS
from maisac.results import ma_gain_rows, read_csv, series

__all__ = ["plot_figure", "draw_figure", "reading_label", "loop_label", "twin_notes"]


def _band(ax, x, ys, label):
    ys = np.asarray(ys, dtype=float)
    m = ys.mean(0)
    ax.plot(x, m, label=label)
    if ys.shape[0] > 1:
        sd = ys.std(0, ddof=1)
        ax.fill_between(x, m - sd, m + sd, alpha=0.2)


def reading_label(scenario: dict[str, Any]) -> str:
    """The action reading of a scenario (model.md §7, §10) in a few words, for figure titles:
    beams, power, flight and antennas, e.g. ``"beams slnr, power entity, flight residual x0.1,
    antennas fixed"``. Fields missing from an older record fall back to today's defaults."""
    cfg = ScenarioConfig().to_dict() | dict(scenario)
    flight = cfg["flight_action"]
    if flight == "residual":
        flight += f" x{cfg['flight_residual_scale']:g}"
    elif flight == "ascent":
        starts = cfg["flight_ascent_starts"]
        flight += f" ({starts} start{'s' * (starts != 1)})"
    return (
        f"beams {cfg['beam_action']}, power {cfg['power_action']}, flight {flight}, "
        f"antennas {cfg['antenna_action']}"
    )


def loop_label(runs: list[dict[str, Any]]) -> str:
    """SAC's and DDPG's epoch in a few words, for figure titles, e.g. ``"SAC, DDPG: 4 episodes an
    epoch"``, with ``", played at once"`` where several are (every run since the one collector;
    an older record says so by its ``collect_batched``), from the first run of each
    in ``runs`` (a figure JSON's records: run name, hyperparameters); "" if there is none (PPO
    and CMA-ES play one episode an epoch). A record from before the field had one episode."""
    labels: dict[str, str] = {}
    for record in runs:
        algo, hp = str(record.get("run", "")).split("-")[0], record.get("hyperparameters")
        if algo in ("sac", "ddpg") and algo not in labels and isinstance(hp, dict):
            n = int(hp.get("episodes_per_epoch", 1))
            label = f"{n} episode{'' if n == 1 else 's'} an epoch"
            at_once = n > 1 and hp.get("collect_batched", True)
            labels[algo] = label + (", played at once" if at_once else "")
    if len(set(labels.values())) == 1:
        return f"{', '.join(a.upper() for a in labels)}: {next(iter(labels.values()))}"
    return "; ".join(f"{a.upper()}: {label}" for a, label in labels.items())


def _fixed_twin(row: dict[str, str]) -> bool:
    """Whether a ``FIG.csv`` row is a run's fixed-array twin (`RunSpec.fixed_arrays`)."""
    return series(row) != row["scheme"]


def twin_notes(rows: list[dict[str, str]]) -> dict[str, str]:
    """For each fixed-array series whose rows of ``FIG.csv`` are all served by its
    movable-antenna twin's runs (`maisac.figures.serving_run`: the arrays are fixed, so the two
    are one system and their lines lie on each other): the note its legend entry carries,
    e.g. ``{"scheme2": "= scheme1 while the arrays are fixed"}``. A run folder's name begins
    ``ALGO-SCHEME-`` (``ALGO-SCHEME-fa-`` for a fixed-array twin), so the files say which run
    served a row."""
    notes = {}
    for fa, ma in MA_TWIN.items():
        served = [Path(r["run_dir"]).name.split("-")[1] for r in rows if r["scheme"] == fa]
        if served and all(s == ma for s in served):
            notes[fa] = f"= {ma} while the arrays are fixed"
    for twin in dict.fromkeys(series(r) for r in rows if _fixed_twin(r)):
        names = [Path(r["run_dir"]).name for r in rows if _fixed_twin(r) and series(r) == twin]
        if all(n.split("-")[2] != "fa" for n in names):
            notes[twin] = f"= {twin.split(',')[0]} while the arrays are fixed"
    return notes


def _integer_ticks(axis) -> None:
    """Ticks at whole numbers only (epochs, antennas, users)."""
    from matplotlib.ticker import MaxNLocator

    axis.set_major_locator(MaxNLocator(integer=True))


def _draw_curves(f, fig: str, root: Path, notes: dict[str, str]):
    """fig2, fig5: the training curves per scheme (fig2) or learner (fig5), mean over seeds."""
    ax = f.add_subplot()
    rows = read_csv(root / f"{fig}_curves.csv")
    key = "scheme" if fig == "fig2" else "algo"
    ycol = "mean_sum_rate_mbps" if fig == "fig2" else "cumulative_reward"
    for name in dict.fromkeys(r[key] for r in rows):
        by_seed: dict[str, dict[int, float]] = {}
        for r in rows:
            if r[key] == name:
                by_seed.setdefault(r["seed"], {})[int(r["epoch"])] = float(r[ycol])
        epochs = sorted(set.intersection(*(set(d) for d in by_seed.values())))
        label = f"{name} ({notes[name]})" if name in notes else name
        _band(ax, epochs, [[d[e] for e in epochs] for d in by_seed.values()], label)
    ax.set_xlabel("epoch")
    _integer_ticks(ax.xaxis)
    ax.set_ylabel(
        "sum rate per slot (Mbit/s)" if fig == "fig2" else "cumulative reward per episode"
    )
    ax.legend()
    return ax


def _draw_trajectory(f, root: Path) -> tuple[Any, str]:
    """fig4: the first seed's evaluated episode, UAVs, users and targets in 3-D; its seed."""
    ax = f.add_subplot(projection="3d")
    rows = read_csv(root / "fig4_trajectory.csv")
    seed = rows[0]["seed"]
    rows = [r for r in rows if r["seed"] == seed]
    for kind, style in (("uav", "-"), ("user", ":"), ("target", "--")):
        for i in sorted({int(r["id"]) for r in rows if r["kind"] == kind}):
            mine = [r for r in rows if r["kind"] == kind and int(r["id"]) == i]
            pts = np.array([[float(r[c]) for c in "xyz"] for r in mine])
            label = f"UAV {i}" if kind == "uav" else (kind + "s" if i == 0 else None)
            color = None if kind == "uav" else ("grey" if kind == "user" else "red")
            ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], style, color=color, label=label)
            marker = {"uav": "o", "user": ".", "target": "^"}[kind]
            ax.scatter(*pts[0], marker=marker, s=14, color=color)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.legend(fontsize=7)
    return ax, seed


def _draw_sweep(f, fig: str, rows: list[dict[str, str]], notes: dict[str, str], cols: int = 1):
    """fig3, fig6, fig7: the mean sum rate against the swept value, bars of one s.d. (the
    first of ``cols`` panels)."""
    ax = f.add_subplot(1, cols, 1)
    for algo, scheme in dict.fromkeys((r["algo"], series(r)) for r in rows):
        sub = [r for r in rows if r["algo"] == algo and series(r) == scheme]
        xs = sorted({float(r["value"]) for r in sub})
        vals = [[float(r["mean_sum_rate_mbps"]) for r in sub if float(r["value"]) == x] for x in xs]
        m = [float(np.mean(v)) for v in vals]
        sd = [float(np.std(v, ddof=1)) if len(v) > 1 else 0.0 for v in vals]
        label = "heuristic" if algo == "heuristic" else f"{scheme} ({algo.upper()})"
        if algo != "heuristic" and scheme in notes:
            label = f"{scheme} ({algo.upper()}; {notes[scheme]})"
        ax.errorbar(xs, m, yerr=sd, marker="o", capsize=3, label=label)
    ax.set_xlabel({"fig3": "antennas M", "fig6": "users K_c", "fig7": "Gamma_thr (dB)"}[fig])
    ax.set_ylabel("mean sum rate per slot (Mbit/s)")
    ax.legend()
    return ax


def _draw_ma_gain(ax, fig: str, root: Path, rows: list[dict[str, str]]) -> None:
    """fig3's second panel: MA's sum rate over its fixed-array twin's (`ma_gain_rows`, paired by
    seed; mean over seeds, bars of one s.d.) against M, and the per-slot optimum's ratio where
    ``root`` holds `maisac.optimum_figure`'s ``fig3-optimum.csv``."""
    gains = ma_gain_rows(rows)
    for algo, ma, fa in dict.fromkeys((g["algo"], g["ma"], g["fa"]) for g in gains):
        sub = [g for g in gains if (g["algo"], g["ma"], g["fa"]) == (algo, ma, fa)]
        xs = sorted({float(g["value"]) for g in sub})
        vals = [[g["sum_rate_ratio"] for g in sub if float(g["value"]) == x] for x in xs]
        sd = [float(np.std(v, ddof=1)) if len(v) > 1 else 0.0 for v in vals]
        label = f"{ma} / {fa} ({algo.upper()})"
        m = [float(np.mean(v)) for v in vals]
        ax.errorbar(xs, m, yerr=sd, marker="o", capsize=3, label=label)
    optimum = root / f"{OPTIMUM_FIGURE}.csv"
    if optimum.is_file():
        ma_rows = [r for r in read_csv(optimum) if r["arrangement"] == "ma"]
        xs = [int(r["n_antennas"]) for r in ma_rows]
        m = [float(r["sum_rate_over_fa_mean"]) for r in ma_rows]
        ax.plot(xs, m, "k--", marker="s", label="per-slot optimum, MA / FA (fig3-optimum)")
    ax.axhline(1.0, color="grey", lw=0.8)
    ax.set_xlabel("antennas M")
    ax.set_ylabel("MA sum rate / FA sum rate")
    ax.legend(fontsize=7)


def _title(fig: str, root: Path, rows: list[dict[str, str]], seeds: list[str]) -> str:
    """The figure's title: what it shows, its profile (and variant), seeds, action reading and,
    for SAC and DDPG, the epoch (from ``FIG.json`` when it is there)."""
    first = rows[0]
    profile = first["profile"] + (f", {first['variant']}" if first.get("variant") else "")
    title = FIGURES[fig].split(":")[0]
    reading = ""
    meta = root / f"{fig}.json"
    if meta.is_file():  # the runs' scenario names the reading
        runs = json.loads(meta.read_text(encoding="utf-8")).get("runs") or [{}]
        reading = "\n" + reading_label(runs[0].get("scenario") or {})
        loop = loop_label(runs)
        reading += f"\n{loop}" if loop else ""
    return f"{fig}: {title}\n(profile {profile}, seeds {', '.join(seeds)}){reading}"


def draw_figure(fig: str, root: str | os.PathLike):
    """The matplotlib figure of ``fig`` from ``root/FIG*.csv`` only (`plot_figure` saves it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    root = Path(root)
    rows = read_csv(root / f"{fig}.csv")
    notes = twin_notes(rows)
    seeds = sorted({r["seed"] for r in rows})
    pairs = fig in SWEEPS and bool(ma_gain_rows(rows))  # fig3: what the antennas earn
    f = plt.figure(figsize=(11.2, 4.6) if pairs else (6.4, 4.4))
    if fig in ("fig2", "fig5"):
        ax = _draw_curves(f, fig, root, notes)
    elif fig == "fig4":
        ax, seed = _draw_trajectory(f, root)
        seeds = [seed]  # one episode is drawn: the first seed's
    else:
        ax = _draw_sweep(f, fig, rows, notes, 2 if pairs else 1)
    if pairs:
        _draw_ma_gain(f.add_subplot(1, 2, 2), fig, root, rows)
        f.suptitle(_title(fig, root, rows, seeds), fontsize=9)
    else:
        ax.set_title(_title(fig, root, rows, seeds), fontsize=9)
    f.tight_layout()
    return f


def plot_figure(fig: str, root: str | os.PathLike) -> Path:
    """Draw ``root/FIG.png`` from ``root/FIG*.csv`` only (mean over seeds, +-1 s.d. band/bars)."""
    f = draw_figure(fig, root)
    import matplotlib.pyplot as plt

    path = Path(root) / f"{fig}.png"
    f.savefig(path, dpi=120)
    plt.close(f)
    return path
