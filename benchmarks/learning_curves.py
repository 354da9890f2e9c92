"""Learning curves of several run folders, side by side: the training-episode return (mean over
blocks of epochs) and the periodic evaluation return (the eval_* columns of metrics.csv) against
the epoch.

Used for the long runs of docs/results.md (three times the quick length, the paper's 1200 epochs):

    python benchmarks/learning_curves.py "seed 0=runs/q0-300" "seed 1=runs/q1-300" \\
        --block 10 --hline "heuristic=1429.0" --out docs/figures/long.png

Each run is LABEL=FOLDER. ``--hline LABEL=VALUE`` draws a horizontal reference line on the
evaluation panel (for example the heuristic's return on the same evaluation episodes; give it in
the label which episodes). Writes the PNG and a JSON beside it with the block means and the
evaluations, so every number in the figure can be read back.

``--from-json LABEL=FILE`` draws the run LABEL as an earlier call of this script saved it in
FILE (its JSON), for a run whose folder is gone; ``LABEL=FILE#SAVED`` takes the run saved as
SAVED and draws it as LABEL. Its block must be ``--block``. A figure can so be redrawn with a new
run beside the old ones:

    python benchmarks/learning_curves.py "new=runs/new" --block 20 --train-only \\
        --from-json "literal action=docs/figures/paper_runs.json#literal action" \\
        --out docs/figures/paper_runs.png
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from maisac.metrics import return_per_episode  # noqa: E402


def read_run(folder: Path) -> dict[str, list[float]]:
    """Epochs, training returns per episode (an epoch's cumulative reward over its ``episodes``:
    SAC and DDPG play four an epoch on maisac; the epochs that played none left out) and
    (epoch, eval return) pairs of one run folder."""
    path = folder / "metrics.csv"
    if not path.is_file():
        raise SystemExit(f"{folder}: no metrics.csv (is it a run folder?)")
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise SystemExit(f"{folder}: metrics.csv has no rows yet")
    played = [r for r in rows if not math.isnan(return_per_episode(r))]  # epochs_per_wave > 1
    return {
        "epoch": [int(r["epoch"]) for r in played],
        "return": [return_per_episode(r) for r in played],
        "eval_epoch": [int(r["epoch"]) for r in rows if r.get("eval_return")],
        "eval_return": [float(r["eval_return"]) for r in rows if r.get("eval_return")],
    }


def block_means(epochs: list[int], values: list[float], block: int) -> tuple[list[float], list]:
    """Mean of ``values`` over consecutive blocks of ``block`` epochs (the last may be shorter)."""
    e, v = np.asarray(epochs), np.asarray(values)
    centres, means = [], []
    for start in range(0, len(e), block):
        centres.append(float(e[start : start + block].mean()))
        means.append(float(v[start : start + block].mean()))
    return centres, means


def saved_run(label: str, file: Path, block: int) -> dict:
    """The run ``label`` from the JSON an earlier call wrote (its block means and evaluations)."""
    if not file.is_file():
        raise SystemExit(f"--from-json: no file {file}")
    saved = json.loads(file.read_text())
    runs = saved.get("runs", {})
    if label not in runs:
        raise SystemExit(f"--from-json: {file} has no run {label!r} (it has {sorted(runs)})")
    if saved.get("block") != block:
        raise SystemExit(
            f"--from-json: {file} holds blocks of {saved.get('block')} epochs, --block is {block}"
        )
    return runs[label]


def _pair(text: str, what: str) -> tuple[str, str]:
    if "=" not in text:
        raise SystemExit(f"{what}: expected LABEL=VALUE, got {text!r}")
    label, value = text.rsplit("=", 1)
    return label, value


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("runs", nargs="*", help="LABEL=FOLDER, one per run")
    p.add_argument(
        "--from-json",
        action="append",
        default=[],
        metavar="LABEL=FILE",
        help="a run as an earlier call saved it in its JSON (FILE#SAVED: the run saved as SAVED)",
    )
    p.add_argument("--out", type=Path, required=True, help="PNG to write (JSON beside it)")
    p.add_argument("--block", type=int, default=10, help="epochs per block of training returns")
    p.add_argument("--hline", action="append", default=[], help="LABEL=VALUE reference line")
    p.add_argument("--title", default=None)
    p.add_argument(
        "--train-only",
        action="store_true",
        help="draw the training returns only (for runs whose periodic evaluations changed size)",
    )
    args = p.parse_args()
    if args.block < 1:
        raise SystemExit(f"--block: must be >= 1, got {args.block}")
    if not args.runs and not args.from_json:
        raise SystemExit("give at least one LABEL=FOLDER or --from-json LABEL=FILE")

    if args.train_only:
        fig, ax_t = plt.subplots(1, 1, figsize=(7, 4.5))
        ax_e = None
    else:
        fig, (ax_t, ax_e) = plt.subplots(1, 2, figsize=(12, 4.5), sharex=True)
    summary: dict[str, dict] = {"block": args.block, "runs": {}, "lines": {}}
    entries = []
    for spec in args.from_json:
        label, file = _pair(spec, "--from-json")
        file, _, saved = file.partition("#")
        entries.append((label, saved_run(saved or label, Path(file), args.block)))
    for spec in args.runs:
        label, folder = _pair(spec, "run")
        run = read_run(Path(folder))
        centres, means = block_means(run["epoch"], run["return"], args.block)
        entries.append(
            (
                label,
                {
                    "folder": folder,
                    "epochs": run["epoch"][-1],
                    "block_centres": centres,
                    "block_mean_return": means,
                    "eval_epoch": run["eval_epoch"],
                    "eval_return": run["eval_return"],
                },
            )
        )
    for label, entry in entries:
        if label in summary["runs"]:
            raise SystemExit(f"run label {label!r} given twice")
        ax_t.plot(entry["block_centres"], entry["block_mean_return"], marker=".", label=label)
        if ax_e is not None and entry["eval_epoch"]:
            ax_e.plot(entry["eval_epoch"], entry["eval_return"], marker=".", label=label)
        summary["runs"][label] = entry
    for spec in args.hline:
        label, value = _pair(spec, "--hline")
        ax = ax_t if ax_e is None else ax_e
        ax.axhline(float(value), ls="--", color="grey", lw=1)
        ax.annotate(label, (ax.get_xlim()[0], float(value)), fontsize=8, va="bottom")
        summary["lines"][label] = float(value)
    ax_t.set(xlabel="epoch", ylabel=f"training-episode return (mean of {args.block} epochs)")
    if ax_e is not None:
        ax_e.set(xlabel="epoch", ylabel="evaluation return per episode")
    for ax in (ax_t,) if ax_e is None else (ax_t, ax_e):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    if args.title:
        fig.suptitle(args.title)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    args.out.with_suffix(".json").write_text(json.dumps(summary, indent=2))
    print(f"wrote {args.out} and {args.out.with_suffix('.json')}")


if __name__ == "__main__":
    main()
