"""`maisac demo`: the main job on small defaults, end to end, in a few minutes on a CPU.

Trains SAC (Algorithm 2) on the default scenario for a few epochs, evaluates the trained policy
and the heuristic on the same episodes, draws the learning curve (``curve.png``, from the run's
``metrics.csv``) and records one evaluated episode of the trained policy for the Rerun viewer
(``episode.rrd``). Everything lands in one output folder; running it again on that folder
continues a stopped demo, or says that a finished one is done and shows its summary again
(``--force`` starts afresh). The summary says whether the trained policy beat the heuristic on
the same episodes (`verdict`).
"""

from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path
from typing import Any

from maisac.metrics import csv_number
from maisac.results import NOT_MEASURED
from maisac.runfolder import make_folder, run_folder_lock, to_json, write_text_atomic

__all__ = ["run_demo", "plot_curve", "draw_curve", "verdict", "COMPARED", "EVAL_EVERY"]

EVAL_EVERY = 5
"""The demo evaluates its policy every this many epochs (and after the last), on the summary's
episodes: the points of its curve (two at the default 10 epochs; a 100-episode evaluation costs
minutes under the default "ascent" flight). The last one is the summary's SAC row."""

COMPARED = (
    ("mean_return", "return", "{:.1f}"),
    ("mean_sum_rate_mbps", "sum rate", "{:.1f} Mbit/s"),
    ("sensing_ok_frac", "sensing", "{:.1%} of target-slots"),
)
"""The evaluation metrics the summary compares, SAC against the heuristic: key, name, format."""


def draw_curve(metrics_csv: str | Path, heuristic: dict | None = None):
    """The matplotlib figure of the learning curve from a run's metrics.csv: mean sum rate and
    sensing satisfaction per epoch (whole-number epoch ticks). Where the run evaluated its
    deterministic policy (the eval_* columns, on the same episodes as the heuristic's line),
    those points are the curve; the training episodes' values (random layouts, exploration
    noise, random warm-up actions) are drawn faint behind them."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    with open(metrics_csv, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    epochs = [int(r["epoch"]) for r in rows]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.6))
    panels = ((a1, "mean_sum_rate_mbps", "eval_sum_rate_mbps"),
              (a2, "sensing_ok_frac", "eval_sensing_ok_frac"))  # fmt: skip
    for ax, key, evaluated in panels:
        # an epoch of a wave that played no episode (epochs_per_wave > 1) has an empty cell
        played = [(e, csv_number(r[key])) for e, r in zip(epochs, rows, strict=True)]
        played = [(e, v) for e, v in played if not math.isnan(v)]
        few = "." if len(played) < 3 else None
        ax.plot(*zip(*played, strict=True), color="C0", alpha=0.3, lw=1, marker=few,
                label="SAC, training episodes")  # fmt: skip
        done = [(int(r["epoch"]), float(r[evaluated])) for r in rows if r.get(evaluated)]
        if done:
            ax.plot(*zip(*done, strict=True), marker="o", color="C0",
                    label="SAC, evaluated (deterministic)")  # fmt: skip
    if heuristic is not None:
        a1.axhline(heuristic["mean_sum_rate_mbps"], color="grey", ls="--", label="heuristic")
        a2.axhline(heuristic["sensing_ok_frac"], color="grey", ls="--", label="heuristic")
    a1.set(xlabel="epoch", ylabel="mean sum rate (Mbit/s)")
    a2.set(xlabel="epoch", ylabel="target-slots meeting Gamma_thr", ylim=(-0.02, 1.02))
    for ax in (a1, a2):
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    a1.legend(fontsize=8)
    fig.suptitle(
        "maisac demo: SAC on the default scenario; evaluated on the heuristic's episodes",
        fontsize=10,
    )
    fig.tight_layout()
    return fig


def plot_curve(metrics_csv: str | Path, out_png: str | Path, heuristic: dict | None = None) -> Path:
    """Training curve from a run's metrics.csv (`draw_curve`), saved to ``out_png``."""
    fig = draw_curve(metrics_csv, heuristic)
    import matplotlib.pyplot as plt

    fig.savefig(out_png, dpi=120)
    plt.close(fig)
    return Path(out_png)


def verdict(summary: dict[str, Any]) -> str:
    """In words, whether the trained policy beat the heuristic on the summary's episodes: return
    and sum rate (and sensing), the two numbers side by side, e.g. ``"... return 1156.0, below
    the heuristic's 1243.0; sum rate 261.0 Mbit/s, below the heuristic's 281.0 Mbit/s; ..."``."""
    sac, heur = summary["sac"], summary["heuristic"]
    parts, beat = [], {}
    for key, name, fmt in COMPARED:
        a, b = sac[key], heur[key]
        beat[key] = a > b
        word = "above" if a > b else "equal to" if a == b else "below"
        parts.append(f"{name} {fmt.format(a)}, {word} the heuristic's {fmt.format(b)}")
    n = summary["eval_episodes"]
    won = [name for key, name, _ in COMPARED[:2] if beat[key]]
    lost = [name for key, name, _ in COMPARED[:2] if not beat[key]]
    if not lost:
        head = "the trained SAC policy beat the heuristic on return and sum rate"
    elif not won:
        head = "the trained SAC policy did not beat the heuristic on return or sum rate"
    else:
        head = f"the trained SAC policy beat the heuristic on {won[0]} but not on {lost[0]}"
    episodes = f"{n} evaluation episode{'s' * (n != 1)}"
    return f"maisac demo: {head} ({episodes}, after {summary['epochs']} epochs): " + "; ".join(
        parts
    )


def run_demo(
    out: str | Path = "runs/demo",
    epochs: int = 10,
    seed: int = 0,
    eval_episodes: int = 100,
    resume: bool = False,
    force: bool = False,
    progress: bool = True,
    scenario_overrides: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Train, evaluate, plot and record; returns the summary (also written to summary.json).

    ``scenario_overrides`` changes ScenarioConfig fields (default: the default scenario). A
    folder that already holds a demo is continued (``resume`` is implied; ``force`` starts
    afresh): a finished one of the same settings returns its summary.json and rewrites nothing,
    an unfinished one trains on from its checkpoint, one of other settings is refused, naming
    the difference.
    """
    from maisac.checkpoint import CHECKPOINT_NAME
    from maisac.config import ScenarioConfig
    from maisac.env import MAISACEnv

    if epochs < 1:
        raise ValueError(f"epochs: must be >= 1, got {epochs}")
    if eval_episodes < 1:
        raise ValueError(f"episodes: must be >= 1, got {eval_episodes}")
    out = Path(out)
    try:
        scenario = ScenarioConfig().replace(**(scenario_overrides or {}))
    except ValueError as exc:
        raise ValueError(f"--set: {exc}") from exc
    env = MAISACEnv(scenario)
    cfg = _learner_config(epochs)
    request = {
        "epochs": cfg.epochs,
        "seed": seed,
        "scenario_overrides": scenario_overrides or {},
        "eval_episodes": eval_episodes,
    }
    make_folder(out, "--out")
    with run_folder_lock(out):
        implied = not force and not resume and (out / CHECKPOINT_NAME).exists()
        finished = None if force else _finished_summary(out, request)
        if implied and finished is None and progress:
            print(
                f"maisac demo: continuing the stopped demo in {out} from its checkpoint, to "
                f"epoch {epochs} (--force starts afresh)",
                file=sys.stderr,
            )
        return _demo(
            out, env, scenario, cfg, request, resume or implied, implied, force, progress, finished
        )


def _learner_config(epochs: int):
    """The demo's learner: SAC with the maisac preset, as `maisac train` uses it (gamma 0.9,
    the slot's reward in the policy loss on 64 rows of a batch, the policy's step at every
    second update, four episodes an epoch, fifty epochs' episodes at once), for ``epochs``
    epochs."""
    from maisac.presets import learner_config

    return learner_config("sac", "maisac", {"epochs": epochs})


def _last_evaluation(metrics: list[dict[str, Any]], epochs: int) -> dict[str, float] | None:
    """The summary's SAC scores from the run's own evaluation after its last epoch (the same
    deterministic policy on the same episodes as `evaluate` would play), or None where this
    call did not train that epoch."""
    if not metrics or metrics[-1].get("epoch") != epochs or "eval_return" not in metrics[-1]:
        return None
    last = metrics[-1]
    return {
        "mean_return": float(last["eval_return"]),
        "mean_sum_rate_mbps": float(last["eval_sum_rate_mbps"]),
        "sensing_ok_frac": float(last["eval_sensing_ok_frac"]),
    }


def _finished_summary(out: Path, request: dict[str, Any]) -> dict[str, Any] | None:
    """The summary.json of a finished demo of these settings in ``out`` whose files are all
    there, or None (none, another demo's, damaged or partial: made again)."""
    try:
        old = json.loads((out / "summary.json").read_text(encoding="utf-8"))
        same = {k: old.get(k) for k in request} == request
        if same and all(Path(f).is_file() for f in old["files"].values()):
            return old
    except (OSError, ValueError, KeyError, AttributeError):
        pass
    return None


def _demo(out, env, scenario, cfg, request, resume, implied, force, progress, finished):
    from maisac.checkpoint import CheckpointError
    from maisac.env import ENV_ID
    from maisac.evaluation import agent_policy, evaluate
    from maisac.record import record_episode
    from maisac.train import RunConfig, train

    try:
        result = train(
            env,
            cfg,
            RunConfig(
                seed=request["seed"],
                out_dir=str(out),
                checkpoint_every=1,
                threads=1,
                eval_every=EVAL_EVERY,
                eval_episodes=request["eval_episodes"],
                progress=progress,
            ),
            preset="maisac",
            env_spec={"id": ENV_ID, "scenario": scenario.to_dict()},
            resume=resume,
            overwrite=force,
            command=["maisac", "demo"],
        )
    except (CheckpointError, ValueError) as exc:
        if not implied:
            raise
        raise ValueError(
            f"{out} holds another demo ({exc}); start afresh with --force or give another --out"
        ) from exc
    if not result.metrics and finished is not None:  # finished before: show it again
        print(
            f"maisac demo: the demo in {out} is already done ({cfg.epochs} epochs): its summary "
            "again, nothing rewritten (--force starts afresh)",
            file=sys.stderr,
        )
        return finished
    eval_episodes = request["eval_episodes"]
    policy = agent_policy(result.agent, env.action_space)
    sac_eval = _last_evaluation(result.metrics, cfg.epochs)
    if sac_eval is None:  # trained before this call: evaluate again
        sac_eval = evaluate(env, policy, episodes=eval_episodes)
    heur_eval = evaluate(env, lambda obs, e: e.unwrapped.heuristic_action(), episodes=eval_episodes)
    curve = plot_curve(out / "metrics.csv", out / "curve.png", heur_eval)
    rec = record_episode(env, lambda obs: policy(obs, env), out / "episode.rrd", seed=10_000)
    keys = [key for key, _, _ in COMPARED]
    summary = {
        **request,
        "sac": {k: sac_eval[k] for k in keys},
        "heuristic": {k: heur_eval[k] for k in keys},
        "sac_beat_heuristic": {k: bool(sac_eval[k] > heur_eval[k]) for k in keys},
        "files": {
            "metrics": str(out / "metrics.csv"),
            "curve": str(curve),
            "recording": str(rec["path"]),
            "checkpoint": str(out / "checkpoint.pt"),
        },
    }
    write_text_atomic(out / "summary.json", to_json(summary, missing=NOT_MEASURED, indent=2) + "\n")
    return summary
