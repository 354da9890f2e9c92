"""The pieces every learner shares: maisac.nets, maisac.buffers, maisac.agent (the interface)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from maisac.agent import Agent, OffPolicyAgent, OnPolicyAgent, seed_streams, seeded_init
from maisac.buffers import Batch, ReplayBuffer, Rollout, RolloutBuffer
from maisac.nets import (
    NonFiniteError,
    check_finite,
    frozen,
    gaussian_log_density,
    mlp,
    polyak_update,
)


# ----------------------------------------------------------------------------- nets
def test_polyak_update_by_hand():
    p, p_target = [torch.tensor([1.0, 3.0])], [torch.tensor([0.0, 1.0])]
    polyak_update(p, p_target, tau=0.25)  # 0.25 * p + 0.75 * p'
    torch.testing.assert_close(p_target[0], torch.tensor([0.25, 1.5]))


def test_gaussian_log_density_matches_torch_distributions():
    g = torch.Generator().manual_seed(0)
    mean, log_std = torch.randn(5, 3, generator=g), torch.randn(5, 3, generator=g)
    u = torch.randn(5, 3, generator=g)
    ref = torch.distributions.Normal(mean, log_std.exp()).log_prob(u).sum(-1)
    z = (u - mean) * torch.exp(-log_std)
    torch.testing.assert_close(gaussian_log_density(z, log_std), ref)


def test_frozen_restores_gradients_even_after_an_error():
    net = mlp(3, (4,), 1)
    with frozen(net):
        assert not any(p.requires_grad for p in net.parameters())
    assert all(p.requires_grad for p in net.parameters())
    with pytest.raises(RuntimeError), frozen(net):
        raise RuntimeError("inside")
    assert all(p.requires_grad for p in net.parameters())


def test_check_finite_names_the_quantity():
    check_finite("loss", torch.tensor(1.0))
    with pytest.raises(NonFiniteError, match="loss is nan"):
        check_finite("loss", torch.tensor(float("nan")))


def test_seeded_init_is_reproducible_and_leaves_the_global_rng_alone():
    state = torch.get_rng_state()
    init_seed, _ = seed_streams(3, 0x5AC)
    with seeded_init(init_seed):
        a = mlp(3, (4,), 2)
    with seeded_init(init_seed):
        b = mlp(3, (4,), 2)
    assert torch.equal(torch.get_rng_state(), state)
    pairs = zip(a.state_dict().values(), b.state_dict().values(), strict=True)
    assert all(torch.equal(x, y) for x, y in pairs)
    assert seed_streams(3, 0x5AC) != seed_streams(4, 0x5AC) != seed_streams(3, 0x990)


# ----------------------------------------------------------------------------- the interface
def test_the_agent_interface_is_explicit():
    from maisac.presets import ALGORITHMS

    kinds = {name: cls for name, (_, cls) in ALGORITHMS.items()}
    assert issubclass(kinds["sac"], OffPolicyAgent) and issubclass(kinds["ddpg"], OffPolicyAgent)
    assert issubclass(kinds["ppo"], OnPolicyAgent) and issubclass(kinds["cmaes"], OnPolicyAgent)
    for name, cls in kinds.items():
        assert issubclass(cls, Agent) and cls.algorithm == name and cls.metric_names
    with pytest.raises(TypeError, match="abstract"):
        OnPolicyAgent(3, 2, "cpu")  # learn_epoch, act_batch, state_dict... must be defined


def test_act_takes_one_observation_or_a_batch():
    from maisac.ddpg import DDPG

    agent = DDPG(3, 2, seed=0)
    one, batch = agent.act(np.zeros(3), True), agent.act(np.zeros((4, 3)), True)
    assert one.shape == (2,) and batch.shape == (4, 2) and one.dtype == torch.float32
    torch.testing.assert_close(batch[0], one)  # up to the rounding of a batched matmul
    assert not batch.requires_grad


# ----------------------------------------------------------------------------- buffers
# ----------------------------------------------------------------------------- replay buffer
def test_replay_buffer_ring_sample_and_round_trip():
    buf = ReplayBuffer(2, 1, capacity=5)
    for i in range(3):
        buf.add([i, i], [0.1 * i], float(i), [i + 1, i + 1], 0.0)
    assert len(buf) == 3 and buf.pos == 3
    buf.add(np.full((4, 2), 9.0), np.zeros((4, 1)), np.arange(4), np.zeros((4, 2)), np.ones(4))
    assert len(buf) == 5 and buf.pos == 2  # wrapped: rows 3, 4, 0, 1 overwritten
    assert buf.rewards.tolist() == [2.0, 3.0, 2.0, 0.0, 1.0]
    assert buf.obs.dtype == torch.float32

    batch = buf.sample(7, torch.Generator().manual_seed(0))
    assert batch.obs.shape == (7, 2) and batch.actions.shape == (7, 1)
    assert batch.rewards.shape == (7,) and batch.terminated.shape == (7,)
    again = buf.sample(7, torch.Generator().manual_seed(0))
    assert batch.slot_models is None  # a buffer without the column
    assert all(torch.equal(x, y) for x, y in zip(batch[:5], again[:5], strict=True))

    clone = ReplayBuffer(2, 1, capacity=5)
    clone.load_state_dict(buf.state_dict())
    assert (clone.pos, clone.size) == (buf.pos, buf.size)
    assert torch.equal(clone.obs, buf.obs) and torch.equal(clone.terminated, buf.terminated)
    with pytest.raises(ValueError, match="capacity"):
        ReplayBuffer(2, 1, capacity=6).load_state_dict(buf.state_dict())
    with pytest.raises(ValueError, match="empty"):
        ReplayBuffer(2, 1, capacity=3).sample(1)


def test_buffer_state_holds_only_the_filled_rows():
    buf = ReplayBuffer(4, 2, capacity=1000)
    buf.add(np.zeros((3, 4)), np.zeros((3, 2)), np.zeros(3), np.zeros((3, 4)), np.zeros(3))
    state = buf.state_dict()
    assert state["rows"].shape == (3, 2 * 4 + 2 + 2)
    assert state["rows"].untyped_storage().nbytes() == 3 * 12 * 4  # a copy, not the whole store


def test_rollout_buffer_hands_out_the_epoch_in_time_order():
    buf = RolloutBuffer(2, 1, capacity=4)
    for i in range(3):
        buf.add([i, i], [0.0], float(i), [i + 1, i + 1], 0.0)
    rollout = buf.rollout([1], 3.0)
    assert isinstance(rollout, Rollout) and isinstance(rollout.transitions, Batch)
    assert rollout.transitions.rewards.tolist() == [0.0, 1.0, 2.0]
    assert rollout.episode_ends == [1] and rollout.reward_sum == 3.0
    buf.clear()
    assert len(buf) == 0 and buf.contents().rewards.shape == (0,)


def test_replay_buffer_refuses_a_checkpoint_with_the_removed_reward_gradients():
    """Checkpoints of the removed stored-gradient variant kept a column of gradients: refused by
    name; one from before either column loads."""
    buf = ReplayBuffer(2, 3, 8)
    buf.add(np.ones(2), np.zeros(3), 1.0, np.ones(2), 0.0)
    old = {**buf.state_dict(), "reward_grads": True}
    with pytest.raises(ValueError, match="reward_grads.*removed"):
        ReplayBuffer(2, 3, 8).load_state_dict(old)
    ReplayBuffer(2, 3, 8).load_state_dict({**buf.state_dict(), "reward_grads": False})


def test_replay_buffer_keeps_slot_models_when_asked():
    buf = ReplayBuffer(2, 3, 8, slot_model=4)
    m = np.array([1.0, 2.0, 3.0, 4.0], dtype=np.float32)
    buf.add(np.ones(2), np.zeros(3), 1.0, np.ones(2), 0.0, m)
    batch = buf.sample(3, torch.Generator().manual_seed(0))
    np.testing.assert_array_equal(batch.slot_models.numpy(), np.tile(m, (3, 1)))
    assert batch.rewards.shape == (3,) and batch.next_obs.shape == (3, 2)
    with pytest.raises(ValueError, match="slot_model"):
        buf.add(np.ones(2), np.zeros(3), 1.0, np.ones(2), 0.0)
    plain = ReplayBuffer(2, 3, 8)
    with pytest.raises(ValueError, match="slot_model"):
        plain.add(np.ones(2), np.zeros(3), 1.0, np.ones(2), 0.0, m)
    with pytest.raises(ValueError, match="slot_model"):
        plain.load_state_dict(buf.state_dict())
    with pytest.raises(ValueError, match="slot_model"):
        ReplayBuffer(2, 3, 8, slot_model=-1)
    old = ReplayBuffer(2, 3, 8).state_dict()  # a checkpoint from before the column
    del old["slot_model"]
    ReplayBuffer(2, 3, 8).load_state_dict(old)
    again = ReplayBuffer(2, 3, 8, slot_model=4)
    again.load_state_dict(buf.state_dict())
    torch.testing.assert_close(again.rows[:1], buf.rows[:1])


def test_saved_settings_drop_removed_fields_that_match_the_code_and_refuse_the_others():
    """A run.json written before the research switches were removed still loads where its
    values are what the code does now, and is refused, naming the field, where they are not."""
    from maisac.ddpg import DDPGConfig
    from maisac.sac import SACConfig

    plain = {
        "reward_grad_source": "stored",
        "reward_grad_mode": "add",
        "amp_bf16": False,
        "fused_critics": True,
        "reward_grad_recent": None,
        "collect_batched": False,
    }
    assert SACConfig.from_saved(plain) == SACConfig()
    task = {
        "reward_grad_actor": True,
        "reward_grad_source": "model",
        "reward_grad_mode": "replace",
        "reward_grad_weight": 1.0,
        "episodes_per_epoch": 4,
        "collect_batched": True,
    }
    assert SACConfig.from_saved(task) == SACConfig(reward_grad_actor=True, episodes_per_epoch=4)
    assert DDPGConfig.from_saved({**task}).reward_grad_actor
    for field, value in [
        ("reward_grad_source", "stored"),
        ("reward_grad_mode", "add"),
        ("reward_grad_weight", 3.0),
        ("reward_grad_recent", 50),
        ("collect_batched", False),
    ]:
        with pytest.raises(ValueError, match=f"{field}: .* was removed"):
            SACConfig.from_saved({**task, field: value})
    with pytest.raises(ValueError, match="amp_bf16"):
        SACConfig.from_saved({"amp_bf16": True})
    # a task that plays one episode at a time anyway (not maisac's environment)
    assert SACConfig.from_saved({**task, "collect_batched": False}, batched=False).gamma == 0.99
    with pytest.raises(ValueError, match="unknown"):
        SACConfig.from_saved({"learning_rate": 1.0})
