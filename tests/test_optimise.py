"""Tests of the per-slot upper reference (maisac/optimise.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from helpers import flight_for

from maisac.config import ScenarioConfig
from maisac.env import MAISACEnv
from maisac.optimise import (
    ARRANGEMENTS,
    OptimiserSettings,
    ma_gain_episode,
    matched_restarts,
    optimise_slot,
    optimise_slots,
    search_layouts,
    upper_reference,
)

FAST = OptimiserSettings(restarts=1, iters=25, grid=16, sweeps=1, layout_starts=1)


@pytest.mark.parametrize(
    "scheme,seed,beam_action",
    [
        ("proposed", 0, "absolute"),
        ("scheme2", 1, "absolute"),
        ("scheme3", 2, "absolute"),
        ("proposed", 3, "slnr"),
    ],
)
def test_never_below_heuristic_on_fixed_seeds(scheme, seed, beam_action):
    cfg = ScenarioConfig(
        scheme=scheme, episode_slots=20, beam_action=beam_action,
        flight_action=flight_for(beam_action),
    )  # fmt: skip
    res = upper_reference(cfg, "heuristic", seed, FAST, slots=3)
    assert np.all(res["optimised_objective"] >= res["heuristic_objective"] - 1e-9)
    # The heuristic policy's own reward is the heuristic objective minus position penalties.
    assert np.all(res["optimised_reward"] >= res["policy_reward"] - 1e-9)
    assert res["optimised_objective"].mean() > res["heuristic_objective"].mean()


def test_replay_keeps_the_trajectory():
    """The optimiser changes beams, power and antennas only: UAV paths are those of the policy."""
    cfg = ScenarioConfig(episode_slots=20)
    env = MAISACEnv(cfg)
    env.reset(seed=4)
    a = env.heuristic_action()
    path = []
    for _ in range(3):
        env.step(a)
        path.append(env.core.state.uav_pos[0].clone())
    env.reset(seed=4)
    vel = env.core.layout.split(torch.as_tensor(a, dtype=torch.float64)[None])[0]
    for t in range(3):
        act, _ = optimise_slot(env.core, vel, FAST)
        env.step(act[0].numpy())
        torch.testing.assert_close(env.core.state.uav_pos[0], path[t])


@pytest.mark.parametrize("beam_action", ["absolute", "slnr"])
def test_optimised_action_is_a_valid_action(beam_action):
    env = MAISACEnv(episode_slots=5, beam_action=beam_action, flight_action=flight_for(beam_action))
    env.reset(seed=0)
    act, obj = optimise_slot(env.core, settings=FAST)
    assert env.action_space.contains(act[0].numpy().astype(np.float32))
    _, r, _, _, info = env.step(act[0].numpy())
    assert torch.isfinite(obj).all() and np.isfinite(r)
    # stepping the returned action earns the objective the optimiser reported
    np.testing.assert_allclose(r, obj[0].item() - 5.0 * info["collisions"], rtol=1e-5, atol=1e-5)


def test_bad_policy_is_refused():
    with pytest.raises(ValueError, match="policy"):
        upper_reference(ScenarioConfig(episode_slots=5), "greedy", 0, FAST, slots=1)


def test_full_search_at_the_default_readings_flight():
    """search= frees the beams and antennas at the policy's own flight (default readings: SLNR
    beams, fixed arrays, residual flight); the replay keeps the flight (checked inside) and the
    free search, started from the heuristic of its own reading, never ends below it."""
    cfg = ScenarioConfig(episode_slots=20)
    search = cfg.replace(
        beam_action="absolute", flight_action="residual", antenna_action="positions"
    )
    res = upper_reference(cfg, "heuristic", 5, FAST, slots=3, search=search)
    assert np.all(res["optimised_objective"] >= res["heuristic_objective"] - 1e-9)
    assert np.all(np.isfinite(res["optimised_reward"]))


def test_search_may_not_change_the_scenario():
    cfg = ScenarioConfig(episode_slots=5)
    with pytest.raises(ValueError, match="search.*k_users"):
        upper_reference(cfg, "heuristic", 0, FAST, slots=1, search=cfg.replace(k_users=6))


# ---------------------------------------------------------------------------- MA at the optimum
FREE = dict(
    beam_action="absolute", flight_action="residual", antenna_action="positions", episode_slots=12
)


@pytest.mark.parametrize("M,seed", [(2, 10_000), (4, 10_001), (6, 10_002)])
def test_ma_never_below_fa_nor_the_heuristic_on_the_same_slot(M, seed):
    """On fixed seeds, the MA optimum (scheme1) is never below the FA optimum (scheme2) on the
    same slot in reward (20), read from each scheme's own step, nor below the FA heuristic; and
    the layout search does find better layouts somewhere (so the check can fail)."""
    rows = ma_gain_episode(ScenarioConfig(n_antennas=M, **FREE), seed, [0, 5, 10], FAST)
    by = {(r["slot"], r["arrangement"]): r for r in rows}
    assert len(rows) == 3 * len(ARRANGEMENTS)
    gains = []
    for t in (0, 5, 10):
        ma, fa, heur = (by[t, a]["reward"] for a in ("ma", "fa", "heuristic"))
        assert ma >= fa - 1e-9
        assert ma >= heur - 1e-9
        assert by[t, "fa"]["reward"] >= heur - 1e-9
        gains.append(ma - fa)
    assert max(gains) > 0.1


def test_ma_gain_episode_flies_one_path_and_checks_its_slots():
    cfg = ScenarioConfig(n_antennas=2, **FREE)
    rows = ma_gain_episode(cfg, 3, [2], OptimiserSettings(iters=5, grid=8, layout_starts=0))
    assert {r["slot"] for r in rows} == {2}
    assert all(r["sum_rate_mbps"] > 0 for r in rows)
    with pytest.raises(ValueError, match="slots"):
        ma_gain_episode(cfg, 3, [12], FAST)


def test_matched_restarts_counts_the_ma_starts():
    # (3 + restarts) starts at each of the fixed layout and the 1 + layout_starts searched ones
    assert matched_restarts(OptimiserSettings(restarts=1, layout_starts=8)) == 4 * 10 - 3
    assert matched_restarts(OptimiserSettings(restarts=0, layout_starts=0)) == 3


def test_search_layouts_are_feasible_and_never_worse_than_their_start():
    from maisac.optimise import _closed_form

    env = MAISACEnv(ScenarioConfig(scheme="scheme1", n_antennas=4, **FREE))
    env.reset(seed=10_000)
    cfg, core = env.config, env.core
    lay = search_layouts(core, 0, OptimiserSettings(grid=32, sweeps=1, layout_starts=2))
    assert lay.shape == (3, cfg.n_uav, 4)
    tol = 1e-12
    assert (lay >= -cfg.d_off_m - tol).all() and (lay <= cfg.d_off_m + tol).all()  # (17c)
    assert (lay.diff(dim=-1) >= cfg.d_min_m - tol).all()  # (17d)
    # the search from the fixed layout ascends the closed-form objective from it
    obj = _closed_form(core, 0, torch.cat([core.fa_r.expand(1, cfg.n_uav, 4), lay[:1]]))[0]
    assert obj[1] >= obj[0] - 1e-12
    assert search_layouts(core, 0, OptimiserSettings(grid=0)).shape[0] == 0


def test_aperture_reading_is_searched_and_stays_valid():
    env = MAISACEnv(
        scheme="scheme1",
        beam_action="absolute",
        flight_action="residual",
        antenna_action="aperture",
        episode_slots=5,
    )
    env.reset(seed=1)
    core = env.core
    _, ant, beams, logits = core.layout.split(core.heuristic_action())
    out = core.physics.evaluate(core.state, core.physics.antenna_positions(core.state, ant),
                                beams, logits)  # fmt: skip
    se, pen = core.physics.objective(out.user_sinr, out.sensing_sinr)
    act, obj = optimise_slot(core, settings=FAST)
    assert env.action_space.contains(act[0].numpy().astype(np.float32))
    assert obj[0] >= (se - pen)[0] - 1e-9
    _, r, _, _, info = env.step(act[0].numpy())
    np.testing.assert_allclose(r, obj[0].item() - 5.0 * info["collisions"], rtol=1e-6, atol=1e-6)


def test_settings_are_validated():
    with pytest.raises(ValueError, match="grid"):
        OptimiserSettings(grid=-1)
    with pytest.raises(ValueError, match="lr"):
        OptimiserSettings(lr=0.0)


def test_reproduce_optimum_smoke_resumes_and_refuses_mixing(tmp_path):
    from maisac.experiments import reproduce_optimum

    paths = reproduce_optimum("smoke", tmp_path, jobs=1)
    for k in ("csv", "slots", "json", "png"):
        assert paths[k].is_file()
    import csv as _csv

    table = list(_csv.DictReader(open(paths["csv"], encoding="utf-8")))
    assert {(r["n_antennas"], r["arrangement"]) for r in table} == {
        (str(m), a) for m in (2, 4) for a in ARRANGEMENTS
    }
    assert all(float(r["ma_reward_ge_fa_frac"]) == 1.0 for r in table)
    raw = paths["slots"].read_text(encoding="utf-8")
    # a second call finds every task done: nothing recomputed, nothing rewritten
    mtime = paths["slots"].stat().st_mtime_ns
    reproduce_optimum("smoke", tmp_path, jobs=1)
    assert paths["slots"].read_text(encoding="utf-8") == raw
    assert paths["slots"].stat().st_mtime_ns == mtime
    # a torn last task is dropped and measured again, to the same numbers
    lines = raw.splitlines(keepends=True)
    paths["slots"].write_text("".join(lines[:-2]), encoding="utf-8")
    reproduce_optimum("smoke", tmp_path, jobs=1)
    got = paths["slots"].read_text(encoding="utf-8").splitlines()
    key = lambda line: line.split(",")[:4]  # noqa: E731
    assert sorted(map(key, got)) == sorted(map(key, raw.splitlines()))
    with pytest.raises(ValueError, match="other slots, scenario"):
        reproduce_optimum("smoke", tmp_path, jobs=1, scenario={"k_users": 6})
    with pytest.raises(ValueError, match="n_antennas"):
        reproduce_optimum("smoke", tmp_path / "x", scenario={"n_antennas": 3})


# ------------------------------------------------------------------ the batched optimiser
def _episode_models(cfg, seed, T):
    """T slots of the heuristic's episode: slot models [T, S] and actions [T, A]."""
    env = MAISACEnv(cfg)
    env.reset(seed=seed)
    models, acts = [], []
    for _ in range(T):
        a = env.heuristic_action()
        models.append(env.step(a)[4]["slot_model"])
        acts.append(a)
    return torch.as_tensor(np.stack(models)), torch.as_tensor(np.stack(acts), dtype=torch.float64)


BATCH = OptimiserSettings(iters=8, restarts=1, lr=0.05)


def test_optimise_slots_batched_is_each_slot_alone_and_never_below_its_starts():
    """Every slot's rows follow their own Adam path (the loss is a sum over rows), so optimising
    three slots at once gives each what it gets alone; the result is never below the policy's
    own action nor the closed form, and the trace never falls."""
    cfg = ScenarioConfig(episode_slots=6)
    models, acts = _episode_models(cfg, 3, 3)
    trace = []
    best, obj = optimise_slots(cfg, models, acts, BATCH, trace=trace)
    phys = MAISACEnv(cfg).core.physics
    torch.testing.assert_close(phys.slot_model_reward(models, best), obj, rtol=1e-10, atol=1e-10)
    assert (obj >= phys.slot_model_reward(models, acts) - 1e-9).all()
    for t in range(3):
        one, o1 = optimise_slots(cfg, models[t : t + 1], acts[t : t + 1], BATCH)
        assert o1.item() == pytest.approx(obj[t].item(), rel=1e-9, abs=1e-9)
    values = [v for _, _, v in trace]
    assert len(values) == BATCH.iters + 1 and values == sorted(values)
    assert values[-1] > values[0]  # it climbs
    assert (best[:, :9] == acts[:, :9]).all()  # the velocity is the policy's


def test_optimise_slots_with_movable_antennas_is_never_below_the_fixed_array():
    """On slots whose stored layout is the lambda/2 array, the search with every antenna free
    (its held starts at the fixed array) ends at least where the search at the fixed array
    ends."""
    cfg = ScenarioConfig(episode_slots=6, antenna_action="fixed")
    models, acts = _episode_models(cfg, 4, 3)
    _, fa = optimise_slots(cfg, models, acts, BATCH)
    ma_cfg = cfg.replace(antenna_action="positions")
    zero = torch.zeros(3, ma_cfg.n_uav * (3 + ma_cfg.n_antennas) + 12, dtype=torch.float64)
    zero[:, -12:] = acts[:, -12:]
    best, ma = optimise_slots(ma_cfg, models, zero, BATCH)
    assert (ma >= fa - 1e-6).all()
    with pytest.raises(ValueError, match="models"):
        optimise_slots(cfg, models[:, :-1], acts, BATCH)
    with pytest.raises(ValueError, match="actions"):
        optimise_slots(cfg, models, acts[:, :-1], BATCH)
