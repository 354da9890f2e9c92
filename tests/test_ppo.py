"""PPO: GAE against its definition as a plain double loop, the clipped objective by hand, the
Gaussian's log-density and entropy against torch.distributions, the first gradient step against a
re-derivation, acting, determinism, state round trip, NaN guard, and runs through `train` on the
maisac environment and Pendulum-v1 (episodes inside a rollout, resume equality)."""

from __future__ import annotations

import copy
import csv
import io
import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from helpers import CrashAt

import maisac.ppo
from maisac.buffers import Batch
from maisac.checkpoint import load_checkpoint
from maisac.collect import TrainingDiverged
from maisac.config import ScenarioConfig
from maisac.env import MAISACEnv
from maisac.ppo import (
    PPO,
    PPOConfig,
    clipped_surrogate_loss,
    gae,
    gaussian_entropy,
    gaussian_log_prob,
    value_loss,
)
from maisac.tasks import to_env_action
from maisac.train import RunConfig, train

SMALL = dict(hidden=(16, 16), rollout_steps=16, minibatch_size=8, update_epochs=2, epochs=4)


def rollout(n=6, obs_dim=3, act_dim=2, seed=0) -> Batch:
    g = torch.Generator().manual_seed(seed)
    return Batch(
        obs=torch.randn(n, obs_dim, generator=g),
        actions=torch.randn(n, act_dim, generator=g),
        rewards=torch.randn(n, generator=g),
        next_obs=torch.randn(n, obs_dim, generator=g),
        terminated=torch.zeros(n),
    )


# ----------------------------------------------------------------------------- GAE, losses
def test_gae_equals_its_definition_as_a_plain_loop():
    """A_t = sum_{l>=0} (gamma lambda)^l delta_{t+l}, summed up to the end of t's episode."""
    g = torch.Generator().manual_seed(1)
    n, gamma, lam = 9, 0.9, 0.8
    rewards, values, next_values = (torch.randn(n, generator=g, dtype=torch.float64) for _ in "rvn")
    terminated = torch.zeros(n, dtype=torch.float64)
    ends = torch.zeros(n, dtype=torch.float64)
    terminated[2] = ends[2] = 1.0  # a true terminal state at t = 2
    ends[5] = 1.0  # a time-limit cut at t = 5: bootstraps from V(s'_5)
    ends[8] = 1.0  # the rollout's last step
    advantages, returns = gae(rewards, values, next_values, terminated, ends, gamma, lam)

    expected = []
    for t in range(n):
        total, weight = 0.0, 1.0
        for k in range(t, n):
            bootstrap = 0.0 if terminated[k] else gamma * float(next_values[k])
            delta = float(rewards[k]) + bootstrap - float(values[k])
            total += weight * delta
            weight *= gamma * lam
            if ends[k]:
                break
        expected.append(total)
    torch.testing.assert_close(advantages, torch.tensor(expected, dtype=torch.float64))
    torch.testing.assert_close(returns, advantages + values)
    # gamma = lambda = 1 on one episode whose V(s'_t) = V(s_{t+1}): the sum telescopes to the
    # return plus the bootstrap V(s'_2), minus V(s_0)
    v, nv = values[:3], torch.cat([values[1:3], next_values[2:3]])
    one, _ = gae(rewards[:3], v, nv, torch.zeros(3), torch.eye(3)[2], 1.0, 1.0)
    assert one[0].item() == pytest.approx((rewards[:3].sum() + nv[2] - v[0]).item())


def test_clipped_surrogate_by_hand():
    ratio = torch.tensor([0.5, 1.0, 1.5, 1.1, 0.5])
    adv = torch.tensor([1.0, -1.0, 1.0, -1.0, -1.0])
    # min(r A, clip(r, 0.8, 1.2) A): 0.5, -1, min(1.5, 1.2) = 1.2, -1.1, min(-0.5, -0.8) = -0.8
    loss = clipped_surrogate_loss(ratio, adv, 0.2)
    assert loss.item() == pytest.approx(-(0.5 - 1.0 + 1.2 - 1.1 - 0.8) / 5)
    assert value_loss(torch.tensor([1.0, 3.0]), torch.tensor([0.0, 1.0])).item() == 1.25


def test_gaussian_log_prob_and_entropy_match_torch_distributions():
    g = torch.Generator().manual_seed(0)
    mean, log_std, u = (
        torch.randn(5, 3, generator=g),
        torch.randn(5, 3, generator=g),
        torch.randn(5, 3, generator=g),
    )
    dist = torch.distributions.Normal(mean, log_std.exp())
    torch.testing.assert_close(gaussian_log_prob(u, mean, log_std), dist.log_prob(u).sum(-1))
    torch.testing.assert_close(gaussian_entropy(log_std), dist.entropy().sum(-1))


def test_first_gradient_step_matches_a_rederivation():
    """One pass, one minibatch of the whole rollout: ratio = 1, so L_clip = -mean(normalised A)
    = 0; L_V from the pre-update V; the step is Adam(eps 1e-5) on the clipped gradient."""
    cfg = PPOConfig(hidden=(8,), update_epochs=1, minibatch_size=64, ent_coef=0.01)
    agent = PPO(3, 2, cfg, seed=5)
    data = rollout()
    policy, critic = copy.deepcopy(agent.policy), copy.deepcopy(agent.critic)
    out, steps = agent.learn(data, [2])
    assert steps == 1

    with torch.no_grad():
        values, next_values = critic(data.obs).squeeze(-1), critic(data.next_obs).squeeze(-1)
    ends = torch.tensor([0.0, 0, 1, 0, 0, 1])
    adv, ret = gae(data.rewards, values, next_values, data.terminated, ends, 0.99, 0.95)
    log_prob, entropy = policy.log_prob_entropy(data.obs, data.actions)
    # the agent visits the rows in a shuffled order; means do not depend on it
    norm_adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    pg = clipped_surrogate_loss((log_prob - log_prob.detach()).exp(), norm_adv, 0.2)
    v = value_loss(critic(data.obs).squeeze(-1), ret)
    assert out["actor_loss"] == pytest.approx(0.0, abs=1e-6) and abs(pg.item()) < 1e-6
    assert out["critic_loss"] == pytest.approx(v.item(), rel=1e-5)
    assert out["entropy"] == pytest.approx(entropy.mean().item(), rel=1e-6)
    assert out["approx_kl"] == 0.0 and out["clip_frac"] == 0.0

    loss = pg - 0.01 * entropy.mean() + 0.5 * v
    params = [*policy.parameters(), *critic.parameters()]
    opt = torch.optim.Adam(params, lr=cfg.lr, eps=1e-5)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(params, 0.5)
    opt.step()
    for p_ref, p in zip(
        params, [*agent.policy.parameters(), *agent.critic.parameters()], strict=True
    ):
        torch.testing.assert_close(p, p_ref, rtol=1e-5, atol=1e-6)


def test_act_samples_the_unclipped_gaussian_and_the_env_gets_it_clipped():
    agent = PPO(3, 2, PPOConfig(hidden=(8,), log_std_init=1.0), seed=1)
    obs = torch.randn(256, 3, generator=torch.Generator().manual_seed(0))
    replica = torch.Generator().manual_seed(0)
    replica.set_state(agent.generator.get_state())
    u = agent.act(obs)
    with torch.no_grad():
        mean, log_std = agent.policy(obs)
    torch.testing.assert_close(u, mean + log_std.exp() * torch.randn(mean.shape, generator=replica))
    assert u.abs().max() > 1.0  # sigma = e: many samples leave the box ...
    space = gym.spaces.Box(-2.0, 2.0, (2,), np.float32)
    assert np.abs(to_env_action(u.numpy(), space)).max() <= 2.0  # ... and are clipped there
    torch.testing.assert_close(agent.act(obs, deterministic=True), mean.clamp(-1, 1))
    assert agent.act(np.zeros(3)).shape == (2,)


def test_non_finite_loss_raises_through_train_with_its_name(monkeypatch):
    monkeypatch.setattr(maisac.ppo, "value_loss", lambda v, r: (v - r).mean() * float("nan"))
    with pytest.raises(TrainingDiverged, match="epoch 1: critic_loss is nan"):
        train(gym.make("Pendulum-v1"), PPOConfig(**SMALL), RunConfig(seed=0), algorithm="ppo")


# ----------------------------------------------------------------------------- determinism, state
def test_same_seed_same_numbers_other_seed_other_numbers():
    def run(seed):
        agent = PPO(3, 2, PPOConfig(hidden=(8,), minibatch_size=4), seed=seed)
        losses = [agent.learn(rollout(seed=k), [5])[0]["critic_loss"] for k in range(3)]
        return agent.parameters_vector(), losses, agent.act(torch.zeros(3)).numpy()

    p0, l0, a0 = run(0)
    p1, l1, a1 = run(0)
    p2, _, _ = run(1)
    assert torch.equal(p0, p1) and l0 == l1 and np.array_equal(a0, a1)
    assert not torch.equal(p0, p2)


def test_state_dict_round_trip_continues_identically():
    cfg = PPOConfig(hidden=(8,), minibatch_size=4)
    agent = PPO(3, 2, cfg, seed=2)
    agent.learn(rollout(seed=0), [5])
    buf = io.BytesIO()
    torch.save(agent.state_dict(), buf)
    buf.seek(0)
    clone = PPO(3, 2, cfg, seed=99)
    clone.load_state_dict(torch.load(buf, weights_only=True))
    for k in (1, 2):
        assert agent.learn(rollout(seed=k), [5]) == clone.learn(rollout(seed=k), [5])
    assert torch.equal(clone.parameters_vector(), agent.parameters_vector())
    assert torch.equal(clone.act(torch.ones(3)), agent.act(torch.ones(3)))


def test_config_defaults_are_the_papers_and_bad_values_are_refused():
    cfg = PPOConfig()
    assert (cfg.hidden, cfg.lr, cfg.minibatch_size, cfg.epochs) == ((256, 256), 1e-4, 256, 1200)
    assert (cfg.rollout_steps, cfg.update_epochs, cfg.gae_lambda, cfg.clip_coef) == (
        None,
        10,
        0.95,
        0.2,
    )
    assert PPOConfig.from_dict(cfg.to_dict()) == cfg
    for name, value in (("clip_coef", 0.0), ("rollout_steps", 0), ("gae_lambda", 1.5)):
        with pytest.raises(ValueError, match=name):
            PPOConfig(**{name: value})
    assert math.isclose(PPO(3, 2, cfg).policy.log_std.exp().mean().item(), 1.0)


# ----------------------------------------------------------------------------- through train()
def test_smoke_run_on_the_maisac_environment(tmp_path):
    env = MAISACEnv(ScenarioConfig(episode_slots=5))
    cfg = PPOConfig(hidden=(16, 16), minibatch_size=4, update_epochs=2, epochs=2)
    res = train(env, cfg, RunConfig(seed=0, out_dir=str(tmp_path)), algorithm="ppo")
    assert [r["updates"] for r in res.metrics] == [4, 8]  # 2 passes of minibatches 4 + 1
    assert [r["env_steps"] for r in res.metrics] == [5, 10]
    with open(tmp_path / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    for col in ("epoch", "cumulative_reward", "mean_sum_rate_mbps", "sensing_ok_frac"):
        assert rows[-1][col] != ""
    for col in PPO.metric_names:
        assert np.isfinite(float(rows[-1][col]))
    state = load_checkpoint(tmp_path / "checkpoint.pt")
    assert state["meta"]["algorithm"] == "ppo" and state["meta"]["steps_per_epoch"] == 5


def test_rollouts_span_episodes_and_hold_only_the_epoch(monkeypatch):
    seen = []
    real = PPO.learn

    def spy(self, data, episode_ends):
        seen.append((data.rewards.shape[0], list(episode_ends), data.obs[0].clone()))
        return real(self, data, episode_ends)

    monkeypatch.setattr(PPO, "learn", spy)
    cfg = PPOConfig(hidden=(8,), rollout_steps=450, minibatch_size=150, update_epochs=1, epochs=2)
    res = train(gym.make("Pendulum-v1"), cfg, RunConfig(seed=0), algorithm="ppo")
    assert [(n, ends) for n, ends, _ in seen] == [(450, [199, 399])] * 2  # 200 + 200 + 50 (cut)
    assert not torch.equal(seen[0][2], seen[1][2])  # each epoch's rollout from its own reset
    assert [r["episodes"] for r in res.metrics] == [2, 2]
    assert len(res.buffer) == 450


def test_pendulum_runs_are_deterministic_and_resume_exactly(tmp_path):
    cfg = PPOConfig(**SMALL)
    full = train(gym.make("Pendulum-v1"), cfg, RunConfig(seed=3), algorithm="ppo")
    again = train(gym.make("Pendulum-v1"), cfg, RunConfig(seed=3), algorithm="ppo")
    other = train(gym.make("Pendulum-v1"), cfg, RunConfig(seed=4), algorithm="ppo")
    assert torch.equal(full.agent.parameters_vector(), again.agent.parameters_vector())
    assert not torch.equal(full.agent.parameters_vector(), other.agent.parameters_vector())

    run = RunConfig(seed=3, out_dir=str(tmp_path), checkpoint_every=2)
    with pytest.raises(KeyboardInterrupt):  # stops in epoch 4: the checkpoint is epoch 2
        train(CrashAt(gym.make("Pendulum-v1"), 3 * 16 + 5), cfg, run, algorithm="ppo")
    resumed = train(gym.make("Pendulum-v1"), cfg, run, algorithm="ppo", resume=True)
    assert torch.equal(resumed.agent.parameters_vector(), full.agent.parameters_vector())
    assert [r["actor_loss"] for r in resumed.metrics] == [r["actor_loss"] for r in full.metrics[2:]]
