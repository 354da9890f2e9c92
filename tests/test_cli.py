"""The ``maisac`` command line: help texts, train/evaluate round trips, resume, clear errors,
and a smoke run on the maisac environment itself."""

from __future__ import annotations

import csv
import json
import math
import shutil
import subprocess

import pytest

from maisac.cli import build_parser, main, parse_overrides
from maisac.profiles import DEFAULT_TRAIN_PROFILE, PROFILES

PENDULUM_SMOKE = ["--env", "Pendulum-v1", "--profile", "smoke", "--hp", "steps_per_epoch=10"]


def rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_every_option_is_explained(capsys):
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name, p in sub.choices.items():
        for action in p._actions:
            assert action.help, f"maisac {name} {action.option_strings or action.dest}: no help"
        with pytest.raises(SystemExit) as exc:
            main([name, "--help"])
        assert exc.value.code == 0
    out = capsys.readouterr().out
    for option in ("--resume", "--scheme", "--scenario", "--set", "--hp", "--profile", "--record"):
        assert option in out


def test_parse_overrides():
    assert parse_overrides(["a=1", "b=true", "c=[1, 2]", "d=64,64", "e=proposed"], "--x") == {
        "a": 1,
        "b": True,
        "c": [1, 2],
        "d": [64, 64],
        "e": "proposed",
    }
    with pytest.raises(SystemExit):
        parse_overrides(["novalue"], "--set")


def test_train_then_evaluate_on_pendulum(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", *PENDULUM_SMOKE, "--out", str(out), "--quiet"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["epochs"] == 2
    assert (out / "run.json").exists() and (out / "checkpoint.pt").exists()
    assert [r["epoch"] for r in rows(out / "metrics.csv")] == ["1", "2"]
    run = json.loads((out / "run.json").read_text())
    assert run["command"][:2] == ["maisac", "train"] and run["hyperparameters"]["hidden"] == [
        16,
        16,
    ]

    report = tmp_path / "eval.json"
    rc = main(["evaluate", str(out), "--episodes", "2", "--random", "--json", str(report)])
    assert rc == 0
    result = json.loads(capsys.readouterr().out)
    assert result["epoch"] == 2 and result["sac"]["episodes"] == 2
    assert math.isfinite(result["sac"]["mean_return"]) and "random" in result
    assert json.loads(report.read_text()) == result


def test_resume_through_the_cli_extends_a_run(tmp_path, capsys):
    out = str(tmp_path / "run")
    assert main(["train", *PENDULUM_SMOKE, "--out", out, "--quiet"]) == 0
    assert main(["train", *PENDULUM_SMOKE, "--out", out, "--quiet"]) == 2  # exists: refused
    assert "--resume" in capsys.readouterr().err
    assert main(["train", *PENDULUM_SMOKE, "--out", out, "--epochs", "3", "--resume"]) == 0
    assert [r["epoch"] for r in rows(tmp_path / "run" / "metrics.csv")] == ["1", "2", "3"]


def test_resume_keeps_the_runs_own_run_settings(tmp_path, monkeypatch):
    """A resume without options keeps the run's evaluation, checkpoint and thread settings (so
    the eval_* columns keep one meaning and the results stay bit-identical); an option given
    now wins."""
    import maisac.cli as cli

    seen = []
    real_train = cli.train

    def spy(env, cfg, run, **kw):
        seen.append(run)
        return real_train(env, cfg, run, **kw)

    monkeypatch.setattr(cli, "train", spy)
    out = str(tmp_path / "run")
    first = ["train", *PENDULUM_SMOKE, "--out", out, "--quiet", "--eval-every", "1"]
    first += ["--eval-episodes", "2", "--checkpoint-every", "1", "--threads", "2"]
    assert main(first) == 0
    assert main(["train", "--out", out, "--resume", "--epochs", "3", "--quiet"]) == 0
    assert (
        main(["train", "--out", out, "--resume", "--epochs", "4", "--quiet", "--threads", "1"]) == 0
    )
    kept = [(r.eval_every, r.eval_episodes, r.checkpoint_every, r.threads) for r in seen]
    assert kept == [(1, 2, 1, 2), (1, 2, 1, 2), (1, 2, 1, 1)]


def test_resume_takes_the_runs_own_settings(tmp_path, capsys):
    """`--out DIR --resume` alone continues a run made with non-default options (scenario,
    algorithm, seed, hyperparameters); an option that contradicts the checkpoint is named."""
    out = str(tmp_path / "run")
    first = ["train", "--profile", "smoke", "--algo", "ddpg", "--seed", "3", "--out", out]
    first += ["--set", "beam_action=slnr", "--hp", "lr=3e-4", "--quiet"]
    assert main(first) == 0
    capsys.readouterr()
    assert main(["train", "--out", out, "--resume", "--epochs", "3", "--quiet"]) == 0
    assert [r["epoch"] for r in rows(tmp_path / "run" / "metrics.csv")] == ["1", "2", "3"]
    run = json.loads((tmp_path / "run" / "run.json").read_text())
    assert run["algorithm"] == "ddpg" and run["seed"] == 3
    assert run["env"]["scenario"]["beam_action"] == "slnr"
    capsys.readouterr()
    bad = ["train", "--out", out, "--resume", "--epochs", "4", "--set", "beam_action=wmmse"]
    assert main(bad) == 2
    err = capsys.readouterr().err
    assert "env.scenario.beam_action: checkpoint 'slnr', now 'wmmse'" in err
    assert "area_m" not in err  # only the differing field is listed
    assert main(["train", "--resume"]) == 2
    assert "--resume needs --out" in capsys.readouterr().err


def test_errors_are_reported_not_raised(tmp_path, capsys):
    out = str(tmp_path / "none")
    assert main(["train", *PENDULUM_SMOKE, "--out", out, "--resume"]) == 2
    assert "no checkpoint" in capsys.readouterr().err
    assert main(["train", *PENDULUM_SMOKE, "--out", out, "--set", "n_uav=4"]) == 2
    assert "only to the maisac environment" in capsys.readouterr().err
    assert main(["train", *PENDULUM_SMOKE, "--out", out, "--hp", "learning_rate=1"]) == 2
    assert "learning_rate" in capsys.readouterr().err
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"junk")
    assert main(["evaluate", str(bad)]) == 2
    assert "not a maisac checkpoint" in capsys.readouterr().err


def test_console_script_is_installed():
    exe = shutil.which("maisac")
    if exe is None:
        pytest.skip("the maisac console script is not on PATH (package not installed)")
    proc = subprocess.run([exe, "--help"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and "evaluate" in proc.stdout


def test_smoke_train_and_evaluate_on_the_maisac_environment(tmp_path, capsys):
    pytest.importorskip("maisac.env")
    out = tmp_path / "maisac"
    rc = main(["train", "--profile", "smoke", "--seed", "1", "--out", str(out), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    capsys.readouterr()
    metrics = rows(out / "metrics.csv")
    assert len(metrics) == 2
    for r in metrics:
        assert float(r["mean_sum_rate_mbps"]) > 0
        assert 0.0 <= float(r["sensing_ok_frac"]) <= 1.0
        assert 0.0 <= float(r["sensing_all_ok_frac"]) <= 1.0
    assert math.isfinite(float(metrics[-1]["critic_loss"]))
    scenario = json.loads((out / "scenario.json").read_text())
    assert scenario["episode_slots"] == 5 and scenario["scheme"] == "proposed"

    rec = tmp_path / "episode.rrd"
    rc = main(["evaluate", str(out), "--episodes", "1", "--heuristic", "--record", str(rec)])
    assert rc == 0, capsys.readouterr().err
    result = json.loads(capsys.readouterr().out)
    assert result["sac"]["steps"] == 5 and result["heuristic"]["steps"] == 5
    assert result["sac"]["mean_sum_rate_mbps"] > 0
    assert rec.exists() and result["recording"]["slots"] == 5
    # the eval_* columns of the periodic evaluation (default every 10 epochs, and the last)
    assert metrics[0]["eval_return"] == "" and math.isfinite(float(metrics[-1]["eval_return"]))

    # --heuristic is the run's reading's zero action; --mr-heuristic the maximum-ratio one
    args = ["evaluate", str(out), "--episodes", "2", "--heuristic", "--mr-heuristic", "--random"]
    assert main(args) == 0
    result = json.loads(capsys.readouterr().out)
    from maisac.config import ScenarioConfig
    from maisac.env import MAISACEnv
    from maisac.evaluation import evaluate

    # the maximum-ratio heuristic (free beams) flies the heuristic's flight, not the ascent
    mr = {"beam_action": "absolute", "flight_action": "residual"}
    for name, reading in (("heuristic", {"beam_action": "wmmse"}), ("heuristic_mr", mr)):
        env = MAISACEnv(ScenarioConfig.from_dict({**scenario, **reading}))
        want = evaluate(env, lambda obs, e: e.heuristic_action(), 2, 10_000)
        assert result[name]["mean_return"] == pytest.approx(want["mean_return"])
    assert result["random"]["steps"] == 10


def test_scheme_and_set_reach_the_scenario(tmp_path, capsys):
    pytest.importorskip("maisac.env")
    out = tmp_path / "s2"
    args = ["train", "--profile", "smoke", "--scheme", "scheme2", "--set", "gamma_thr_db=5"]
    assert main([*args, "--epochs", "1", "--out", str(out), "--quiet"]) == 0
    scenario = json.loads((out / "scenario.json").read_text())
    assert scenario["scheme"] == "scheme2" and scenario["gamma_thr_db"] == 5.0
    scenario_file = tmp_path / "scn.json"
    scenario_file.write_text(json.dumps({**scenario, "k_users": 6}))
    out2 = tmp_path / "from-file"
    args = ["train", "--profile", "smoke", "--scenario", str(scenario_file), "--epochs", "1"]
    assert main([*args, "--out", str(out2), "--quiet"]) == 0
    assert json.loads((out2 / "scenario.json").read_text())["k_users"] == 6


def test_reproduce_a_variant_from_the_command_line(tmp_path, capsys):
    out = tmp_path / "res"
    args = ["reproduce", "fig4", "--profile", "smoke", "--out", str(out), "--jobs", "1"]
    assert main([*args, "--set", "beam_action=slnr", "--hp", "alpha_lr=0.001"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert set(printed["fig4"]) >= {"csv", "json", "png", "trajectory"}
    run = out / "runs" / "smoke+alpha_lr=0.001,beam_action=slnr" / "sac-proposed-seed0"
    assert json.loads((run / "eval.json").read_text())["scenario"]["beam_action"] == "slnr"
    assert main([*args, "--hp", "alpha_lrr=0.001"]) == 2
    assert "alpha_lrr" in capsys.readouterr().err


class _Stop(Exception):
    pass


def test_one_table_of_profiles_for_train_and_reproduce(monkeypatch, tmp_path):
    """Each profile name means the same in `maisac train` and `maisac reproduce`: the same
    hyperparameters (task defaults, overrides, epochs), scenario and evaluation episodes."""
    import maisac.cli as cli
    import maisac.experiments as ex

    assert ex.PROFILES is PROFILES
    assert {k: p.epochs for k, p in PROFILES.items()} == {
        "smoke": 2,
        "quick30": 30,
        "quick": 100,
        "paper": 1200,
    }
    seen = {}

    def spy(env, cfg, run, **kw):
        seen.update(cfg=cfg, run=run, scenario=kw["env_spec"]["scenario"])
        raise _Stop  # before training

    monkeypatch.setattr(cli, "train", spy)
    for name, profile in PROFILES.items():
        for algo in ("sac", "ppo", "cmaes"):
            with pytest.raises(_Stop):
                main(["train", "--profile", name, "--algo", algo, "--out", str(tmp_path / name)])
            assert seen["cfg"] == ex.run_hyperparameters(algo, profile), (name, algo)
            assert seen["run"].eval_episodes == profile.eval_episodes
            spec = ex.RunSpec(algo, "proposed")
            assert seen["scenario"] == spec.scenario(profile).to_dict()
    with pytest.raises(_Stop):  # no --profile: DEFAULT_TRAIN_PROFILE's settings
        main(["train", "--out", str(tmp_path / "default")])
    assert seen["cfg"].epochs == PROFILES[DEFAULT_TRAIN_PROFILE].epochs
    assert seen["cfg"] == ex.run_hyperparameters("sac", PROFILES[DEFAULT_TRAIN_PROFILE])


def test_the_help_names_the_default_profile_from_its_one_place(capsys):
    """train --help reads the default profile from `maisac.profiles.DEFAULT_TRAIN_PROFILE`."""
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    default = PROFILES[DEFAULT_TRAIN_PROFILE]
    assert f"Default: {DEFAULT_TRAIN_PROFILE} ({default.epochs} epochs;" in out
    assert "--profile paper" in out


def test_each_command_takes_set_with_its_own_meaning():
    """--set is one option (KEY=VALUE, repeatable) in every command, explained for each."""
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    helps = {}
    for name, p in sub.choices.items():
        (opt,) = [a for a in p._actions if "--set" in a.option_strings]
        assert (opt.metavar, opt.default, type(opt).__name__) == (
            "KEY=VALUE",
            None,
            "_AppendAction",
        )
        helps[name] = opt.help
    assert len(set(helps.values())) == 4  # one text per command's meaning


def test_reproduce_refuses_an_out_folder_of_other_files(tmp_path, capsys):
    """reproduce --out into a folder of other things is refused, naming the folder and a file,
    before any work; nothing in it is touched."""
    (tmp_path / "paper.pdf").write_text("not a figure")
    args = ["reproduce", "fig4", "--profile", "smoke", "--out", str(tmp_path), "--jobs", "1"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert f"--out: {tmp_path} holds files that are not a reproduce's (paper.pdf)" in err
    assert [p.name for p in tmp_path.iterdir()] == ["paper.pdf"]


def test_train_applies_the_tasks_preset_records_it_and_takes_none(tmp_path, capsys):
    """On maisac, `maisac train` applies the maisac preset and records it by name; `--preset
    none` trains the learner's own defaults (plain SAC); an unknown preset, or another preset on
    --resume, is refused naming the option."""
    smoke = ["--profile", "smoke", "--quiet", "--eval-every", "0"]
    assert main(["train", *smoke, "--out", str(tmp_path / "m")]) == 0
    run = json.loads((tmp_path / "m" / "run.json").read_text())
    hp = run["hyperparameters"]
    assert run["preset"] == "maisac" and hp["gamma"] == 0.9 and hp["reward_grad_actor"] is True
    assert hp["episodes_per_epoch"] == 4
    assert main(["train", *smoke, "--preset", "none", "--out", str(tmp_path / "p")]) == 0
    run = json.loads((tmp_path / "p" / "run.json").read_text())
    hp = run["hyperparameters"]
    assert run["preset"] is None and hp["gamma"] == 0.99 and hp["reward_grad_actor"] is False
    assert hp["episodes_per_epoch"] == 1
    capsys.readouterr()
    assert main(["train", *smoke, "--preset", "bogus", "--out", str(tmp_path / "b")]) == 2
    assert "--preset: must be one of ['maisac'] or none" in capsys.readouterr().err
    assert main(["train", "--out", str(tmp_path / "m"), "--resume", "--preset", "none"]) == 2
    assert "trained with preset 'maisac'" in capsys.readouterr().err


def test_the_periodic_evaluation_follows_the_profile_unless_given():
    """`maisac train`'s --eval-every default is the profile's (quick: every 20 epochs, the
    others 10); given, it wins; other tasks keep 10."""
    import maisac.cli as cli

    def run_of(argv):
        args = build_parser().parse_args(["train", *argv])
        _, profile, _, _ = cli._train_defaults(args, None)
        return cli._train_run_config(args, None, profile, "out")

    assert run_of(["--profile", "quick"]).eval_every == PROFILES["quick"].eval_every == 50
    assert run_of([]).eval_every == 50  # quick is the default profile
    assert run_of(["--profile", "quick30"]).eval_every == 10
    assert run_of(["--profile", "quick", "--eval-every", "5"]).eval_every == 5
    assert run_of(["--env", "Pendulum-v1", "--profile", "quick"]).eval_every == 10
