"""Time to quality: the evaluation return, sum rate and sensing of training runs against wall
time, with the heuristic and the random policy as horizontal lines, and the time at which the
seeds' mean first passes the heuristic on each.

Reads the periodic evaluations (the eval_* columns that ``maisac train --eval-every N`` writes)
of several run folders of one configuration (typically seeds 0, 1, 2), evaluates the heuristic
and the random policy of the runs' own scenario (the same reading) on the same episodes (seeds
eval_seed + i), and draws the mean and the spread (min to max) over the runs. The x axis is
training wall time (wall_time_s: collection, updates and checkpoints, not the evaluations).

    maisac train --profile quick --seed 0 --out runs/q0    # and 1, 2
    python benchmarks/time_to_quality.py runs/q0 runs/q1 runs/q2 --out docs/figures/ttq.png

Writes the PNG and a JSON beside it (the curves, the reference returns, the crossing time), and
prints each metric's mean over the first and the last tenth of the epochs with its spread over
the runs (the issue's test of a rising curve; evaluate every epoch, ``--eval-every 1``, for a
first tenth of more than one point).
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from maisac.evaluation import evaluate  # noqa: E402
from maisac.tasks import make_env  # noqa: E402

METRICS = (
    # (metrics.csv column, evaluate() key, axis label, scale)
    ("eval_return", "mean_return", "return", 1.0),
    ("eval_sum_rate_mbps", "mean_sum_rate_mbps", "sum rate (Mbit/s)", 1.0),
    ("eval_sensing_ok_frac", "sensing_ok_frac", "target-slots meeting Gamma_thr (%)", 100.0),
)


def read_curve(run: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(epochs, wall time s, [3, n] eval return, sum rate, sensing) of one run's evaluations."""
    path = run / "metrics.csv"
    if not path.is_file():
        raise SystemExit(f"{run}: no metrics.csv (is it a run folder?)")
    with open(path, newline="", encoding="utf-8") as fh:
        rows = [r for r in csv.DictReader(fh) if r.get("eval_return")]
    if not rows:
        raise SystemExit(f"{path}: no eval_return values (train with --eval-every N)")
    epochs = np.array([int(r["epoch"]) for r in rows])
    wall = np.array([float(r["wall_time_s"]) for r in rows])
    values = np.array([[float(r[col]) * sc for r in rows] for col, _, _, sc in METRICS])
    return epochs, wall, values


def tenths(epochs: np.ndarray, values: np.ndarray) -> dict[str, dict[str, float]]:
    """The issue's test of a rising curve, per metric: each run's mean over its evaluations in
    the first tenth of the epochs (epoch <= last / 10) and in the last tenth (epoch > 0.9 last),
    then the mean and the standard deviation of those over the runs. values [runs, 3, n]."""
    last = epochs[-1]
    first_m, last_m = epochs <= last / 10, epochs > 0.9 * last
    out = {}
    for m, (col, _, _, _) in enumerate(METRICS):
        a, b = values[:, m, first_m].mean(-1), values[:, m, last_m].mean(-1)
        out[col] = {
            "first_tenth_mean": float(a.mean()),
            "first_tenth_sd": float(a.std(ddof=1)) if len(a) > 1 else 0.0,
            "last_tenth_mean": float(b.mean()),
            "last_tenth_sd": float(b.std(ddof=1)) if len(b) > 1 else 0.0,
            "evaluations_first": int(first_m.sum()),
            "evaluations_last": int(last_m.sum()),
        }
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("runs", nargs="+", type=Path, help="run folders of one configuration")
    p.add_argument("--out", type=Path, required=True, help="PNG to write (JSON beside it)")
    p.add_argument("--title", default=None, help="figure title")
    args = p.parse_args(argv)

    runs = [json.loads((r / "run.json").read_text(encoding="utf-8")) for r in args.runs]
    specs = {json.dumps(r["env"], sort_keys=True) for r in runs}
    if len(specs) != 1:
        raise SystemExit("the runs have different environments; give runs of one configuration")
    episodes = {r["run"].get("eval_episodes", 5) for r in runs}
    eval_seed = {r["run"].get("eval_seed", 10_000) for r in runs}
    if len(episodes) != 1 or len(eval_seed) != 1:
        raise SystemExit("the runs were evaluated on different episodes")
    n_ep, seed = episodes.pop(), eval_seed.pop()
    curves = [read_curve(r) for r in args.runs]
    common = min(len(c[0]) for c in curves)
    epochs = curves[0][0][:common]
    if any(not np.array_equal(c[0][:common], epochs) for c in curves):
        raise SystemExit("the runs were evaluated at different epochs")
    wall = np.mean([c[1][:common] for c in curves], axis=0)
    values = np.stack([c[2][:, :common] for c in curves])  # [runs, 3, n]

    env = make_env(runs[0]["env"])
    heur = evaluate(env, lambda obs, e: e.unwrapped.heuristic_action(), n_ep, seed)
    env.action_space.seed(seed)
    rand = evaluate(env, lambda obs, e: e.action_space.sample(), n_ep, seed)

    fig, axes = plt.subplots(1, 3, figsize=(13.0, 3.8))
    crossings = {}
    for m, (ax, (col, key, label, sc)) in enumerate(zip(axes, METRICS, strict=True)):
        vals = values[:, m]
        mean = vals.mean(0)
        h, r = heur[key] * sc, rand[key] * sc
        above = np.flatnonzero(mean > h)
        cross = (
            None
            if above.size == 0
            else {"epoch": int(epochs[above[0]]), "wall_s": float(wall[above[0]])}
        )
        crossings[col] = cross
        ax.fill_between(wall / 60, vals.min(0), vals.max(0), alpha=0.25, label="min-max over runs")
        ax.plot(wall / 60, mean, marker="o", ms=3, label=f"mean of {len(curves)} runs")
        ax.axhline(h, color="k", ls="--", lw=1, label="heuristic (same reading)")
        ax.axhline(r, color="gray", ls=":", lw=1, label="random")
        if cross is not None:
            ax.axvline(cross["wall_s"] / 60, color="C3", lw=0.8)
            ax.annotate(
                f"passes the heuristic\nat {cross['wall_s'] / 60:.1f} min (epoch {cross['epoch']})",
                (cross["wall_s"] / 60, h),
                xytext=(8, -34),
                textcoords="offset points",
                fontsize=8,
            )
        ax.set_xlabel("training wall time (min, mean over runs)")
        ax.set_ylabel(f"evaluation {label} ({n_ep} episodes)", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="lower right")
    fig.suptitle(args.title or "time to quality", fontsize=9)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    summary = {
        "runs": [str(r) for r in args.runs],
        "epochs": epochs.tolist(),
        "wall_time_s_mean": wall.tolist(),
        "eval_return": values[:, 0].tolist(),
        "eval_sum_rate_mbps": values[:, 1].tolist(),
        "eval_sensing_ok_pct": values[:, 2].tolist(),
        "heuristic_return": heur["mean_return"],
        "random_return": rand["mean_return"],
        "heuristic_sum_rate_mbps": heur["mean_sum_rate_mbps"],
        "heuristic_sensing_ok_frac": heur["sensing_ok_frac"],
        "first_above_heuristic": crossings["eval_return"],
        "first_above_heuristic_by_metric": crossings,
        "tenths": tenths(epochs, values),
    }
    args.out.with_suffix(".json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    print(
        json.dumps(
            {k: summary[k] for k in ("heuristic_return", "random_return")}
            | {"first_above_heuristic": crossings}
        )
    )
    for col, t in summary["tenths"].items():
        print(
            f"{col}: first tenth {t['first_tenth_mean']:.1f} (s.d. {t['first_tenth_sd']:.1f} over "
            f"runs, {t['evaluations_first']} evaluations), last tenth {t['last_tenth_mean']:.1f} "
            f"(s.d. {t['last_tenth_sd']:.1f}, {t['evaluations_last']})"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
