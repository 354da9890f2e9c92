"""Tests of the per-slot upper reference (maisac/optimise.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from maisac.config import ScenarioConfig
from maisac.env import MAISACEnv
from maisac.optimise import OptimiserSettings, optimise_slot, upper_reference

FAST = OptimiserSettings(restarts=1, iters=25)


@pytest.mark.parametrize(
    "scheme,seed,beam_action",
    [
        ("proposed", 0, "absolute"),
        ("scheme2", 1, "absolute"),
        ("scheme3", 2, "absolute"),
        ("proposed", 3, "mr_residual"),
    ],
)
def test_never_below_heuristic_on_fixed_seeds(scheme, seed, beam_action):
    cfg = ScenarioConfig(scheme=scheme, episode_slots=20, beam_action=beam_action)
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
        path.append(env.core.uav_pos[0].clone())
    env.reset(seed=4)
    vel = env.core.layout.split(torch.as_tensor(a, dtype=torch.float64)[None])[0]
    for t in range(3):
        act, _ = optimise_slot(env.core, vel, FAST)
        env.step(act[0].numpy())
        torch.testing.assert_close(env.core.uav_pos[0], path[t])


@pytest.mark.parametrize("beam_action", ["absolute", "mr_residual"])
def test_optimised_action_is_a_valid_action(beam_action):
    env = MAISACEnv(episode_slots=5, beam_action=beam_action)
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
    search = cfg.replace(beam_action="absolute", antenna_action="positions")
    res = upper_reference(cfg, "heuristic", 5, FAST, slots=3, search=search)
    assert np.all(res["optimised_objective"] >= res["heuristic_objective"] - 1e-9)
    assert np.all(np.isfinite(res["optimised_reward"]))


def test_search_may_not_change_the_scenario():
    cfg = ScenarioConfig(episode_slots=5)
    with pytest.raises(ValueError, match="search.*k_users"):
        upper_reference(cfg, "heuristic", 0, FAST, slots=1, search=cfg.replace(k_users=6))
