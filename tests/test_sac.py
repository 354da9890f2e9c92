"""SAC: each loss of (22)-(25) against a hand computation, the squashed Gaussian, the update
against an independent re-derivation, determinism, state round trips, NaN guard. (The replay
buffer and Polyak averaging, shared by the learners: test_learner_common.py.)"""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
import torch

from maisac.buffers import Batch
from maisac.nets import NonFiniteError
from maisac.sac import (
    SAC,
    Actor,
    SACConfig,
    TwinQ,
    actor_loss,
    alpha_loss,
    critic_loss,
    model_slot_actor_loss,
    soft_q_target,
    tanh_log_abs_det_jacobian,
)

TINY = SACConfig(hidden=(8, 8), batch_size=4, buffer_size=64, learning_starts=0)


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
def test_soft_q_target_by_hand():
    # y = r + gamma (1 - d) (min(Q1', Q2') - alpha log pi')
    y = soft_q_target(
        rewards=torch.tensor([1.0, 2.0]),
        terminated=torch.tensor([0.0, 1.0]),
        qf1_next_target=torch.tensor([3.0, 5.0]),
        qf2_next_target=torch.tensor([4.0, 1.0]),
        next_log_pi=torch.tensor([-1.0, 0.5]),
        alpha=0.2,
        gamma=0.9,
    )
    # row 0: 1 + 0.9 * (3 - 0.2 * -1) = 3.88; row 1 terminal: 2
    torch.testing.assert_close(y, torch.tensor([3.88, 2.0]))


def test_critic_loss_by_hand():
    q1, q2, y = torch.tensor([1.0, 2.0]), torch.tensor([0.0, 4.0]), torch.tensor([1.5, 3.0])
    # 1/2 mean((q1 - y)^2) = 1/2 (0.25 + 1)/2 = 0.3125; 1/2 mean((q2 - y)^2) = 1/2 (2.25 + 1)/2
    assert critic_loss(q1, q2, y).item() == pytest.approx(0.3125 + 0.8125)


def test_actor_loss_by_hand():
    log_pi, q1, q2 = torch.tensor([-1.0, 2.0]), torch.tensor([3.0, 1.0]), torch.tensor([2.0, 5.0])
    # mean(0.5 * log_pi - min(q1, q2)) = mean(-0.5 - 2, 1 - 1) = -1.25
    assert actor_loss(log_pi, q1, q2, 0.5).item() == pytest.approx(-1.25)


def test_alpha_loss_by_hand_and_its_gradient_direction():
    log_alpha = torch.tensor(math.log(0.5), requires_grad=True)
    log_pi = torch.tensor([-1.0, -3.0])
    # (25): mean(-alpha log pi - alpha H) = -0.5 * mean((-1 - 2), (-3 - 2)) = 2.0 with H = -2
    loss = alpha_loss(log_alpha, log_pi, target_entropy=-2.0)
    assert loss.item() == pytest.approx(2.0)
    loss.backward()
    # entropy -mean(log pi) = 2 is above the target -2: descent lowers alpha
    assert log_alpha.grad.item() == pytest.approx(2.0)


# ----------------------------------------------------------------------------- squashed Gaussian
def test_tanh_correction_is_exact_and_finite():
    u = torch.linspace(-8, 8, 101, dtype=torch.float64)
    naive = torch.log(1 - torch.tanh(u) ** 2)
    torch.testing.assert_close(tanh_log_abs_det_jacobian(u), naive)
    big = torch.tensor([-50.0, 50.0])  # float32 1 - tanh^2 underflows to 0 here
    out = tanh_log_abs_det_jacobian(big)
    assert torch.isfinite(out).all()
    torch.testing.assert_close(out, 2 * (math.log(2) - big.abs()))


def test_actor_log_prob_matches_torch_distributions():
    torch.manual_seed(0)
    actor = Actor(3, 2, (8,)).double()
    obs = torch.randn(5, 3, dtype=torch.float64)
    g = torch.Generator().manual_seed(1)
    action, log_pi = actor.sample(obs, g)
    mean, log_std = actor(obs)
    dist = torch.distributions.TransformedDistribution(
        torch.distributions.Normal(mean.double(), log_std.double().exp()),
        [torch.distributions.TanhTransform()],
    )
    u = torch.atanh(action)
    expected = dist.base_dist.log_prob(u).sum(-1) - torch.log(1 - action**2).sum(-1)
    torch.testing.assert_close(log_pi, expected, rtol=1e-6, atol=1e-6)
    assert (action.abs() < 1).all()
    torch.testing.assert_close(actor.deterministic(obs), torch.tanh(mean))


def test_log_std_is_clamped_and_log_pi_finite():
    actor = Actor(2, 3, (4,), log_std_min=-20.0, log_std_max=2.0)
    with torch.no_grad():
        actor.head.bias[3:] = 1e4  # log-std head far above the clamp
        actor.head.bias[:3] = 1e3  # mean far into tanh saturation
    _, log_std = actor(torch.zeros(1, 2))
    assert (log_std == 2.0).all()
    _, log_pi = actor.sample(torch.zeros(1, 2), torch.Generator().manual_seed(0))
    assert torch.isfinite(log_pi).all()


# ----------------------------------------------------------------------------- critics
def test_twin_critics_are_two_networks_from_the_seed_evaluated_at_once():
    """The fused twin critics equal the two `mlp` members built from the same seed, each
    evaluated on its own."""
    from maisac.nets import mlp

    torch.manual_seed(3)
    members = [mlp(5, (8, 8), 1) for _ in range(2)]
    torch.manual_seed(3)
    fused = TwinQ(3, 2, (8, 8))
    obs, act = torch.randn(6, 3), torch.randn(6, 2)
    q = fused(obs, act)
    assert q.shape == (2, 6)
    sa = torch.cat([obs, act], -1)
    want = torch.stack([m(sa).squeeze(-1) for m in members])
    torch.testing.assert_close(q, want, rtol=1e-6, atol=1e-6)


def test_alpha_init_defaults_to_one_over_action_dim():
    assert SAC(3, 1, TINY).alpha == pytest.approx(1.0)  # SB3 / CleanRL's 1.0 for a 1-D action
    assert SAC(3, 33, TINY).alpha == pytest.approx(1 / 33)
    cfg = SACConfig(alpha_init=0.2, **_no("alpha_init"))
    assert SAC(3, 33, cfg).alpha == pytest.approx(0.2)
    with pytest.raises(ValueError, match="alpha_init"):
        SACConfig(alpha_init=0.0)


def test_target_entropy_defaults_to_minus_action_dim():
    assert SAC(3, 5, TINY).target_entropy == -5.0
    assert SAC(3, 5, SACConfig(target_entropy=-1.5, **_no("target_entropy"))).target_entropy == -1.5


def _no(*names):
    return {k: v for k, v in TINY.to_dict().items() if k not in names}


def test_fixed_alpha_does_not_move():
    agent = SAC(
        3, 2, SACConfig(autotune_alpha=False, alpha_init=0.3, **_no("autotune_alpha", "alpha_init"))
    )
    for k in range(3):
        out = agent.update(tiny_batch(seed=k))
    assert agent.alpha == pytest.approx(0.3)
    assert out["alpha_loss"].item() == 0.0


def test_alpha_lr_sets_the_step_of_log_alpha():
    """Adam's first step moves a parameter by its learning rate (sign of the gradient)."""
    steps = {}
    for alpha_lr in (None, 1e-3):
        agent = SAC(3, 2, SACConfig(lr=1e-4, alpha_lr=alpha_lr, **_no("lr", "alpha_lr")))
        before = agent.log_alpha.item()
        agent.update(tiny_batch())
        steps[alpha_lr] = abs(agent.log_alpha.item() - before)
    assert steps[None] == pytest.approx(1e-4, rel=1e-3)  # None: the networks' lr
    assert steps[1e-3] == pytest.approx(1e-3, rel=1e-3)


def test_non_finite_loss_raises_before_any_step():
    agent = SAC(3, 2, TINY)
    before = agent.parameters_vector()
    bad = tiny_batch()._replace(rewards=torch.tensor([0.0, float("nan"), 0.0, 0.0]))
    with pytest.raises(NonFiniteError, match="critic_loss") as info:
        agent.update(bad)
    assert info.value.name == "critic_loss"
    torch.testing.assert_close(agent.parameters_vector(), before, rtol=0, atol=0)


# ----------------------------------------------------------------------------- determinism, state
def test_same_seed_same_numbers_other_seed_other_numbers():
    def run(seed):
        agent = SAC(3, 2, TINY, seed=seed)
        losses = [agent.update(tiny_batch(seed=k))["critic_loss"].item() for k in range(4)]
        return agent.parameters_vector(), losses, agent.act(torch.zeros(3)).numpy()

    p0, l0, a0 = run(0)
    p1, l1, a1 = run(0)
    p2, _, _ = run(1)
    assert torch.equal(p0, p1) and l0 == l1 and np.array_equal(a0, a1)
    assert not torch.equal(p0, p2)


def test_state_dict_round_trip_continues_identically():
    agent = SAC(3, 2, TINY, seed=2)
    for k in range(3):
        agent.update(tiny_batch(seed=k))
    buf = io.BytesIO()
    torch.save(agent.state_dict(), buf)
    buf.seek(0)
    clone = SAC(3, 2, TINY, seed=99)  # other seed: everything must come from the state
    clone.load_state_dict(torch.load(buf, weights_only=True))
    assert torch.equal(clone.parameters_vector(), agent.parameters_vector())
    for k in range(3, 6):
        a, b = agent.update(tiny_batch(seed=k)), clone.update(tiny_batch(seed=k))
        assert a["actor_loss"].item() == b["actor_loss"].item()
    assert torch.equal(clone.parameters_vector(), agent.parameters_vector())
    assert torch.equal(clone.act(torch.ones(3)), agent.act(torch.ones(3)))


def _flat(module):
    return torch.cat([p.detach().reshape(-1).clone() for p in module.parameters()])


def test_policy_delay_steps_the_policy_and_alpha_every_dth_update_and_the_critics_always():
    agent = SAC(3, 2, SACConfig(policy_delay=3, **_no("policy_delay")), seed=1)
    moved = []
    for k in range(7):
        actor, critic, alpha = _flat(agent.actor), _flat(agent.critic), agent.alpha
        out = agent.update(tiny_batch(seed=k))
        assert not torch.equal(_flat(agent.critic), critic)  # the critics: every update
        moved.append(not torch.equal(_flat(agent.actor), actor))
        assert moved[-1] == (agent.alpha != alpha)  # alpha steps with the policy
        if moved[-1]:
            last = out
        else:  # a skipped update reports the latest policy step's losses
            for name in ("actor_loss", "alpha_loss", "entropy"):
                assert out[name].item() == last[name].item()
    assert moved == [True, False, False, True, False, False, True]
    assert agent.updates == 7


def test_policy_delay_one_is_every_update_and_the_count_survives_a_state_dict():
    a = SAC(3, 2, TINY, seed=4)
    assert TINY.policy_delay == 1  # the paper's Algorithm 2 by default
    for k in range(3):
        actor = _flat(a.actor)
        a.update(tiny_batch(seed=k))
        assert not torch.equal(_flat(a.actor), actor)  # the policy steps at every update
    cfg = SACConfig(policy_delay=2, **_no("policy_delay"))
    agent = SAC(3, 2, cfg, seed=5)
    agent.update(tiny_batch(seed=0))  # the policy stepped; the next update skips it
    buf = io.BytesIO()
    torch.save(agent.state_dict(), buf)
    buf.seek(0)
    clone = SAC(3, 2, cfg, seed=5)
    clone.load_state_dict(torch.load(buf, weights_only=True))
    assert clone.updates == 1
    for k in (1, 2):
        agent.update(tiny_batch(seed=k)), clone.update(tiny_batch(seed=k))
    assert torch.equal(clone.parameters_vector(), agent.parameters_vector())
    old = agent.state_dict()
    del old["updates"]  # a checkpoint from before the count: it starts at 0
    clone.load_state_dict(old)
    assert clone.updates == 0


def test_state_dict_of_another_shape_is_refused():
    state = SAC(3, 2, TINY).state_dict()
    with pytest.raises(RuntimeError):
        SAC(4, 2, TINY).load_state_dict(state)


# ----------------------------------------------------------------------------- config
def test_config_defaults_are_the_papers():
    cfg = SACConfig()
    assert cfg.hidden == (256, 256) and cfg.lr == 1e-4 and cfg.batch_size == 256
    assert cfg.epochs == 1200 and cfg.gamma == 0.99 and cfg.tau == 0.005
    assert SACConfig.from_dict(cfg.to_dict()) == cfg


@pytest.mark.parametrize(
    "field,value",
    [
        ("lr", 0.0),
        ("lr", float("nan")),
        ("batch_size", 0),
        ("batch_size", 2.5),
        ("hidden", (0, 3)),
        ("hidden", ()),
        ("gamma", 1.5),
        ("tau", 0.0),
        ("learning_starts", -1),
        ("reward_grad_actor", 1),
        ("log_std_min", 3.0),
        ("alpha_lr", 0.0),
        ("reward_grad_step_db", -1.0),
        ("reward_grad_step_db", float("inf")),
        ("policy_delay", 0),
    ],
)
def test_config_refuses_bad_values_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        SACConfig(**{field: value})


def test_config_from_dict_names_unknown_keys_and_accepts_json_types():
    with pytest.raises(ValueError, match="learning_rate"):
        SACConfig.from_dict({"learning_rate": 1e-3})
    cfg = SACConfig.from_dict({"hidden": [64, 64], "batch_size": 64.0, "lr": 1})
    assert cfg.hidden == (64, 64) and cfg.batch_size == 64 and cfg.lr == 1.0
    assert SACConfig(hidden=64).hidden == (64,) and SACConfig(steps_per_epoch=None).epochs == 1200


class LinearCritics(torch.nn.Module):
    """Q_1 = w_0 . a and Q_2 = w_1 . a, stacked as the twin critics return them."""

    def __init__(self, w):
        super().__init__()
        self.w = w

    def forward(self, obs, a):
        return torch.stack([a @ self.w[0], a @ self.w[1]])


def test_model_slot_actor_loss_follows_the_slot_reward_at_the_policys_action():
    """Linear critics Q_i = w_i . a and a slot reward r(a) = -(a_2 - 0.5)^2 - (a_3 + 0.2)^2 of
    the policy's own action: the loss is (24) minus r(pi); its gradient on the known entries is
    -dr/da alone, -w_min (the smaller critic's) elsewhere, plus alpha d log pi."""

    w = torch.tensor([[1.0, 2.0, 3.0], [1.5, 2.5, -1.0]])
    critic, obs = LinearCritics(w), torch.zeros(2, 1)
    pi = torch.tensor([[0.1, 0.2, 0.3], [0.4, -0.5, 0.6]], requires_grad=True)
    log_pi = torch.tensor([0.5, -0.5], requires_grad=True)
    known = torch.tensor([False, True, True])

    def r(a):
        return -((a[:, 1] - 0.5) ** 2) - (a[:, 2] + 0.2) ** 2

    q = torch.stack([pi @ w[0], pi @ w[1]]).detach()
    which = torch.where(pi.detach() @ w[0] <= pi.detach() @ w[1], 0, 1)
    dr = torch.stack([torch.zeros(2), -2 * (pi[:, 1] - 0.5), -2 * (pi[:, 2] + 0.2)], -1).detach()
    loss = model_slot_actor_loss(critic, obs, pi, log_pi, r(pi), known, 0.1)
    want = (0.1 * log_pi - torch.min(q[0], q[1]) - r(pi)).detach().mean()
    assert loss.item() == pytest.approx(want.item())
    dpi, dlog = torch.autograd.grad(loss, (pi, log_pi))
    wq = torch.stack([w[which[b]] for b in range(2)])
    crit = torch.where(known, torch.zeros_like(wq), wq)
    torch.testing.assert_close(dpi, (-crit - dr) / 2)
    torch.testing.assert_close(dlog, torch.tensor([0.05, 0.05]))


class QuadraticSlotReward:
    """A stand-in slot reward model: r(a) = -sum_known (a - m)^2, m the model's first entries."""

    size = 2

    def __init__(self, act_dim: int = 2) -> None:
        self.known = torch.tensor([False, True])

    def __call__(self, models, actions):
        return -((actions[:, 1] - models[:, 0]) ** 2)


def test_reward_grad_actor_takes_the_slot_reward_at_construction_and_its_batches():
    """reward_grad_actor without a slot reward, or a slot reward without it, is refused at
    construction, naming the setting; a batch without slot models is refused by the update."""
    cfg = SACConfig(hidden=(8,), batch_size=4, reward_grad_actor=True)
    with pytest.raises(ValueError, match="reward_grad_actor.*slot_reward"):
        SAC(3, 2, cfg, seed=0)
    with pytest.raises(ValueError, match="slot_reward.*reward_grad_actor is false"):
        SAC(3, 2, SACConfig(hidden=(8,)), slot_reward=QuadraticSlotReward())
    agent = SAC(3, 2, cfg, seed=0, slot_reward=QuadraticSlotReward())
    assert SAC.slot_reward_step_db(cfg) == 0.0 and SAC.slot_reward_step_db(TINY) is None
    with pytest.raises(ValueError, match="slot_models"):
        agent.update(tiny_batch(act_dim=2))


def test_the_slot_reward_moves_the_known_entries_toward_its_optimum():
    """Updates with the quadratic slot reward whose optimum is a_2 = 0.6 move the policy's mean
    of a_2 there, whatever the critics (the rewards are noise); a_1 follows the critics."""
    cfg = SACConfig(hidden=(16,), batch_size=32, reward_grad_actor=True, lr=3e-3)
    agent = SAC(3, 2, cfg, seed=1, slot_reward=QuadraticSlotReward())
    g = torch.Generator().manual_seed(0)
    for _ in range(300):
        batch = tiny_batch(n=4, seed=int(torch.randint(0, 10**6, (1,), generator=g)))
        batch = Batch(
            *[torch.cat([x] * 8) for x in batch[:5]],
            slot_models=torch.tensor([[0.6, 0.0]]).expand(32, 2),
        )
        agent.update(batch)
    a = agent.act(torch.randn(64, 3, generator=g), deterministic=True)
    assert abs(float(a[:, 1].mean()) - 0.6) < 0.1


@pytest.mark.parametrize("algo", ["sac", "ddpg"])
def test_reward_grad_batch_evaluates_the_slot_reward_on_the_first_rows(algo):
    """reward_grad_batch=n: the slot's reward model is called on the batch's first n rows only
    (0: all of them), by SAC and DDPG alike; a negative value is refused naming the field."""
    from maisac.ddpg import DDPG, DDPGConfig

    class Counting(QuadraticSlotReward):
        def __init__(self):
            super().__init__()
            self.rows = []

        def __call__(self, models, actions):
            self.rows.append(len(models))
            return super().__call__(models, actions)

    make_cfg, make = (SACConfig, SAC) if algo == "sac" else (DDPGConfig, DDPG)
    for n, want in ((3, 3), (0, 8), (50, 8)):
        cfg = make_cfg(hidden=(8,), batch_size=8, reward_grad_actor=True, reward_grad_batch=n)
        model = Counting()
        agent = make(3, 2, cfg, seed=0, slot_reward=model)
        b = tiny_batch(n=4, act_dim=2)
        batch = Batch(*[torch.cat([x, x]) for x in b[:5]], slot_models=torch.zeros(8, 2))
        agent.update(batch)
        assert model.rows == [want]
    with pytest.raises(ValueError, match="reward_grad_batch"):
        make_cfg(reward_grad_batch=-1)
