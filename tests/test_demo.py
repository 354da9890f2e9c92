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
    for name in ("metrics.csv", "curve.png", "episode.rrd", "checkpoint.pt", "summary.json"):
        assert (out / name).stat().st_size > 0, name
    assert summary["epochs"] == 2 and summary["scenario_overrides"] == {"episode_slots": 5}
    assert set(summary["sac"]) == {"mean_sum_rate_mbps", "sensing_ok_frac", "mean_return"}
    # A used folder is refused without --resume or --force, with a clear message.
    assert main([*argv, "--set", "episode_slots=5"]) == 2
    assert "already holds a run" in capsys.readouterr().err


def test_reproduce_command_line(tmp_path, capsys):
    args = ["reproduce", "fig4", "--out", str(tmp_path), "--jobs", "1", "--profile", "smoke"]
    assert main(args) == 0
    paths = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["fig4"]
    assert paths["png"].endswith("fig4.png")
    assert main([*args, "--seeds", "-1"]) == 2
    assert "seeds" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:  # no default profile: say how long the runs train
        main(args[:-2])
    assert exc.value.code == 2 and "--profile" in capsys.readouterr().err
