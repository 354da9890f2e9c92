"""DDPG: critic target and losses by hand, one update against an independent re-derivation,
exploration noise, determinism, state round trip, NaN guard, and runs through `train` on the
maisac environment and Pendulum-v1 (with resume equality)."""

from __future__ import annotations

import copy
import csv
import io

import gymnasium as gym
import numpy as np
import pytest
import torch
from helpers import SMALL, CrashAt

from maisac.buffers import Batch
from maisac.checkpoint import load_checkpoint
from maisac.config import ScenarioConfig
from maisac.ddpg import (
    DDPG,
    DDPGConfig,
    ddpg_actor_loss,
    ddpg_critic_loss,
    ddpg_model_slot_actor_loss,
    ddpg_target,
)
from maisac.env import MAISACEnv
from maisac.nets import NonFiniteError
from maisac.train import RunConfig, train

TINY = DDPGConfig(hidden=(8, 8), batch_size=4, buffer_size=64, learning_starts=0)


def tiny_batch(obs_dim=3, act_dim=2, n=4, seed=0) -> Batch:
    g = torch.Generator().manual_seed(seed)
    return Batch(
        obs=torch.randn(n, obs_dim, generator=g),
        actions=torch.rand(n, act_dim, generator=g) * 2 - 1,
        rewards=torch.randn(n, generator=g),
        next_obs=torch.randn(n, obs_dim, generator=g),
        terminated=torch.tensor([0.0, 1.0, 0.0, 0.0])[:n],
    )


# ----------------------------------------------------------------------------- losses by hand
def test_critic_target_by_hand():
    # y = r + gamma (1 - d) Q'(s', mu'(s'))
    y = ddpg_target(
        rewards=torch.tensor([1.0, 2.0, -1.0]),
        terminated=torch.tensor([0.0, 1.0, 0.0]),
        qf_next_target=torch.tensor([3.0, 5.0, -2.0]),
        gamma=0.9,
    )
    torch.testing.assert_close(y, torch.tensor([1.0 + 2.7, 2.0, -1.0 - 1.8]))


def test_critic_and_actor_losses_by_hand():
    qf, y = torch.tensor([1.0, 2.0]), torch.tensor([0.0, 4.0])
    assert ddpg_critic_loss(qf, y).item() == pytest.approx((1.0 + 4.0) / 2)
    assert ddpg_actor_loss(torch.tensor([1.0, 3.0])).item() == pytest.approx(-2.0)


def test_update_matches_an_independent_rederivation():
    """Critic step on (Q - y)^2 with y from the targets, actor step on -Q(s, mu(s)) through the
    updated critic, then Polyak targets; redone here by hand with plain Adam."""
    agent = DDPG(3, 2, TINY, seed=4)
    data = tiny_batch()
    actor, critic = copy.deepcopy(agent.actor), copy.deepcopy(agent.critic)
    actor_t, critic_t = copy.deepcopy(agent.actor_target), copy.deepcopy(agent.critic_target)
    out = agent.update(data)

    with torch.no_grad():
        sa_next = torch.cat([data.next_obs, actor_t(data.next_obs)], 1)
        y = data.rewards + 0.99 * (1 - data.terminated) * critic_t.net(sa_next).squeeze(-1)
    q = critic.net(torch.cat([data.obs, data.actions], 1)).squeeze(-1)
    loss_q = ((q - y) ** 2).mean()
    assert out["critic_loss"].item() == pytest.approx(loss_q.item(), rel=1e-6)
    opt_q = torch.optim.Adam(critic.parameters(), lr=TINY.lr)
    loss_q.backward()
    opt_q.step()
    for p_ref, p in zip(critic.parameters(), agent.critic.parameters(), strict=True):
        torch.testing.assert_close(p, p_ref)

    loss_pi = -critic.net(torch.cat([data.obs, actor(data.obs)], 1)).mean()
    assert out["actor_loss"].item() == pytest.approx(loss_pi.item(), rel=1e-6)
    opt_pi = torch.optim.Adam(actor.parameters(), lr=TINY.lr)
    opt_pi.zero_grad()
    loss_pi.backward()
    opt_pi.step()
    for p_ref, p in zip(actor.parameters(), agent.actor.parameters(), strict=True):
        torch.testing.assert_close(p, p_ref)

    for net, net_t, agent_t in (
        (critic, critic_t, agent.critic_target),
        (actor, actor_t, agent.actor_target),
    ):
        for p, p_t, p_agent in zip(
            net.parameters(), net_t.parameters(), agent_t.parameters(), strict=True
        ):
            torch.testing.assert_close(p_agent, 0.005 * p + 0.995 * p_t)


def test_exploration_is_clipped_gaussian_noise_around_mu():
    agent = DDPG(3, 2, DDPGConfig(hidden=(8,), exploration_noise=0.5), seed=1)
    obs = torch.randn(64, 3, generator=torch.Generator().manual_seed(0))
    replica = torch.Generator().manual_seed(0)
    replica.set_state(agent.generator.get_state())
    noisy = agent.act(obs)
    with torch.no_grad():
        mu = agent.actor(obs)
    eps = torch.randn(mu.shape, generator=replica)
    torch.testing.assert_close(noisy, (mu + 0.5 * eps).clamp(-1, 1))
    assert noisy.abs().max() <= 1.0 and (noisy.abs() == 1.0).any()  # sigma 0.5: some clip
    torch.testing.assert_close(agent.act(obs, deterministic=True), mu)
    assert agent.act(np.zeros(3)).shape == (2,)


def test_non_finite_loss_raises_before_any_step():
    agent = DDPG(3, 2, TINY)
    before = agent.parameters_vector()
    bad = tiny_batch()._replace(rewards=torch.tensor([0.0, float("nan"), 0.0, 0.0]))
    with pytest.raises(NonFiniteError, match="critic_loss"):
        agent.update(bad)
    torch.testing.assert_close(agent.parameters_vector(), before, rtol=0, atol=0)


# ----------------------------------------------------------------------------- determinism, state
def test_same_seed_same_numbers_other_seed_other_numbers():
    def run(seed):
        agent = DDPG(3, 2, TINY, seed=seed)
        losses = [agent.update(tiny_batch(seed=k))["critic_loss"].item() for k in range(4)]
        return agent.parameters_vector(), losses, agent.act(torch.zeros(3)).numpy()

    p0, l0, a0 = run(0)
    p1, l1, a1 = run(0)
    p2, _, _ = run(1)
    assert torch.equal(p0, p1) and l0 == l1 and np.array_equal(a0, a1)
    assert not torch.equal(p0, p2)


def test_state_dict_round_trip_continues_identically():
    agent = DDPG(3, 2, TINY, seed=2)
    for k in range(3):
        agent.update(tiny_batch(seed=k))
    buf = io.BytesIO()
    torch.save(agent.state_dict(), buf)
    buf.seek(0)
    clone = DDPG(3, 2, TINY, seed=99)
    clone.load_state_dict(torch.load(buf, weights_only=True))
    for k in range(3, 6):
        assert (
            agent.update(tiny_batch(seed=k))["actor_loss"]
            == clone.update(tiny_batch(seed=k))["actor_loss"]
        )
    assert torch.equal(clone.parameters_vector(), agent.parameters_vector())
    assert torch.equal(clone.act(torch.ones(3)), agent.act(torch.ones(3)))


def test_config_defaults_are_the_papers_and_bad_values_are_refused():
    cfg = DDPGConfig()
    assert (cfg.hidden, cfg.lr, cfg.batch_size, cfg.epochs) == ((256, 256), 1e-4, 256, 1200)
    assert (cfg.gamma, cfg.tau, cfg.exploration_noise) == (0.99, 0.005, 0.1)
    assert DDPGConfig.from_dict(cfg.to_dict()) == cfg
    assert DDPGConfig.from_dict({"hidden": [4, 4], "batch_size": 8.0}).batch_size == 8
    with pytest.raises(ValueError, match="exploration_noise"):
        DDPGConfig(exploration_noise=-0.1)
    with pytest.raises(ValueError, match="hidden"):
        DDPGConfig(hidden=(0,))
    with pytest.raises(ValueError, match="unknown"):
        DDPGConfig.from_dict({"alpha_init": 1.0})


class LinearCritic(torch.nn.Module):
    """Q = w . a (the observation ignored)."""

    def __init__(self, w):
        super().__init__()
        self.w = w

    def forward(self, obs, a):
        return a @ self.w


def test_model_slot_actor_loss_follows_the_slot_reward_at_the_policys_action():
    """A linear critic Q = w . a and a slot reward r(a) = -(a_2 - 0.5)^2 - (a_3 + 0.2)^2 of the
    policy's own action: the loss is -E[Q] - E[r]; its gradient on the known entries is -dr/da
    alone, -w elsewhere."""
    w = torch.tensor([1.0, 2.0, 3.0])
    critic, obs = LinearCritic(w), torch.zeros(2, 1)
    pi = torch.tensor([[0.1, 0.2, 0.3], [0.4, -0.5, 0.6]], requires_grad=True)
    known = torch.tensor([False, True, True])

    def r(a):
        return -((a[:, 1] - 0.5) ** 2) - (a[:, 2] + 0.2) ** 2

    dr = torch.stack([torch.zeros(2), -2 * (pi[:, 1] - 0.5), -2 * (pi[:, 2] + 0.2)], -1).detach()
    loss = ddpg_model_slot_actor_loss(critic, obs, pi, r(pi), known)
    want = -(pi.detach() @ w).mean() - r(pi).detach().mean()
    assert loss.item() == pytest.approx(want.item())
    (dpi,) = torch.autograd.grad(loss, pi)
    crit = torch.where(known, torch.zeros(3), w).expand(2, 3)
    torch.testing.assert_close(dpi, (-crit - dr) / 2)


def test_reward_grad_actor_needs_the_slot_reward_at_construction():
    cfg = DDPGConfig(hidden=(8,), batch_size=4, reward_grad_actor=True)
    with pytest.raises(ValueError, match="reward_grad_actor.*slot_reward"):
        DDPG(3, 2, cfg, seed=0)
    assert DDPG.slot_reward_step_db(cfg) == 0.0 and DDPG.slot_reward_step_db(TINY) is None
    with pytest.raises(ValueError, match="reward_grad_step_db"):
        DDPGConfig(reward_grad_step_db=-1.0)


def test_reward_grad_actor_trains_on_the_stored_slot_models(tmp_path):
    """On maisac's environment the loop builds the slot's reward model, keeps each slot's in the
    buffer and gives DDPG the model's reward; the stored rows give the stored rewards back,
    training runs, and Pendulum (no slot model) is refused by name."""
    from maisac.tasks import SlotReward

    env = MAISACEnv(ScenarioConfig(episode_slots=5))
    cfg = DDPGConfig(
        hidden=(16, 16), batch_size=8, learning_starts=6, buffer_size=100, epochs=3,
        reward_grad_actor=True, reward_grad_step_db=1.0,
    )  # fmt: skip
    res = train(env, cfg, RunConfig(seed=0, out_dir=str(tmp_path)), algorithm="ddpg")
    assert isinstance(res.agent.slot_reward, SlotReward)
    assert np.isfinite(res.metrics[-1]["actor_loss"])
    buf = load_checkpoint(tmp_path / "checkpoint.pt")["buffer"]
    assert buf["slot_model"] == env.slot_model_size
    O, A = buf["obs_dim"], buf["act_dim"]
    rows = buf["rows"]
    models, actions = rows[:, 2 * O + A + 2 :], rows[:, O : O + A]
    # the flight's penalties are zero here, so the model gives the stored reward back
    torch.testing.assert_close(
        SlotReward(env)(models, actions), rows[:, O + A], rtol=1e-4, atol=1e-3
    )
    with pytest.raises(ValueError, match="reward_grad_actor"):
        train(gym.make("Pendulum-v1"), cfg, RunConfig(seed=0), algorithm="ddpg")


def test_the_maisac_preset_gives_ddpg_the_slot_model():
    from maisac.presets import learner_config

    cfg = learner_config("ddpg", "maisac")
    assert cfg.reward_grad_actor and cfg.reward_grad_step_db == 1.0 and cfg.gamma == 0.9
    assert not learner_config("ddpg").reward_grad_actor


# ----------------------------------------------------------------------------- through train()
def test_smoke_run_on_the_maisac_environment(tmp_path):
    env = MAISACEnv(ScenarioConfig(episode_slots=5))
    cfg = DDPGConfig(hidden=(16, 16), batch_size=8, learning_starts=6, buffer_size=100, epochs=3)
    res = train(env, cfg, RunConfig(seed=0, out_dir=str(tmp_path)), algorithm="ddpg")
    assert [r["updates"] for r in res.metrics] == [0, 5, 10]
    with open(tmp_path / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 3
    for col in ("epoch", "cumulative_reward", "mean_sum_rate_mbps", "sensing_ok_frac", "q"):
        assert rows[-1][col] != ""
    assert np.isfinite(res.metrics[-1]["critic_loss"])
    assert load_checkpoint(tmp_path / "checkpoint.pt")["meta"]["algorithm"] == "ddpg"


def test_pendulum_runs_are_deterministic_and_resume_exactly(tmp_path):
    cfg = DDPGConfig(**SMALL)
    full = train(gym.make("Pendulum-v1"), cfg, RunConfig(seed=3), algorithm="ddpg")
    again = train(gym.make("Pendulum-v1"), cfg, RunConfig(seed=3), algorithm="ddpg")
    other = train(gym.make("Pendulum-v1"), cfg, RunConfig(seed=4), algorithm="ddpg")
    assert torch.equal(full.agent.parameters_vector(), again.agent.parameters_vector())
    assert not torch.equal(full.agent.parameters_vector(), other.agent.parameters_vector())

    run = RunConfig(seed=3, out_dir=str(tmp_path), checkpoint_every=2)
    with pytest.raises(KeyboardInterrupt):  # stops in epoch 4: the checkpoint is epoch 2
        train(CrashAt(gym.make("Pendulum-v1"), 3 * 8 + 4), cfg, run, algorithm="ddpg")
    resumed = train(gym.make("Pendulum-v1"), cfg, run, algorithm="ddpg", resume=True)
    assert torch.equal(resumed.agent.parameters_vector(), full.agent.parameters_vector())
    assert [r["critic_loss"] for r in resumed.metrics] == [
        r["critic_loss"] for r in full.metrics[2:]
    ]
