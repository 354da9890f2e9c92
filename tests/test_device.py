"""Every tensor the simulator makes is made on its ``device``.

This machine has no GPU, so the check is made the other way round: torch's default device is
set to ``meta`` (tensors without data) while an environment runs on ``"cpu"``. A tensor that
any code makes without naming its device then lands on ``meta``, and the first operation that
mixes it with the environment's tensors, or reads its values, fails. On a CUDA machine the
same tensor would be on the CPU beside CUDA tensors: the bug this finds. The results must also
equal those of the environment built without a device.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from maisac.config import ScenarioConfig
from maisac.env import MAISACEnv, MAISACVectorEnv

VARIANTS = {
    "defaults": {},
    "float32": {},
    "scheme1": {"scheme": "scheme1"},
    "scheme2": {"scheme": "scheme2"},
    "scheme3": {"scheme": "scheme3"},
    "scheme4": {"scheme": "scheme4"},
    "residual flight": {"flight_action": "residual"},
    "absolute, positions, slot power": {
        "beam_action": "absolute",
        "power_action": "slot",
        "flight_action": "absolute",
        "antenna_action": "positions",
    },
    "slnr, aperture": {"beam_action": "slnr", "antenna_action": "aperture"},
    "ascent rounds": {
        "flight_ascent_starts": 4,
        "flight_ascent_rounds": 2,
        "flight_ascent_steps": 1,
    },
    "flight model": {"flight_action": "residual", "flight_model_weight": 0.5},
}


@pytest.fixture
def meta_default():
    """torch's default device set to ``meta`` for the test (restored after it)."""
    before = torch.get_default_device()
    torch.set_default_device("meta")
    try:
        yield
    finally:
        torch.set_default_device(before)


def _play(env, steps: int, seed: int = 5):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for _ in range(steps):
        obs, reward, _, _, info = env.step(env.heuristic_action() * 0.5 + 0.1)
        out += [obs, reward, info["sum_rate_mbps"], info["slot_model"]]
    return out


@pytest.mark.parametrize("name", list(VARIANTS))
def test_the_vector_env_makes_its_tensors_on_its_device(name, meta_default):
    cfg = ScenarioConfig(episode_slots=12, recluster_slots=4, **VARIANTS[name])
    dtype = torch.float32 if name == "float32" else torch.float64
    env = MAISACVectorEnv(2, cfg, dtype=dtype, device="cpu")
    got = _play(env, 5)
    assert env.device == torch.device("cpu")
    assert env.core.state.uav_pos.device == torch.device("cpu")
    torch.set_default_device("cpu")
    want = _play(MAISACVectorEnv(2, cfg, dtype=dtype), 5)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)


def test_one_env_with_a_planners_flight_and_the_slot_model_on_its_device(meta_default):
    env = MAISACEnv(ScenarioConfig(episode_slots=6), device="cpu")
    env.reset(seed=1)
    pos = env.core.state.uav_pos[0].numpy()
    nxt = pos + np.array([1.0, 0.0, 0.0])
    _, reward, _, _, info = env.step(env.heuristic_action(), uav_next=nxt)
    np.testing.assert_allclose(env.core.state.uav_pos[0].numpy(), nxt)
    model = torch.as_tensor(info["slot_model"], device="cpu")
    action = torch.zeros(env.action_space.shape, device="cpu", requires_grad=True)
    value = env.slot_model_reward(model, action)
    value.backward()
    assert action.grad.device == torch.device("cpu") and np.isfinite(float(value.detach()))
    img = env.core.imagine(3, knows_draws=False)
    assert img.device == torch.device("cpu") and img.state.uav_pos.shape[0] == 3


def test_a_device_torch_cannot_use_is_refused_by_name():
    with pytest.raises(ValueError, match="device"):
        MAISACVectorEnv(2, device="nonsense")
    with pytest.raises(ValueError, match="device"):
        MAISACEnv(device="nonsense")


def test_the_planner_plays_on_its_device(meta_default):
    from maisac.planner import PlannerSettings, play_planned

    cfg = ScenarioConfig(episode_slots=4, flight_action="residual")
    s = PlannerSettings(horizon=2, population=4, iterations=1, elites=2)
    got = play_planned(cfg, episodes=2, settings=s, device="cpu")
    torch.set_default_device("cpu")
    want = play_planned(cfg, episodes=2, settings=s)
    assert got["returns"] == want["returns"]


def test_the_optimisers_run_on_their_device(meta_default):
    from maisac.optimise import OptimiserSettings, optimise_slot, upper_reference

    s = OptimiserSettings(iters=3, grid=4, sweeps=1, layout_starts=1)
    cfg = ScenarioConfig(episode_slots=3, antenna_action="positions", flight_action="residual")
    got = upper_reference(cfg, "heuristic", seed=2, settings=s, device="cpu")
    env = MAISACEnv(cfg, device="cpu")
    env.reset(seed=2)
    act, obj = optimise_slot(env.core, settings=s)
    torch.set_default_device("cpu")
    want = upper_reference(cfg, "heuristic", seed=2, settings=s)
    for k in ("optimised_reward", "optimised_objective", "heuristic_objective"):
        np.testing.assert_array_equal(got[k], want[k])
    env = MAISACEnv(cfg)
    env.reset(seed=2)
    act2, obj2 = optimise_slot(env.core, settings=s)
    assert torch.equal(act, act2) and torch.equal(obj, obj2)


def test_a_maisac_training_run_keeps_its_learner_and_simulator_on_their_device(
    meta_default, tmp_path
):
    """Two epochs of the maisac preset's SAC (the slot model's loss, a wave of two epochs'
    episodes played at once, a periodic evaluation), learner and simulator on ``"cpu"``: the
    same metrics as with no device named; then its checkpoint loaded and evaluated there."""
    from helpers import SMALL

    from maisac.evaluation import agent_policy, evaluate, load_agent
    from maisac.presets import learner_config
    from maisac.tasks import make_env
    from maisac.train import RunConfig, train

    small = {k: v for k, v in SMALL.items() if k not in ("steps_per_epoch", "updates_per_epoch")}
    cfg = learner_config(
        "sac",
        "maisac",
        small,
        {"episodes_per_epoch": 2, "learning_starts": 0, "epochs_per_wave": 2, "epochs": 2},
    )
    spec = {"id": "maisac/MAISAC-v0", "scenario": ScenarioConfig(episode_slots=4).to_dict()}
    run = RunConfig(seed=1, device="cpu", eval_every=2, eval_episodes=2, out_dir=str(tmp_path))
    got = train(make_env(spec, device="cpu"), cfg, run, env_spec=spec).metrics
    agent, _, _ = load_agent(tmp_path, device="cpu")
    env = make_env(spec, device="cpu")
    scores = evaluate(env, agent_policy(agent, env.action_space), episodes=2)
    torch.set_default_device("cpu")
    run = dataclasses.replace(run, out_dir=None)
    want = train(make_env(spec), cfg, run, env_spec=spec).metrics
    assert scores["mean_return"] == got[-1]["eval_return"]  # the run's last evaluation
    keys = ("cumulative_reward", "actor_loss", "critic_loss", "q", "eval_return")
    np.testing.assert_array_equal(  # (nan where no evaluation ran: equal too)
        [[r[k] for k in keys] for r in got], [[r[k] for k in keys] for r in want]
    )
    assert not np.isnan(got[-1]["eval_return"])


def test_make_env_refuses_a_device_for_a_gymnasium_environment():
    from maisac.tasks import make_env

    with pytest.raises(ValueError, match="device"):
        make_env({"id": "Pendulum-v1"}, device="meta")
    assert make_env({"id": "Pendulum-v1"}).observation_space.shape == (3,)


def test_a_recording_reads_its_episode_from_the_simulators_device(meta_default, tmp_path):
    from maisac.record import record_episode

    env = MAISACEnv(ScenarioConfig(episode_slots=3), device="cpu")
    path = tmp_path / "episode.rrd"
    record_episode(env, "heuristic", path, seed=0)
    assert path.stat().st_size > 0


def test_a_figures_runs_train_on_the_device_reproduce_is_given(meta_default, tmp_path):
    """`reproduce("fig4", "smoke", device="cpu")` under the meta default device: every run
    trains and evaluates there, and the figure is the same as without a device."""
    import json

    from maisac.experiments import reproduce

    reproduce("fig4", "smoke", [0], tmp_path / "a", jobs=1, device="cpu")
    torch.set_default_device("cpu")
    reproduce("fig4", "smoke", [0], tmp_path / "b", jobs=1)
    a, b = (json.loads((tmp_path / x / "fig4.json").read_text()) for x in "ab")
    assert a["runs"] and [r["run"] for r in a["runs"]] == [r["run"] for r in b["runs"]]
    for name in ("fig4.csv", "fig4_trajectory.csv"):  # the runs' scores, the paths flown
        assert (tmp_path / "a" / name).read_text() == (tmp_path / "b" / name).read_text()
    with pytest.raises(ValueError, match="device"):
        reproduce("fig4", "smoke", [0], tmp_path / "c", device="meta", runner=lambda *a: None)
