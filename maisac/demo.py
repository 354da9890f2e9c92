"""`maisac demo`: the main job on small defaults, end to end, in a few minutes on a CPU.

Trains SAC (Algorithm 2) on the default scenario for a few epochs, evaluates the trained policy
and the heuristic on the same episodes, draws the learning curve (``curve.png``, from the run's
``metrics.csv``) and records one evaluated episode of the trained policy for the Rerun viewer
(``episode.rrd``). Everything lands in one output folder; running it again on that folder
continues a stopped demo, or shows a finished one again (``--force`` starts afresh).
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path
from typing import Any

from maisac.runfolder import make_folder, run_folder_lock, to_json, write_text_atomic

__all__ = ["run_demo", "plot_curve"]


def plot_curve(metrics_csv: str | Path, out_png: str | Path, heuristic: dict | None = None) -> Path:
    """Training curve from a run's metrics.csv: mean sum rate and sensing satisfaction per epoch."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(metrics_csv, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    epochs = [int(r["epoch"]) for r in rows]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.6))
    a1.plot(epochs, [float(r["mean_sum_rate_mbps"]) for r in rows], marker=".", label="SAC")
    a2.plot(epochs, [float(r["sensing_ok_frac"]) for r in rows], marker=".", label="SAC")
    if heuristic is not None:
        a1.axhline(heuristic["mean_sum_rate_mbps"], color="grey", ls="--", label="heuristic")
        a2.axhline(heuristic["sensing_ok_frac"], color="grey", ls="--", label="heuristic")
    a1.set(xlabel="epoch", ylabel="mean sum rate (Mbit/s)")
    a2.set(xlabel="epoch", ylabel="target-slots meeting Gamma_thr", ylim=(-0.02, 1.02))
    a1.legend()
    fig.suptitle("maisac demo: SAC on the default scenario (training episodes)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out_png, dpi=120)
    plt.close(fig)
    return Path(out_png)


def run_demo(
    out: str | Path = "runs/demo",
    epochs: int = 10,
    seed: int = 0,
    eval_episodes: int = 2,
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
    from maisac.config import ScenarioConfig
    from maisac.env import ENV_ID, MAISACEnv
    from maisac.sac import SACConfig
    from maisac.train import CHECKPOINT_NAME, task_hyperparameters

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
    # the task's learner settings, as `maisac train` uses them (gamma 0.9, the exact gradient)
    cfg = SACConfig(**{**task_hyperparameters("sac", ENV_ID), "epochs": epochs})
    make_folder(out, "--out")
    with run_folder_lock(out):
        implied = not force and not resume and (out / CHECKPOINT_NAME).exists()
        if implied and progress:
            print(
                f"maisac demo: continuing the demo in {out} (--force starts afresh)",
                file=sys.stderr,
            )
        return _demo(
            out, env, scenario, cfg, seed, eval_episodes,
            resume or implied, implied, force, progress, scenario_overrides or {},
        )  # fmt: skip


def _demo(
    out, env, scenario, cfg, seed, eval_episodes, resume, implied, force, progress, overrides
):
    from maisac.env import ENV_ID
    from maisac.record import record_episode
    from maisac.train import CheckpointError, RunConfig, agent_policy, evaluate, train

    try:
        result = train(
            env,
            cfg,
            RunConfig(
                seed=seed, out_dir=str(out), checkpoint_every=1, threads=1, progress=progress
            ),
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
    summary_path = out / "summary.json"
    request = {
        "epochs": cfg.epochs,
        "seed": seed,
        "scenario_overrides": overrides,
        "eval_episodes": eval_episodes,
    }
    if not result.metrics and summary_path.is_file():  # finished before: show it again
        try:
            old = json.loads(summary_path.read_text(encoding="utf-8"))
            same = {k: old.get(k) for k in request} == request
            if same and all(Path(f).is_file() for f in old["files"].values()):
                return old
        except (OSError, ValueError, KeyError, AttributeError):
            pass  # damaged or partial: made again below
    policy = agent_policy(result.agent, env.action_space)
    sac_eval = evaluate(env, policy, episodes=eval_episodes)
    heur_eval = evaluate(env, lambda obs, e: e.unwrapped.heuristic_action(), episodes=eval_episodes)
    curve = plot_curve(out / "metrics.csv", out / "curve.png", heur_eval)
    rec = record_episode(env, lambda obs: policy(obs, env), out / "episode.rrd", seed=10_000)
    keys = ("mean_sum_rate_mbps", "sensing_ok_frac", "mean_return")
    summary = {
        **request,
        "sac": {k: sac_eval[k] for k in keys},
        "heuristic": {k: heur_eval[k] for k in keys},
        "files": {
            "metrics": str(out / "metrics.csv"),
            "curve": str(curve),
            "recording": str(rec["path"]),
            "checkpoint": str(out / "checkpoint.pt"),
        },
    }
    missing = ("mean_sum_rate_mbps", "sensing_ok_frac")
    write_text_atomic(summary_path, to_json(summary, missing=missing, indent=2) + "\n")
    return summary
