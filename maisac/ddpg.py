"""Deep deterministic policy gradient (DDPG), a baseline of the paper's Fig. 5.

Lillicrap et al. 2016, "Continuous control with deep reinforcement learning", in the one-file
style of CleanRL's ``ddpg_continuous_action.py``: a deterministic policy mu_phi(s) = tanh(...), one
Q-network Q_theta(s, a), target copies mu_phi' and Q_theta', and

    y        = r + gamma (1 - d) Q_theta'(s', mu_phi'(s'))            (critic target)
    L(theta) = E[(Q_theta(s, a) - y)^2]                               (critic loss)
    L(phi)   = -E[Q_theta(s, mu_phi(s))]                              (actor loss)
    theta' <- tau theta + (1 - tau) theta',  phi' <- tau phi + (1 - tau) phi'

Exploration: a = clip(mu_phi(s) + sigma_e eps, -1, 1), eps ~ N(0, I), sigma_e = 0.1 of the
half-range of every action (the TD3 paper's and CleanRL's Gaussian noise; the DDPG paper used an
Ornstein-Uhlenbeck process, which Fujimoto et al. 2018 found no better). The replay buffer stores
the clipped action, the one the environment executed.

On maisac's environment the ``maisac`` preset (`maisac.presets.PRESETS`) also gives DDPG
SAC's fix of the power split (beyond DDPG; model.md §10): with ``reward_grad_actor`` the
actor loss takes the slot's reward at the policy's own action from the environment's model of
the slot on every entry but the velocity, in place of the critic's gradient there
(`ddpg_model_slot_actor_loss`).

The agent is an `maisac.agent.OffPolicyAgent`, as SAC is, so `maisac.train.train` runs it the
same way (Algorithm 2's loop: T steps into the replay buffer, then K updates from it); its
networks and guards come from `maisac.nets`. Actions live in [-1, 1]^dim(A).
"""

from __future__ import annotations

import copy
import functools
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor, nn

from maisac.agent import (
    HyperparameterDict,
    OffPolicyAgent,
    SlotRewardModel,
    check_common_fields,
    seed_streams,
    seeded_init,
)
from maisac.buffers import Batch
from maisac.config import check_rule
from maisac.nets import (
    DeterministicActor,
    check_finite,
    flat_float64,
    frozen,
    fused_adam,
    mlp,
    polyak_update,
)

__all__ = [
    "DDPGConfig",
    "DDPG",
    "QNetwork",
    "ddpg_target",
    "ddpg_critic_loss",
    "ddpg_actor_loss",
    "ddpg_model_slot_actor_loss",
]


@dataclass(frozen=True)
class DDPGConfig(HyperparameterDict):
    """DDPG hyperparameters: the paper's common settings (Section IV), the usual ones elsewhere.

    The loop (`maisac.train.train`) reads ``epochs``, ``steps_per_epoch``, ``updates_per_epoch``,
    ``learning_starts``, ``batch_size`` and ``buffer_size``, as for SAC.
    """

    hidden: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the policy and of the Q-network (paper: [256, 256])."""
    lr: float = 1e-4
    """Adam learning rate of the policy and the Q-network (paper: 1e-4 for every learner; the
    DDPG paper used 1e-4 for the actor and 1e-3 for the critic)."""
    batch_size: int = 256
    """Transitions per gradient step (paper: 256)."""
    epochs: int = 1200
    """N_epoch of Algorithm 2 (paper: 1200)."""
    steps_per_epoch: int | None = None
    """T_step, environment steps per epoch. None: ``episodes_per_epoch`` times the environment's
    episode length."""
    episodes_per_epoch: int = 1
    """Episodes an epoch plays before its K updates, as `maisac.sac.SACConfig`'s (the ``maisac``
    preset sets 4)."""
    epochs_per_wave: int = 1
    """Epochs whose episodes one wave plays at once, as `maisac.sac.SACConfig`'s (1: Algorithm
    2)."""
    updates_per_epoch: int | None = None
    """K, gradient steps after each epoch. None: the steps of one episode, steps_per_epoch /
    episodes_per_epoch (one update per transition at one episode per epoch, as the DDPG paper
    and CleanRL do)."""
    gamma: float = 0.99
    """Discount factor gamma (DDPG paper: 0.99)."""
    tau: float = 0.005
    """Polyak coefficient of both target networks (SB3, CleanRL, TD3; the DDPG paper used 0.001)."""
    buffer_size: int = 1_000_000
    """Replay buffer capacity (DDPG paper, SB3, CleanRL: 1e6)."""
    learning_starts: int = 1000
    """Warm-up: environment steps with uniform random actions and no update (as SACConfig)."""
    exploration_noise: float = 0.1
    """sigma_e, standard deviation of the Gaussian action noise in units of the half-range of
    each action, i.e. on the agent's [-1, 1] scale (TD3 paper, CleanRL: 0.1)."""
    reward_grad_actor: bool = False
    """The actor loss takes the slot's reward at the policy's own action from the environment's
    model of the slot, on every entry but the velocity, in place of the critic's gradient there
    (beyond DDPG; SAC's fix, model.md §10: `ddpg_model_slot_actor_loss`). False: DDPG's actor
    loss. It needs the slot's reward model at construction (``DDPG(..., slot_reward=...)``, as
    `maisac.sac.SAC`). The ``maisac`` preset sets True."""
    reward_grad_step_db: float = 0.0
    """With ``reward_grad_actor``: the scale (dB) of the logistic through which the actor's
    gradient sees the sensing term's step at Gamma_thr (the value is unchanged; as SAC's)."""
    reward_grad_batch: int = 0
    """With ``reward_grad_actor``: the rows of each batch on which the policy loss evaluates the
    slot's reward (0: all). The slot's model recomputes the slot's physics, beams included, so
    it costs more than the networks; the mean over a uniform sub-batch is an unbiased estimate of
    the same term. As SAC's; the ``maisac`` preset sets 64."""

    def __post_init__(self) -> None:
        check_common_fields(self)
        need = functools.partial(check_rule, self)  # need(ok, name, rule)
        need(self.exploration_noise >= 0, "exploration_noise", "must be >= 0")


# ----------------------------------------------------------------------------- networks
# the policy mu_phi(s) = tanh(mlp(s)) is `maisac.nets.DeterministicActor`
class QNetwork(nn.Module):
    """Q_theta(s, a), an `mlp` on the concatenation [s, a]: [B, O], [B, A] -> [B]."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.net = mlp(obs_dim + act_dim, hidden, 1)

    def forward(self, obs: Tensor, action: Tensor) -> Tensor:
        return self.net(torch.cat([obs, action], dim=-1)).squeeze(-1)


# ----------------------------------------------------------------------------- losses
def ddpg_target(
    rewards: Tensor, terminated: Tensor, qf_next_target: Tensor, gamma: float
) -> Tensor:
    """Critic target y = r + gamma (1 - d) Q_theta'(s', mu_phi'(s')).

    (1 - d) stops bootstrapping at a true terminal state only; time-limit cuts bootstrap.
    Inputs: all [B] (terminated as 0/1 floats); Returns y : [B]
    """
    return rewards + (1.0 - terminated) * gamma * qf_next_target


def ddpg_critic_loss(qf: Tensor, y: Tensor) -> Tensor:
    """L(theta) = E[(Q_theta(s, a) - y)^2] (the DDPG paper's mean squared Bellman error)."""
    return (qf - y).pow(2).mean()


def ddpg_actor_loss(qf_pi: Tensor) -> Tensor:
    """L(phi) = -E[Q_theta(s, mu_phi(s))]: ascend the critic along the policy's actions."""
    return -qf_pi.mean()


def ddpg_model_slot_actor_loss(
    critic: nn.Module, obs: Tensor, pi: Tensor, slot_reward: Tensor, known: Tensor
) -> Tensor:
    """L(phi) = -E[Q_theta(s, a~) + r_slot(s, mu_phi(s))] (beyond DDPG; model.md §10): the
    slot's reward at the policy's own action, from the slot's stored model, on the entries
    ``known`` (all but the velocity), where dQ/da = dr/da because they do not move the next state;
    a~ is mu_phi(s) with the known entries detached, so there the policy follows r_slot alone.
    SAC's counterpart is `maisac.sac.model_slot_actor_loss`.

    Inputs: obs [B, O]; pi [B, A]; slot_reward [B'] (a function of pi's first B' rows, B' <= B:
    ``reward_grad_batch``); known [A] bool.
    Returns a scalar.
    """
    qf_pi = critic(obs, torch.where(known, pi.detach(), pi))
    return ddpg_actor_loss(qf_pi) - slot_reward.float().mean()


# ----------------------------------------------------------------------------- the agent
class DDPG(OffPolicyAgent):
    """DDPG agent (`maisac.agent.OffPolicyAgent`, as SAC).

    ``seed`` fixes the initial weights and the agent's ``torch.Generator`` (exploration noise and
    the loop's replay sampling); the global torch RNG is not touched.
    """

    algorithm = "ddpg"
    metric_names = ("critic_loss", "actor_loss", "q")
    """What `update` reports (the columns of metrics.csv after the environment's)."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        cfg: DDPGConfig | None = None,
        *,
        seed: int = 0,
        device: str | torch.device = "cpu",
        slot_reward: SlotRewardModel | None = None,
    ) -> None:
        cfg = cfg if cfg is not None else DDPGConfig()
        super().__init__(obs_dim, act_dim, device, slot_reward, cfg.reward_grad_actor)
        self.cfg = cfg
        init_seed, noise_seed = seed_streams(seed, 0xDD96)
        with seeded_init(init_seed):
            self.actor = DeterministicActor(obs_dim, act_dim, cfg.hidden)
            self.critic = QNetwork(obs_dim, act_dim, cfg.hidden)
        self.actor.to(self.device)
        self.critic.to(self.device)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.generator = torch.Generator(self.device).manual_seed(noise_seed)
        self.actor_optimizer = fused_adam(self.actor.parameters(), cfg.lr, self.device)
        self.critic_optimizer = fused_adam(self.critic.parameters(), cfg.lr, self.device)

    @classmethod
    def slot_reward_step_db(cls, cfg: DDPGConfig) -> float | None:
        return cfg.reward_grad_step_db if cfg.reward_grad_actor else None

    def act_batch(self, obs: Tensor, deterministic: bool) -> Tensor:
        """Actions in [-1, 1], [B, A]: mu_phi(s), plus clipped Gaussian noise sigma_e eps unless
        ``deterministic``."""
        action = self.actor(obs)
        if not deterministic:
            eps = torch.randn(
                action.shape, generator=self.generator, dtype=action.dtype, device=self.device
            )
            action = (action + self.cfg.exploration_noise * eps).clamp(-1.0, 1.0)
        return action

    def update(self, data: Batch) -> dict[str, Tensor]:
        """One gradient step of the critic, then of the actor, then both Polyak target updates.

        Raises `NonFiniteError` before applying a non-finite loss.
        Returns detached scalars: critic_loss, actor_loss, q.
        """
        cfg = self.cfg
        models = self.slot_models(data)  # the slots' reward models: with reward_grad_actor only
        # --- critic: y from the target networks, mean squared Bellman error
        with torch.no_grad():
            next_actions = self.actor_target(data.next_obs)
            qf_next_target = self.critic_target(data.next_obs, next_actions)
        y = ddpg_target(data.rewards, data.terminated, qf_next_target, cfg.gamma)
        qf = self.critic(data.obs, data.actions)
        qf_loss = ddpg_critic_loss(qf, y)
        check_finite("critic_loss", qf_loss)
        self.critic_optimizer.zero_grad(set_to_none=True)
        qf_loss.backward()
        self.critic_optimizer.step()

        # --- actor: through the just-updated critic (DDPG's order), whose weights are frozen
        # for this backward as in SAC (L(phi) trains phi only)
        with frozen(self.critic):
            pi = self.actor(data.obs)
            if models is not None:  # beyond DDPG (model.md §10)
                known = self.slot_reward.known.to(pi.device)
                slot_reward = self.slot_reward(*self.slot_rows(models, pi, cfg.reward_grad_batch))
                pi_loss = ddpg_model_slot_actor_loss(self.critic, data.obs, pi, slot_reward, known)
            else:
                pi_loss = ddpg_actor_loss(self.critic(data.obs, pi))
        check_finite("actor_loss", pi_loss)
        self.actor_optimizer.zero_grad(set_to_none=True)
        pi_loss.backward()
        self.actor_optimizer.step()

        # --- target networks, every step (the DDPG paper; TD3's delayed updates are not DDPG)
        polyak_update(self.critic.parameters(), self.critic_target.parameters(), cfg.tau)
        polyak_update(self.actor.parameters(), self.actor_target.parameters(), cfg.tau)
        return {
            "critic_loss": qf_loss.detach(),
            "actor_loss": pi_loss.detach(),
            "q": qf.detach().mean(),
        }

    # ------------------------------------------------------------------ persistence
    def state_dict(self) -> dict[str, Any]:
        """Weights, target weights, optimisers and the noise generator."""
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "actor_target": self.actor_target.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "actor_optimizer": self.actor_optimizer.state_dict(),
            "critic_optimizer": self.critic_optimizer.state_dict(),
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from `state_dict` (strict: a network of another shape raises)."""
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.actor_target.load_state_dict(state["actor_target"])
        self.critic_target.load_state_dict(state["critic_target"])
        self.actor_optimizer.load_state_dict(state["actor_optimizer"])
        self.critic_optimizer.load_state_dict(state["critic_optimizer"])
        self.generator.set_state(state["generator"])

    def parameters_vector(self) -> Tensor:
        """Every network's values (actor, critic and both targets) as one flat float64 vector."""
        return flat_float64(
            [
                *self.actor.state_dict().values(),
                *self.critic.state_dict().values(),
                *self.actor_target.state_dict().values(),
                *self.critic_target.state_dict().values(),
            ]
        )
