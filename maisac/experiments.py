"""The paper's experiments (Section IV, model.md §9): one command per figure, raw numbers, plots.

``maisac reproduce FIG --profile PROFILE --seeds 0 1 2`` runs what figure FIG needs (the profiles
of `maisac.profiles`: smoke, quick30, quick, paper),
each run in its own folder named by its parameters under ``OUT/runs/``, in parallel processes
where runs are independent. A finished run (its ``eval.json`` exists) is skipped; an interrupted
one resumes from its checkpoint, so a stopped sweep goes on where it stopped. Runs are shared
between figures: the proposed scheme's SAC run at the defaults serves fig2, fig3 (M = 4), fig4,
fig5, fig6 (K_c = 9) and fig7 (10 dB).

For each figure it writes, under ``OUT/``:

- ``FIG.csv``: one row per run (figure, algorithm, scheme, swept parameter and value, seed,
  profile, epochs, evaluation metrics, run folder);
- ``FIG_curves.csv`` (fig2, fig5): one row per run and epoch (training metrics);
- ``FIG_trajectory.csv`` (fig4): UAV, user and target positions per slot of one evaluated episode;
- ``FIG.json``: profile, seeds, the scenario and hyperparameters of every run, package versions;
- ``FIG.png``: drawn by `plot_figure` from the CSV files alone (mean over seeds, with the spread).

A variant of a figure (``--set beam_action=absolute``, ``--hp alpha_lr=1e-3``) applies its
overrides to every run and keeps its runs apart, under ``OUT/runs/PROFILE+OVERRIDES/``.

Every trained policy is evaluated deterministically on the same episodes (reset seeds 10 000 +
i); the heuristic policy of the environment is evaluated alongside as a reference where a figure
sweeps a parameter.

This module runs the figures; the pieces live beside it and are re-exported here:
`maisac.figures` (which runs a figure needs, their names and folders), `maisac.pool` (the worker
processes and their signals), `maisac.results` (the CSV and JSON files), `maisac.plots` (the
PNGs) and `maisac.optimum_figure` (fig3 at the per-slot optimum, no learner).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from maisac.config import ScenarioConfig, check_device
from maisac.env import ENV_ID
from maisac.figures import (
    EVAL_SEED,
    FIG5_ALGOS,
    FIGURE_PRESET,
    FIGURES,
    MA_TWIN,
    OPTIMUM_FIGURE,
    OPTIMUM_TITLE,
    SWEEPS,
    RunSpec,
    check_overrides,
    default_value,
    figure_runs,
    run_hyperparameters,
    run_root,
    serving_run,
    variant_name,
    variant_profile,
)
from maisac.optimum_figure import (
    OPTIMUM_M,
    OPTIMUM_PROFILES,
    OptimumProfile,
    plot_optimum,
    reproduce_optimum,
    summarise_optimum,
)
from maisac.plots import draw_figure, loop_label, plot_figure, reading_label, twin_notes
from maisac.pool import log, task_results, worker_pool
from maisac.profiles import PROFILES, Profile
from maisac.results import check_output_folder, collect, read_csv, versions, write_csv, write_json
from maisac.runfolder import make_folder, run_folder_lock

__all__ = [
    "FIGURES",
    "PROFILES",
    "Profile",
    "RunSpec",
    "serving_run",
    "figure_runs",
    "run_one",
    "is_done",
    "reproduce",
    "collect",
    "plot_figure",
    "BACKENDS",
    "RunsFailed",
    # re-exported from the modules beside this one
    "EVAL_SEED",
    "FIG5_ALGOS",
    "MA_TWIN",
    "SWEEPS",
    "OPTIMUM_FIGURE",
    "OPTIMUM_TITLE",
    "OPTIMUM_M",
    "OPTIMUM_PROFILES",
    "OptimumProfile",
    "check_output_folder",
    "check_overrides",
    "default_value",
    "draw_figure",
    "log",
    "loop_label",
    "plot_optimum",
    "read_csv",
    "reading_label",
    "reproduce_optimum",
    "run_hyperparameters",
    "run_root",
    "summarise_optimum",
    "task_results",
    "twin_notes",
    "variant_name",
    "variant_profile",
    "worker_pool",
]

BACKENDS = ("local", "ray")
"""Where ``maisac reproduce --backend`` runs a figure's runs: local processes (`reproduce`,
``jobs``) or Ray tasks (`maisac.ray_backend.reproduce`, the optional extra ``maisac[ray]``)."""


class RunsFailed(RuntimeError):
    """Runs of a figure failed for a reason of their own (reported, not retried); the figure's
    other runs finished. ``failures``: run name -> (error, attempts)."""

    def __init__(self, fig: str, failures: dict[str, tuple[str, int]]) -> None:
        self.fig, self.failures = fig, dict(failures)
        lines = [
            f"  {name} ({n} attempt{'s' * (n > 1)}): {err}" for name, (err, n) in failures.items()
        ]
        super().__init__(
            f"{fig}: {len(failures)} run(s) failed; fix the cause and run again (finished runs "
            "are kept, the others resume):\n" + "\n".join(lines)
        )


def _trajectory(env, policy) -> list[dict[str, Any]]:
    """Positions of every UAV, user and target at each slot of one episode (seed EVAL_SEED)."""
    rows = []
    obs, _ = env.reset(seed=EVAL_SEED)
    core = env.unwrapped.core
    done, slot = False, 0
    while True:
        state = core.state  # the slot's frozen state (`maisac.scenario.SlotState`)
        for kind, pos in (
            ("uav", state.uav_pos),
            ("user", state.user_pos),
            ("target", state.target_pos),
        ):
            for i, p in enumerate(pos[0].tolist()):
                rows.append({"slot": slot, "kind": kind, "id": i, "x": p[0], "y": p[1], "z": p[2]})
        if done:
            return rows
        obs, _, terminated, truncated, _ = env.step(policy(np.asarray(obs, np.float32), env))
        done = terminated or truncated
        slot += 1


def run_one(
    spec: RunSpec,
    profile_name: str,
    root: str | os.PathLike,
    scenario_overrides: dict[str, Any] | None = None,
    hp_overrides: dict[str, Any] | None = None,
    callback=None,
    device: str = "cpu",
) -> dict[str, Any]:
    """Train (or resume) and evaluate one run; writes ``eval.json`` last, as its done-marker.

    ``scenario_overrides`` and ``hp_overrides`` are the user's overrides on top of the profile (see
    `reproduce`). ``callback`` goes to `maisac.train.train` (``callback(epoch, row, agent)``).
    ``device``: the torch device of the run's networks and simulator. Returns the evaluation
    record. A run whose ``eval.json`` exists is not redone.
    """
    s_over, hp_over = dict(scenario_overrides or {}), dict(hp_overrides or {})
    profile = variant_profile(PROFILES[profile_name], s_over, hp_over)
    out = run_root(Path(root), profile_name, variant_name(s_over, hp_over)) / spec.name
    make_folder(out, "out")
    with run_folder_lock(out):  # one process per run folder (a second is refused)
        return _run_one(spec, profile_name, profile, out, s_over, hp_over, callback, device)


def _train_run(
    spec, profile_name, profile, out, env, scenario, s_over, hp_over, callback, device="cpu"
):
    """Train (or resume) a run of a learner in ``out``; its policy and learner config."""
    from maisac.evaluation import agent_policy
    from maisac.train import RunConfig, train

    hp = run_hyperparameters(spec.algo, profile)
    resume = (out / "checkpoint.pt").exists()
    result = train(
        env,
        hp,
        RunConfig(
            seed=spec.seed, out_dir=str(out), checkpoint_every=5, threads=1, device=str(device)
        ),
        algorithm=spec.algo,
        preset=FIGURE_PRESET,
        env_spec={"id": ENV_ID, "scenario": scenario.to_dict()},
        resume=resume,
        overwrite=not resume,
        callback=callback,
        command=["maisac", "reproduce", f"--profile={profile_name}"]
        + [f"--set={k}={v}" for k, v in s_over.items()]
        + [f"--hp={k}={v}" for k, v in hp_over.items()],
    )
    return agent_policy(result.agent, env.action_space), hp


def _run_one(
    spec: RunSpec,
    profile_name: str,
    profile: Profile,
    out: Path,
    s_over: dict[str, Any],
    hp_over: dict[str, Any],
    callback=None,
    device: str = "cpu",
) -> dict[str, Any]:
    import torch

    from maisac.env import MAISACEnv
    from maisac.evaluation import evaluate

    stale = _stale(out, spec, profile_name, profile)
    if stale:
        raise ValueError(stale)
    done = out / "eval.json"
    if is_done(out, profile.eval_episodes):
        return json.loads(done.read_text(encoding="utf-8"))
    torch.set_num_threads(1)
    scenario = spec.scenario(profile)
    env = MAISACEnv(scenario, device=device)
    t0 = time.perf_counter()
    hp = None
    if spec.algo == "heuristic":
        policy = lambda obs, e: e.unwrapped.heuristic_action()  # noqa: E731
        epochs = 0
    else:
        train_args = (profile_name, profile, out, env, scenario, s_over, hp_over, callback, device)
        policy, hp = _train_run(spec, *train_args)
        epochs = hp.epochs
    ev = evaluate(env, policy, episodes=profile.eval_episodes, seed=EVAL_SEED)
    plain = spec.param is None and not spec.fixed_arrays
    if spec.algo != "heuristic" and spec.scheme == "proposed" and plain:
        write_csv(out / "trajectory.csv", _trajectory(env, policy))
    record = {
        "run": spec.name,
        "algo": spec.algo,
        "scheme": spec.scheme,
        "fixed_arrays": spec.fixed_arrays,
        "param": spec.param,
        "value": spec.value,
        "seed": spec.seed,
        "profile": profile_name,
        "overrides": {"scenario": s_over, "hyperparameters": hp_over},
        "epochs": epochs,
        **{k: v for k, v in ev.items() if k != "returns"},
        "returns": ev["returns"],
        "scenario": scenario.to_dict(),
        "hyperparameters": hp.to_dict() if hp is not None else None,
        "versions": versions(),
        "seconds": time.perf_counter() - t0,
    }
    write_json(done, record)
    return record


def _saved_settings(path: Path) -> tuple[dict, Any, Any]:
    """A run folder's record ``path`` (eval.json or run.json): its scenario (as today's
    ScenarioConfig reads it), hyperparameters and epochs. Raises what a damaged file raises."""
    rec = json.loads(path.read_text(encoding="utf-8"))
    hp = rec.get("hyperparameters")
    if path.name == "eval.json":
        return ScenarioConfig.from_saved(rec["scenario"]).to_dict(), hp, rec["epochs"]
    return ScenarioConfig.from_saved(rec["env"]["scenario"]).to_dict(), hp, hp["epochs"]


def _stale(run_dir: Path, spec: RunSpec, profile_name: str, profile: Profile) -> str | None:
    """Why ``run_dir`` holds a run of other settings than ``profile`` gives ``spec`` now (a
    profile whose meaning changed, a folder copied in), or None. Such a run is neither reused
    nor resumed (that would extend or overwrite it): `reproduce` refuses before any work."""
    from maisac.presets import ALGORITHMS

    want_scenario = spec.scenario(profile).to_dict()
    want_hp = run_hyperparameters(spec.algo, profile).to_dict() if spec.algo in ALGORITHMS else None
    found: list[tuple[str, Any, Any]] = []
    for name in ("eval.json", "run.json"):
        path = run_dir / name
        if not path.is_file():
            continue
        try:
            scenario, hp, epochs = _saved_settings(path)
        except (OSError, ValueError, KeyError, TypeError) as exc:
            return f"{path} is damaged ({exc}); move the folder away to redo the run"
        if want_hp is not None and epochs != want_hp["epochs"]:
            found.append(("epochs", epochs, want_hp["epochs"]))
        found += [(f"scenario.{k}", scenario.get(k), v) for k, v in want_scenario.items()
                  if scenario.get(k) != v]  # fmt: skip
        if want_hp is not None and isinstance(hp, dict):
            algo_cls = ALGORITHMS[spec.algo][0]
            try:  # an older version's run: its removed settings read as today's, or refused
                hp = algo_cls.from_saved(hp).to_dict()
            except (ValueError, TypeError) as exc:
                why = (
                    "holds a setting this version removed"
                    if "removed" in str(exc)
                    else "is damaged"
                )
                return f"{path} {why} ({exc}); move the folder away to redo the run"
            found += [(f"hyperparameters.{k}", hp.get(k), v) for k, v in want_hp.items()
                      if k != "epochs" and hp.get(k) != v]  # fmt: skip
        if found:
            return _stale_message(run_dir, profile_name, found)
    return None


def _stale_message(run_dir: Path, profile_name: str, found: list[tuple[str, Any, Any]]) -> str:
    diffs = ", ".join(f"{k}: run {a!r}, profile {b!r}" for k, a, b in found[:4])
    hint = ""
    if profile_name == "quick" and ("epochs", 30, 100) in found:
        hint = " (the 30-epoch profile once called quick is now quick30)"
    return (
        f"{run_dir} holds a run of other settings than profile {profile_name} gives it "
        f"({diffs}){hint}; it is left as it is: move it to the folder of its profile "
        "or give another --out"
    )


def is_done(run_dir: Path, episodes: int) -> bool:
    """Whether a run folder holds a finished run: an ``eval.json`` of ``episodes`` episodes. One of
    another size (an older profile's) is not: `run_one` then evaluates the run again from its
    checkpoint, without training it again."""
    path = run_dir / "eval.json"
    if not path.exists():
        return False
    try:
        return json.loads(path.read_text(encoding="utf-8"))["episodes"] == episodes
    except (ValueError, KeyError):
        return False


def _checked_seeds(seeds: Iterable[int]) -> list[int]:
    """``seeds`` as a list of distinct ints >= 0 (a repeat runs once), or a ValueError."""
    seeds = list(seeds)
    if not seeds or any(not isinstance(s, int) or isinstance(s, bool) or s < 0 for s in seeds):
        raise ValueError(f"seeds: need one or more ints >= 0, got {seeds!r}")
    if len(set(seeds)) < len(seeds):
        log(f"seeds: {seeds} has repeats; each seed runs once")
        seeds = list(dict.fromkeys(seeds))
    return seeds


def _check_arguments(fig, profile, jobs, runner, scenario, hyperparameters, specs) -> None:
    """`reproduce`'s arguments, refused before any work with a ValueError naming the argument:
    the profile, jobs, runner, a learner that is missing, and the overrides."""
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
        raise ValueError(f"jobs: must be an int >= 1 or None, got {jobs!r}")
    if runner is not None and not callable(runner):
        raise ValueError(f"runner: must be callable or None, got {runner!r}")
    algos = sorted({s.algo for s in specs} - {"heuristic"})
    for algo in algos:
        run_hyperparameters(algo, PROFILES[profile])  # fails if a learner is missing
    check_overrides(fig, scenario, hyperparameters, algos)


def _run_locally(fig, todo, profile, root, extra, jobs, note, done) -> None:
    """The runs ``todo`` in ``jobs`` worker processes (1: in this one), a line as each ends."""
    jobs = max(1, min(jobs, len(todo)))
    log(f"{fig}: {len(todo) + done} runs{note}, {done} already done, {jobs} process(es)")
    t0 = time.perf_counter()
    tasks = [(s, profile, str(root) if jobs > 1 else root, *extra) for s in todo]
    with task_results(run_one, tasks, jobs) as results:
        for i, (_, rec) in enumerate(results, 1):
            log(f"  [{i}/{len(todo)}] {rec['run']}: {rec['mean_sum_rate_mbps']:.1f} Mbit/s"
                f" ({time.perf_counter() - t0:.0f} s)")  # fmt: skip


def reproduce(
    fig: str,
    profile: str,
    seeds: Iterable[int] = (0,),
    out: str | os.PathLike = "results",
    jobs: int | None = None,
    scenario: dict[str, Any] | None = None,
    hyperparameters: dict[str, Any] | None = None,
    runner: Callable[..., None] | None = None,
    device: str = "cpu",
) -> dict[str, Path]:
    """Run figure ``fig`` at ``profile`` for ``seeds`` under ``out``; write its files and PNG.

    Returns the paths written. ``jobs`` worker processes (default: the CPU count) run the
    independent runs; finished runs are skipped and interrupted ones resume. A seed given more
    than once runs once. Each run folder is locked while it is worked on, so a second process
    on the same run (another ``reproduce`` into the same ``out``) is refused with
    `maisac.runfolder.RunFolderBusy`; a run folder holding a run of other settings than the
    profile gives it (a profile whose meaning changed) is refused before any work, and so is an
    ``out`` that holds files of something else than a reproduce (`check_output_folder`).

    ``scenario`` (ScenarioConfig fields) and ``hyperparameters`` (fields of the figure's
    learners; each learner takes those it has) override the profile for every run of a variant
    of the figure, e.g. ``scenario={"beam_action": "absolute"}``. A variant's runs live in
    their own folder, ``OUT/runs/PROFILE+NAME``; its figure files replace those in ``OUT``, so
    give each variant its own ``out`` to keep both.

    ``runner(fig, todo, profile, root, scenario, hyperparameters)``, if given, runs the runs
    still to do (a list of `RunSpec`) instead of the local processes, and raises `RunsFailed` for
    runs that failed; the figure is then collected here as usual. `maisac.ray_backend.reproduce`
    passes one that runs them as Ray tasks (this module never imports Ray or its backend).

    ``device``: the torch device of every local run's networks and simulator (all ``jobs``
    processes share it); a ``runner``'s runs are its own, so another device than ``"cpu"`` is
    refused with one.
    """
    scenario, hyperparameters = dict(scenario or {}), dict(hyperparameters or {})
    if profile not in PROFILES:
        raise ValueError(f"profile: must be one of {sorted(PROFILES)}, got {profile!r}")
    seeds = _checked_seeds(seeds)
    specs = figure_runs(fig, seeds)
    _check_arguments(fig, profile, jobs, runner, scenario, hyperparameters, specs)
    device = str(check_device(device))
    if runner is not None and device != "cpu":
        raise ValueError(f"device: {device!r} is for the local processes; the runner's are its own")
    variant = variant_name(scenario, hyperparameters)
    root = Path(out)
    runs = run_root(root, profile, variant)
    full = variant_profile(PROFILES[profile], scenario, hyperparameters)
    serving = {s.name: serving_run(s, full) for s in specs}
    distinct = list({r.name: r for r in serving.values()}.values())
    stale = [m for m in (_stale(runs / s.name, s, profile, full) for s in distinct) if m]
    if stale:
        more = f" (and {len(stale) - 1} more)" if len(stale) > 1 else ""
        raise ValueError(stale[0] + more)
    check_output_folder(root)
    make_folder(root, "out")
    shared = len(specs) - len(distinct)
    note = f" ({shared} served by the same run of another scheme)" if shared else ""
    todo = [s for s in distinct if not is_done(runs / s.name, PROFILES[profile].eval_episodes)]
    done = len(distinct) - len(todo)
    if runner is not None:
        where = getattr(runner, "where", "the given runner")
        log(f"{fig}: {len(distinct)} runs{note}, {done} already done, on {where}")
        if todo:
            runner(fig, todo, profile, root, scenario, hyperparameters)
    else:
        jobs = jobs or os.cpu_count() or 1
        extra = (scenario, hyperparameters, None, device)  # run_one's arguments after root
        _run_locally(fig, todo, profile, root, extra, jobs, note, done)
    paths = collect(fig, specs, profile, seeds, root, variant, serving)
    plot_figure(fig, root)
    return paths
