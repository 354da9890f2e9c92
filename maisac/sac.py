"""Soft actor-critic (SAC), the paper's learner: eqs. (21)-(25); its loop, Algorithm 2, is train.py.

One readable file in the spirit of CleanRL's ``sac_continuous_action.py``: a tanh-squashed
Gaussian policy pi_vartheta, two Q-networks Q_theta1, Q_theta2 and their target copies
Q_theta1', Q_theta2', the clipped double-Q target (22), the critic loss (23), the policy loss
(24), the entropy-coefficient loss (25) with H_target = -dim(A), and Polyak target updates.
The paper's entropy coefficient lambda_e is called ``alpha`` here, as in every SAC code base.

What every learner shares comes from `maisac.nets` (`mlp`, `EnsembleMLP`, the NaN guard, Polyak
averaging), `maisac.buffers` (the replay buffer and `Batch`) and `maisac.agent` (the interface
`OffPolicyAgent`, seeding, the config checks).

Actions: the agent works in [-1, 1]^dim(A) (the tanh range); `maisac.tasks.to_env_action` maps
that box onto an environment's own bounds. The replay buffer stores the agent's [-1, 1] actions.

Shapes: ``B`` batch, ``E`` ensemble members (2 for the twin critics), ``O`` observation size,
``A`` action size.
"""

from __future__ import annotations

import copy
import functools
import math
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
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
    EnsembleMLP,
    check_finite,
    flat_float64,
    frozen,
    fused_adam,
    gaussian_log_density,
    mlp,
    polyak_update,
)

__all__ = [
    "SACConfig",
    "SAC",
    "Actor",
    "TwinQ",
    "soft_q_target",
    "critic_loss",
    "actor_loss",
    "alpha_loss",
    "model_slot_actor_loss",
    "tanh_log_abs_det_jacobian",
]


# ----------------------------------------------------------------------------- hyperparameters
@dataclass(frozen=True)
class SACConfig(HyperparameterDict):
    """SAC hyperparameters. Paper values (Section IV) where it gives them, the usual ones elsewhere.

    The training loop (`maisac.train.train`) reads ``epochs``, ``steps_per_epoch``,
    ``updates_per_epoch``, ``learning_starts``, ``batch_size`` and ``buffer_size``; any other
    learner's config that has those fields runs in the same loop.
    """

    hidden: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the policy and of each Q-network (paper: [256, 256])."""
    lr: float = 1e-4
    """Adam learning rate of the policy and the Q-networks (paper: 1e-4)."""
    alpha_lr: float | None = None
    """Adam learning rate of log alpha (25). None: ``lr`` (the paper gives one learning rate;
    CleanRL uses 1e-3 for alpha). Adam moves log alpha by about alpha_lr per update, so at 1e-4
    alpha falls from 1 to about e^-2 = 0.14 in 20 000 updates at the earliest."""
    batch_size: int = 256
    """Transitions per gradient step (paper: 256)."""
    epochs: int = 1200
    """N_epoch of Algorithm 2 (paper: 1200)."""
    steps_per_epoch: int | None = None
    """T_step of Algorithm 2, environment steps per epoch. None: ``episodes_per_epoch`` times
    the environment's episode length (T = `episode_slots` = 200 for maisac, 200 for
    Pendulum-v1)."""
    episodes_per_epoch: int = 1
    """Episodes an epoch plays, each from a fresh reset (its own random layout), before its K
    updates (Algorithm 2 plays one; several are a departure, model.md §10). K stays one episode's
    steps unless ``updates_per_epoch`` is set, so more episodes give the same updates more
    layouts to learn from. On maisac's own environment the epoch's episodes are played at once,
    as the copies of one `maisac.env.MAISACVectorEnv` (`maisac.collect.Collector`). The
    ``maisac`` preset sets 4 (`maisac.presets.PRESETS`): with one, the policy fitted the layouts
    of its buffer and its power split generalised poorly to fresh ones (docs/results.md)."""
    epochs_per_wave: int = 1
    """Epochs whose episodes are played at once (beyond the paper; model.md §10). 1 is
    Algorithm 2: each epoch plays its own episodes with the current policy. With k > 1, epoch e
    with (e - 1) % k = 0 plays the episodes of epochs e, ..., e + k - 1 (each with the reset seed
    it would have had, `maisac.tasks.episode_seed`) as one wave, with the policy of epoch e, and
    stores them all; the next k - 1 epochs only update. The buffer then holds what it would hold,
    sooner; the behaviour policy is up to k - 1 epochs old. On maisac's own environment the
    wave is one `maisac.env.MAISACVectorEnv` of k * episodes_per_epoch copies, whose cost grows
    far slower than its size (docs/results.md). The last wave is cut at the run's last epoch,
    so a resume that extends a run plays nothing until the next multiple (k = 16 from 30 to 40
    epochs: epochs 31 and 32 only update). Needs whole-episode epochs (``steps_per_epoch``
    None)."""
    updates_per_epoch: int | None = None
    """K of Algorithm 2, gradient steps after each epoch. None: the steps of one episode,
    steps_per_epoch / episodes_per_epoch (one update per transition at one episode per epoch,
    the usual SAC update-to-data ratio; the paper does not give K)."""
    gamma: float = 0.99
    """Discount factor gamma of (21)-(22) (paper silent; the usual 0.99)."""
    tau: float = 0.005
    """Polyak coefficient of the target update theta' <- tau theta + (1 - tau) theta' (paper
    silent; 0.005 as in the SAC paper, Stable-Baselines3 and CleanRL)."""
    buffer_size: int = 1_000_000
    """Replay buffer capacity (paper silent; 1e6 as in SB3/CleanRL, which holds the whole paper run
    of 1200 x 200 transitions). Memory is committed only as the buffer fills."""
    learning_starts: int = 1000
    """Warm-up: environment steps with uniform random actions and no gradient step before
    learning (not in Algorithm 2; SB3 uses 100, CleanRL 5000). 1000 = 5 epochs of T = 200, so the
    first batches are not 256 draws from the 200 transitions of one episode."""
    alpha_init: float | None = None
    """Initial entropy coefficient lambda_e. None: 1 / dim(A), so that the entropy bonus of the
    first updates, alpha times an entropy that grows like dim(A), stays of the order of one
    reward unit whatever the action's size. That is SB3's and CleanRL's 1.0 for a 1-D action
    (Pendulum), and about 0.05 for maisac's 21 (paper silent; docs/model.md, where 1.0 kept the soft
    Q-values mostly entropy bonus for hundreds of epochs and nothing was learned)."""
    autotune_alpha: bool = True
    """Learn alpha by (25). False keeps alpha at its initial value."""
    target_entropy: float | None = None
    """H_target of (25). None: -dim(A) (the paper's choice)."""
    log_std_min: float = -20.0
    """Lower clamp of the policy's log standard deviation (SAC reference code and SB3)."""
    log_std_max: float = 2.0
    """Upper clamp of the policy's log standard deviation (SAC reference code and SB3)."""
    reward_grad_actor: bool = False
    """The policy loss (24) takes the slot's reward at the policy's own action, through the
    environment's model of the slot, on the entries whose effect ends with the slot (the power
    logits), in place of the critics' gradient there (beyond the paper; model.md §10,
    `model_slot_actor_loss`): there dQ/da = dr/da exactly, because those entries do not move
    the next state. False (the paper's (24)): the critics' gradient alone. It needs the slot's
    reward model at construction (``SAC(..., slot_reward=maisac.tasks.SlotReward(env))``,
    which only maisac's environment has). The ``maisac`` preset sets True."""
    reward_grad_step_db: float = 0.0
    """With ``reward_grad_actor``: the slot reward's gradient also sees the sensing term's step
    of f_1 at Gamma_thr through a logistic of this scale in dB (the reward itself is unchanged;
    `maisac.scenario.SlotPhysics.sensing_step_surrogate`, model.md §10). 0: the exact gradient, to
    which the step is invisible (on a target just above the threshold it asks only for less
    power). The ``maisac`` preset sets 1 dB."""
    reward_grad_batch: int = 0
    """With ``reward_grad_actor``: the rows of each batch on which the policy loss evaluates the
    slot's reward (0: all). The slot's model recomputes the slot's physics, beams included, so
    it costs more than the networks; the mean over a uniform sub-batch is an unbiased estimate of
    the same term. The ``maisac`` preset sets 64 (16 on the evening of 2026-12-23, with
    ``policy_delay`` 1; model.md §10)."""
    policy_delay: int = 1
    """d: the policy (24) and alpha (25) are updated at every d-th training iteration, the
    Q-networks (23) and their targets at every one (TD3's delayed policy update, Fujimoto, van
    Hoof and Meger, ICML 2018; beyond the paper, model.md §10). 1 (the paper's Algorithm 2):
    every iteration. A skipped iteration reports the latest policy step's actor_loss,
    alpha_loss and entropy. The ``maisac`` preset sets 2: the policy's step, with the slot
    model's loss, was about 70 % of an update (docs/results.md, "The policy's step every
    second update")."""

    def __post_init__(self) -> None:
        check_common_fields(self)
        need = functools.partial(check_rule, self)  # need(ok, name, rule)
        need(self.alpha_init is None or self.alpha_init > 0, "alpha_init", "must be > 0")
        need(self.alpha_lr is None or self.alpha_lr > 0, "alpha_lr", "must be > 0 or None")
        need(self.log_std_min < self.log_std_max, "log_std_min", "must be < log_std_max")
        need(self.policy_delay >= 1, "policy_delay", "must be >= 1")


# ----------------------------------------------------------------------------- networks
class Actor(nn.Module):
    """pi_vartheta(a | s): tanh-squashed diagonal Gaussian, a = tanh(u), u ~ N(mu(s), sigma(s)^2).

    A shared trunk and one linear head giving [mu, log sigma] (one matmul instead of two).
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden: tuple[int, ...],
        log_std_min: float = -20.0,
        log_std_max: float = 2.0,
    ) -> None:
        super().__init__()
        self.trunk = mlp(obs_dim, hidden, None)
        self.head = nn.Linear(hidden[-1], 2 * act_dim)
        self.log_std_min = log_std_min
        self.log_std_max = log_std_max

    def forward(self, obs: Tensor) -> tuple[Tensor, Tensor]:
        """mu, log sigma : [B, A] each."""
        out = self.head(self.trunk(obs))
        mean, log_std = out.chunk(2, dim=-1)
        # Bounded log-std (SAC reference code, SB3): sigma in [e^-20, e^2] keeps exp() and the
        # log-density finite whatever the trunk outputs.
        log_std = log_std.clamp(self.log_std_min, self.log_std_max)
        return mean, log_std

    def sample(self, obs: Tensor, generator: torch.Generator | None) -> tuple[Tensor, Tensor]:
        """A reparameterised sample a = tanh(mu + sigma * eps) and its log-density log pi(a | s).

        Returns
            action : [B, A] in (-1, 1);  log_pi : [B]
        """
        mean, log_std = self(obs)
        eps = torch.randn(mean.shape, generator=generator, dtype=mean.dtype, device=mean.device)
        u = mean + log_std.exp() * eps  # reparameterisation trick: gradients flow to mu, sigma
        action = torch.tanh(u)
        # log N(u; mu, sigma^2), whose standardised sample (u - mu) / sigma is eps
        log_prob_u = gaussian_log_density(eps, log_std)
        # change of variables a = tanh(u): log pi(a|s) = log N(u) - sum log(1 - tanh(u)^2)
        log_pi = log_prob_u - tanh_log_abs_det_jacobian(u).sum(-1)
        return action, log_pi

    def deterministic(self, obs: Tensor) -> Tensor:
        """The policy's mode tanh(mu(s)), [B, A] (evaluation)."""
        mean, _ = self(obs)
        return torch.tanh(mean)


def tanh_log_abs_det_jacobian(u: Tensor) -> Tensor:
    """log(1 - tanh(u)^2), elementwise, computed on the unsquashed u.

    log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u))

    SB3 and CleanRL write ``log(1 - tanh(u)^2 + 1e-6)``; this identity (TensorFlow Probability's
    TanhBijector, Spinning Up) is exact and finite for every finite u, where 1 - tanh(u)^2
    underflows to 0 in float32 for |u| > 9 and the 1e-6 then caps the correction.
    """
    return 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))


class TwinQ(nn.Module):
    """Q_theta1(s, a) and Q_theta2(s, a), each an `mlp` on the concatenation [s, a], evaluated as
    one `EnsembleMLP` (one batched matmul a layer; the same initial weights as the two separate
    networks built from the same seed).

    Returns
        [2, B]: row 0 is Q_theta1, row 1 is Q_theta2
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.q = EnsembleMLP([mlp(obs_dim + act_dim, hidden, 1) for _ in range(2)])

    def forward(self, obs: Tensor, action: Tensor) -> Tensor:
        return self.q(torch.cat([obs, action], dim=-1)).squeeze(-1)


# ----------------------------------------------------------------------------- losses (22)-(25)
def soft_q_target(
    rewards: Tensor,
    terminated: Tensor,
    qf1_next_target: Tensor,
    qf2_next_target: Tensor,
    next_log_pi: Tensor,
    alpha: Tensor | float,
    gamma: float,
) -> Tensor:
    """Soft Bellman target y, eq. (22), one sample a' ~ pi(.|s') per transition.

    y = r + gamma (1 - d) (min_i Q_theta_i'(s', a') - alpha log pi(a'|s'))

    The (1 - d) factor is not in (22): maisac episodes only end by truncation (d = 0, bootstrap),
    but a generic gymnasium task may terminate, and then there is no future value (SB3, CleanRL).

    Inputs: all [B] (terminated as 0/1 floats); Returns y : [B]
    """
    min_qf_next_target = torch.min(qf1_next_target, qf2_next_target) - alpha * next_log_pi
    return rewards + (1.0 - terminated) * gamma * min_qf_next_target


def critic_loss(qf1: Tensor, qf2: Tensor, y: Tensor) -> Tensor:
    """Sum of the two Q-network losses, eq. (23): L(theta_i) = E[1/2 (Q_theta_i(s, a) - y)^2].

    The two networks have disjoint parameters, so one optimiser on the sum is two updates.
    Inputs: [B] each; Returns a scalar.
    """
    qf1_loss = 0.5 * (qf1 - y).pow(2).mean()
    qf2_loss = 0.5 * (qf2 - y).pow(2).mean()
    return qf1_loss + qf2_loss


def actor_loss(log_pi: Tensor, qf1_pi: Tensor, qf2_pi: Tensor, alpha: Tensor | float) -> Tensor:
    """Policy loss, eq. (24): L(vartheta) = E[alpha log pi(a|s) - min_i Q_theta_i(s, a)], a ~ pi.

    Inputs: [B] each; Returns a scalar.
    """
    min_qf_pi = torch.min(qf1_pi, qf2_pi)
    return (alpha * log_pi - min_qf_pi).mean()


def model_slot_actor_loss(
    critic: nn.Module,
    obs: Tensor,
    pi: Tensor,
    log_pi: Tensor,
    slot_reward: Tensor,
    known: Tensor,
    alpha: Tensor | float,
) -> Tensor:
    """Policy loss (24) with the slot's reward at the policy's own action (beyond the paper;
    model.md §10): E[alpha log pi(a|s) - min_i Q_theta_i(s, a~) - r_slot(s, a)], a ~ pi.

    r_slot(s, a) is the slot's reward from its stored model (`SACConfig.reward_grad_actor`),
    differentiable in a's entries ``known`` (all but the velocity), where dQ/da = dr/da because they
    do not move the next state; a~ is a with the known entries detached, so there the policy
    follows r_slot alone and the critics' gradient drives the other entries.

    Inputs: obs [B, O]; pi, log_pi [B, A], [B]; slot_reward [B'] (a function of pi's first B'
    rows, B' <= B: ``reward_grad_batch``); known [A] bool. Returns a scalar.
    """
    q = critic(obs, torch.where(known, pi.detach(), pi))
    return (alpha * log_pi - torch.min(q[0], q[1])).mean() - slot_reward.float().mean()


def alpha_loss(log_alpha: Tensor, log_pi: Tensor, target_entropy: float) -> Tensor:
    """Entropy-coefficient loss, eq. (25): L(alpha) = E[-alpha log pi(a|s) - alpha H_target].

    alpha = exp(log_alpha): we optimise log alpha so that alpha stays positive (SB3, following
    softlearning#37; CleanRL). The value is (25) exactly; its gradient in log alpha is alpha times
    (25)'s gradient in alpha, the same direction.

    Inputs: log_alpha scalar (learnable), log_pi [B] (detached); Returns a scalar.
    """
    return (-log_alpha.exp() * (log_pi + target_entropy)).mean()


# ----------------------------------------------------------------------------- the agent
class SAC(OffPolicyAgent):
    """Soft actor-critic agent: networks, optimisers, alpha and the update of Algorithm 2.

    ``seed`` fixes the initial weights and the agent's own ``torch.Generator``, which draws every
    policy sample (acting and training), so a run is reproducible without touching the global
    torch RNG. ``slot_reward`` (`maisac.agent.SlotRewardModel`, e.g. `maisac.tasks.SlotReward`):
    the slot's reward model that ``cfg.reward_grad_actor`` needs, and only it. `maisac.train.train`
    runs the agent through the `OffPolicyAgent` interface.
    """

    algorithm = "sac"
    metric_names = ("critic_loss", "actor_loss", "alpha_loss", "alpha", "entropy", "q")
    """What `update` reports (the columns of metrics.csv after the environment's)."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        cfg: SACConfig | None = None,
        *,
        seed: int = 0,
        device: str | torch.device = "cpu",
        slot_reward: SlotRewardModel | None = None,
    ) -> None:
        cfg = cfg if cfg is not None else SACConfig()
        super().__init__(obs_dim, act_dim, device, slot_reward, cfg.reward_grad_actor)
        self.cfg = cfg
        init_seed, sample_seed = seed_streams(seed, 0x5AC)
        with seeded_init(init_seed):
            self.actor = Actor(obs_dim, act_dim, cfg.hidden, cfg.log_std_min, cfg.log_std_max)
            self.critic = TwinQ(obs_dim, act_dim, cfg.hidden)
        self.actor.to(self.device)
        self.critic.to(self.device)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.generator = torch.Generator(self.device).manual_seed(sample_seed)

        # H_target = -dim(A), the paper's (and the SAC paper's) choice
        self.target_entropy = (
            -float(act_dim) if cfg.target_entropy is None else float(cfg.target_entropy)
        )
        alpha_init = 1.0 / act_dim if cfg.alpha_init is None else cfg.alpha_init
        self.log_alpha = torch.tensor(
            math.log(alpha_init), device=self.device, requires_grad=cfg.autotune_alpha
        )
        self.actor_optimizer = fused_adam(self.actor.parameters(), cfg.lr, self.device)
        self.critic_optimizer = fused_adam(self.critic.parameters(), cfg.lr, self.device)
        alpha_lr = cfg.lr if cfg.alpha_lr is None else cfg.alpha_lr
        self.alpha_optimizer = fused_adam([self.log_alpha], alpha_lr, self.device)
        self.updates = 0
        """Training iterations so far (`update`; ``policy_delay`` counts them)."""
        self._policy_metrics: dict[str, Tensor] = {}

    @classmethod
    def slot_reward_step_db(cls, cfg: SACConfig) -> float | None:
        return cfg.reward_grad_step_db if cfg.reward_grad_actor else None

    @property
    def alpha(self) -> float:
        """The entropy coefficient lambda_e = exp(log alpha)."""
        return float(self.log_alpha.detach().exp())

    def metrics_without_update(self) -> dict[str, float]:
        """alpha: it means something before the first update too (warm-up epochs log it)."""
        return {"alpha": self.alpha}

    def act_batch(self, obs: Tensor, deterministic: bool) -> Tensor:
        """Actions in [-1, 1], [B, A]: a sample, or tanh(mu) if ``deterministic``."""
        if deterministic:
            return self.actor.deterministic(obs)
        action, _ = self.actor.sample(obs, self.generator)
        return action

    def update(self, data: Batch) -> dict[str, Tensor]:
        """One training iteration of Algorithm 2: critics (22)-(23), policy (24), alpha (25),
        targets (Polyak). Raises `NonFiniteError` before applying a non-finite loss.

        Returns detached scalars: critic_loss, actor_loss, alpha_loss, alpha, entropy, q.
        """
        cfg = self.cfg
        models = self.slot_models(data)  # the slots' reward models: with reward_grad_actor only
        alpha = self.log_alpha.detach().exp()  # lambda_e for this iteration

        # --- Q-networks: target y of (22), loss (23)
        with torch.no_grad():
            next_actions, next_log_pi = self.actor.sample(data.next_obs, self.generator)
            qf_next_target = self.critic_target(data.next_obs, next_actions)
        y = soft_q_target(
            data.rewards,
            data.terminated,
            qf_next_target[0],
            qf_next_target[1],
            next_log_pi,
            alpha,
            cfg.gamma,
        )
        qf = self.critic(data.obs, data.actions)
        qf_loss = critic_loss(qf[0], qf[1], y)
        check_finite("critic_loss", qf_loss)
        self.critic_optimizer.zero_grad(set_to_none=True)
        qf_loss.backward()
        self.critic_optimizer.step()

        # --- policy (24) and alpha (25): every policy_delay-th iteration (1: every one)
        if self.updates % cfg.policy_delay == 0:
            self._policy_metrics = self._update_policy(data, models, alpha)
        self.updates += 1

        # --- target Q-networks: theta_i' <- tau theta_i + (1 - tau) theta_i'
        polyak_update(self.critic.parameters(), self.critic_target.parameters(), cfg.tau)

        pm = self._policy_metrics
        return {
            "critic_loss": qf_loss.detach(),
            "actor_loss": pm["actor_loss"],
            "alpha_loss": pm["alpha_loss"],
            "alpha": alpha,
            "entropy": pm["entropy"],
            "q": qf.detach().mean(),
        }

    def _update_policy(
        self, data: Batch, models: Tensor | None, alpha: Tensor
    ) -> dict[str, Tensor]:
        """The policy's step (24) and alpha's (25) of `update`; returns actor_loss, alpha_loss
        and entropy, detached."""
        cfg = self.cfg
        # --- policy: loss (24), through the just-updated Q-networks (paper's order, as SB3),
        # frozen for this backward: (24) trains vartheta only
        with frozen(self.critic):
            pi, log_pi = self.actor.sample(data.obs, self.generator)
            if models is not None:  # beyond the paper (model.md §10)
                slot_reward = self.slot_reward(*self.slot_rows(models, pi, cfg.reward_grad_batch))
                known = self.slot_reward.known.to(pi.device)
                pi_loss = model_slot_actor_loss(
                    self.critic, data.obs, pi, log_pi, slot_reward, known, alpha
                )
            else:
                qf_pi = self.critic(data.obs, pi)
                pi_loss = actor_loss(log_pi, qf_pi[0], qf_pi[1], alpha)
        check_finite("actor_loss", pi_loss)
        self.actor_optimizer.zero_grad(set_to_none=True)
        pi_loss.backward()
        self.actor_optimizer.step()

        # --- entropy coefficient: loss (25), on this iteration's log pi (detached; SB3 does the
        # same with the pre-update sample; CleanRL draws a fresh one, a forward pass more)
        log_pi = log_pi.detach()
        if cfg.autotune_alpha:
            a_loss = alpha_loss(self.log_alpha, log_pi, self.target_entropy)
            check_finite("alpha_loss", a_loss)
            self.alpha_optimizer.zero_grad(set_to_none=True)
            a_loss.backward()
            self.alpha_optimizer.step()
        else:
            a_loss = torch.zeros((), device=self.device)
        return {
            "actor_loss": pi_loss.detach(),
            "alpha_loss": a_loss.detach(),
            "entropy": -log_pi.mean(),
        }

    # ------------------------------------------------------------------ persistence
    def state_dict(self) -> dict[str, Any]:
        """Everything that determines the agent's future: weights, optimisers, alpha, RNG."""
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "actor_optimizer": self.actor_optimizer.state_dict(),
            "critic_optimizer": self.critic_optimizer.state_dict(),
            "alpha_optimizer": self.alpha_optimizer.state_dict(),
            "generator": self.generator.get_state(),
            "updates": self.updates,
            "policy_metrics": {k: v.clone() for k, v in self._policy_metrics.items()},
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from `state_dict` (strict: a network of another shape raises)."""
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.critic_target.load_state_dict(state["critic_target"])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.actor_optimizer.load_state_dict(state["actor_optimizer"])
        self.critic_optimizer.load_state_dict(state["critic_optimizer"])
        self.alpha_optimizer.load_state_dict(state["alpha_optimizer"])
        self.generator.set_state(state["generator"])
        # a checkpoint written before the field counted nothing: policy_delay was 1 then
        self.updates = int(state.get("updates", 0))
        self._policy_metrics = dict(state.get("policy_metrics", {}))

    def parameters_vector(self) -> Tensor:
        """All learnable values (actor, critics, targets, log alpha) as one flat float64 vector."""
        return flat_float64(
            [
                *self.actor.state_dict().values(),
                *self.critic.state_dict().values(),
                *self.critic_target.state_dict().values(),
                self.log_alpha.detach().reshape(1),
            ]
        )
