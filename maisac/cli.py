"""The ``maisac`` command: ``demo``, ``train``, ``evaluate`` and ``reproduce``.

Examples::

    maisac demo --out runs/demo                                 # the main job, a few minutes
    maisac reproduce fig2 --profile quick --seeds 0 1 2 --out results
    maisac reproduce fig5 --profile quick --set beam_action=mr_residual --out results-mr

    maisac train --profile quick --seed 0 --out runs/quick-proposed-s0
    maisac train --scheme scheme2 --set gamma_thr_db=15 --epochs 300
    maisac train --out runs/quick-proposed-s0 --resume          # continue a stopped run
    maisac train --env Pendulum-v1 --hp lr=3e-4 --epochs 100    # any gymnasium Box-action task
    maisac evaluate runs/quick-proposed-s0 --episodes 10 --heuristic
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import fields
from pathlib import Path
from typing import Any

from maisac.train import (
    ALGORITHMS,
    MAISAC_ENV_ID,
    CheckpointError,
    RunConfig,
    TrainingDiverged,
    agent_policy,
    evaluate,
    load_agent,
    make_env,
    task_hyperparameters,
    train,
)

PROFILES: dict[str, dict[str, dict[str, Any]]] = {
    "smoke": {
        "hyperparameters": {
            "epochs": 2,
            "hidden": (32, 32),
            "batch_size": 16,
            "learning_starts": 5,
            "buffer_size": 10_000,
            "popsize": 2,  # CMA-ES: the 2 smoke epochs are one whole generation
        },
        "scenario": {"episode_slots": 5},
    },
    "quick": {"hyperparameters": {"epochs": 100}, "scenario": {}},
    "paper": {"hyperparameters": {}, "scenario": {}},
}
"""Presets for ``--profile``: hyperparameter and scenario overrides (explicit options win).
smoke: seconds (tests, CI); quick: minutes on a laptop CPU; paper: the paper's 1200 epochs."""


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


def build_scenario(
    args: argparse.Namespace, profile_scenario: dict[str, Any], saved: dict[str, Any] | None = None
):
    """ScenarioConfig from: defaults < --profile (or a resumed run's ``saved`` scenario) <
    --scenario FILE < --scheme < --set."""
    from maisac.config import ScenarioConfig

    config = ScenarioConfig.from_json(args.scenario) if args.scenario else None
    if config is None and saved is not None:
        config = ScenarioConfig.from_dict(saved)
    if config is None:
        config = ScenarioConfig().replace(**profile_scenario)
    if args.scheme is not None:
        config = config.replace(scheme=args.scheme)
    overrides = parse_overrides(args.set, "--set")
    return config.replace(**overrides) if overrides else config


def _hyperparameters(args: argparse.Namespace, profile_hp: dict[str, Any], task: bool = True):
    """The learner's config: its defaults < the task's (`TASK_HYPERPARAMETERS`, unless ``task``
    is False: a resumed run's saved settings already hold them) < the profile < --hp, --epochs."""
    config_cls, _ = ALGORITHMS[args.algo]
    names = {f.name for f in fields(config_cls)}
    hp = task_hyperparameters(args.algo, args.env) if task else {}
    # a profile's presets apply where the learner has the field (PPO has no replay buffer)
    hp.update({k: v for k, v in profile_hp.items() if k in names})
    hp.update(parse_overrides(args.hp, "--hp"))
    if args.epochs is not None:
        hp["epochs"] = args.epochs
    unknown = sorted(set(hp) - names)
    if unknown:
        raise ValueError(
            f"unknown {args.algo} hyperparameter(s) {unknown}; known: {', '.join(sorted(names))}"
        )
    return config_cls(**hp)


def _saved_settings(args: argparse.Namespace) -> dict[str, Any] | None:
    """For --resume: the run.json of --out, whose settings are the defaults of this call."""
    if not args.resume:
        return None
    if args.out is None:
        raise ValueError("--resume needs --out, the folder of the run to continue")
    path = Path(args.out) / "run.json"
    if not path.exists():
        return None  # train() reports the missing checkpoint
    return json.loads(path.read_text(encoding="utf-8"))


def _cmd_train(args: argparse.Namespace) -> int:
    # Defaults: the saved run's settings when resuming (so `--out DIR --resume` is enough, and
    # an option given now that contradicts the checkpoint is reported by train()), else these.
    saved = _saved_settings(args)
    if saved is not None:
        args.algo = args.algo or saved["algorithm"]
        args.seed = saved["seed"] if args.seed is None else args.seed
        args.env = args.env or saved["env"]["id"]
    args.algo, args.env = args.algo or "sac", args.env or MAISAC_ENV_ID
    args.seed = 0 if args.seed is None else args.seed
    profile = PROFILES[args.profile or "paper"]
    if saved is not None and args.profile is None:
        profile = {"hyperparameters": dict(saved["hyperparameters"]), "scenario": {}}
    is_maisac = args.env == MAISAC_ENV_ID
    if not is_maisac and (args.scheme or args.scenario or args.set):
        raise ValueError("--scheme, --scenario and --set apply only to the maisac environment")
    cfg = _hyperparameters(
        args, profile["hyperparameters"], task=saved is None or bool(args.profile)
    )
    if is_maisac:
        saved_scenario = None if saved is None else saved["env"].get("scenario")
        scenario = build_scenario(args, profile["scenario"], saved_scenario)
        env_spec = {"id": MAISAC_ENV_ID, "scenario": scenario.to_dict()}
        label = scenario.scheme
    else:
        env_spec = {"id": args.env}
        label = args.env.replace("/", "-")
    name = f"{label}-{args.algo}-{args.profile or 'paper'}-seed{args.seed}"
    out = args.out or str(Path("runs") / name)
    # Run settings: given now, else the resumed run's own, else the defaults.
    saved_run = {} if saved is None else saved.get("run", {})
    defaults = {
        "checkpoint_every": 10,
        "threads": 1,
        "eval_every": 10,
        "eval_episodes": 100 if is_maisac else 10,
    }
    chosen = {
        k: getattr(args, k) if getattr(args, k) is not None else saved_run.get(k, v)
        for k, v in defaults.items()
    }
    run = RunConfig(
        seed=args.seed, out_dir=out, device=args.device, progress=not args.quiet, **chosen
    )
    env = make_env(env_spec)
    command = ["maisac", *sys.argv[1:]] if args.argv is None else ["maisac", *args.argv]
    result = train(
        env,
        cfg,
        run,
        algorithm=args.algo,
        env_spec=env_spec,
        resume=args.resume,
        overwrite=args.force,
        command=command,
    )
    last = result.metrics[-1] if result.metrics else {}
    summary = {
        "out_dir": out,
        "epochs": result.epochs_done,
        "last_epoch": {k: v for k, v in last.items() if not k.endswith("_s")},
    }
    print(json.dumps(summary, indent=2, default=str))
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    import torch

    if args.threads is not None:
        torch.set_num_threads(args.threads)
    agent, state, ckpt_path = load_agent(args.run)
    meta = state["meta"]
    env_spec = dict(meta["env"])
    overrides = parse_overrides(args.set, "--set")
    if overrides:
        if env_spec["id"] != MAISAC_ENV_ID:
            raise ValueError("--set applies only to the maisac environment")
        env_spec["scenario"] = {**env_spec["scenario"], **overrides}
    env = make_env(env_spec)

    policies = {meta["algorithm"]: agent_policy(agent, env.action_space)}
    if args.heuristic:
        if not hasattr(env.unwrapped, "heuristic_action"):
            raise ValueError("--heuristic needs an environment with heuristic_action()")
        policies["heuristic"] = lambda obs, e: e.unwrapped.heuristic_action()
    if args.random:
        policies["random"] = lambda obs, e: e.action_space.sample()
        env.action_space.seed(args.seed)

    results: dict[str, Any] = {"checkpoint": str(ckpt_path), "epoch": state["epoch"]}
    for name, policy in policies.items():
        results[name] = evaluate(env, policy, episodes=args.episodes, seed=args.seed)
    if args.mr_heuristic:
        if env_spec["id"] != MAISAC_ENV_ID:
            raise ValueError("--mr-heuristic applies only to the maisac environment")
        mr_env = make_env(
            {**env_spec, "scenario": {**env_spec["scenario"], "beam_action": "absolute"}}
        )
        results["heuristic_mr"] = evaluate(
            mr_env, lambda obs, e: e.unwrapped.heuristic_action(), args.episodes, args.seed
        )
    if args.record:
        if env_spec["id"] != MAISAC_ENV_ID:
            raise ValueError("--record applies only to the maisac environment")
        from maisac.record import record_episode

        agent_act = policies[meta["algorithm"]]
        results["recording"] = record_episode(
            env, lambda obs: agent_act(obs, env), args.record, seed=args.seed
        )
    text = json.dumps(results, indent=2, default=str)
    print(text)
    if args.json:
        Path(args.json).write_text(text + "\n", encoding="utf-8")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from maisac.demo import run_demo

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
    print(json.dumps(summary, indent=2))
    print(f"view the episode with: rerun {summary['files']['recording']}", file=sys.stderr)
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from maisac.experiments import FIGURES, RunsFailed, reproduce

    figs = sorted(FIGURES) if args.figure == "all" else [args.figure]
    if args.dry_run:
        from maisac.plan import format_plan, plan

        runs = plan(
            figs,
            args.profile,
            args.seeds,
            args.out,
            scenario=parse_overrides(args.set, "--set"),
            hyperparameters=parse_overrides(args.hp, "--hp"),
        )
        print(format_plan(runs, args.profile, args.seeds))
        return 0
    failed, failed_runs = [], set()
    if args.backend == "ray" and len(figs) > 1:  # every figure's runs at once, then each figure
        from maisac.experiments import figure_runs
        from maisac.ray_backend import DEFAULT_MAX_RETRIES, run_figures

        try:
            run_figures(
                figs,
                args.profile,
                args.seeds,
                args.out,
                scenario=parse_overrides(args.set, "--set"),
                hyperparameters=parse_overrides(args.hp, "--hp"),
                address=args.address,
                num_cpus=args.jobs,
                max_retries=DEFAULT_MAX_RETRIES if args.max_retries is None else args.max_retries,
            )
        except RunsFailed as exc:
            print(f"maisac reproduce: error: {exc}", file=sys.stderr)
            failed_runs = set(exc.failures)
        failed = [f for f in figs if {s.name for s in figure_runs(f, args.seeds)} & failed_runs]
        if failed:
            print(f"maisac reproduce: not drawn: {', '.join(failed)}", file=sys.stderr)
    for fig in figs:
        if fig in failed:
            continue
        try:
            paths = reproduce(
                fig,
                args.profile,
                args.seeds,
                args.out,
                jobs=args.jobs,
                scenario=parse_overrides(args.set, "--set"),
                hyperparameters=parse_overrides(args.hp, "--hp"),
                backend=args.backend,
                address=args.address,
                max_retries=args.max_retries,
            )
        except RunsFailed as exc:  # the other figures still run (on a cluster: hours of work)
            print(f"maisac reproduce: error: {exc}", file=sys.stderr)
            failed.append(fig)
            continue
        print(json.dumps({fig: {k: str(v) for k, v in paths.items()}}))
    return 2 if failed else 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="maisac",
        description="Movable-antenna ISAC with multiple UAVs: train and evaluate the SAC agent "
        "(Algorithm 2 of the paper) and the baselines, and reproduce the paper's figures.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=__doc__.split("Examples::", 1)[1],
    )
    sub = parser.add_subparsers(
        dest="command", required=True, metavar="{demo,train,evaluate,reproduce}"
    )

    d = sub.add_parser(
        "demo",
        help="short SAC run on the default scenario: metrics, curve.png, episode.rrd",
        description="The main job on small defaults: train SAC on the default scenario for a "
        "few epochs (progress on stderr), evaluate it and the heuristic on the same episodes, "
        "draw the learning curve (curve.png) and write a Rerun recording of one evaluated "
        "episode (episode.rrd; view with `rerun FILE`). Prints a JSON summary.",
    )
    d.add_argument("--out", default="runs/demo", metavar="DIR", help="output folder")
    d.add_argument("--epochs", type=int, default=10, help="training epochs (default: 10)")
    d.add_argument("--seed", type=int, default=0, help="run seed (default: 0)")
    d.add_argument(
        "--episodes", type=int, default=2, help="evaluation episodes per policy (default: 2)"
    )
    d.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override one ScenarioConfig field, e.g. --set episode_slots=50 (repeatable)",
    )
    d.add_argument("--resume", action="store_true", help="continue a stopped demo in --out")
    d.add_argument("--force", action="store_true", help="start afresh in a used folder")
    d.add_argument("--quiet", action="store_true", help="no progress line on stderr")
    d.set_defaults(func=_cmd_demo)

    r = sub.add_parser(
        "reproduce",
        help="run what one of the paper's figures needs and draw it (fig2 ... fig7)",
        description="Run the training and evaluation runs that figure FIG needs (model.md §9), in "
        "parallel processes, skipping runs already finished in OUT and resuming interrupted "
        "ones; write FIG.csv (one row per run), FIG.json (configs, seeds, versions), curves or "
        "trajectories where the figure has them, and FIG.png drawn from those files only.",
    )
    from maisac.experiments import FIGURES
    from maisac.experiments import PROFILES as FIG_PROFILES

    r.add_argument(
        "figure",
        choices=[*sorted(FIGURES), "all"],
        help="; ".join(f"{k}: {v}" for k, v in FIGURES.items()),
    )
    r.add_argument(
        "--profile",
        default="smoke",
        choices=list(FIG_PROFILES),
        help="smoke: seconds (CI); quick: "
        f"{FIG_PROFILES['quick'].epochs} epochs per run (minutes each); paper: "
        f"{FIG_PROFILES['paper'].epochs} epochs (default: smoke)",
    )
    r.add_argument("--seeds", type=int, nargs="+", default=[0], help="run seeds (default: 0)")
    r.add_argument("--out", default="results", metavar="DIR", help="output folder")
    r.add_argument(
        "--jobs", type=int, help="worker processes (default: the number of CPUs; 1: in-process)"
    )
    r.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="a variant of the figure: override one ScenarioConfig field in every run, e.g. "
        "--set beam_action=mr_residual (repeatable; not scheme or the swept field). A variant's "
        "runs go to OUT/runs/PROFILE+OVERRIDES; its figure files replace OUT's, so give each "
        "variant its own --out",
    )
    r.add_argument(
        "--hp",
        action="append",
        metavar="KEY=VALUE",
        help="override one hyperparameter in every run whose learner has the field, e.g. --hp "
        "alpha_lr=1e-3 (repeatable; a field no learner of the figure has is an error)",
    )
    r.add_argument(
        "--backend",
        choices=("local", "ray"),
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
        "--dry-run",
        action="store_true",
        help="list the runs the figure(s) need, which are done or started, and the CPU hours "
        "left (measured per-epoch costs, maisac.plan); runs nothing, writes nothing",
    )
    r.set_defaults(func=_cmd_reproduce)

    p = sub.add_parser(
        "train",
        help="train a learner (Algorithm 2), writing metrics and checkpoints",
        description="Train a learner by Algorithm 2: each epoch plays T slots from a fresh "
        "reset, then runs K gradient updates. Writes run.json (every setting, versions), "
        "scenario.json, metrics.csv (one row per epoch as it ends) and checkpoint.pt "
        "(atomic) to the output folder.",
    )
    p.add_argument(
        "--env",
        help=f"environment id: {MAISAC_ENV_ID} (default) or any gymnasium id with a bounded Box "
        "action space, e.g. Pendulum-v1 (with --resume, the run's)",
    )
    p.add_argument(
        "--scheme",
        choices=("proposed", "scheme1", "scheme2", "scheme3", "scheme4"),
        help="scheme of model.md §8 (default: the scenario's, 'proposed')",
    )
    p.add_argument(
        "--scenario",
        metavar="FILE",
        help="scenario JSON (ScenarioConfig.from_json; a run's scenario.json works)",
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override one ScenarioConfig field, e.g. --set gamma_thr_db=15 (repeatable)",
    )
    p.add_argument(
        "--algo",
        choices=sorted(ALGORITHMS),
        help="learner (default: sac; with --resume, the run's)",
    )
    p.add_argument(
        "--hp",
        action="append",
        metavar="KEY=VALUE",
        help="override one hyperparameter, e.g. --hp lr=3e-4 --hp hidden=64,64 (repeatable; "
        "see maisac.sac.SACConfig, maisac.ddpg.DDPGConfig, maisac.ppo.PPOConfig, "
        "maisac.cmaes.CMAESConfig)",
    )
    p.add_argument(
        "--profile",
        choices=sorted(PROFILES),
        help="preset: smoke (seconds: 2 epochs of 5 slots, small nets), quick (100 epochs), "
        "paper (1200 epochs, the default; with --resume, the run's saved settings)",
    )
    p.add_argument("--epochs", type=int, help="number of epochs (overrides the profile)")
    p.add_argument("--seed", type=int, help="run seed (default: 0; with --resume, the run's)")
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
    p.add_argument(
        "--checkpoint-every",
        type=int,
        default=None,
        metavar="N",
        help="write the checkpoint every N epochs and after the last (default: 10; on --resume "
        "the run's own)",
    )
    p.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch CPU threads (default: 1, the fastest at these network sizes on a shared "
        "CPU, see benchmarks/bench_sac.py; on --resume the run's own, which keeps the results "
        "bit-identical)",
    )
    p.add_argument(
        "--eval-every",
        type=int,
        default=None,
        metavar="N",
        help="evaluate the deterministic policy every N epochs and after the last, on "
        "--eval-episodes episodes seeded 10000+i (the eval_* columns of metrics.csv; it draws "
        "no training randomness); 0: never (default: 10; on --resume the run's own)",
    )
    p.add_argument(
        "--eval-episodes",
        type=int,
        default=None,
        metavar="K",
        help="episodes per periodic evaluation (default: 100 on maisac, played at once in a "
        "vector environment; 10 elsewhere; on --resume the run's own, so that the eval_* "
        "columns keep one meaning)",
    )
    p.add_argument("--device", default="cpu", help="torch device (default: cpu)")
    p.add_argument("--quiet", action="store_true", help="no progress line on stderr")
    p.set_defaults(func=_cmd_train)

    e = sub.add_parser(
        "evaluate",
        help="evaluate a checkpoint's deterministic policy on N episodes",
        description="Play N episodes with a checkpoint's deterministic policy tanh(mu(s)), "
        "episode i reset with seed SEED + i, and print the mean return, sum rate and sensing "
        "satisfaction as JSON.",
    )
    e.add_argument("run", help="a run folder (uses its checkpoint.pt) or a checkpoint file")
    e.add_argument("--episodes", type=int, default=10, help="episodes (default: 10)")
    e.add_argument(
        "--seed", type=int, default=10_000, help="seed of the first episode (default: 10000)"
    )
    e.add_argument(
        "--heuristic",
        action="store_true",
        help="also evaluate the environment's heuristic policy on the same episodes: the run's "
        "own reading's zero action (its beams, equal power, guidance flight)",
    )
    e.add_argument(
        "--mr-heuristic",
        action="store_true",
        help="also evaluate the maximum-ratio heuristic: the same scenario with "
        "beam_action='absolute' (maisac only)",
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
    e.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="evaluate under a changed scenario field (same observation/action sizes)",
    )
    e.add_argument("--threads", type=int, default=1, help="torch CPU threads (default: 1)")
    e.set_defaults(func=_cmd_evaluate)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``maisac`` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = argv
    try:
        return args.func(args)
    except (CheckpointError, TrainingDiverged, FileExistsError, ValueError) as exc:
        print(f"maisac {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
