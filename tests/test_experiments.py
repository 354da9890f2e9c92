"""Tests of the experiment runner (maisac/experiments.py and the modules beside it: figures,
pool, results, plots, optimum_figure): every figure at the smoke profile."""

from __future__ import annotations

import csv
import json
import math

import pytest

from maisac.experiments import FIGURES, SWEEPS, figure_runs, plot_figure, reproduce

METRICS = ("mean_sum_rate_mbps", "sensing_ok_frac", "mean_return")


def read(path):
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    """All six figures at the smoke profile, two seeds, into one folder (runs are shared)."""
    out = tmp_path_factory.mktemp("results")
    paths = {fig: reproduce(fig, "smoke", [0, 1], out, jobs=1) for fig in sorted(FIGURES)}
    return out, paths


@pytest.mark.parametrize("fig", sorted(FIGURES))
def test_each_figure_writes_its_files_with_one_row_per_run(smoke, fig):
    out, paths = smoke
    rows = read(paths[fig]["csv"])
    specs = figure_runs(fig, [0, 1])
    assert len(rows) == len(specs)
    assert {r["seed"] for r in rows} == {"0", "1"}
    for r in rows:
        assert r["figure"] == fig and r["profile"] == "smoke"
        for col in METRICS:
            assert math.isfinite(float(r[col])), (fig, col, r)
        assert 0.0 <= float(r["sensing_ok_frac"]) <= 1.0
        assert (out / r["run_dir"] / "eval.json").exists()
    if fig in SWEEPS:
        param, values = SWEEPS[fig]
        assert {r["param"] for r in rows} == {param}
        assert sorted({float(r["value"]) for r in rows}) == sorted(float(v) for v in values)
    meta = json.loads(paths[fig]["json"].read_text())
    assert meta["profile"] == "smoke" and meta["seeds"] == [0, 1]
    assert "torch" in meta["versions"] and len(meta["runs"]) == len(specs)
    assert paths[fig]["png"].stat().st_size > 10_000


def test_training_curves_have_every_epoch(smoke):
    out, paths = smoke
    for fig, key, names in (
        ("fig2", "scheme", {"proposed", "scheme1", "scheme2", "scheme3", "scheme4"}),
        ("fig5", "algo", {"sac", "ddpg", "ppo", "cmaes"}),
    ):
        rows = read(paths[fig]["curves"])
        assert {r[key] for r in rows} == names
        for name in names:
            for seed in ("0", "1"):
                epochs = [int(r["epoch"]) for r in rows if r[key] == name and r["seed"] == seed]
                assert epochs == [1, 2]
        assert all(math.isfinite(float(r["cumulative_reward"])) for r in rows)


def test_fig4_trajectory_has_every_slot_and_entity(smoke):
    out, paths = smoke
    rows = read(paths["fig4"]["trajectory"])
    seed0 = [r for r in rows if r["seed"] == "0"]
    slots = sorted({int(r["slot"]) for r in seed0})
    assert slots == list(range(6))  # slots 0..T with T = 5 at the smoke profile
    kinds = {(r["kind"], r["id"]) for r in seed0}
    assert {("uav", "0"), ("uav", "2"), ("user", "8"), ("target", "2")} <= kinds


def test_plot_reads_only_the_files(smoke, tmp_path):
    """The PNG is drawn from the CSV files alone: copy them elsewhere and redraw."""
    out, paths = smoke
    for name in ("fig7.csv", "fig2.csv", "fig2_curves.csv"):
        (tmp_path / name).write_bytes((out / name).read_bytes())
    assert plot_figure("fig7", tmp_path).stat().st_size > 10_000
    assert plot_figure("fig2", tmp_path).stat().st_size > 10_000


def test_interrupted_reproduce_resumes_without_redoing_finished_runs(smoke, capfd):
    out, paths = smoke
    runs = out / "runs" / "smoke"
    finished = {p: p.stat().st_mtime_ns for p in runs.glob("*/eval.json")}
    # Interrupt one run after training (its checkpoint stays, its done-marker is lost).
    victim = runs / "sac-proposed-seed0" / "eval.json"
    before = json.loads(victim.read_text())
    victim.unlink()
    reproduce("fig4", "smoke", [0, 1], out, jobs=1)
    err = capfd.readouterr().err
    assert "2 runs, 1 already done" in err
    after = json.loads(victim.read_text())
    assert after["mean_sum_rate_mbps"] == before["mean_sum_rate_mbps"]
    for p, mtime in finished.items():
        if p != victim:
            assert p.stat().st_mtime_ns == mtime, p


def test_a_new_evaluation_size_reevaluates_without_retraining(smoke, capfd):
    """A finished run evaluated on another number of episodes (an older profile's) is evaluated
    again from its checkpoint: its training is not repeated, its numbers are those of the new
    size, and runs already of that size are left alone."""
    import maisac.experiments as ex

    out, _ = smoke
    runs = out / "runs" / "smoke"
    victim = runs / "sac-proposed-seed1" / "eval.json"
    old = json.loads(victim.read_text())
    old["episodes"] = 7
    victim.write_text(json.dumps(old))
    ckpt = runs / "sac-proposed-seed1" / "checkpoint.pt"
    ckpt_bytes = ckpt.read_bytes()
    other = runs / "sac-proposed-seed0" / "eval.json"
    other_mtime = other.stat().st_mtime_ns
    reproduce("fig4", "smoke", [0, 1], out, jobs=1)
    assert "2 runs, 1 already done" in capfd.readouterr().err
    new = json.loads(victim.read_text())
    assert new["episodes"] == ex.PROFILES["smoke"].eval_episodes
    assert new["mean_sum_rate_mbps"] == pytest.approx(old["mean_sum_rate_mbps"])
    assert ckpt.read_bytes() == ckpt_bytes  # not trained again
    assert other.stat().st_mtime_ns == other_mtime


def test_a_fixed_array_scheme_is_served_by_its_twins_run_only_while_arrays_are_fixed(smoke):
    """fig2 at the defaults (candidate layouts: the MA arrays move): every scheme is its own run;
    with the arrays fixed (a profile or variant with antenna_action='fixed') scheme 2's rows
    would be scheme 1's run and scheme 4's scheme 3's (`serving_run`)."""
    from maisac.experiments import PROFILES, Profile, RunSpec, serving_run

    out, paths = smoke
    rows = {(r["scheme"], r["seed"]): r for r in read(paths["fig2"]["csv"])}
    for fa, ma in (("scheme2", "scheme1"), ("scheme4", "scheme3")):
        for seed in ("0", "1"):
            a, b = rows[(fa, seed)], rows[(ma, seed)]
            assert a["run_dir"] == f"runs/smoke/sac-{fa}-seed{seed}"
            assert b["run_dir"] == f"runs/smoke/sac-{ma}-seed{seed}"
        assert (out / "runs" / "smoke" / f"sac-{fa}-seed0").exists()
    smoke_prof = PROFILES["smoke"]
    fixed = Profile(
        smoke_prof.epochs,
        smoke_prof.eval_episodes,
        smoke_prof.scenario + (("antenna_action", "fixed"),),
        smoke_prof.hyperparameters,
    )
    spec = RunSpec("sac", "scheme2", "n_antennas", 6, 1)
    assert serving_run(spec, fixed) == RunSpec("sac", "scheme1", "n_antennas", 6, 1)
    assert serving_run(spec, smoke_prof) == spec
    assert serving_run(RunSpec("sac", "proposed"), fixed) == RunSpec("sac", "proposed")
    twin = RunSpec("sac", "proposed", "n_antennas", 6, 1, fixed_arrays=True)
    assert serving_run(twin, smoke_prof) == twin
    assert serving_run(twin, fixed) == RunSpec("sac", "proposed", "n_antennas", 6, 1)


def test_fig3_has_the_proposed_schemes_fixed_array_twin_at_every_m(smoke):
    """fig3 runs proposed twice at each M: as it is (the arrays move) and with the arrays held
    at λ/2 (`RunSpec.fixed_arrays`), every other setting the same; its rows say which, and the
    legend names the twin."""
    from maisac.experiments import PROFILES, RunSpec, draw_figure

    out, paths = smoke
    profile = PROFILES["smoke"]
    twins = [s for s in figure_runs("fig3", [0]) if s.fixed_arrays]
    assert [(s.algo, s.scheme, s.value) for s in twins] == [
        ("sac", "proposed", m if m != 4 else None) for m in (2, 4, 6, 8)
    ]
    for s in twins:
        sweep = "" if s.param is None else f"-n_antennas={s.value}"
        assert s.name == f"sac-proposed-fa{sweep}-seed0"
        fa = s.scenario(profile)
        ma = RunSpec(s.algo, s.scheme, s.param, s.value, s.seed).scenario(profile)
        assert ma.antenna_action != "fixed" and fa == ma.replace(antenna_action="fixed")
    rows = read(paths["fig3"]["csv"])
    fa_rows = [r for r in rows if r["fixed_arrays"] == "True"]
    assert len(fa_rows) == 8 and {r["scheme"] for r in fa_rows} == {"proposed"}
    assert all("-fa" in r["run_dir"] for r in fa_rows)
    assert all("-fa" not in r["run_dir"] for r in rows if r["fixed_arrays"] == "False")
    ma_rows = {
        (r["value"], r["seed"]): r["mean_return"]
        for r in rows
        if r["scheme"] == "proposed" and r["algo"] == "sac" and r["fixed_arrays"] == "False"
    }
    assert any(r["mean_return"] != ma_rows[(r["value"], r["seed"])] for r in fa_rows)
    record = json.loads((out / fa_rows[0]["run_dir"] / "eval.json").read_text())
    assert record["fixed_arrays"] is True and record["scenario"]["antenna_action"] == "fixed"
    labels = [t.get_text() for t in draw_figure("fig3", out).axes[0].get_legend().get_texts()]
    assert "proposed, arrays fixed (SAC)" in labels and "proposed (SAC)" in labels


def test_ma_gain_pairs_each_movable_run_with_its_fixed_array_twin():
    """Hand case: MA's sum rate over FA's and the return and sensing differences, paired by
    learner, value and seed; a run without its twin and the heuristic give no row."""
    from maisac.results import ma_gain_rows

    def row(scheme, seed, rate, ret, sens, fixed=False, algo="sac", value="4"):
        return {"algo": algo, "scheme": scheme, "fixed_arrays": str(fixed), "param": "n_antennas",
                "value": value, "seed": seed, "mean_sum_rate_mbps": rate, "mean_return": ret,
                "sensing_ok_frac": sens}  # fmt: skip

    rows = [
        row("proposed", "0", 120.0, -50.0, 0.5),
        row("proposed", "0", 100.0, -80.0, 0.25, fixed=True),
        row("scheme1", "0", 90.0, 10.0, 0.5),
        row("scheme2", "0", 60.0, 20.0, 0.75),
        row("proposed", "1", 99.0, 1.0, 0.5),  # no twin at seed 1
        row("proposed", "0", 50.0, 1.0, 0.5, algo="heuristic"),
    ]
    got = {(g["ma"], g["seed"]): g for g in ma_gain_rows(rows)}
    assert set(got) == {("proposed", "0"), ("scheme1", "0")}
    p, s = got[("proposed", "0")], got[("scheme1", "0")]
    assert p["fa"] == "proposed, arrays fixed" and s["fa"] == "scheme2"
    assert p["sum_rate_ratio"] == pytest.approx(1.2) and s["sum_rate_ratio"] == pytest.approx(1.5)
    assert p["return_gain"] == pytest.approx(30.0) and s["return_gain"] == pytest.approx(-10.0)
    assert p["sensing_gain"] == pytest.approx(0.25) and s["sensing_gain"] == pytest.approx(-0.25)


def test_fig3_writes_and_draws_the_ma_gain_beside_the_optimums(smoke, tmp_path):
    """fig3_ma_gain.csv has a row per pair, M and seed, equal to the ratio of fig3.csv's rows;
    the figure's second panel draws it, and the optimum's MA / FA where fig3-optimum.csv is in
    the same folder."""
    import shutil

    from maisac.experiments import draw_figure

    out, paths = smoke
    gains = read(out / "fig3_ma_gain.csv")
    assert len(gains) == 2 * 4 * 2  # (proposed, scheme1) x M x seeds
    rows = read(paths["fig3"]["csv"])
    rate = {(r["scheme"], r["fixed_arrays"], r["value"], r["seed"]): float(r["mean_sum_rate_mbps"])
            for r in rows if r["algo"] == "sac"}  # fmt: skip
    for g in gains:
        ma, fa = ("proposed", "False"), ("proposed", "True")
        if g["ma"] == "scheme1":
            ma, fa = ("scheme1", "False"), ("scheme2", "False")
        want = rate[(*ma, g["value"], g["seed"])] / rate[(*fa, g["value"], g["seed"])]
        assert float(g["sum_rate_ratio"]) == pytest.approx(want)
    for name in ("fig3.csv", "fig3.json"):
        shutil.copy(out / name, tmp_path / name)
    f = draw_figure("fig3", tmp_path)
    assert len(f.axes) == 2
    labels = [t.get_text() for t in f.axes[1].get_legend().get_texts()]
    assert labels == ["proposed / proposed, arrays fixed (SAC)", "scheme1 / scheme2 (SAC)"]
    optimum = "n_antennas,arrangement,sum_rate_over_fa_mean\n2,ma,1.1\n4,ma,1.2\n2,fa,1.0\n"
    (tmp_path / "fig3-optimum.csv").write_text(optimum)
    f = draw_figure("fig3", tmp_path)
    labels = [t.get_text() for t in f.axes[1].get_legend().get_texts()]
    assert "per-slot optimum, MA / FA (fig3-optimum)" in labels
    line = [ln for ln in f.axes[1].get_lines() if ln.get_label().startswith("per-slot")]
    assert list(line[0].get_xdata()) == [2, 4] and list(line[0].get_ydata()) == [1.1, 1.2]
    assert len(draw_figure("fig7", out).axes) == 1  # no pairs: one panel
    fig2 = read(out / "fig2_ma_gain.csv")  # scheme1 / scheme2 and scheme3 / scheme4 per seed
    assert sorted((g["ma"], g["fa"], g["seed"]) for g in fig2) == [
        (ma, fa, seed) for ma, fa in (("scheme1", "scheme2"), ("scheme3", "scheme4"))
        for seed in ("0", "1")
    ]  # fmt: skip
    assert len(draw_figure("fig2", out).axes) == 1  # curves: no second panel
    assert not (out / "fig7_ma_gain.csv").exists()


def test_a_fixed_array_twin_needs_a_scheme_whose_antennas_move():
    from maisac.experiments import RunSpec

    for scheme in ("scheme2", "scheme4"):
        with pytest.raises(ValueError, match="fixed_arrays"):
            RunSpec("sac", scheme, fixed_arrays=True)
    assert RunSpec("sac", "scheme3", fixed_arrays=True).name == "sac-scheme3-fa-seed0"


def test_parallel_processes_give_the_same_numbers(smoke, tmp_path):
    out, _ = smoke
    paths = reproduce("fig7", "smoke", [0, 1], tmp_path, jobs=2)
    a = {(r["algo"], r["scheme"], r["value"], r["seed"]): r for r in read(paths["csv"])}
    b = {(r["algo"], r["scheme"], r["value"], r["seed"]): r for r in read(out / "fig7.csv")}
    assert a.keys() == b.keys()
    for k in a:
        assert float(a[k]["mean_sum_rate_mbps"]) == pytest.approx(
            float(b[k]["mean_sum_rate_mbps"]), rel=1e-9
        )


def test_bad_arguments_are_refused(tmp_path):
    with pytest.raises(ValueError, match="figure"):
        reproduce("fig9", "smoke", [0], tmp_path)
    with pytest.raises(ValueError, match="profile"):
        reproduce("fig2", "huge", [0], tmp_path)
    with pytest.raises(ValueError, match="seeds"):
        reproduce("fig2", "smoke", [], tmp_path)


def test_a_variant_runs_in_its_own_folder_with_its_overrides(smoke, tmp_path):
    """--set/--hp: every run gets the overrides, lives under runs/PROFILE+NAME, and the figure
    files say which variant they are; the plain runs are not touched."""
    out, _ = smoke
    paths = reproduce(
        "fig4",
        "smoke",
        [0],
        tmp_path,
        jobs=1,
        scenario={"beam_action": "slnr"},
        hyperparameters={"alpha_lr": 0.001},
    )
    run = tmp_path / "runs" / "smoke+alpha_lr=0.001,beam_action=slnr" / "sac-proposed-seed0"
    rec = json.loads((run / "eval.json").read_text())
    assert rec["scenario"]["beam_action"] == "slnr"
    assert rec["hyperparameters"]["alpha_lr"] == 0.001
    assert rec["overrides"] == {
        "scenario": {"beam_action": "slnr"},
        "hyperparameters": {"alpha_lr": 0.001},
    }
    rows = read(paths["csv"])
    assert [r["variant"] for r in rows] == ["alpha_lr=0.001,beam_action=slnr"]
    assert json.loads(paths["json"].read_text())["overrides"]["scenario"] == {"beam_action": "slnr"}
    assert not (tmp_path / "runs" / "smoke").exists()
    # the same policy seed on another action meaning: a different evaluation
    plain = json.loads((out / "runs" / "smoke" / "sac-proposed-seed0" / "eval.json").read_text())
    assert plain["scenario"]["beam_action"] == "wmmse"  # the default
    assert rec["mean_sum_rate_mbps"] != plain["mean_sum_rate_mbps"]


def test_bad_overrides_are_refused_before_any_work(tmp_path):
    with pytest.raises(ValueError, match="k_users"):
        reproduce("fig6", "smoke", [0], tmp_path, scenario={"k_users": 5})
    with pytest.raises(ValueError, match="scheme"):
        reproduce("fig2", "smoke", [0], tmp_path, scenario={"scheme": "scheme1"})
    with pytest.raises(ValueError, match="beem_action"):
        reproduce("fig2", "smoke", [0], tmp_path, scenario={"beem_action": "absolute"})
    with pytest.raises(ValueError, match="beam_action"):
        reproduce("fig2", "smoke", [0], tmp_path, scenario={"beam_action": "sideways"})
    with pytest.raises(ValueError, match="alpha_lrr"):
        reproduce("fig5", "smoke", [0], tmp_path, hyperparameters={"alpha_lrr": 1e-3})
    assert not (tmp_path / "runs").exists()


def test_figures_name_their_reading():
    from maisac.config import ScenarioConfig
    from maisac.experiments import reading_label

    assert reading_label(ScenarioConfig().to_dict()) == (
        "beams wmmse, power entity, flight ascent (2 starts), antennas candidates"
    )
    literal = ScenarioConfig(
        beam_action="absolute", power_action="slot", flight_action="absolute",
        antenna_action="positions",
    )  # fmt: skip
    assert reading_label(literal.to_dict()) == (
        "beams absolute, power slot, flight absolute, antennas positions"
    )


def test_figures_name_the_learners_epoch():
    from maisac.experiments import loop_label

    heuristic = {"run": "heuristic-proposed-seed0", "hyperparameters": None}
    ppo = {"run": "ppo-proposed-seed0", "hyperparameters": {"rollout_steps": None}}
    sac = {"run": "sac-proposed-seed0", "hyperparameters": {"episodes_per_epoch": 4}}
    ddpg = {"run": "ddpg-proposed-seed0", "hyperparameters": {"episodes_per_epoch": 4}}
    # since the one collector, several episodes are always played at once
    assert loop_label([heuristic, ppo, sac, ddpg, sac]) == (
        "SAC, DDPG: 4 episodes an epoch, played at once"
    )
    older = {"run": "ddpg-x-seed1", "hyperparameters": {"episodes_per_epoch": 2,
                                                        "collect_batched": False}}  # fmt: skip
    assert loop_label([sac, older]) == (
        "SAC: 4 episodes an epoch, played at once; DDPG: 2 episodes an epoch"
    )
    assert loop_label([{"run": "sac-proposed-seed0", "hyperparameters": {}}]) == (
        "SAC: 1 episode an epoch"  # a record from before the field
    )
    assert loop_label([heuristic, ppo]) == ""


def test_an_epochs_override_is_honoured(tmp_path):
    """--hp epochs=N trains N epochs (it was accepted, then overwritten by the profile's)."""
    paths = reproduce("fig4", "smoke", [0], tmp_path, jobs=1, hyperparameters={"epochs": 3})
    rows = read(paths["csv"])
    assert [r["epochs"] for r in rows] == ["3"]
    run = tmp_path / rows[0]["run_dir"]
    assert [int(r["epoch"]) for r in read(run / "metrics.csv")] == [1, 2, 3]


def test_the_legend_says_which_lines_are_one_system(smoke):
    """A fixed-array scheme whose rows its twin's runs served (the arrays fixed) has a legend
    note saying so; at the defaults (the MA arrays move) each scheme is its own run and no
    legend entry has one."""
    from maisac.experiments import draw_figure, twin_notes

    out, paths = smoke
    rows = read(paths["fig2"]["csv"])
    assert twin_notes(rows) == {}
    labels = {
        fig: [t.get_text() for t in draw_figure(fig, out).axes[0].get_legend().get_texts()]
        for fig in ("fig2", "fig3")
    }
    assert "scheme2" in labels["fig2"] and "scheme1" in labels["fig2"]
    assert not any("arrays are fixed" in t for t in labels["fig2"] + labels["fig3"])
    served = [dict(r, run_dir=r["run_dir"].replace("scheme2", "scheme1").replace(
        "scheme4", "scheme3")) for r in rows]  # fmt: skip
    assert twin_notes(served) == {
        "scheme2": "= scheme1 while the arrays are fixed",
        "scheme4": "= scheme3 while the arrays are fixed",
    }
    fig3 = read(paths["fig3"]["csv"])
    assert twin_notes(fig3) == {}
    served = [dict(r, run_dir=r["run_dir"].replace("-fa", "")) for r in fig3]
    assert twin_notes(served) == {"proposed, arrays fixed": "= proposed while the arrays are fixed"}


def test_epoch_axes_have_whole_numbers(smoke):
    """Two smoke epochs: the ticks are 1 and 2, not 1.0, 1.2, ..., 2.0."""
    from maisac.experiments import draw_figure

    out, _ = smoke
    for fig in ("fig2", "fig5"):
        ax = draw_figure(fig, out).axes[0]
        ticks = [t for t in ax.get_xticks() if ax.get_xlim()[0] <= t <= ax.get_xlim()[1]]
        assert ticks and all(float(t).is_integer() for t in ticks), (fig, ticks)


def test_an_output_folder_of_other_files_is_refused(smoke, tmp_path):
    """reproduce --out into a folder holding files that are not a reproduce's is refused before
    any work, naming the folder and the files; nothing is deleted. A folder holding only a
    previous reproduce (any figure's) is accepted."""
    from maisac.experiments import check_output_folder, reproduce_optimum

    out, _ = smoke
    check_output_folder(out)  # six figures and their runs: accepted
    check_output_folder(tmp_path / "new")  # not there yet: accepted
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    (mixed / "notes.txt").write_text("mine")
    (mixed / "fig2.csv").write_text("")
    (mixed / ".fig2.json.123.tmp").write_text("")
    with pytest.raises(
        ValueError, match=r"mixed holds files that are not a reproduce's \(notes.txt\)"
    ):
        reproduce("fig4", "smoke", [0], mixed, jobs=1)
    with pytest.raises(ValueError, match="notes.txt"):
        reproduce_optimum("smoke", mixed, jobs=1)
    assert sorted(p.name for p in mixed.iterdir()) == [
        ".fig2.json.123.tmp",
        "fig2.csv",
        "notes.txt",
    ]


def test_the_optimum_figure_has_a_measurement_for_every_profile():
    from maisac.experiments import OPTIMUM_PROFILES, PROFILES

    assert list(OPTIMUM_PROFILES) == list(PROFILES)


def test_the_curves_skip_epochs_that_played_nothing(tmp_path):
    """A run with ``epochs_per_wave`` > 1 has epochs without episodes (NaN reward in
    metrics.csv): its training curve keeps only the epochs that played, per episode."""
    from maisac.figures import RunSpec
    from maisac.results import _curve_rows

    cols = "epoch,env_steps,updates,cumulative_reward,mean_sum_rate_mbps,sensing_ok_frac,episodes"
    (tmp_path / "metrics.csv").write_text(
        f"{cols}\n1,40,8,80.0,300.0,0.5,8\n2,40,16,,,,0\n3,80,24,160.0,310.0,0.6,8\n"
    )
    rows = _curve_rows("fig2", RunSpec("sac", "proposed"), tmp_path)
    assert [r["epoch"] for r in rows] == [1, 3]
    assert [r["cumulative_reward"] for r in rows] == [10.0, 20.0]
