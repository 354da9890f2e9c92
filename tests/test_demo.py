"""The README's main job (`maisac demo`) and the `reproduce` command line, end to end."""

from __future__ import annotations

import json

import pytest

from maisac.cli import main


def test_demo_writes_metrics_curve_recording_and_summary(tmp_path, capsys):
    out = tmp_path / "demo"
    argv = ["demo", "--out", str(out), "--epochs", "2", "--episodes", "1", "--quiet"]
    assert main([*argv, "--set", "episode_slots=5"]) == 0
    summary = json.loads(capsys.readouterr().out)
    names = ("metrics.csv", "curve.png", "episode.rrd", "checkpoint.pt", "summary.json")
    for name in names:
        assert (out / name).stat().st_size > 0, name
    assert summary["epochs"] == 2 and summary["scenario_overrides"] == {"episode_slots": 5}
    assert set(summary["sac"]) == {"mean_sum_rate_mbps", "sensing_ok_frac", "mean_return"}
    saved = {n: (out / n).read_bytes() for n in (*names, "run.json")}

    # The same command again (the README's first command, re-run): the finished demo is shown
    # again and nothing in the folder is rewritten.
    assert main([*argv, "--set", "episode_slots=5"]) == 0
    assert json.loads(capsys.readouterr().out) == summary
    assert {n: (out / n).read_bytes() for n in saved} == saved

    # Other settings on a used folder: refused, naming the difference; nothing touched.
    assert main([*argv, "--set", "episode_slots=6"]) == 2
    err = capsys.readouterr().err
    assert "holds another demo" in err and "episode_slots" in err and "--force" in err
    assert main([*argv[:4], "1", *argv[5:], "--set", "episode_slots=5"]) == 2
    assert "epochs" in capsys.readouterr().err
    assert {n: (out / n).read_bytes() for n in saved} == saved

    # A longer demo continues the same run (resume), then --force starts afresh.
    assert main([*argv[:4], "3", *argv[5:], "--set", "episode_slots=5"]) == 0
    assert json.loads(capsys.readouterr().out)["epochs"] == 3
    assert main([*argv, "--set", "episode_slots=6", "--force"]) == 0
    assert json.loads(capsys.readouterr().out)["scenario_overrides"] == {"episode_slots": 6}


def test_reproduce_command_line(tmp_path, capsys):
    args = ["reproduce", "fig4", "--out", str(tmp_path), "--jobs", "1"]
    assert main([*args, "--profile", "smoke"]) == 0
    paths = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["fig4"]
    assert paths["png"].endswith("fig4.png")
    for bad, option in (
        ([], "--profile"),  # no default profile: the user says how long the runs train
        (["--profile", "smoke", "--seeds", "-1"], "--seeds"),
        (["--profile", "smoke", "--jobs", "0"], "--jobs"),
        (["--profile", "smoke", "--jobs", "-3"], "--jobs"),
        (["--profile", "huge"], "--profile"),
    ):
        with pytest.raises(SystemExit) as exc:
            main([*args, *bad])
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert option in err and "Traceback" not in err
