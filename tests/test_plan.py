"""``maisac reproduce ... --dry-run`` (maisac/plan.py): the runs, their state, the CPU hours."""

from __future__ import annotations

import csv
import re

import pytest

from maisac.cli import main
from maisac.experiments import figure_runs, reproduce
from maisac.plan import (
    EPISODE_SECONDS,
    EPOCH_SECONDS,
    RUN_SECONDS,
    format_plan,
    plan,
)
from maisac.profiles import PROFILES


def test_a_fresh_folder_plans_every_run_at_the_table_cost(tmp_path):
    runs = plan(["fig5"], "paper", [0, 1], tmp_path)
    assert [p.spec for p in runs] == figure_runs("fig5", [0, 1])
    assert {p.status for p in runs} == {"pending"} and {p.cost_source for p in runs} == {"table"}
    by_algo = {p.spec.algo: p for p in runs}
    # SAC and DDPG play maisac's four episodes an epoch; PPO and CMA-ES one
    per_epoch = EPOCH_SECONDS["paper"]["sac"] + 3 * EPISODE_SECONDS["paper"]
    assert by_algo["sac"].seconds_left == pytest.approx(1200 * per_epoch + RUN_SECONDS["paper"])
    per_epoch = EPOCH_SECONDS["paper"]["ddpg"] + 3 * EPISODE_SECONDS["paper"]
    assert by_algo["ddpg"].seconds_left == pytest.approx(1200 * per_epoch + RUN_SECONDS["paper"])
    assert by_algo["ppo"].seconds_left == pytest.approx(
        1200 * EPOCH_SECONDS["paper"]["ppo"] + RUN_SECONDS["paper"]
    )
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_one_episode_an_epoch_plans_at_the_table_cost_alone(tmp_path):
    """``--hp episodes_per_epoch=1`` (Algorithm 2's one episode) costs EPOCH_SECONDS itself."""
    runs = plan(["fig5"], "paper", [0], tmp_path, hyperparameters={"episodes_per_epoch": 1})
    sac = next(p for p in runs if p.spec.algo == "sac")
    assert sac.seconds_left == pytest.approx(
        1200 * EPOCH_SECONDS["paper"]["sac"] + RUN_SECONDS["paper"]
    )


@pytest.mark.parametrize("profile", sorted(PROFILES))
def test_every_profile_can_be_planned(profile, tmp_path):
    """Each profile of maisac.profiles has a cost in both tables (quick30 once had none, and
    ``--dry-run --profile quick30`` failed with a KeyError)."""
    assert set(EPOCH_SECONDS) == set(EPISODE_SECONDS) == set(RUN_SECONDS) == set(PROFILES)
    runs = plan(["fig5"], profile, [0], tmp_path)
    epochs = PROFILES[profile].epochs
    sac = next(p for p in runs if p.spec.algo == "sac")
    per_epoch = EPOCH_SECONDS[profile]["sac"] + 3 * EPISODE_SECONDS[profile]
    assert sac.seconds_left == pytest.approx(epochs * per_epoch + RUN_SECONDS[profile])


def test_shared_runs_count_once_and_heuristics_cost_their_evaluation(tmp_path):
    runs = plan(["fig2", "fig4"], "quick", [0], tmp_path)
    names = [p.spec.name for p in runs]
    # fig4's run is fig2's proposed one; schemes 1-4 are their own runs (the MA arrays move)
    assert len(names) == len(set(names)) == 5
    assert next(p for p in runs if p.spec.name == "sac-proposed-seed0").figures == ["fig2", "fig4"]
    heur = next(p for p in plan(["fig7"], "quick", [0], tmp_path) if p.spec.algo == "heuristic")
    assert heur.epochs == 0 and heur.seconds_left == RUN_SECONDS["quick"]


def test_done_and_started_runs_and_their_measured_rates(tmp_path):
    """Finished runs cost nothing; a started one its epochs left at its own rate; a pending one
    the rate measured by the same learner's runs in the folder."""
    reproduce("fig4", "smoke", [0], tmp_path, jobs=1, hyperparameters={"epochs": 4})
    run = tmp_path / "runs" / "smoke+epochs=4" / "sac-proposed-seed0"
    finished = {name: (run / name).read_bytes() for name in ("eval.json", "metrics.csv")}
    (run / "eval.json").unlink()  # as if stopped after epoch 2: two rows left
    with open(run / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    with open(run / "metrics.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows[:2])
    runs = plan(["fig4"], "smoke", [0, 1], tmp_path, hyperparameters={"epochs": 4})
    started, pending = runs
    assert (started.status, started.epochs_done, started.cost_source) == ("started", 2, "run")
    rate = float(rows[1]["wall_time_s"]) / 2
    assert started.epoch_seconds == pytest.approx(rate)
    assert started.seconds_left == pytest.approx(2 * rate + RUN_SECONDS["smoke"])
    assert (pending.status, pending.cost_source) == ("pending", "folder")
    assert pending.epoch_seconds == pytest.approx(rate)
    text = format_plan(runs, "smoke", [0, 1])
    assert "fig4 (profile smoke, seeds 0 1): 2 runs, 0 done, 1 started, 1 pending" in text
    assert re.search(r"sac-proposed-seed0 +started 2/4", text)
    for name, data in finished.items():  # the run finished after all (its checkpoint is at 4)
        (run / name).write_bytes(data)
    done = plan(["fig4"], "smoke", [0], tmp_path, hyperparameters={"epochs": 4})[0]
    assert (done.status, done.seconds_left) == ("done", 0.0)


def test_the_cli_dry_run_lists_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "results"
    assert main(["reproduce", "fig7", "--profile", "quick", "--dry-run", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert text.startswith("fig7 (profile quick, seeds 0): 10 runs, 0 done, 0 started, 10 pending")
    assert "heuristic-proposed-gamma_thr_db=0.0-seed0" in text
    assert re.search(r"^total: 10 distinct runs .* [0-9.]+ CPU hours", text, re.M)
    assert not out.exists()
    argv = ["reproduce", "fig6", "--profile", "quick", "--dry-run", "--out", str(out)]
    assert main([*argv, "--set", "k_users=5"]) == 2


def test_the_readme_states_the_paper_total():
    """The README quotes `reproduce all --profile paper --seeds 0 1 2 --dry-run` on an empty
    folder: the number of runs and the CPU hours of the table."""
    from pathlib import Path

    from maisac.experiments import FIGURES

    text = format_plan(plan(sorted(FIGURES), "paper", [0, 1, 2], "/nonexistent"), "paper", [0])
    total = text.splitlines()[-1]
    runs, hours = re.search(r"total: (\d+) distinct runs.* ([0-9.]+) CPU hours", total).groups()
    readme = (Path(__file__).parents[1] / "README.md").read_text(encoding="utf-8")
    assert f"{runs} distinct runs" in readme and f"**{hours} CPU hours**" in readme
    assert total in readme  # the dry-run's own last line
