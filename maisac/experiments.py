"""The paper's experiments (Section IV, model.md §9): one command per figure, raw numbers, plots.

``maisac reproduce FIG --profile {smoke,quick,paper} --seeds 0 1 2`` runs what figure FIG needs,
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

import csv
import json
import os
import sys
import time
from collections.abc import Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from maisac.config import SCHEMES, ScenarioConfig

__all__ = [
    "FIGURES",
    "PROFILES",
    "Profile",
    "RunSpec",
    "figure_runs",
    "run_one",
    "reproduce",
    "plot_figure",
    "BACKENDS",
    "RunsFailed",
]

EVAL_SEED = 10_000
BACKENDS = ("local", "ray")
"""Where `reproduce` runs a figure's runs: local processes (``jobs``) or Ray tasks
(`maisac.ray_backend`, the optional extra ``maisac[ray]``)."""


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
class Profile:
    """How long a figure's runs train and how many episodes evaluate them."""

    epochs: int
    eval_episodes: int
    scenario: tuple[tuple[str, Any], ...] = ()
    """Scenario overrides (e.g. shorter episodes for smoke)."""
    hyperparameters: tuple[tuple[str, Any], ...] = ()
    """Hyperparameter overrides, applied where the learner's config has the field."""


PROFILES: dict[str, Profile] = {
    # Seconds: tiny networks and episodes; checks the plumbing, not the learning.
    "smoke": Profile(
        epochs=2,
        eval_episodes=1,
        scenario=(("episode_slots", 6),),
        hyperparameters=(
            ("hidden", (16, 16)),
            ("batch_size", 8),
            ("learning_starts", 4),
            ("buffer_size", 1000),
            ("popsize", 2),
            ("rollout_steps", 6),
            ("minibatch_size", 6),
        ),
    ),
    # Minutes per run on a 2-core CPU: 30 episodes of the default scenario. CMA-ES gets 10
    # candidates per generation (3 generations) instead of cma's default 40 (not one generation).
    # 100 evaluation episodes (played at once, seconds): one episode's return ranges over
    # thousands with its random layout, so fewer cannot rank policies (README, Training).
    "quick": Profile(epochs=30, eval_episodes=100, hyperparameters=(("popsize", 10),)),
    # The paper: 1200 epochs (hours per run on a CPU).
    "paper": Profile(epochs=1200, eval_episodes=100),
}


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
    names = {f.name for f in fields(config_cls)}
    hp = task_hyperparameters(algo, MAISAC_ENV_ID)  # the task's defaults, then the profile's
    hp["epochs"] = profile.epochs  # before the overrides, so that --hp epochs=N is honoured
    hp.update({k: v for k, v in profile.hyperparameters if k in names})
    return config_cls(**hp)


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
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str) + "\n", encoding="utf-8")
    os.replace(tmp, path)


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
    import torch

    from maisac.env import MAISACEnv
    from maisac.train import RunConfig, agent_policy, evaluate, train

    torch.set_num_threads(1)
    s_over, hp_over = dict(scenario_overrides or {}), dict(hp_overrides or {})
    base = PROFILES[profile_name]
    profile = Profile(
        base.epochs,
        base.eval_episodes,
        scenario=base.scenario + tuple(s_over.items()),
        hyperparameters=base.hyperparameters + tuple(hp_over.items()),
    )
    out = _run_root(Path(root), profile_name, _variant_name(s_over, hp_over)) / spec.name
    done = out / "eval.json"
    if _is_done(out, profile.eval_episodes):
        return json.loads(done.read_text(encoding="utf-8"))
    out.mkdir(parents=True, exist_ok=True)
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
            env_spec={"id": "maisac/MAISAC-v0", "scenario": scenario.to_dict()},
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


def reproduce(
    fig: str,
    profile: str = "smoke",
    seeds: Iterable[int] = (0,),
    out: str | os.PathLike = "results",
    jobs: int | None = None,
    scenario: dict[str, Any] | None = None,
    hyperparameters: dict[str, Any] | None = None,
    backend: str = "local",
    address: str | None = None,
    max_retries: int | None = None,
    progress_every: float = 30.0,
) -> dict[str, Path]:
    """Run figure ``fig`` at ``profile`` for ``seeds`` under ``out``; write its files and PNG.

    Returns the paths written. ``jobs`` worker processes (default: the CPU count) run the
    independent runs; finished runs are skipped and interrupted ones resume.

    ``scenario`` (ScenarioConfig fields) and ``hyperparameters`` (fields of the figure's
    learners; each learner takes those it has) override the profile for every run of a variant
    of the figure, e.g. ``scenario={"beam_action": "mr_residual"}``. A variant's runs live in
    their own folder, ``OUT/runs/PROFILE+NAME``; its figure files replace those in ``OUT``, so
    give each variant its own ``out`` to keep both.

    ``backend="ray"`` runs them as Ray tasks instead (`maisac.ray_backend.run_on_ray`): on the
    cluster at ``address``, else on a local Ray instance of ``jobs`` CPUs; a task whose worker
    dies is retried up to ``max_retries`` times (default 3) and resumes from its checkpoint; a
    run that raises is reported (`RunsFailed`, after the other runs) and not retried; a progress
    line every ``progress_every`` seconds. ``out`` must then be storage every node mounts.
    """
    scenario, hyperparameters = dict(scenario or {}), dict(hyperparameters or {})
    if profile not in PROFILES:
        raise ValueError(f"profile: must be one of {sorted(PROFILES)}, got {profile!r}")
    seeds = list(seeds)
    if not seeds or any(not isinstance(s, int) or s < 0 for s in seeds):
        raise ValueError(f"seeds: need one or more ints >= 0, got {seeds!r}")
    if backend not in BACKENDS:
        raise ValueError(f"backend: must be one of {list(BACKENDS)}, got {backend!r}")
    if backend != "ray" and (address is not None or max_retries is not None):
        raise ValueError("address and max_retries apply to the ray backend only")
    if backend == "ray":
        from maisac.ray_backend import check_out

        check_out(out)  # before any folder is made: a URI is not a path
    specs = figure_runs(fig, seeds)
    algos = sorted({s.algo for s in specs} - {"heuristic"})
    for algo in algos:
        _hyperparameters(algo, PROFILES[profile])  # fail before any work if a learner is missing
    _check_overrides(fig, scenario, hyperparameters, algos)
    variant = _variant_name(scenario, hyperparameters)
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    runs = _run_root(root, profile, variant)
    if backend == "ray":
        from maisac.ray_backend import DEFAULT_MAX_RETRIES, run_on_ray

        todo = [s for s in specs if not _is_done(runs / s.name, PROFILES[profile].eval_episodes)]
        _log(f"{fig}: {len(specs)} runs, {len(specs) - len(todo)} already done, on Ray")
        if todo:
            run_on_ray(
                fig, todo, profile, root, scenario, hyperparameters, address=address,
                num_cpus=jobs, progress_every=progress_every,
                max_retries=DEFAULT_MAX_RETRIES if max_retries is None else max_retries,
            )  # fmt: skip
        return collect(fig, specs, profile, seeds, root, variant)
    jobs = jobs or os.cpu_count() or 1
    episodes = PROFILES[profile].eval_episodes
    todo = [s for s in specs if not _is_done(runs / s.name, episodes)]
    extra = (scenario, hyperparameters)
    _log(f"{fig}: {len(specs)} runs, {len(specs) - len(todo)} already done, {jobs} process(es)")
    t0 = time.perf_counter()
    if todo and jobs > 1:
        import multiprocessing as mp

        with ProcessPoolExecutor(jobs, mp_context=mp.get_context("spawn")) as pool:
            futures = {pool.submit(run_one, s, profile, str(root), *extra): s for s in todo}
            for i, fut in enumerate(as_completed(futures), 1):
                rec = fut.result()
                _log(f"  [{i}/{len(todo)}] {rec['run']}: {rec['mean_sum_rate_mbps']:.1f} Mbit/s"
                     f" ({time.perf_counter() - t0:.0f} s)")  # fmt: skip
    else:
        for i, s in enumerate(todo, 1):
            rec = run_one(s, profile, root, *extra)
            _log(f"  [{i}/{len(todo)}] {rec['run']}: {rec['mean_sum_rate_mbps']:.1f} Mbit/s"
                 f" ({time.perf_counter() - t0:.0f} s)")  # fmt: skip
    return collect(fig, specs, profile, seeds, root, variant)


def collect(
    fig: str, specs: list[RunSpec], profile: str, seeds: list[int], root: Path, variant: str = ""
):
    """Gather the runs' files into the figure's CSV/JSON files and draw its PNG."""
    rows, curves, configs = [], [], []
    overrides: dict[str, Any] = {}
    for s in specs:
        run_dir = _run_root(root, profile, variant) / s.name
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
                            "cumulative_reward": float(m["cumulative_reward"]),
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
            traj_csv = _run_root(root, profile, variant) / s.name / "trajectory.csv"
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
    beams, power, flight and antennas, e.g. ``"beams slnr, power entity, flight residual x0.25,
    antennas fixed"``. Fields missing from an older record fall back to today's defaults."""
    cfg = ScenarioConfig().to_dict() | dict(scenario)
    flight = cfg["flight_action"]
    if flight == "residual":
        flight += f" x{cfg['flight_residual_scale']:g}"
    return (
        f"beams {cfg['beam_action']}, power {cfg['power_action']}, flight {flight}, "
        f"antennas {cfg['antenna_action']}"
    )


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
        ax.set_ylabel("sum rate per slot (Mbit/s)" if fig == "fig2" else "cumulative reward")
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
    ax.set_title(
        f"{fig}: {title}\n(profile {profile}, seeds {', '.join(seeds)}){reading}", fontsize=9
    )
    f.tight_layout()
    path = root / f"{fig}.png"
    f.savefig(path, dpi=120)
    plt.close(f)
    return path
