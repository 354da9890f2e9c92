"""The README's main job (`maisac demo`) and the `reproduce` command line, end to end."""

from __future__ import annotations

import json

import pytest

from maisac.cli import main


def test_demo_writes_metrics_curve_recording_and_summary(tmp_path, capsys):
    out = tmp_path / "demo"
    argv = ["demo", "--out", str(out), "--epochs", "2", "--episodes", "1", "--quiet"]
    assert main([*argv, "--set", "episode_slots=5"]) == 0
    printed = capsys.readouterr()
    summary = json.loads(printed.out)
    names = ("metrics.csv", "curve.png", "episode.rrd", "checkpoint.pt", "summary.json")
    for name in names:
        assert (out / name).stat().st_size > 0, name
    assert summary["epochs"] == 2 and summary["scenario_overrides"] == {"episode_slots": 5}
    assert set(summary["sac"]) == {"mean_sum_rate_mbps", "sensing_ok_frac", "mean_return"}
    # the summary says plainly whether SAC beat the heuristic, with both numbers
    beat = summary["sac_beat_heuristic"]
    for key in ("mean_return", "mean_sum_rate_mbps"):
        assert beat[key] == (summary["sac"][key] > summary["heuristic"][key])
    line = next(x for x in printed.err.splitlines() if "the heuristic" in x)
    both = beat["mean_return"] and beat["mean_sum_rate_mbps"]
    assert ("beat the heuristic on return and sum rate" in line) == both
    assert f"return {summary['sac']['mean_return']:.1f}, " in line
    assert f"the heuristic's {summary['heuristic']['mean_sum_rate_mbps']:.1f} Mbit/s" in line
    saved = {n: (out / n).read_bytes() for n in (*names, "run.json")}

    # The same command again (the README's first command, re-run): the finished demo says it is
    # done, is shown again, and nothing in the folder is rewritten.
    assert main([*argv, "--set", "episode_slots=5"]) == 0
    printed = capsys.readouterr()
    assert json.loads(printed.out) == summary
    assert f"the demo in {out} is already done (2 epochs)" in printed.err
    assert "continuing" not in printed.err
    assert {n: (out / n).read_bytes() for n in saved} == saved

    # Other settings on a used folder: refused, naming the difference; nothing touched.
    assert main([*argv, "--set", "episode_slots=6"]) == 2
    err = capsys.readouterr().err
    assert "holds another demo" in err and "episode_slots" in err and "--force" in err
    assert main([*argv[:4], "1", *argv[5:], "--set", "episode_slots=5"]) == 2
    assert "epochs" in capsys.readouterr().err
    assert {n: (out / n).read_bytes() for n in saved} == saved

    # A longer demo continues the same run (resume), saying so, then --force starts afresh.
    longer = [*argv[:4], "3", *argv[5:-1], "--set", "episode_slots=5"]  # not --quiet
    assert main(longer) == 0
    printed = capsys.readouterr()
    assert json.loads(printed.out)["epochs"] == 3
    assert f"continuing the stopped demo in {out} from its checkpoint, to epoch 3" in printed.err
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


def test_the_curve_has_whole_epochs(tmp_path):
    from maisac.demo import draw_curve

    metrics = tmp_path / "metrics.csv"
    metrics.write_text("epoch,mean_sum_rate_mbps,sensing_ok_frac\n1,300,0.4\n2,310,0.5\n")
    fig = draw_curve(metrics, {"mean_sum_rate_mbps": 305.0, "sensing_ok_frac": 0.45})
    for ax in fig.axes:
        lo, hi = ax.get_xlim()
        ticks = [t for t in ax.get_xticks() if lo <= t <= hi]
        assert ticks and all(float(t).is_integer() for t in ticks), ticks


def test_the_verdict_says_who_won_with_both_numbers():
    from maisac.demo import verdict

    base = {"epochs": 10, "eval_episodes": 2}
    lost = {
        **base,
        "sac": {"mean_return": 1156.0, "mean_sum_rate_mbps": 261.0, "sensing_ok_frac": 0.5},
        "heuristic": {"mean_return": 1243.0, "mean_sum_rate_mbps": 281.0, "sensing_ok_frac": 0.4},
    }
    text = verdict(lost)
    assert "did not beat the heuristic on return or sum rate" in text
    assert "return 1156.0, below the heuristic's 1243.0" in text
    assert "sum rate 261.0 Mbit/s, below the heuristic's 281.0 Mbit/s" in text
    assert "(2 evaluation episodes, after 10 epochs)" in text
    won = {**lost, "sac": lost["heuristic"], "heuristic": lost["sac"]}
    assert "the trained SAC policy beat the heuristic on return and sum rate" in verdict(won)
    mixed = {**lost, "sac": {**lost["sac"], "mean_return": 1300.0}}
    assert "beat the heuristic on return but not on sum rate" in verdict(mixed)


def test_the_curve_draws_the_evaluated_points_where_the_run_has_them(tmp_path):
    """The eval_* columns (the deterministic policy on the heuristic's episodes) are the curve's
    points, one per evaluated epoch; the training episodes' values are drawn behind them."""
    from maisac.demo import draw_curve

    metrics = tmp_path / "metrics.csv"
    metrics.write_text(
        "epoch,mean_sum_rate_mbps,sensing_ok_frac,eval_sum_rate_mbps,eval_sensing_ok_frac\n"
        "1,300,0.4,,\n2,310,0.5,320.5,0.47\n3,290,0.3,,\n4,315,0.5,322.0,0.46\n"
    )
    fig = draw_curve(metrics, {"mean_sum_rate_mbps": 305.0, "sensing_ok_frac": 0.45})
    rate, sensing = fig.axes
    lines = {ln.get_label(): ln for ln in rate.get_lines()}
    evaluated = lines["SAC, evaluated (deterministic)"]
    assert list(evaluated.get_xdata()) == [2, 4] and list(evaluated.get_ydata()) == [320.5, 322.0]
    assert len(lines["SAC, training episodes"].get_xdata()) == 4
    evaluated = {ln.get_label(): ln for ln in sensing.get_lines()}["SAC, evaluated (deterministic)"]
    assert list(evaluated.get_ydata()) == [0.47, 0.46]


def test_the_demo_learner_is_the_preset():
    """The demo trains SAC with the maisac preset (the policy at every second update, the slot
    model on 64 rows), its epochs its own."""
    from maisac.demo import _learner_config
    from maisac.presets import learner_config

    demo = _learner_config(7)
    assert demo == learner_config("sac", "maisac", {"epochs": 7})
    assert demo.epochs == 7 and demo.policy_delay == 2 and demo.reward_grad_batch == 64
