"""Tests of the flight planner (maisac/planner.py): its settings, the constraints of every flight it
returns, its imagined returns against the environment's own steps, a brute-force grid at H = 1,
and batched episodes against one-by-one."""

from __future__ import annotations

import copy
import itertools
import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from maisac.config import ScenarioConfig
from maisac.env import MAISACVectorEnv
from maisac.planner import FlightPlanner, PlannerSettings, play_planned

SHORT = dict(episode_slots=6, recluster_slots=4, antenna_action="fixed")


@pytest.mark.parametrize(
    "kw, field",
    [
        (dict(horizon=0), "horizon"),
        (dict(population=2), "population"),
        (dict(iterations=1.5), "iterations"),
        (dict(knots=0), "knots"),
        (dict(elites=40, population=32), "elites"),
        (dict(init_std=-1.0), "init_std"),
        (dict(min_std=0.6, init_std=0.5), "min_std"),
        (dict(imagined_antennas="free"), "imagined_antennas"),
        (dict(knows_draws=1), "knows_draws"),
    ],
)
def test_settings_refuse_bad_values_by_name(kw, field):
    with pytest.raises(ValueError, match=field):
        PlannerSettings(**kw)


def test_the_fixed_circle_has_no_flight_to_plan():
    env = MAISACVectorEnv(1, ScenarioConfig(scheme="scheme3", **SHORT))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="circle"):
        FlightPlanner().reset(env.core, [0])


@settings(max_examples=6, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    horizon=st.integers(1, 4),
    knots=st.integers(1, 4),
    scheme=st.sampled_from(["proposed", "scheme1", "scheme2"]),
)
def test_every_planned_flight_keeps_the_box_and_the_speed_limit(seed, horizon, knots, scheme):
    cfg = ScenarioConfig(scheme=scheme, **SHORT)
    env = MAISACVectorEnv(2, cfg)
    env.reset(seed=seed)
    core = env.core
    planner = FlightPlanner(
        PlannerSettings(horizon=horizon, knots=knots, population=6, iterations=2, elites=2)
    )
    planner.reset(core, [seed, seed + 1])
    lo = torch.tensor([0.0, 0.0, cfg.z_min_m], dtype=torch.float64)
    hi = torch.tensor([cfg.area_m, cfg.area_m, cfg.z_max_m], dtype=torch.float64)
    for _ in range(cfg.episode_slots):
        pos = core.state.uav_pos.clone()
        new = planner.plan(core)
        assert bool(((new >= lo) & (new <= hi)).all())  # (17e-17g)
        assert float(torch.linalg.vector_norm(new - pos, dim=-1).max()) <= cfg.v_max_m * (1 + 1e-12)
        core.step(core.heuristic_action(), uav_next=new)


def _hand_built(cfg: ScenarioConfig) -> MAISACVectorEnv:
    """Two UAVs at 100 m height, one user and one target on the ground, everything still."""
    env = MAISACVectorEnv(1, cfg)
    env.reset(seed=3)
    core = env.core
    uav = torch.tensor([[[150.0, 200.0, 100.0], [330.0, 260.0, 100.0]]], dtype=torch.float64)
    users = torch.tensor([[[170.0, 160.0, 0.0]]], dtype=torch.float64)
    targets = torch.tensor([[[300.0, 300.0, 0.0]]], dtype=torch.float64)
    still = torch.zeros(1, 2, 2, dtype=torch.float64)
    core.enter_slot(uav, users, targets, still, core.fa_r.expand(1, 2, -1).clone())
    return env


HAND = dict(
    n_uav=2,
    k_users=1,
    k_targets=1,
    scheme="scheme1",
    episode_slots=3,
    user_speed_max=0.0,
    attitude_std_deg=0.0,
    antenna_action="fixed",
)


def _next_slot_value(core, new) -> float:
    """What a real step says displacement ``new`` is worth at H = 1: the next slot's reward
    (se - sensing penalty) less f_col per collision of the move."""
    c = copy.deepcopy(core)
    _, _, _, info = c.step(c.heuristic_action(), uav_next=new)
    _, _, _, info2 = c.step(c.heuristic_action())
    return float(
        info2["spectral_efficiency"][0]
        - info2["sensing_penalty"][0]
        - c.cfg.f_col * info["collisions"][0]
    )


def test_imagined_returns_are_the_environments_own_next_slot():
    env = _hand_built(ScenarioConfig(**HAND))
    core = env.core
    planner = FlightPlanner(PlannerSettings(horizon=1, imagined_antennas=None, knows_draws=True))
    gen = torch.Generator().manual_seed(0)
    cmds = torch.rand((1, 5, 1, 2, 3), generator=gen, dtype=torch.float64) * 2 - 1
    val, flown = planner.imagined_returns(core, cmds)
    for p in range(5):
        new = core.state.uav_pos + core.cfg.v_max_m * flown[:, p, 0]
        assert val[0, p].item() == pytest.approx(_next_slot_value(core, new), rel=1e-12)


def test_h1_planner_matches_a_brute_force_grid_of_velocities():
    env = _hand_built(ScenarioConfig(**HAND))
    core = env.core
    axis = torch.linspace(-1, 1, 5, dtype=torch.float64)
    one = torch.tensor(list(itertools.product(axis, axis, axis)), dtype=torch.float64)  # [125, 3]
    grid = torch.stack(
        [torch.stack([a, b]) for a, b in itertools.product(one, one)]
    )  # [G, 2, 3]: every pair of the UAVs' commands
    grid = grid[torch.linalg.vector_norm(grid, dim=-1).max(-1).values <= 1 + 1e-12]
    s = PlannerSettings(
        horizon=1, population=64, iterations=8, elites=8, imagined_antennas=None, knows_draws=True
    )
    planner = FlightPlanner(s)
    val, _ = planner.imagined_returns(core, grid.view(1, -1, 1, 2, 3))
    best_grid = float(val.max())
    planner.reset(core, [0])
    new = planner.plan(core)
    got = _next_slot_value(core, new)
    assert got == pytest.approx(float(planner.last_value[0]), rel=1e-12)
    # the continuous search does at least as well as the grid's best (and the grid's spread is
    # real: hovering is worse), by less than the grid's whole spread (the landscape is smooth)
    spread = best_grid - float(val.min())
    assert spread > 1e-3 * abs(best_grid)
    assert got >= best_grid - 1e-9 * abs(best_grid)
    assert got <= best_grid + spread


def test_the_plan_is_never_worse_than_the_heuristics_flight_on_the_imagined_slots():
    cfg = ScenarioConfig(**SHORT)
    env = MAISACVectorEnv(2, cfg)
    env.reset(seed=5)
    core = env.core
    planner = FlightPlanner(PlannerSettings(horizon=3, population=5, iterations=1, elites=2))
    planner.reset(core, [5, 6])
    for _ in range(3):
        heur, _ = planner.imagined_returns(
            core, torch.zeros(2, 1, 3, cfg.n_uav, 3, dtype=torch.float64), torch.tensor([True])
        )
        new = planner.plan(core)
        assert bool((planner.last_value >= heur[:, 0] - 1e-9 * heur[:, 0].abs()).all())
        core.step(core.heuristic_action(), uav_next=new)


def test_batched_episodes_plan_as_one_by_one():
    cfg = ScenarioConfig(**SHORT)
    s = PlannerSettings(horizon=3, population=6, iterations=2, elites=2)
    both = play_planned(cfg, 2, 100, s)
    alone = [play_planned(cfg, 1, 100 + i, s)["returns"][0] for i in range(2)]
    np.testing.assert_allclose(both["returns"], alone, rtol=1e-9)
    assert both["steps"] == 2 * cfg.episode_slots
    assert both["settings"]["horizon"] == 3
    assert math.isfinite(both["planner_s_per_slot"])


def test_play_planned_refuses_bad_episodes():
    with pytest.raises(ValueError, match="episodes"):
        play_planned(ScenarioConfig(**SHORT), 0)


def test_the_flight_reference_example_writes_resumes_and_refuses_other_settings(tmp_path):
    """examples/flight_reference.py end to end on 3-slot episodes: a row per flight, a rerun
    adds nothing, a rerun under other planner settings is refused."""
    import csv
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "examples" / "flight_reference.py"
    out = tmp_path / "f.csv"
    base = [sys.executable, str(script), "--horizons", "1", "--seeds", "0", "--episodes", "1"]
    base += ["--slots", "3", "--population", "4", "--iterations", "1", "--elites", "2"]
    done = subprocess.run([*base, "--out", str(out)], capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    rows = list(csv.DictReader(out.open()))
    assert [r["flight"] for r in rows] == [
        "heuristic",
        "scheme1",
        "circle",
        "ascent",
        "planner H=1",
    ]
    assert "| planner H=1 |" in done.stdout
    again = subprocess.run([*base, "--out", str(out)], capture_output=True, text=True, check=False)
    assert again.returncode == 0, again.stderr
    assert len(list(csv.DictReader(out.open()))) == 5
    other = subprocess.run(
        [*base, "--knots", "1", "--out", str(out)], capture_output=True, text=True, check=False
    )
    assert other.returncode != 0 and "other settings" in other.stderr
    more = subprocess.run(
        [*base, "--ascent-starts", "1", "2", "--out", str(out)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert more.returncode == 0, more.stderr
    rows = list(csv.DictReader(out.open()))
    assert [r["flight"] for r in rows][5:] == ["ascent S=2"]
    bad = subprocess.run(
        [*base, "--ascent-starts", "0", "--out", str(out)], capture_output=True, text=True
    )
    assert bad.returncode == 2 and "flight_ascent_starts" in bad.stderr


def test_the_flight_paths_example_plays_each_flight_as_its_reference_does(tmp_path):
    """examples/flight_paths.py on 3-slot episodes: the heuristic's and the planner's returns
    are `evaluate`'s and `play_planned`'s on the same episode, a run's policy gets its own
    panel, every entity is logged each slot, and the figure and recordings are written."""
    import csv
    import importlib.util
    import json
    from pathlib import Path

    from maisac.cli import main as cli
    from maisac.env import MAISACEnv
    from maisac.evaluation import evaluate

    run = tmp_path / "smoke-run"
    assert cli(["train", "--profile", "smoke", "--seed", "1", "--out", str(run), "--quiet"]) == 0
    script = Path(__file__).resolve().parents[1] / "examples" / "flight_paths.py"
    spec = importlib.util.spec_from_file_location("flight_paths", script)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "paths"
    args = ["--slots", "3", "--horizon", "1", "--seed", "7", "--run", str(run), "--record"]
    got = mod.main([*args, "--out", str(out)])
    assert list(got) == ["heuristic", "planner H=1", "smoke-run"]
    cfg = ScenarioConfig(episode_slots=3)
    heur = evaluate(MAISACEnv(cfg), lambda o, e: e.unwrapped.heuristic_action(), 1, 7)
    assert got["heuristic"]["return"] == pytest.approx(heur["mean_return"], rel=1e-9)
    planned = play_planned(cfg, 1, 7, PlannerSettings(horizon=1))
    assert got["planner H=1"]["return"] == pytest.approx(planned["mean_return"], rel=1e-9)
    rows = list(csv.DictReader((out / "paths.csv").open()))
    per_slot = cfg.n_uav + cfg.k_users + cfg.k_targets
    for name in got:
        assert sum(r["flight"] == name for r in rows) == 4 * per_slot  # slots 0..3
    assert json.loads((out / "paths.json").read_text()) == got
    for f in ("paths.png", "heuristic.rrd", "planner_H_1.rrd", "smoke-run.rrd"):
        assert (out / f).stat().st_size > 0
    with pytest.raises(SystemExit):
        mod.main(["--horizon", "-1", "--out", str(out)])
