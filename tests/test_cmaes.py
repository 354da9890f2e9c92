"""CMA-ES: one epoch per episode (a generation = popsize epochs), fitness = the epoch's return,
separable CMA by default, a known-answer search over the weights, determinism without the global
numpy RNG, checkpoint round trips and resume in the middle of a generation, and runs through
`train` on the maisac environment and Pendulum-v1."""

from __future__ import annotations

import csv
import io

import gymnasium as gym
import numpy as np
import pytest
import torch
from helpers import CrashAt

from maisac.checkpoint import load_checkpoint
from maisac.cmaes import CMAES, CMAESConfig
from maisac.config import ScenarioConfig
from maisac.env import MAISACEnv
from maisac.train import RunConfig, train

TINY = CMAESConfig(hidden=(4,), popsize=3)


def pendulum():
    return gym.make("Pendulum-v1")


def weights(net):
    return torch.nn.utils.parameters_to_vector(net.parameters()).detach().double().numpy()


# ----------------------------------------------------------------------------- the search
def test_a_generation_is_popsize_epochs_and_fitness_is_the_episode_return():
    cfg = CMAESConfig(hidden=(8,), popsize=3, epochs=7)
    res = train(pendulum(), cfg, RunConfig(seed=0), algorithm="cmaes")
    rows = res.metrics
    assert [r["candidate"] for r in rows] == [0, 1, 2, 0, 1, 2, 0]
    assert [r["updates"] for r in rows] == [0, 0, 1, 1, 1, 2, 2]  # told after epochs 3 and 6
    assert [r["generation"] for r in rows] == [0, 0, 1, 1, 1, 2, 2]
    assert [r["env_steps"] for r in rows] == [200 * e for e in range(1, 8)]  # one episode each
    returns = [r["cumulative_reward"] for r in rows]
    assert rows[2]["generation_mean_return"] == pytest.approx(np.mean(returns[:3]))
    assert rows[5]["generation_mean_return"] == pytest.approx(np.mean(returns[3:6]))
    assert rows[6]["best_return"] == pytest.approx(max(returns[:6]))
    assert res.agent.returns == [returns[6]]


def test_each_epoch_plays_its_candidate_and_evaluation_uses_the_mean():
    agent = CMAES(3, 2, TINY, seed=0)
    assert agent.es.opts["CMA_diagonal"] is True and agent.popsize == 3
    obs = torch.randn(5, 3, generator=torch.Generator().manual_seed(0))
    m0 = weights(agent.policy_mean)
    played = []
    for i in range(3):
        np.testing.assert_allclose(weights(agent.policy), agent.candidates[i], rtol=1e-6)
        played.append(agent.act(obs))
        torch.testing.assert_close(agent.act(obs, deterministic=True), agent.policy_mean(obs))
        agent.tell_return(float(-i))
    assert not torch.equal(played[0], played[1])
    np.testing.assert_allclose(m0, CMAES(3, 2, TINY, seed=0).es.x0, rtol=1e-6)  # m_0 = x0
    assert not np.allclose(weights(agent.policy_mean), m0)  # the told generation moved m
    np.testing.assert_allclose(weights(agent.policy_mean), agent.es.mean, rtol=1e-6)


def test_the_search_finds_known_weights():
    """Fitness -||x - x*||^2 of the weights themselves: sep-CMA-ES must close in on x*."""
    agent = CMAES(2, 1, CMAESConfig(hidden=(2,), popsize=8, sigma0=0.5), seed=1)
    target = np.linspace(-1.0, 1.0, agent.n_params)
    start = np.sum((agent.es.mean - target) ** 2)
    for _ in range(60 * agent.popsize):
        agent.tell_return(-float(np.sum((agent.candidates[len(agent.returns)] - target) ** 2)))
    assert np.sum((agent.es.mean - target) ** 2) < 1e-3 * start


def test_full_covariance_option_and_cma_default_popsize():
    assert CMAES(3, 2, CMAESConfig(hidden=(4,), diagonal=False)).es.opts["CMA_diagonal"] is False
    agent = CMAES(3, 2, CMAESConfig(hidden=(4,)))
    assert agent.popsize == 4 + int(3 * np.log(agent.n_params))  # cma's default lambda
    with pytest.raises(ValueError, match="popsize"):
        CMAESConfig(popsize=1)
    assert CMAESConfig.from_dict(CMAESConfig().to_dict()) == CMAESConfig()
    assert (CMAESConfig().hidden, CMAESConfig().epochs) == ((256, 256), 1200)


# ----------------------------------------------------------------------------- determinism, state
def test_same_seed_same_search_and_the_global_numpy_rng_is_untouched():
    def run(seed):
        agent = CMAES(3, 2, TINY, seed=seed)
        for k in range(7):
            agent.tell_return(float(np.sin(k)))
        return agent.parameters_vector()

    before = np.random.get_state()[1].copy()  # noqa: NPY002 (checking, not drawing)
    a, b, c = run(0), run(0), run(1)
    assert np.array_equal(np.random.get_state()[1], before)  # noqa: NPY002
    assert torch.equal(a, b) and not torch.equal(a, c)


def test_state_dict_round_trip_mid_generation_continues_identically():
    agent = CMAES(3, 2, TINY, seed=2)
    for k in range(4):  # one generation told, one candidate of the next played
        agent.tell_return(float(k))
    buf = io.BytesIO()
    torch.save(agent.state_dict(), buf)
    buf.seek(0)
    clone = CMAES(3, 2, TINY, seed=99)
    clone.load_state_dict(torch.load(buf, weights_only=True))
    assert torch.equal(clone.parameters_vector(), agent.parameters_vector())
    obs = torch.ones(3)
    assert torch.equal(clone.act(obs), agent.act(obs))
    assert torch.equal(clone.act(obs, deterministic=True), agent.act(obs, deterministic=True))
    for k in range(5):
        assert agent.tell_return(-float(k)) == clone.tell_return(-float(k))
    assert torch.equal(clone.parameters_vector(), agent.parameters_vector())
    with pytest.raises(ValueError, match="dimension"):
        CMAES(4, 2, TINY).load_state_dict(agent.state_dict())


# ----------------------------------------------------------------------------- through train()
def test_smoke_run_on_the_maisac_environment(tmp_path):
    env = MAISACEnv(ScenarioConfig(episode_slots=5))
    cfg = CMAESConfig(hidden=(8, 8), popsize=2, epochs=3)
    res = train(env, cfg, RunConfig(seed=0, out_dir=str(tmp_path)), algorithm="cmaes")
    with open(tmp_path / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["epoch"] for r in rows] == ["1", "2", "3"] and rows[-1]["updates"] == "1"
    for col in ("cumulative_reward", "mean_sum_rate_mbps", "sensing_ok_frac", "sigma"):
        assert all(r[col] != "" for r in rows)
    assert [float(r["cumulative_reward"]) for r in rows[2:]] == res.agent.returns
    assert load_checkpoint(tmp_path / "checkpoint.pt")["meta"]["algorithm"] == "cmaes"


def test_pendulum_resume_in_the_middle_of_a_generation_equals_an_uninterrupted_run(tmp_path):
    cfg = CMAESConfig(hidden=(8,), popsize=3, epochs=5)
    full = train(pendulum(), cfg, RunConfig(seed=3), algorithm="cmaes")
    run = RunConfig(seed=3, out_dir=str(tmp_path), checkpoint_every=2)
    with pytest.raises(KeyboardInterrupt):  # stops in epoch 4: checkpoint at epoch 2 (mid-gen)
        train(CrashAt(pendulum(), 3 * 200 + 7), cfg, run, algorithm="cmaes")
    assert load_checkpoint(tmp_path / "checkpoint.pt")["agent"]["returns"].__len__() == 2
    resumed = train(pendulum(), cfg, run, algorithm="cmaes", resume=True)
    assert torch.equal(resumed.agent.parameters_vector(), full.agent.parameters_vector())
    assert [r["cumulative_reward"] for r in resumed.metrics] == [
        r["cumulative_reward"] for r in full.metrics[2:]
    ]
