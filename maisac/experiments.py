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

A variant of a figure (``--set beam_action=mr_residual``, ``--hp alpha_lr=1e-3``) applies its
overrides to every run and keeps its runs apart, under ``OUT/runs/PROFILE+OVERRIDES/``.

Every trained policy is evaluated deterministically on the same episodes (reset seeds 10 000 +
i); the heuristic policy of the environment is evaluated alongside as a reference where a figure
sweeps a parameter.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from maisac.config import SCHEMES, ScenarioConfig
from maisac.env import ENV_ID
from maisac.metrics import return_per_episode
from maisac.profiles import PROFILES, Profile
from maisac.runfolder import make_folder, run_folder_lock, to_json, write_text_atomic

__all__ = [
    "FIGURES",
    "PROFILES",
    "Profile",
    "RunSpec",
    "serving_run",
    "figure_runs",
    "run_one",
    "reproduce",
    "plot_figure",
    "BACKENDS",
    "RunsFailed",
]

EVAL_SEED = 10_000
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


@dataclass(frozen=True)
class RunSpec:
    """One training-and-evaluation run: learner, scheme, one swept scenario field, seed."""

    algo: str
    """"sac", "ddpg", "ppo", "cmaes" (trained) or "heuristic" (evaluated only)."""
    scheme: str
    param: str | None = None
    """Swept ScenarioConfig field (n_antennas, k_users, gamma_thr_db) or None."""
    value: Any = None
    seed: int = 0

    @property
    def name(self) -> str:
        sweep = f"-{self.param}={self.value}" if self.param is not None else ""
        return f"{self.algo}-{self.scheme}{sweep}-seed{self.seed}"

    def scenario(self, profile: Profile) -> ScenarioConfig:
        cfg = ScenarioConfig(scheme=self.scheme).replace(**dict(profile.scenario))
        return cfg.replace(**{self.param: self.value}) if self.param is not None else cfg


MA_TWIN = {"scheme2": "scheme1", "scheme4": "scheme3"}
"""Each fixed-array (FA) scheme and the movable-antenna scheme it differs from only in that."""


def serving_run(spec: RunSpec, profile: Profile) -> RunSpec:
    """The run whose results serve ``spec``: itself, or, for a fixed-array scheme (2, 4) when
    the arrays are fixed anyway (``antenna_action='fixed'`` after ``profile``'s overrides, the
    default), the same run of its movable-antenna twin (1, 3; `MA_TWIN`). The twins share
    association and flight and differ only in whether the antennas may move
    (`ScenarioConfig.uses_ma`); with fixed arrays neither moves them, so they are one system,
    trained and evaluated alike to the bit (tested). `reproduce` trains it once and gives both
    rows its numbers (their ``run_dir`` in the CSV names the twin's folder)."""
    if spec.scheme in MA_TWIN and spec.scenario(profile).antenna_action == "fixed":
        return replace(spec, scheme=MA_TWIN[spec.scheme])
    return spec


SWEEPS = {
    "fig3": ("n_antennas", (2, 4, 6, 8)),
    "fig6": ("k_users", (6, 9, 12, 15)),
    "fig7": ("gamma_thr_db", (0.0, 5.0, 10.0, 15.0, 20.0)),
}
FIGURES = {
    "fig2": "Sum rate under different schemes: SAC training curves, proposed and schemes 1-4",
    "fig3": "Average rate vs number of antennas M (MA scheme1 vs FA scheme2, and proposed)",
    "fig4": "UAV trajectories with users and targets, one evaluated episode (proposed, SAC)",
    "fig5": "Cumulative reward under algorithms: SAC, DDPG, PPO, CMA-ES (proposed)",
    "fig6": "Sum rate vs number of users K_c (K_s = 3)",
    "fig7": "Sum rate vs sensing threshold Gamma_thr",
}
FIG5_ALGOS = ("sac", "ddpg", "ppo", "cmaes")


def _default_value(param: str) -> Any:
    return getattr(ScenarioConfig(), param)


def figure_runs(fig: str, seeds: Iterable[int]) -> list[RunSpec]:
    """The runs figure ``fig`` needs (model.md §9), shared names across figures."""
    if fig not in FIGURES:
        raise ValueError(f"figure: must be one of {sorted(FIGURES)}, got {fig!r}")
    runs: list[RunSpec] = []
    for seed in seeds:
        if fig == "fig2":
            runs += [RunSpec("sac", s, seed=seed) for s in SCHEMES]
        elif fig == "fig4":
            runs.append(RunSpec("sac", "proposed", seed=seed))
        elif fig == "fig5":
            runs += [RunSpec(a, "proposed", seed=seed) for a in FIG5_ALGOS]
        else:
            param, values = SWEEPS[fig]
            schemes = ("proposed", "scheme1", "scheme2") if fig == "fig3" else ("proposed",)
            for v in values:
                # The default value is the plain run that the other figures share.
                p, val = (None, None) if v == _default_value(param) else (param, v)
                for s in schemes:
                    runs.append(RunSpec("sac", s, p, val, seed))
                runs.append(RunSpec("heuristic", "proposed", p, val, seed))
    return runs


def _versions() -> dict[str, str]:
    from maisac.train import _versions as versions

    return versions()


def _hyperparameters(algo: str, profile: Profile):
    from maisac.train import ALGORITHMS, MAISAC_ENV_ID, task_hyperparameters

    if algo not in ALGORITHMS:
        raise ValueError(f"algorithm: {algo!r} is not available (have {sorted(ALGORITHMS)})")
    config_cls = ALGORITHMS[algo][0]
    # the epochs before the overrides, so that --hp epochs=N is honoured
    presets = {"epochs": profile.epochs, **dict(profile.hyperparameters)}
    return config_cls(**task_hyperparameters(algo, MAISAC_ENV_ID, presets))


def _check_overrides(
    fig: str, scenario: dict[str, Any], hyperparameters: dict[str, Any], algos: Iterable[str]
) -> None:
    """Refuse overrides a figure cannot take, naming them: scenario overrides apply to every run
    but cannot name ``scheme`` or the figure's swept field; each hyperparameter must be a field of
    at least one of the figure's learners (else it would be silently ignored)."""
    from maisac.train import ALGORITHMS

    bad = set(scenario) & ({"scheme"} | ({SWEEPS[fig][0]} if fig in SWEEPS else set()))
    if bad:
        raise ValueError(
            f"scenario override {sorted(bad)}: {fig} chooses this field itself; drop the override"
        )
    ScenarioConfig().replace(**scenario)  # unknown fields and invalid values fail here
    known = set().union(*({f.name for f in fields(ALGORITHMS[a][0])} for a in algos))
    unknown = set(hyperparameters) - known
    if unknown:
        raise ValueError(
            f"hyperparameter override {sorted(unknown)}: not a field of any learner of {fig} "
            f"({', '.join(sorted(algos))})"
        )


def _variant_name(scenario: dict[str, Any], hyperparameters: dict[str, Any]) -> str:
    """Name of the folder that runs with these overrides live in ("" for none): readable when
    short and safe for a file system (``beam_action=mr_residual``), else a hash."""
    import hashlib

    items = sorted({**scenario, **hyperparameters}.items())
    if not items:
        return ""
    text = ",".join(f"{k}={v if isinstance(v, str) else json.dumps(v)}" for k, v in items)
    if len(text) <= 80 and all(c.isalnum() or c in "_.=,+-" for c in text):
        return text
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def _run_root(root: Path, profile: str, variant: str) -> Path:
    return root / "runs" / (f"{profile}+{variant}" if variant else profile)


def _trajectory(env, policy) -> list[dict[str, Any]]:
    """Positions of every UAV, user and target at each slot of one episode (seed EVAL_SEED)."""
    rows = []
    obs, _ = env.reset(seed=EVAL_SEED)
    core = env.unwrapped.core
    done, slot = False, 0
    while True:
        for kind, pos in (
            ("uav", core.uav_pos),
            ("user", core.user_pos),
            ("target", core.target_pos),
        ):
            for i, p in enumerate(pos[0].tolist()):
                rows.append({"slot": slot, "kind": kind, "id": i, "x": p[0], "y": p[1], "z": p[2]})
        if done:
            return rows
        obs, _, terminated, truncated, _ = env.step(policy(np.asarray(obs, np.float32), env))
        done = terminated or truncated
        slot += 1


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, path)


def _write_json(path: Path, data: Any) -> None:
    """Standard JSON, written atomically; NaN only where a metric is not measured (null)."""
    missing = ("mean_sum_rate_mbps", "sensing_ok_frac", "sensing_all_ok_frac")
    write_text_atomic(path, to_json(data, missing=missing, indent=2, default=str) + "\n")


def run_one(
    spec: RunSpec,
    profile_name: str,
    root: str | os.PathLike,
    scenario_overrides: dict[str, Any] | None = None,
    hp_overrides: dict[str, Any] | None = None,
    callback=None,
) -> dict[str, Any]:
    """Train (or resume) and evaluate one run; writes ``eval.json`` last, as its done-marker.

    ``scenario_overrides`` and ``hp_overrides`` are the user's overrides on top of the profile (see
    `reproduce`). ``callback`` goes to `maisac.train.train` (``callback(epoch, row, agent)``).
    Returns the evaluation record. A run whose ``eval.json`` exists is not redone.
    """
    s_over, hp_over = dict(scenario_overrides or {}), dict(hp_overrides or {})
    base = PROFILES[profile_name]
    profile = Profile(
        base.epochs,
        base.eval_episodes,
        scenario=base.scenario + tuple(s_over.items()),
        hyperparameters=base.hyperparameters + tuple(hp_over.items()),
    )
    out = _run_root(Path(root), profile_name, _variant_name(s_over, hp_over)) / spec.name
    make_folder(out, "out")
    with run_folder_lock(out):  # one process per run folder (a second is refused)
        return _run_one(spec, profile_name, profile, out, s_over, hp_over, callback)


def _run_one(
    spec: RunSpec,
    profile_name: str,
    profile: Profile,
    out: Path,
    s_over: dict[str, Any],
    hp_over: dict[str, Any],
    callback=None,
) -> dict[str, Any]:
    import torch

    from maisac.env import MAISACEnv
    from maisac.train import RunConfig, agent_policy, evaluate, train

    stale = _stale(out, spec, profile_name, profile)
    if stale:
        raise ValueError(stale)
    done = out / "eval.json"
    if _is_done(out, profile.eval_episodes):
        return json.loads(done.read_text(encoding="utf-8"))
    torch.set_num_threads(1)
    scenario = spec.scenario(profile)
    env = MAISACEnv(scenario)
    t0 = time.perf_counter()
    hp = None
    if spec.algo == "heuristic":
        policy = lambda obs, e: e.unwrapped.heuristic_action()  # noqa: E731
        epochs = 0
    else:
        hp = _hyperparameters(spec.algo, profile)
        resume = (out / "checkpoint.pt").exists()
        result = train(
            env,
            hp,
            RunConfig(seed=spec.seed, out_dir=str(out), checkpoint_every=5, threads=1),
            algorithm=spec.algo,
            env_spec={"id": ENV_ID, "scenario": scenario.to_dict()},
            resume=resume,
            overwrite=not resume,
            callback=callback,
            command=["maisac", "reproduce", f"--profile={profile_name}"]
            + [f"--set={k}={v}" for k, v in s_over.items()]
            + [f"--hp={k}={v}" for k, v in hp_over.items()],
        )
        policy = agent_policy(result.agent, env.action_space)
        epochs = hp.epochs
    ev = evaluate(env, policy, episodes=profile.eval_episodes, seed=EVAL_SEED)
    if spec.algo != "heuristic" and spec.scheme == "proposed" and spec.param is None:
        _write_csv(out / "trajectory.csv", _trajectory(env, policy))
    record = {
        "run": spec.name,
        "algo": spec.algo,
        "scheme": spec.scheme,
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
        "versions": _versions(),
        "seconds": time.perf_counter() - t0,
    }
    _write_json(done, record)
    return record


def _stale(run_dir: Path, spec: RunSpec, profile_name: str, profile: Profile) -> str | None:
    """Why ``run_dir`` holds a run of other settings than ``profile`` gives ``spec`` now (a
    profile whose meaning changed, a folder copied in), or None. Such a run is neither reused
    nor resumed (that would extend or overwrite it): `reproduce` refuses before any work."""
    from maisac.train import ALGORITHMS

    want_scenario = spec.scenario(profile).to_dict()
    want_hp = _hyperparameters(spec.algo, profile).to_dict() if spec.algo in ALGORITHMS else None
    found: list[tuple[str, Any, Any]] = []
    for name in ("eval.json", "run.json"):
        path = run_dir / name
        if not path.is_file():
            continue
        try:
            rec = json.loads(path.read_text(encoding="utf-8"))
            hp = rec.get("hyperparameters")
            if name == "eval.json":
                scenario = ScenarioConfig.from_saved(rec["scenario"]).to_dict()
                epochs = rec["epochs"]
            else:
                scenario = ScenarioConfig.from_saved(rec["env"]["scenario"]).to_dict()
                epochs = hp["epochs"]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            return f"{path} is damaged ({exc}); move the folder away to redo the run"
        if want_hp is not None and epochs != want_hp["epochs"]:
            found.append(("epochs", epochs, want_hp["epochs"]))
        found += [(f"scenario.{k}", scenario.get(k), v) for k, v in want_scenario.items()
                  if scenario.get(k) != v]  # fmt: skip
        if want_hp is not None and isinstance(hp, dict):
            algo_cls = ALGORITHMS[spec.algo][0]
            try:
                hp = algo_cls.from_dict(hp).to_dict()
            except (ValueError, TypeError) as exc:
                return f"{path} is damaged ({exc}); move the folder away to redo the run"
            found += [(f"hyperparameters.{k}", hp.get(k), v) for k, v in want_hp.items()
                      if k != "epochs" and hp.get(k) != v]  # fmt: skip
        if found:
            diffs = ", ".join(f"{k}: run {a!r}, profile {b!r}" for k, a, b in found[:4])
            hint = ""
            if profile_name == "quick" and ("epochs", 30, 100) in found:
                hint = " (the 30-epoch profile once called quick is now quick30)"
            return (
                f"{run_dir} holds a run of other settings than profile {profile_name} gives it "
                f"({diffs}){hint}; it is left as it is: move it to the folder of its profile "
                "or give another --out"
            )
    return None


def _is_done(run_dir: Path, episodes: int) -> bool:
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


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _exit_with_parent(parent: int) -> None:
    """A worker's initializer: a daemon thread ends the worker (exit status 70) once its parent
    is gone (``os.getppid()`` changes: the parent was killed, even by SIGKILL), so that no
    orphan goes on training; its run resumes from its last checkpoint next time."""
    import threading

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(70)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


@contextlib.contextmanager
def _worker_pool(jobs: int) -> Iterator[ProcessPoolExecutor]:
    """``jobs`` spawned worker processes that stop with the parent.

    A ``KeyboardInterrupt`` in the parent (Ctrl-C; SIGINT or SIGTERM to the parent alone, which
    this turns into one while the pool is open) cancels the tasks not started and terminates
    the workers, whose runs resume from their last checkpoint next time; before, the pool's
    exit waited for every running run to end. A parent killed outright (SIGKILL) takes its
    workers with it within a second (`_exit_with_parent`). Any other exception leaves the
    running tasks to finish, as before (their results are saved), and cancels the rest."""
    import multiprocessing as mp
    import signal
    import threading

    pool = ProcessPoolExecutor(
        jobs,
        mp_context=mp.get_context("spawn"),
        initializer=_exit_with_parent,
        initargs=(os.getpid(),),
    )
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _interrupt) if main else None
    try:
        yield pool
    except KeyboardInterrupt:
        workers = list((getattr(pool, "_processes", None) or {}).values())  # no public API
        pool.shutdown(wait=False, cancel_futures=True)
        for w in workers:
            w.terminate()
        for w in workers:
            w.join(timeout=30)
        _log("interrupted: the workers were stopped; the same command resumes their runs")
        raise
    finally:
        if main and previous is not None:  # None: a handler not set from Python, left as is
            signal.signal(signal.SIGTERM, previous)
        pool.shutdown(wait=True, cancel_futures=True)


def reproduce(
    fig: str,
    profile: str,
    seeds: Iterable[int] = (0,),
    out: str | os.PathLike = "results",
    jobs: int | None = None,
    scenario: dict[str, Any] | None = None,
    hyperparameters: dict[str, Any] | None = None,
    runner: Callable[..., None] | None = None,
) -> dict[str, Path]:
    """Run figure ``fig`` at ``profile`` for ``seeds`` under ``out``; write its files and PNG.

    Returns the paths written. ``jobs`` worker processes (default: the CPU count) run the
    independent runs; finished runs are skipped and interrupted ones resume. A seed given more
    than once runs once. Each run folder is locked while it is worked on, so a second process
    on the same run (another ``reproduce`` into the same ``out``) is refused with
    `maisac.runfolder.RunFolderBusy`; a run folder holding a run of other settings than the
    profile gives it (a profile whose meaning changed) is refused before any work.

    ``scenario`` (ScenarioConfig fields) and ``hyperparameters`` (fields of the figure's
    learners; each learner takes those it has) override the profile for every run of a variant
    of the figure, e.g. ``scenario={"beam_action": "mr_residual"}``. A variant's runs live in
    their own folder, ``OUT/runs/PROFILE+NAME``; its figure files replace those in ``OUT``, so
    give each variant its own ``out`` to keep both.

    ``runner(fig, todo, profile, root, scenario, hyperparameters)``, if given, runs the runs
    still to do (a list of `RunSpec`) instead of the local processes, and raises `RunsFailed` for
    runs that failed; the figure is then collected here as usual. `maisac.ray_backend.reproduce`
    passes one that runs them as Ray tasks (this module never imports Ray or its backend).
    """
    scenario, hyperparameters = dict(scenario or {}), dict(hyperparameters or {})
    if profile not in PROFILES:
        raise ValueError(f"profile: must be one of {sorted(PROFILES)}, got {profile!r}")
    seeds = list(seeds)
    if not seeds or any(not isinstance(s, int) or isinstance(s, bool) or s < 0 for s in seeds):
        raise ValueError(f"seeds: need one or more ints >= 0, got {seeds!r}")
    if len(set(seeds)) < len(seeds):
        _log(f"seeds: {seeds} has repeats; each seed runs once")
        seeds = list(dict.fromkeys(seeds))
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
        raise ValueError(f"jobs: must be an int >= 1 or None, got {jobs!r}")
    if runner is not None and not callable(runner):
        raise ValueError(f"runner: must be callable or None, got {runner!r}")
    specs = figure_runs(fig, seeds)
    algos = sorted({s.algo for s in specs} - {"heuristic"})
    for algo in algos:
        _hyperparameters(algo, PROFILES[profile])  # fail before any work if a learner is missing
    _check_overrides(fig, scenario, hyperparameters, algos)
    variant = _variant_name(scenario, hyperparameters)
    root = Path(out)
    runs = _run_root(root, profile, variant)
    full = Profile(
        PROFILES[profile].epochs,
        PROFILES[profile].eval_episodes,
        PROFILES[profile].scenario + tuple(scenario.items()),
        PROFILES[profile].hyperparameters + tuple(hyperparameters.items()),
    )
    serving = {s.name: serving_run(s, full) for s in specs}
    distinct = list({r.name: r for r in serving.values()}.values())
    stale = [m for m in (_stale(runs / s.name, s, profile, full) for s in distinct) if m]
    if stale:
        more = f" (and {len(stale) - 1} more)" if len(stale) > 1 else ""
        raise ValueError(stale[0] + more)
    make_folder(root, "out")
    shared = len(specs) - len(distinct)
    note = f" ({shared} served by the same run of another scheme)" if shared else ""
    if runner is not None:
        episodes = PROFILES[profile].eval_episodes
        todo = [s for s in distinct if not _is_done(runs / s.name, episodes)]
        where = getattr(runner, "where", "the given runner")
        done = len(distinct) - len(todo)
        _log(f"{fig}: {len(distinct)} runs{note}, {done} already done, on {where}")
        if todo:
            runner(fig, todo, profile, root, scenario, hyperparameters)
        return collect(fig, specs, profile, seeds, root, variant, serving)
    jobs = jobs or os.cpu_count() or 1
    episodes = PROFILES[profile].eval_episodes
    todo = [s for s in distinct if not _is_done(runs / s.name, episodes)]
    jobs = max(1, min(jobs, len(todo)))
    extra = (scenario, hyperparameters)
    done = len(distinct) - len(todo)
    _log(f"{fig}: {len(distinct)} runs{note}, {done} already done, {jobs} process(es)")
    t0 = time.perf_counter()
    if todo and jobs > 1:
        with _worker_pool(jobs) as pool:
            futures = {pool.submit(run_one, s, profile, str(root), *extra): s for s in todo}
            for i, fut in enumerate(as_completed(futures), 1):
                try:
                    rec = fut.result()
                except BaseException:
                    for f in futures:  # runs not started yet are not started
                        f.cancel()
                    raise
                _log(f"  [{i}/{len(todo)}] {rec['run']}: {rec['mean_sum_rate_mbps']:.1f} Mbit/s"
                     f" ({time.perf_counter() - t0:.0f} s)")  # fmt: skip
    else:
        for i, s in enumerate(todo, 1):
            rec = run_one(s, profile, root, *extra)
            _log(f"  [{i}/{len(todo)}] {rec['run']}: {rec['mean_sum_rate_mbps']:.1f} Mbit/s"
                 f" ({time.perf_counter() - t0:.0f} s)")  # fmt: skip
    return collect(fig, specs, profile, seeds, root, variant, serving)


def collect(
    fig: str,
    specs: list[RunSpec],
    profile: str,
    seeds: list[int],
    root: Path,
    variant: str = "",
    serving: dict[str, RunSpec] | None = None,
):
    """Gather the runs' files into the figure's CSV/JSON files and draw its PNG. ``serving``:
    spec name -> the run that serves it (`serving_run`; default: each its own)."""
    rows, curves, configs = [], [], []
    overrides: dict[str, Any] = {}
    serving = serving or {}
    for s in specs:
        run_dir = _run_root(root, profile, variant) / serving.get(s.name, s).name
        rec = json.loads((run_dir / "eval.json").read_text(encoding="utf-8"))
        param, value = s.param, s.value
        if fig in SWEEPS and param is None:
            param, value = SWEEPS[fig][0], _default_value(SWEEPS[fig][0])
        rows.append(
            {
                "figure": fig,
                "algo": s.algo,
                "scheme": s.scheme,
                "param": param or "",
                "value": value if value is not None else "",
                "seed": s.seed,
                "profile": profile,
                "variant": variant,
                "epochs": rec["epochs"],
                "mean_sum_rate_mbps": rec["mean_sum_rate_mbps"],
                "sensing_ok_frac": rec["sensing_ok_frac"],
                "sensing_all_ok_frac": rec["sensing_all_ok_frac"],
                "mean_return": rec["mean_return"],
                "eval_episodes": rec["episodes"],
                "run_dir": str(run_dir.relative_to(root)),
            }
        )
        configs.append({k: rec[k] for k in ("run", "scenario", "hyperparameters", "versions")})
        overrides = rec.get("overrides", overrides)
        if fig in ("fig2", "fig5"):
            with open(run_dir / "metrics.csv", newline="", encoding="utf-8") as fh:
                for m in csv.DictReader(fh):
                    curves.append(
                        {
                            "figure": fig,
                            "algo": s.algo,
                            "scheme": s.scheme,
                            "seed": s.seed,
                            "epoch": int(m["epoch"]),
                            # per episode: SAC and DDPG play several an epoch on maisac
                            "cumulative_reward": return_per_episode(m),
                            "mean_sum_rate_mbps": float(m["mean_sum_rate_mbps"]),
                            "sensing_ok_frac": float(m["sensing_ok_frac"]),
                        }
                    )
    paths = {"csv": root / f"{fig}.csv", "json": root / f"{fig}.json", "png": root / f"{fig}.png"}
    _write_csv(paths["csv"], rows)
    if curves:
        paths["curves"] = root / f"{fig}_curves.csv"
        _write_csv(paths["curves"], curves)
    if fig == "fig4":
        traj = []
        for s in specs:
            traj_csv = _run_root(root, profile, variant) / serving.get(s.name, s).name
            traj_csv = traj_csv / "trajectory.csv"
            with open(traj_csv, encoding="utf-8") as fh:
                traj += [{"seed": s.seed, **r} for r in csv.DictReader(fh)]
        paths["trajectory"] = root / f"{fig}_trajectory.csv"
        _write_csv(paths["trajectory"], traj)
    _write_json(
        paths["json"],
        {
            "figure": fig,
            "title": FIGURES[fig],
            "profile": profile,
            "overrides": overrides,
            "seeds": seeds,
            "eval_seed": EVAL_SEED,
            "runs": configs,
            "versions": _versions(),
        },
    )
    plot_figure(fig, root)
    return paths


# ----------------------------------------------------------------------------- plotting
def _read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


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
    return (
        f"beams {cfg['beam_action']}, power {cfg['power_action']}, flight {flight}, "
        f"antennas {cfg['antenna_action']}"
    )


def loop_label(runs: list[dict[str, Any]]) -> str:
    """SAC's and DDPG's epoch in a few words, for figure titles, e.g. ``"SAC, DDPG: 4 episodes an
    epoch"``, with ``", played at once"`` under ``collect_batched``, from the first run of each
    in ``runs`` (a figure JSON's records: run name, hyperparameters); "" if there is none (PPO
    and CMA-ES play one episode an epoch). A record from before the field had one episode."""
    labels: dict[str, str] = {}
    for record in runs:
        algo, hp = str(record.get("run", "")).split("-")[0], record.get("hyperparameters")
        if algo in ("sac", "ddpg") and algo not in labels and isinstance(hp, dict):
            n = int(hp.get("episodes_per_epoch", 1))
            label = f"{n} episode{'' if n == 1 else 's'} an epoch"
            labels[algo] = label + (", played at once" if hp.get("collect_batched") else "")
    if len(set(labels.values())) == 1:
        return f"{', '.join(a.upper() for a in labels)}: {next(iter(labels.values()))}"
    return "; ".join(f"{a.upper()}: {label}" for a, label in labels.items())


def plot_figure(fig: str, root: str | os.PathLike) -> Path:
    """Draw ``root/FIG.png`` from ``root/FIG*.csv`` only (mean over seeds, +-1 s.d. band/bars)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    root = Path(root)
    f = plt.figure(figsize=(6.4, 4.4))
    if fig in ("fig2", "fig5"):
        ax = f.add_subplot()
        rows = _read_csv(root / f"{fig}_curves.csv")
        key = "scheme" if fig == "fig2" else "algo"
        ycol = "mean_sum_rate_mbps" if fig == "fig2" else "cumulative_reward"
        for name in dict.fromkeys(r[key] for r in rows):
            sub = [r for r in rows if r[key] == name]
            by_seed: dict[str, dict[int, float]] = {}
            for r in sub:
                by_seed.setdefault(r["seed"], {})[int(r["epoch"])] = float(r[ycol])
            epochs = sorted(set.intersection(*(set(d) for d in by_seed.values())))
            _band(ax, epochs, [[d[e] for e in epochs] for d in by_seed.values()], name)
        ax.set_xlabel("epoch")
        ax.set_ylabel(
            "sum rate per slot (Mbit/s)" if fig == "fig2" else "cumulative reward per episode"
        )
        ax.legend()
    elif fig == "fig4":
        ax = f.add_subplot(projection="3d")
        rows = _read_csv(root / "fig4_trajectory.csv")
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
    else:
        ax = f.add_subplot()
        rows = _read_csv(root / f"{fig}.csv")
        groups = dict.fromkeys((r["algo"], r["scheme"]) for r in rows)
        for algo, scheme in groups:
            sub = [r for r in rows if r["algo"] == algo and r["scheme"] == scheme]
            xs = sorted({float(r["value"]) for r in sub})
            vals = [
                [float(r["mean_sum_rate_mbps"]) for r in sub if float(r["value"]) == x] for x in xs
            ]
            m = [float(np.mean(v)) for v in vals]
            sd = [float(np.std(v, ddof=1)) if len(v) > 1 else 0.0 for v in vals]
            label = "heuristic" if algo == "heuristic" else f"{scheme} ({algo.upper()})"
            ax.errorbar(xs, m, yerr=sd, marker="o", capsize=3, label=label)
        xlabel = {"fig3": "antennas M", "fig6": "users K_c", "fig7": "Gamma_thr (dB)"}[fig]
        ax.set_xlabel(xlabel)
        ax.set_ylabel("mean sum rate per slot (Mbit/s)")
        ax.legend()
    seeds = sorted({r["seed"] for r in _read_csv(root / f"{fig}.csv")})
    if fig == "fig4":
        seeds = [seed]  # one episode is drawn: the first seed's
    first = _read_csv(root / f"{fig}.csv")[0]
    profile = first["profile"] + (f", {first['variant']}" if first.get("variant") else "")
    title = FIGURES[fig].split(":")[0]
    reading = ""
    meta = root / f"{fig}.json"
    if meta.is_file():  # the runs' scenario names the reading
        runs = json.loads(meta.read_text(encoding="utf-8")).get("runs") or [{}]
        reading = "\n" + reading_label(runs[0].get("scenario") or {})
        loop = loop_label(runs)
        reading += f"\n{loop}" if loop else ""
    ax.set_title(
        f"{fig}: {title}\n(profile {profile}, seeds {', '.join(seeds)}){reading}", fontsize=9
    )
    f.tight_layout()
    path = root / f"{fig}.png"
    f.savefig(path, dpi=120)
    plt.close(f)
    return path


# ----------------------------------------------------------------------------- fig3 at the optimum
OPTIMUM_FIGURE = "fig3-optimum"
OPTIMUM_TITLE = "MA gain at the per-slot optimum vs number of antennas M (scheme1 vs scheme2)"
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
    from dataclasses import asdict

    from maisac.optimise import OptimiserSettings

    if profile not in OPTIMUM_PROFILES:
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
    root = make_folder(out, "out")
    with run_folder_lock(root):  # one measurement per folder (a second is refused)
        return _measure_optimum(root, profile, prof, base, settings, jobs)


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
        "versions": _versions(),
    }
    done: set[tuple[int, int]] = set()
    if raw_path.exists():
        old = json.loads(meta_path.read_text(encoding="utf-8")) if meta_path.exists() else {}
        keys = ("scenario", "settings", "antennas", "episodes", "slots")
        same = all(old.get(k) == meta[k] for k in keys)
        if not same:
            raise ValueError(
                f"{raw_path}: holds a measurement of other slots, scenario or optimiser settings "
                f"(see {meta_path}); give this one its own --out"
            )
        rows = _read_csv(raw_path)
        for n_ant, ep in {(int(r["n_antennas"]), int(r["episode"])) for r in rows}:
            got = [r for r in rows if int(r["n_antennas"]) == n_ant and int(r["episode"]) == ep]
            if len(got) == len(prof.slots) * 4:
                done.add((n_ant, ep))
        kept = [r for r in rows if (int(r["n_antennas"]), int(r["episode"])) in done]
        if len(kept) < len(rows):  # a task is appended whole: only a torn last write is dropped
            if kept:
                _write_csv(raw_path, kept)
            else:
                raw_path.unlink()
    _write_json(meta_path, meta)
    tasks = [(m, ep) for m in prof.antennas for ep in meta["episodes"] if (m, ep) not in done]
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(tasks) or 1))
    _log(
        f"{OPTIMUM_FIGURE}: {len(prof.antennas) * prof.episodes} (M, episode) tasks of "
        f"{len(prof.slots)} slots, {len(prof.antennas) * prof.episodes - len(tasks)} already "
        f"done, {jobs} process(es)"
    )
    t0 = time.perf_counter()

    def append(rows: list[dict[str, Any]]) -> None:
        new = not raw_path.exists() or raw_path.stat().st_size == 0
        with open(raw_path, "a", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=_SLOT_FIELDS)
            if new:
                w.writeheader()
            w.writerows(rows)

    def args(m: int, ep: int):
        return (base.replace(n_antennas=m).to_dict(), ep, list(prof.slots), settings)

    if tasks and jobs > 1:
        with _worker_pool(jobs) as pool:
            futures = {pool.submit(_optimum_task, *args(m, ep)): (m, ep) for m, ep in tasks}
            for i, fut in enumerate(as_completed(futures), 1):
                append(fut.result())
                m, ep = futures[fut]
                _log(f"  [{i}/{len(tasks)}] M={m} episode {ep} ({time.perf_counter() - t0:.0f} s)")
    else:
        for i, (m, ep) in enumerate(tasks, 1):
            append(_optimum_task(*args(m, ep)))
            _log(f"  [{i}/{len(tasks)}] M={m} episode {ep} ({time.perf_counter() - t0:.0f} s)")
    return summarise_optimum(root)


def summarise_optimum(root: str | os.PathLike) -> dict[str, Path]:
    """``fig3-optimum.csv`` and ``.png`` from ``fig3-optimum_slots.csv`` alone."""
    from maisac.optimise import ARRANGEMENTS

    root = Path(root)
    rows = _read_csv(root / f"{OPTIMUM_FIGURE}_slots.csv")
    table = []
    for m in sorted({int(r["n_antennas"]) for r in rows}):
        at_m = [r for r in rows if int(r["n_antennas"]) == m]
        key = lambda r: (r["episode"], r["slot"])  # noqa: E731
        by = {a: {key(r): r for r in at_m if r["arrangement"] == a} for a in ARRANGEMENTS}
        slots = sorted(by["ma"])
        ma_ge_fa = np.mean(
            [float(by["ma"][k]["reward"]) >= float(by["fa"][k]["reward"]) - 1e-9 for k in slots]
        )
        for a in ARRANGEMENTS:
            rec: dict[str, Any] = {"n_antennas": m, "arrangement": a, "slots": len(slots)}
            for col in ("sum_rate_mbps", "sensing_ok", "reward", "objective", "seconds"):
                v = np.array([float(by[a][k][col]) for k in slots])
                rec[f"{col}_mean"] = float(v.mean())
                rec[f"{col}_sd"] = float(v.std(ddof=1)) if len(v) > 1 else 0.0
            # paired, slot by slot: this arrangement's sum rate over FA's on the same slot
            ratio = np.array(
                [
                    float(by[a][k]["sum_rate_mbps"]) / float(by["fa"][k]["sum_rate_mbps"])
                    for k in slots
                ]
            )
            rec["sum_rate_over_fa_mean"] = float(ratio.mean())
            rec["sum_rate_over_fa_sd"] = float(ratio.std(ddof=1)) if len(ratio) > 1 else 0.0
            rec["ma_reward_ge_fa_frac"] = float(ma_ge_fa)
            table.append(rec)
    paths = {
        "csv": root / f"{OPTIMUM_FIGURE}.csv",
        "slots": root / f"{OPTIMUM_FIGURE}_slots.csv",
        "json": root / f"{OPTIMUM_FIGURE}.json",
        "png": root / f"{OPTIMUM_FIGURE}.png",
    }
    _write_csv(paths["csv"], table)
    plot_optimum(root)
    return paths


def plot_optimum(root: str | os.PathLike) -> Path:
    """Draw ``fig3-optimum.png`` from ``fig3-optimum.csv``: sum rate and sensing against M."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    root = Path(root)
    rows = _read_csv(root / f"{OPTIMUM_FIGURE}.csv")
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
