"""The ``maisac`` command: ``demo``, ``train``, ``evaluate`` and ``reproduce``.

Examples::

    maisac demo --out runs/demo                # the main job: about 2.5 minutes on a CPU
    maisac reproduce fig2 --profile quick30 --seeds 0 1 2 --out results
    maisac reproduce fig5 --profile quick30 --set gamma_thr_db=15 --out results-15db

    maisac train --profile quick --seed 0 --out runs/quick-proposed-s0
    maisac train --scheme scheme2 --set gamma_thr_db=15 --epochs 300
    maisac train --out runs/quick-proposed-s0 --resume          # continue a stopped run
    maisac train --env Pendulum-v1 --hp lr=3e-4 --epochs 100    # any gymnasium Box-action task
    maisac train --preset none --epochs 100                    # plain SAC on maisac
    maisac evaluate runs/quick-proposed-s0 --episodes 10 --heuristic

Profiles (``--profile``, one table for train and reproduce, `maisac.profiles`): smoke (2
epochs, seconds), quick30 (30 epochs), quick (100 epochs), paper (1200 epochs). ``maisac train``
without ``--profile`` trains `maisac.profiles.DEFAULT_TRAIN_PROFILE`.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import sys
from pathlib import Path
from typing import Any

from maisac.allocator import keep_freed_memory
from maisac.checkpoint import CHECKPOINT_NAME, CheckpointError
from maisac.collect import TrainingDiverged
from maisac.env import ENV_ID as MAISAC_ENV_ID
from maisac.evaluation import agent_policy, evaluate, load_agent
from maisac.presets import ALGORITHMS
from maisac.profiles import DEFAULT_TRAIN_PROFILE, PROFILES
from maisac.results import NOT_MEASURED
from maisac.runfolder import (
    RunFolderError,
    make_folder,
    read_run_json,
    run_folder_lock,
    to_json,
    write_text_atomic,
)
from maisac.tasks import check_device, check_spaces, make_env
from maisac.train import RunConfig, signal_name, stop_on_signals, train


def _int_at_least(low: int):
    """An argparse type: an int >= ``low`` (argparse names the option in its error)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be >= {low}, got {value}")
        return value

    parse.__name__ = f"int >= {low}"
    return parse


_positive = _int_at_least(1)
_non_negative = _int_at_least(0)


def _parse_value(text: str) -> Any:
    """A --set / --hp value: JSON when it parses (numbers, true/false, null, lists), a
    comma-separated list of JSON values, or else the raw string."""
    try:
        return json.loads(text)
    except ValueError:
        pass
    if "," in text:
        return [_parse_value(part) for part in text.split(",")]
    return text


def parse_overrides(pairs: list[str] | None, what: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for pair in pairs or []:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise SystemExit(f"maisac: {what} expects KEY=VALUE, got {pair!r}")
        out[key.strip()] = _parse_value(value.strip())
    return out


def _scenario_file(path: str):
    """``--scenario FILE`` read and validated; errors name the option and the file."""
    from maisac.config import ScenarioConfig

    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        reason = getattr(exc, "strerror", None) or exc
        raise ValueError(f"--scenario: cannot read {path}: {reason}") from exc
    try:
        data = json.loads(text)
    except ValueError as exc:
        raise ValueError(f"--scenario {path}: not JSON ({exc})") from exc
    try:
        return ScenarioConfig.from_dict(data)
    except ValueError as exc:
        raise ValueError(f"--scenario {path}: {exc}") from exc


def build_scenario(
    args: argparse.Namespace, profile_scenario: dict[str, Any], saved: dict[str, Any] | None = None
):
    """ScenarioConfig from: defaults < --profile (or a resumed run's ``saved`` scenario) <
    --scenario FILE < --scheme < --set."""
    from maisac.config import ScenarioConfig

    config = _scenario_file(args.scenario) if args.scenario else None
    if config is None and saved is not None:
        config = ScenarioConfig.from_saved(saved)
    if config is None:
        config = ScenarioConfig().replace(**profile_scenario)
    if args.scheme is not None:
        config = config.replace(scheme=args.scheme)
    overrides = parse_overrides(args.set, "--set")
    try:
        return config.replace(**overrides) if overrides else config
    except ValueError as exc:
        raise ValueError(f"--set: {exc}") from exc


def _preset(args: argparse.Namespace, saved: dict[str, Any] | None) -> str | None:
    """The preset of the run (`maisac.presets`): ``--preset`` (``none``: none), else a resumed
    run's own (a run from before presets: its task's, which its settings hold), else the task's
    (``maisac`` on maisac/MAISAC-v0)."""
    from maisac.presets import PRESETS, task_preset

    given = None if args.preset in (None, "none") else args.preset
    if given is not None and given not in PRESETS:
        raise ValueError(f"--preset: must be one of {sorted(PRESETS)} or none, got {given!r}")
    if saved is None:
        return given if args.preset is not None else task_preset(args.env)
    own = saved.get("preset", task_preset(args.env))
    if args.preset is not None and given != own:
        raise ValueError(
            f"--preset: the run in {args.out} was trained with preset {own!r}; resume it with "
            "that one (or leave --preset out)"
        )
    return own


def _preset_help() -> str:
    from maisac.presets import PRESETS

    return "; ".join(f"{name}: {p.summary}" for name, p in PRESETS.items())


def _hyperparameters(
    args: argparse.Namespace, profile_hp: dict[str, Any], preset: str | None, saved: bool
):
    """The learner's config (`maisac.presets.learner_config`): its defaults < the ``preset`` <
    the profile's budget (a resumed run's own settings when ``saved``) < --hp, --epochs."""
    from maisac.presets import learner_config

    overrides = parse_overrides(args.hp, "--hp")
    if args.epochs is not None:
        overrides["epochs"] = args.epochs
    config_cls, _ = ALGORITHMS[args.algo]
    if saved:  # a resumed run's settings, written by an older maisac too
        try:
            profile_hp = config_cls.from_saved(profile_hp, args.env == MAISAC_ENV_ID).to_dict()
        except (TypeError, ValueError) as exc:
            raise RunFolderError(f"{Path(args.out) / 'run.json'}: hyperparameters: {exc}") from exc
    try:
        return learner_config(args.algo, preset, profile_hp, overrides)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"--hp: {exc}") from exc


def _saved_settings(args: argparse.Namespace) -> dict[str, Any] | None:
    """For --resume: the run.json of --out, whose settings are the defaults of this call; a run
    folder without one, or with a damaged one, is an error naming the file."""
    if not args.resume:
        return None
    if args.out is None:
        raise ValueError("--resume needs --out, the folder of the run to continue")
    out = Path(args.out)
    if not out.is_dir() or not any((out / n).exists() for n in (CHECKPOINT_NAME, "run.json")):
        raise CheckpointError(
            f"no checkpoint at {out / CHECKPOINT_NAME}: no run to resume in {out}"
        )
    saved = read_run_json(out)
    if saved["algorithm"] not in ALGORITHMS:
        raise RunFolderError(
            f"{out / 'run.json'} is damaged: algorithm {saved['algorithm']!r} is not one of "
            f"{sorted(ALGORITHMS)}"
        )
    return saved


def _last_row(path: Path) -> dict[str, Any]:
    """The last row of a metrics.csv, numbers parsed (empty: None)."""
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
    except OSError:
        return {}
    if not rows:
        return {}
    ints = {"epoch", "env_steps", "updates", "episodes"}
    return {
        k: None if v in ("", None) else int(v) if k in ints else float(v)
        for k, v in rows[-1].items()
    }


def _cmd_train(args: argparse.Namespace) -> int:
    with contextlib.ExitStack() as stack:
        if args.resume and args.out is not None and Path(args.out).is_dir():
            stack.enter_context(run_folder_lock(args.out))  # before run.json is read
        return _train_command(args)


def _train_defaults(args: argparse.Namespace, saved: dict[str, Any] | None):
    """Fill ``args.algo``, ``args.env`` and ``args.seed`` (the resumed run's, else the defaults)
    and return the profile's name, the profile, and its hyperparameters and scenario (a resumed
    run without --profile: its saved hyperparameters, and no scenario overrides)."""
    if saved is not None:
        args.algo = args.algo or saved["algorithm"]
        args.seed = saved["seed"] if args.seed is None else args.seed
        args.env = args.env or saved["env"]["id"]
    args.algo, args.env = args.algo or "sac", args.env or MAISAC_ENV_ID
    args.seed = 0 if args.seed is None else args.seed
    profile_name = args.profile or DEFAULT_TRAIN_PROFILE
    profile = PROFILES[profile_name]
    profile_hp = {**dict(profile.hyperparameters), "epochs": profile.epochs}
    profile_scenario = dict(profile.scenario)
    if saved is not None and args.profile is None:
        profile_hp, profile_scenario = dict(saved["hyperparameters"]), {}
    return profile_name, profile, profile_hp, profile_scenario


def _train_env_spec(args, saved, profile_scenario) -> tuple[dict[str, Any], str]:
    """The environment's spec (maisac: with the scenario built from the options) and the label
    that names the default output folder."""
    if args.env != MAISAC_ENV_ID:
        return {"id": args.env}, args.env.replace("/", "-")
    saved_scenario = None if saved is None else saved["env"].get("scenario")
    if saved_scenario is not None:
        from maisac.config import ScenarioConfig

        try:
            ScenarioConfig.from_saved(saved_scenario)
        except ValueError as exc:
            where = Path(args.out) / "run.json"
            raise RunFolderError(f"{where} is damaged: env.scenario: {exc}") from exc
    scenario = build_scenario(args, profile_scenario, saved_scenario)
    return {"id": MAISAC_ENV_ID, "scenario": scenario.to_dict()}, scenario.scheme


def _train_run_config(args, saved, profile, out: str) -> RunConfig:
    """The run's settings: given now, else the resumed run's own, else the defaults."""
    saved_run = {} if saved is None else saved.get("run", {})
    defaults = {
        "checkpoint_every": 10,
        "threads": 1,
        "eval_every": profile.eval_every if args.env == MAISAC_ENV_ID else 10,
        "eval_episodes": profile.eval_episodes if args.env == MAISAC_ENV_ID else 10,
    }
    chosen = {
        k: getattr(args, k) if getattr(args, k) is not None else saved_run.get(k, v)
        for k, v in defaults.items()
    }
    try:
        return RunConfig(
            seed=args.seed, out_dir=out, device=args.device, progress=not args.quiet, **chosen
        )
    except (TypeError, ValueError) as exc:  # the options are checked: a saved setting is bad
        raise RunFolderError(f"{Path(out) / 'run.json'} is damaged: run: {exc}") from exc


def _train_command(args: argparse.Namespace) -> int:
    # Defaults: the saved run's settings when resuming (so `--out DIR --resume` is enough, and
    # an option given now that contradicts the checkpoint is reported by train()), else these.
    saved = _saved_settings(args)
    profile_name, profile, profile_hp, profile_scenario = _train_defaults(args, saved)
    if args.env != MAISAC_ENV_ID and (args.scheme or args.scenario or args.set):
        raise ValueError("--scheme, --scenario and --set apply only to the maisac environment")
    try:
        check_device(args.device)
    except ValueError as exc:
        raise ValueError(f"--{exc}") from exc
    if args.env_device is not None:
        try:
            check_device(args.env_device)
        except ValueError as exc:
            raise ValueError(f"--env-{exc}") from exc
    preset = _preset(args, saved)
    cfg = _hyperparameters(args, profile_hp, preset, saved is not None and args.profile is None)
    env_spec, label = _train_env_spec(args, saved, profile_scenario)
    out = args.out or str(Path("runs") / f"{label}-{args.algo}-{profile_name}-seed{args.seed}")
    run = _train_run_config(args, saved, profile, out)
    env_device = args.env_device or (args.device if args.env == MAISAC_ENV_ID else "cpu")
    try:
        env = make_env(env_spec, device=env_device)
        check_spaces(env)
    except ValueError as exc:
        raise ValueError(f"--env: {exc}") from exc
    make_folder(out, "--out")
    command = ["maisac", *sys.argv[1:]] if args.argv is None else ["maisac", *args.argv]
    with stop_on_signals() as stop:  # SIGINT, SIGTERM: stop after the epoch in progress
        result = train(
            env,
            cfg,
            run,
            algorithm=args.algo,
            preset=preset,
            env_spec=env_spec,
            resume=args.resume,
            overwrite=args.force,
            command=command,
            stop=stop,
        )
    if result.stopped is not None:
        line = _stopped_line(out, result.epochs_done, cfg.epochs, result.stopped)
        print(("\n" if sys.stderr.isatty() else "") + line, file=sys.stderr)
        return 128 + result.stopped
    if result.metrics:
        last = result.metrics[-1]
    else:
        last = _last_row(Path(out) / "metrics.csv")
        print(
            f"maisac train: the run in {out} is already at epoch {result.epochs_done} of "
            f"{cfg.epochs}; nothing to train (--epochs N to extend it)",
            file=sys.stderr,
        )
    summary = {
        "out_dir": out,
        "epochs": result.epochs_done,
        "last_epoch": {k: v for k, v in last.items() if not k.endswith("_s")},
    }
    print(to_json(summary, missing=True, indent=2, default=str))
    return 0


def _stopped_line(out: str, done: int, epochs: int, signum: int) -> str:
    """What a run stopped by a signal says: where it stopped and how it goes on."""
    name = signal_name(signum)
    if done == 0:
        return (
            f"maisac train: stopped by {name} before epoch 1 ended: no checkpoint; start the run "
            f"in {out} afresh (--force)"
        )
    return (
        f"maisac train: stopped by {name} after epoch {done} of {epochs}: "
        f"{Path(out) / CHECKPOINT_NAME} holds epoch {done}, as metrics.csv does; "
        f"'maisac train --out {out} --resume' continues it (exit status {128 + signum})"
    )


def _evaluation_env(args: argparse.Namespace, meta: dict[str, Any], ckpt_path):
    """The environment to evaluate on: the checkpoint's, with ``--set``'s changes; its spec. A
    scenario of other observation or action sizes than the policy's is refused."""
    env_spec = dict(meta["env"])
    overrides = parse_overrides(args.set, "--set")
    if overrides:
        if env_spec["id"] != MAISAC_ENV_ID:
            raise ValueError("--set applies only to the maisac environment")
        env_spec["scenario"] = {**env_spec["scenario"], **overrides}
    try:
        device = args.device if env_spec["id"] == MAISAC_ENV_ID else "cpu"
        env = make_env(env_spec, device=device)
    except ValueError as exc:
        raise ValueError(f"--set: {exc}" if overrides else str(exc)) from exc
    sizes = (int(env.observation_space.shape[0]), int(env.action_space.shape[0]))
    if sizes != (meta["obs_dim"], meta["act_dim"]):
        raise ValueError(
            f"--set {' '.join(f'{k}={v}' for k, v in overrides.items())}: this scenario has "
            f"{sizes[0]} observations and {sizes[1]} actions, the policy of {ckpt_path} was "
            f"trained on {meta['obs_dim']} and {meta['act_dim']}; evaluate it on a scenario of "
            "the same sizes"
        )
    return env, env_spec


def _evaluation_policies(args, agent, env, algorithm: str, env_id: str) -> dict[str, Any]:
    """The policies to evaluate, by name: the checkpoint's, and those the options ask for."""
    policies = {algorithm: agent_policy(agent, env.action_space)}
    if args.heuristic:
        if not hasattr(env.unwrapped, "heuristic_action"):
            raise ValueError("--heuristic needs an environment with heuristic_action()")
        policies["heuristic"] = lambda obs, e: e.unwrapped.heuristic_action()
    if args.random:
        policies["random"] = lambda obs, e: e.action_space.sample()
        env.action_space.seed(args.seed)
    if args.mr_heuristic and env_id != MAISAC_ENV_ID:
        raise ValueError("--mr-heuristic applies only to the maisac environment")
    if args.record and env_id != MAISAC_ENV_ID:
        raise ValueError("--record applies only to the maisac environment")
    return policies


def _write_evaluation(args, results: dict[str, Any], env, agent_act) -> list[str]:
    """The recording and the JSON file the options ask for, after the results are printed; the
    errors of the paths that could not be written."""
    errors = []
    if args.record:
        from maisac.record import record_episode

        try:
            results["recording"] = record_episode(
                env, lambda obs: agent_act(obs, env), args.record, seed=args.seed
            )
        except (ValueError, OSError) as exc:
            errors.append(f"--record: {exc}")
    missing = (*NOT_MEASURED, "sensing_satisfaction")
    text = to_json(results, missing=missing, indent=2, default=str)
    print(text)
    if args.json:
        try:
            write_text_atomic(args.json, text + "\n", fsync=True)  # whole or not at all
        except OSError as exc:
            errors.append(f"--json: cannot write {args.json}: {exc.strerror or exc}")
    return errors


def _cmd_evaluate(args: argparse.Namespace) -> int:
    import torch

    torch.set_num_threads(args.threads)
    try:
        check_device(args.device)
    except ValueError as exc:
        raise ValueError(f"--{exc}") from exc
    agent, state, ckpt_path = load_agent(args.run, device=args.device)
    meta = state["meta"]
    env, env_spec = _evaluation_env(args, meta, ckpt_path)
    policies = _evaluation_policies(args, agent, env, meta["algorithm"], env_spec["id"])
    results: dict[str, Any] = {"checkpoint": str(ckpt_path), "epoch": state["epoch"]}
    for name, policy in policies.items():
        results[name] = evaluate(env, policy, episodes=args.episodes, seed=args.seed)
    if args.mr_heuristic:
        from maisac.config import ScenarioConfig

        # free beams cannot fly the ascent: the maximum-ratio heuristic flies the heuristic's
        mr = ScenarioConfig.from_dict(env_spec["scenario"]).with_beams("absolute")
        mr_env = make_env({**env_spec, "scenario": mr.to_dict()}, device=args.device)
        results["heuristic_mr"] = evaluate(
            mr_env, lambda obs, e: e.unwrapped.heuristic_action(), args.episodes, args.seed
        )
    # Writing files comes last: a path that cannot be written is reported after the results.
    errors = _write_evaluation(args, results, env, policies[meta["algorithm"]])
    for err in errors:
        print(f"maisac evaluate: error: {err} (the results are printed above)", file=sys.stderr)
    return 2 if errors else 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from maisac.demo import run_demo, verdict

    summary = run_demo(
        args.out,
        epochs=args.epochs,
        seed=args.seed,
        eval_episodes=args.episodes,
        resume=args.resume,
        force=args.force,
        progress=not args.quiet,
        scenario_overrides=parse_overrides(args.set, "--set"),
    )
    print(to_json(summary, missing=NOT_MEASURED, indent=2))
    print(verdict(summary), file=sys.stderr)
    print(f"view the episode with: rerun {summary['files']['recording']}", file=sys.stderr)
    return 0


def _reproduce_dry_run(args, figs: list[str], trained: list[str], overrides) -> int:
    """--dry-run: the runs the figures need, which are done, and the CPU hours left."""
    from maisac.experiments import OPTIMUM_FIGURE
    from maisac.plan import format_plan, plan

    if trained:
        runs = plan(trained, args.profile, args.seeds, args.out, **overrides)
        print(format_plan(runs, args.profile, args.seeds))
    if OPTIMUM_FIGURE in figs:
        print(
            f"{OPTIMUM_FIGURE}: no training runs; the per-slot optimiser on its profile's "
            "slots, in local processes (docs/results.md, MA at the optimum, for its wall time)"
        )
    return 0


def _reproduce_all_on_ray(args, trained: list[str], overrides) -> list[str]:
    """Every trained figure's runs at once on Ray (each figure is collected after); the
    figures that lost a run and are not drawn."""
    from maisac.experiments import RunsFailed, figure_runs
    from maisac.ray_backend import DEFAULT_MAX_RETRIES, run_figures

    failed_runs = set()
    try:
        run_figures(
            trained,
            args.profile,
            args.seeds,
            args.out,
            **overrides,
            address=args.address,
            num_cpus=args.jobs,
            max_retries=DEFAULT_MAX_RETRIES if args.max_retries is None else args.max_retries,
        )
    except RunsFailed as exc:
        print(f"maisac reproduce: error: {exc}", file=sys.stderr)
        failed_runs = set(exc.failures)
    failed = [f for f in trained if {s.name for s in figure_runs(f, args.seeds)} & failed_runs]
    if failed:
        print(f"maisac reproduce: not drawn: {', '.join(failed)}", file=sys.stderr)
    return failed


def _reproduce_figure(args, fig: str, overrides) -> dict[str, Any]:
    """One figure's runs (local processes or Ray) and files; the paths written."""
    from maisac.experiments import OPTIMUM_FIGURE, reproduce, reproduce_optimum

    if fig == OPTIMUM_FIGURE:
        if args.backend == "ray":
            print(f"{OPTIMUM_FIGURE}: runs in local processes, not on Ray", file=sys.stderr)
        if args.device != "cpu":
            print(f"{OPTIMUM_FIGURE}: runs on the CPU, not on {args.device}", file=sys.stderr)
        return reproduce_optimum(
            args.profile, args.out, jobs=args.jobs, scenario=overrides["scenario"]
        )
    try:
        if args.backend == "ray":
            from maisac.ray_backend import reproduce as reproduce_on_ray

            return reproduce_on_ray(
                fig, args.profile, args.seeds, args.out, jobs=args.jobs, **overrides,
                address=args.address, max_retries=args.max_retries,
            )  # fmt: skip
        return reproduce(
            fig, args.profile, args.seeds, args.out, jobs=args.jobs, device=args.device, **overrides
        )
    except ValueError as exc:  # name the option: reproduce()'s arguments are `out`, `device`
        text = str(exc)
        named = text.startswith(("out: ", "device: "))
        raise ValueError("--" + text if named else text) from exc


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from maisac.experiments import FIGURES, OPTIMUM_FIGURE, RunsFailed, check_output_folder

    figs = [*sorted(FIGURES), OPTIMUM_FIGURE] if args.figure == "all" else [args.figure]
    trained = [f for f in figs if f != OPTIMUM_FIGURE]  # the optimum figure trains nothing
    if args.backend != "ray" and (args.address is not None or args.max_retries is not None):
        raise ValueError("--address and --max-retries apply to --backend ray only")
    try:
        check_device(args.device)
    except ValueError as exc:
        raise ValueError(f"--{exc}") from exc
    if args.backend == "ray" and args.device != "cpu":
        raise ValueError("--device applies to the local processes only (--backend local)")
    if OPTIMUM_FIGURE in figs and args.hp:
        raise ValueError(f"--hp: {OPTIMUM_FIGURE} trains no learner")
    overrides = {
        "scenario": parse_overrides(args.set, "--set"),
        "hyperparameters": parse_overrides(args.hp, "--hp"),
    }
    if args.dry_run:
        return _reproduce_dry_run(args, figs, trained, overrides)
    try:
        check_output_folder(args.out)  # before any figure's work, on any backend
    except ValueError as exc:
        raise ValueError(f"--{exc}") from exc
    failed = []
    if args.backend == "ray" and len(trained) > 1:  # every figure's runs at once, then each
        failed = _reproduce_all_on_ray(args, trained, overrides)
    for fig in figs:
        if fig in failed:
            continue
        try:
            paths = _reproduce_figure(args, fig, overrides)
        except RunsFailed as exc:  # the other figures still run (on a cluster: hours of work)
            print(f"maisac reproduce: error: {exc}", file=sys.stderr)
            failed.append(fig)
            continue
        print(json.dumps({fig: {k: str(v) for k, v in paths.items()}}))
    return 2 if failed else 0


def _profile_help() -> str:
    return "; ".join(f"{name}: {p.summary}" for name, p in PROFILES.items())


# ----------------------------------------------------------------------------- the parser
def _add_set(p: argparse.ArgumentParser, what: str) -> None:
    """``--set KEY=VALUE`` (repeatable), one ScenarioConfig field; ``what`` says what it does in
    this command."""
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help=what)


def _add_hp(p: argparse.ArgumentParser, what: str) -> None:
    """``--hp KEY=VALUE`` (repeatable), one hyperparameter of the learner(s)."""
    p.add_argument("--hp", action="append", metavar="KEY=VALUE", help=what)


def _add_scenario_options(p: argparse.ArgumentParser) -> None:
    """The scenario of a new run: --scheme, --scenario FILE and --set (`build_scenario`)."""
    from maisac.config import SCHEMES

    p.add_argument(
        "--scheme",
        choices=SCHEMES,
        help="scheme of model.md §8 (default: the scenario's, 'proposed')",
    )
    p.add_argument(
        "--scenario",
        metavar="FILE",
        help="scenario JSON (ScenarioConfig.from_json; a run's scenario.json works)",
    )
    _add_set(p, "override one ScenarioConfig field, e.g. --set gamma_thr_db=15 (repeatable)")


def _add_quiet(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quiet", action="store_true", help="no progress line on stderr")


def _add_demo_parser(sub) -> None:
    d = sub.add_parser(
        "demo",
        help="short SAC run on the default scenario: metrics, curve.png, episode.rrd",
        description="The main job on small defaults: train SAC on the default scenario for a "
        "few epochs (progress on stderr), evaluate it and the heuristic on the same episodes, "
        "draw the learning curve (curve.png) and write a Rerun recording of one evaluated "
        "episode (episode.rrd; view with `rerun FILE`). Prints a JSON summary, and on stderr "
        "whether the trained policy beat the heuristic.",
    )
    d.add_argument("--out", default="runs/demo", metavar="DIR", help="output folder")
    d.add_argument("--epochs", type=_positive, default=10, help="training epochs (default: 10)")
    d.add_argument("--seed", type=_non_negative, default=0, help="run seed (default: 0)")
    d.add_argument(
        "--episodes",
        type=_positive,
        default=100,
        help="evaluation episodes per policy, the same for both, played at once (default: 100: "
        "one episode's return ranges over hundreds with its random layout, so a few cannot "
        "rank two policies)",
    )
    _add_set(d, "override one ScenarioConfig field, e.g. --set episode_slots=50 (repeatable)")
    d.add_argument(
        "--resume",
        action="store_true",
        help="continue a stopped demo in --out (the default when --out holds one: a finished "
        "demo is shown again, an unfinished one continued, one of other settings refused)",
    )
    d.add_argument("--force", action="store_true", help="start afresh in a used folder")
    _add_quiet(d)
    d.set_defaults(func=_cmd_demo)


def _add_backend_options(r: argparse.ArgumentParser) -> None:
    """Where reproduce runs its runs: --backend, and Ray's --address and --max-retries."""
    from maisac.experiments import BACKENDS

    r.add_argument(
        "--backend",
        choices=BACKENDS,
        default="local",
        help="local: --jobs processes on this machine (default); ray: one Ray task (one CPU) "
        "per run on the cluster at --address, or on a local Ray instance of --jobs CPUs; a run "
        "whose worker or node dies is retried and resumes from its checkpoint (needs "
        'pip install "maisac[ray]"; --out must be a path every node mounts)',
    )
    r.add_argument(
        "--address",
        metavar="ADDR",
        help="with --backend ray: the cluster to join, run on one of its nodes (auto, HOST:6379; "
        "default: start a local Ray instance)",
    )
    r.add_argument(
        "--max-retries",
        type=int,
        metavar="N",
        help="with --backend ray: retries of a run whose worker or node died (default: 3); a "
        "run that fails by itself (bad configuration, divergence) is reported, never retried",
    )
    r.add_argument(
        "--device",
        default="cpu",
        help="with --backend local: the torch device of every run's networks and simulator, "
        "shared by the --jobs processes (default: cpu; the optimum figure runs on the CPU)",
    )


def _add_reproduce_parser(sub) -> None:
    from maisac.experiments import FIGURES, OPTIMUM_FIGURE, OPTIMUM_TITLE

    r = sub.add_parser(
        "reproduce",
        help="run what one of the paper's figures needs and draw it (fig2 ... fig7)",
        description="Run the training and evaluation runs that figure FIG needs (model.md §9), in "
        "parallel processes, skipping runs already finished in OUT and resuming interrupted "
        "ones; write FIG.csv (one row per run), FIG.json (configs, seeds, versions), curves or "
        "trajectories where the figure has them, and FIG.png drawn from those files only.",
    )
    r.add_argument(
        "figure",
        choices=[*sorted(FIGURES), OPTIMUM_FIGURE, "all"],
        help="; ".join(f"{k}: {v}" for k, v in {**FIGURES, OPTIMUM_FIGURE: OPTIMUM_TITLE}.items())
        + " (no learner: the per-slot optimiser, MA against FA on the same slots)",
    )
    r.add_argument(
        "--profile",
        required=True,
        choices=list(PROFILES),
        help=f"how long each run trains (required; the same table as maisac train's): "
        f"{_profile_help()}. The figures of docs/results.md are quick30",
    )
    r.add_argument(
        "--seeds",
        type=_non_negative,
        nargs="+",
        default=[0],
        help="run seeds (default: 0; a seed given twice runs once)",
    )
    r.add_argument(
        "--out",
        default="results",
        metavar="DIR",
        help="output folder: new, empty, or holding only a previous reproduce (a folder of "
        "other files is refused)",
    )
    r.add_argument(
        "--jobs",
        type=_positive,
        help="worker processes (default: the number of CPUs; 1: in-process)",
    )
    _add_set(
        r,
        "a variant of the figure: override one ScenarioConfig field in every run, e.g. "
        "--set gamma_thr_db=15 (repeatable; not scheme or the swept field). A variant's "
        "runs go to OUT/runs/PROFILE+OVERRIDES; its figure files replace OUT's, so give each "
        "variant its own --out",
    )
    _add_hp(
        r,
        "override one hyperparameter in every run whose learner has the field, e.g. --hp "
        "alpha_lr=1e-3 (repeatable; a field no learner of the figure has is an error)",
    )
    _add_backend_options(r)
    r.add_argument(
        "--dry-run",
        action="store_true",
        help="list the runs the figure(s) need, which are done or started, and the CPU hours "
        "left (measured per-epoch costs, maisac.plan); runs nothing, writes nothing",
    )
    r.set_defaults(func=_cmd_reproduce)


def _add_train_run_options(p: argparse.ArgumentParser) -> None:
    """How a training run writes, evaluates and computes (`maisac.train.RunConfig`)."""
    p.add_argument(
        "--checkpoint-every",
        type=_non_negative,
        default=None,
        metavar="N",
        help="write the checkpoint every N epochs and after the last (default: 10; on --resume "
        "the run's own)",
    )
    p.add_argument(
        "--threads",
        type=_positive,
        default=None,
        help="torch CPU threads (default: 1, the fastest at these network sizes on a shared "
        "CPU, see benchmarks/bench_sac.py; on --resume the run's own, which keeps the results "
        "bit-identical)",
    )
    p.add_argument(
        "--eval-every",
        type=_non_negative,
        default=None,
        metavar="N",
        help="evaluate the deterministic policy every N epochs and after the last, on "
        "--eval-episodes episodes seeded 10000+i (the eval_* columns of metrics.csv; it draws "
        "no training randomness); 0: never (default: the profile's, 10, or 20 for quick on "
        "maisac; on --resume the run's own)",
    )
    p.add_argument(
        "--eval-episodes",
        type=_positive,
        default=None,
        metavar="K",
        help="episodes per periodic evaluation (default: the profile's on maisac, 100 but for "
        "smoke, played at once in a vector environment; 10 elsewhere; on --resume the run's "
        "own, so that the eval_* columns keep one meaning)",
    )
    p.add_argument("--device", default="cpu", help="torch device of the networks (default: cpu)")
    p.add_argument(
        "--env-device",
        default=None,
        metavar="DEVICE",
        help="torch device of maisac's simulator (default: --device's; other environments run "
        "on the CPU); observations and actions cross between the two as numpy arrays",
    )
    _add_quiet(p)


def _add_train_parser(sub) -> None:
    p = sub.add_parser(
        "train",
        help="train a learner (Algorithm 2), writing metrics and checkpoints",
        description="Train a learner by Algorithm 2: each epoch plays T slots from a fresh "
        "reset, then runs K gradient updates. Writes run.json (every setting, versions), "
        "scenario.json, metrics.csv (one row per epoch as it ends), checkpoint.pt "
        "(atomic) and checkpoint.buffer/ (the replay buffer's rows, written where they "
        "changed) to the output folder. SIGINT (Ctrl-C) or SIGTERM: the epoch in progress is "
        "finished and its checkpoint written, so that --resume trains no epoch again; a second "
        "signal stops at once (the last checkpoint written stays whole).",
        epilog="Exit status: 0 done (also when a signal came during the last epoch); 2 bad "
        "input, a damaged or busy run folder, divergence; 130 stopped by SIGINT, 143 by "
        "SIGTERM (128 + the signal's number, after the first signal or at once after a "
        "second).",
    )
    p.add_argument(
        "--env",
        help=f"environment id: {MAISAC_ENV_ID} (default) or any gymnasium id with a bounded Box "
        "action space, e.g. Pendulum-v1 (with --resume, the run's)",
    )
    _add_scenario_options(p)
    p.add_argument(
        "--algo",
        choices=sorted(ALGORITHMS),
        help="learner (default: sac; with --resume, the run's)",
    )
    p.add_argument(
        "--preset",
        metavar="NAME",
        help=f"the learner settings a task needs, over the learner's own defaults (plain SAC, "
        f"DDPG, PPO, CMA-ES): {_preset_help()}, or none (default: the task's, maisac on "
        "maisac/MAISAC-v0, none elsewhere; with --resume, the run's); saved in run.json",
    )
    _add_hp(
        p,
        "override one hyperparameter, e.g. --hp lr=3e-4 --hp hidden=64,64 (repeatable; "
        "see maisac.sac.SACConfig, maisac.ddpg.DDPGConfig, maisac.ppo.PPOConfig, "
        "maisac.cmaes.CMAESConfig)",
    )
    default = PROFILES[DEFAULT_TRAIN_PROFILE]
    p.add_argument(
        "--profile",
        choices=list(PROFILES),
        help=f"how long the run trains (the same table as maisac reproduce's): {_profile_help()}. "
        f"Default: {DEFAULT_TRAIN_PROFILE} ({default.epochs} epochs; the paper's "
        f"{PROFILES['paper'].epochs} only by name, --profile paper); with --resume, the run's "
        "saved settings",
    )
    p.add_argument(
        "--epochs",
        type=_positive,
        help="number of epochs (overrides the profile; with --resume, the epochs to continue "
        "to, default: the epochs last asked for)",
    )
    p.add_argument(
        "--seed", type=_non_negative, help="run seed (default: 0; with --resume, the run's)"
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        help="output folder (default: runs/<scheme or env>-<algo>-<profile>-seed<seed>)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out from its checkpoint with the settings saved in its "
        "run.json (options given now change them: --epochs may grow, any other change is an "
        "error); the result is identical to an uninterrupted run. A missing, damaged or "
        "mismatched checkpoint is an error",
    )
    p.add_argument(
        "--force", action="store_true", help="start afresh in a folder that already holds a run"
    )
    _add_train_run_options(p)
    p.set_defaults(func=_cmd_train)


def _add_evaluate_parser(sub) -> None:
    e = sub.add_parser(
        "evaluate",
        help="evaluate a checkpoint's deterministic policy on N episodes",
        description="Play N episodes with a checkpoint's deterministic policy tanh(mu(s)), "
        "episode i reset with seed SEED + i, and print the mean return, sum rate and sensing "
        "satisfaction as JSON.",
    )
    e.add_argument("run", help="a run folder (uses its checkpoint.pt) or a checkpoint file")
    e.add_argument("--episodes", type=_positive, default=10, help="episodes (default: 10)")
    e.add_argument(
        "--seed",
        type=_non_negative,
        default=10_000,
        help="seed of the first episode (default: 10000)",
    )
    e.add_argument(
        "--heuristic",
        action="store_true",
        help="also evaluate the environment's heuristic policy on the same episodes: the run's "
        "own reading's zero action (its beams, equal power, its flight reading's own flight: "
        "the ascent's under the default)",
    )
    e.add_argument(
        "--mr-heuristic",
        action="store_true",
        help="also evaluate the maximum-ratio heuristic: the same scenario with "
        "beam_action='absolute', and the heuristic's flight where the run flies 'ascent' "
        "(maisac only)",
    )
    e.add_argument(
        "--random",
        action="store_true",
        help="also evaluate a uniform random policy (of the run's reading)",
    )
    e.add_argument(
        "--record",
        metavar="FILE.rrd",
        help="also write a Rerun recording of the agent's first episode (seed SEED; maisac only)",
    )
    e.add_argument("--json", metavar="FILE", help="also write the results to FILE")
    _add_set(e, "evaluate under a changed scenario field (same observation/action sizes)")
    e.add_argument("--threads", type=_positive, default=1, help="torch CPU threads (default: 1)")
    e.add_argument(
        "--device",
        default="cpu",
        help="torch device of the policy's network and of maisac's simulator (default: cpu)",
    )
    e.set_defaults(func=_cmd_evaluate)


def build_parser() -> argparse.ArgumentParser:
    """The ``maisac`` parser: one subparser per command (`_add_demo_parser`, ...)."""
    import maisac

    parser = argparse.ArgumentParser(
        prog="maisac",
        description="Movable-antenna ISAC with multiple UAVs: train and evaluate the SAC agent "
        "(Algorithm 2 of the paper) and the baselines, and reproduce the paper's figures.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=__doc__.split("Examples::", 1)[1],
    )
    parser.add_argument("--version", action="version", version=f"maisac {maisac.__version__}")
    sub = parser.add_subparsers(
        dest="command", required=True, metavar="{demo,train,evaluate,reproduce}"
    )
    for add in (_add_demo_parser, _add_reproduce_parser, _add_train_parser, _add_evaluate_parser):
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``maisac`` console script; returns the exit status."""
    keep_freed_memory()  # maisac.allocator: faster steps at large batches
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = argv
    try:
        return args.func(args)
    except (RunFolderError, TrainingDiverged, ValueError, OSError) as exc:
        # bad input and damaged run folders: a message naming the option, field or file
        if isinstance(exc, OSError) and not isinstance(exc, FileExistsError) and exc.filename:
            exc = f"{exc.filename}: {exc.strerror}"
        print(f"maisac {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:  # Ctrl-C; in train, a second SIGINT or SIGTERM
        signum = getattr(exc, "signum", None)  # `maisac.train.Interrupted`'s
        said = f" ({signal_name(signum)})" if signum is not None else ""
        print(f"maisac {args.command}: interrupted{said}", file=sys.stderr)
        return 130 if signum is None else 128 + signum


if __name__ == "__main__":
    sys.exit(main())
