"""Proximal policy optimisation (PPO), a baseline of the paper's Fig. 5.

Schulman et al. 2017, "Proximal policy optimization algorithms", in the one-file style of
CleanRL's ``ppo_continuous_action.py`` (and its implementation details, Huang et al. 2022, "The
37 implementation details of PPO"). With r_t(phi) = pi_phi(u_t|s_t) / pi_phi_old(u_t|s_t):

    delta_t = r_t + gamma (1 - d_t) V(s'_t) - V(s_t)
    A_t     = delta_t + gamma lambda (1 - e_t) A_{t+1}                  (GAE(lambda))
    L_clip  = -E[min(r_t A_t, clip(r_t, 1 - eps, 1 + eps) A_t)]         (clipped surrogate)
    L_V     = E[1/2 (V_psi(s_t) - (A_t + V(s_t)))^2]                    (value loss)
    L       = L_clip + c_V L_V - c_H E[H(pi_phi(.|s_t))]                (entropy bonus)

d_t is 1 at a true terminal state; e_t is 1 wherever the stored sequence breaks (an episode ended
at t, by termination or time limit, or t is the rollout's last step). V(s'_t) is evaluated on the
stored next state, so a time-limit cut bootstraps from the true successor (SB3 does the same by
adding gamma V(s'_T) to the reward).

One paper "epoch" = one rollout of T environment steps from a fresh reset (`maisac.train`'s
Algorithm 2 loop, T = ``rollout_steps``), then ``update_epochs`` passes of shuffled minibatches of
``minibatch_size`` over it. Unlike standard PPO, an episode does not continue into the next
rollout: every epoch starts from a reset, as Algorithm 2 does for every learner (with the default
T = episode length, nothing is cut).

Policy: a diagonal Gaussian u ~ N(mu_phi(s), diag(sigma^2)) with a state-independent learnable
log sigma (PPO paper, SB3, CleanRL), **clipped** to the action box at the environment (not
tanh-squashed): the rollout stores the raw u, so log pi(u|s) at update time is exact and needs no
atanh of an action near +-1 (ill-conditioned in float32), and the clipped Gaussian is what SB3,
CleanRL and OpenAI Baselines use for PPO. `maisac.tasks.to_env_action` does the clipping.

Networks: the policy mean and the value function V_psi are separate `mlp` stacks (no shared
trunk, as CleanRL and SB3's default for continuous actions), with orthogonal initialisation (gain
sqrt 2 in hidden layers, 0.01 on the policy output, 1 on the value output; Baselines, SB3,
CleanRL).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor, nn

from maisac.agent import (
    HyperparameterDict,
    OnPolicyAgent,
    check_common_fields,
    seed_streams,
    seeded_init,
)
from maisac.buffers import Batch, Rollout
from maisac.config import check_rule
from maisac.nets import check_finite, flat_float64, gaussian_log_density, mlp

__all__ = [
    "PPOConfig",
    "PPO",
    "GaussianPolicy",
    "gae",
    "clipped_surrogate_loss",
    "value_loss",
    "gaussian_log_prob",
    "gaussian_entropy",
    "orthogonal_init",
]


@dataclass(frozen=True)
class PPOConfig(HyperparameterDict):
    """PPO hyperparameters: the paper's common settings (Section IV), the usual ones elsewhere
    (SB3's and CleanRL's PPO defaults, which agree).

    The loop (`maisac.train.train`) reads ``epochs`` and ``rollout_steps``.
    """

    hidden: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the policy mean and of the value network (paper: [256, 256])."""
    lr: float = 1e-4
    """Adam learning rate, constant (paper: 1e-4; SB3/CleanRL use 3e-4, CleanRL annealed)."""
    minibatch_size: int = 256
    """Transitions per gradient step (paper's batch size: 256). A rollout shorter than this is
    one minibatch."""
    epochs: int = 1200
    """N_epoch, rollouts of the run (paper: 1200)."""
    rollout_steps: int | None = None
    """T, environment steps per rollout (= per epoch). None: the environment's episode length
    (200 for maisac and Pendulum-v1), so one epoch is one episode as for the other learners."""
    update_epochs: int = 10
    """Passes over each rollout (SB3 n_epochs, CleanRL update_epochs: 10)."""
    gamma: float = 0.99
    """Discount factor (SB3, CleanRL: 0.99)."""
    gae_lambda: float = 0.95
    """lambda of GAE (SB3, CleanRL: 0.95)."""
    clip_coef: float = 0.2
    """eps of the clipped surrogate (PPO paper, SB3, CleanRL: 0.2)."""
    ent_coef: float = 0.0
    """c_H, weight of the entropy bonus (SB3 and CleanRL's continuous-action default: 0.0, the
    Gaussian's learnable sigma does the exploring; the term is computed and logged either way)."""
    vf_coef: float = 0.5
    """c_V, weight of the value loss (SB3, CleanRL: 0.5)."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip of each step (SB3, CleanRL: 0.5)."""
    normalize_advantages: bool = True
    """Standardise A_t within each minibatch (SB3, CleanRL; not in the PPO paper)."""
    log_std_init: float = 0.0
    """Initial log sigma of the Gaussian (SB3, CleanRL: 0, i.e. sigma = 1 on the [-1, 1] box)."""

    def __post_init__(self) -> None:
        check_common_fields(self)
        need = functools.partial(check_rule, self)  # need(ok, name, rule)
        need(self.minibatch_size >= 1, "minibatch_size", "must be >= 1")
        need(
            self.rollout_steps is None or self.rollout_steps >= 1,
            "rollout_steps",
            "must be None or >= 1",
        )
        need(self.update_epochs >= 1, "update_epochs", "must be >= 1")
        need(0.0 <= self.gae_lambda <= 1.0, "gae_lambda", "must be in [0, 1]")
        need(self.clip_coef > 0, "clip_coef", "must be > 0")
        need(self.ent_coef >= 0, "ent_coef", "must be >= 0")
        need(self.vf_coef >= 0, "vf_coef", "must be >= 0")
        need(self.max_grad_norm > 0, "max_grad_norm", "must be > 0")


# ----------------------------------------------------------------------------- networks
def orthogonal_init(net: nn.Sequential, out_gain: float) -> nn.Sequential:
    """Orthogonal weights (gain sqrt 2 in hidden layers, ``out_gain`` on the last), zero biases:
    PPO's usual initialisation (Baselines, SB3, CleanRL's ``layer_init``)."""
    linears = [m for m in net if isinstance(m, nn.Linear)]
    for i, lin in enumerate(linears):
        nn.init.orthogonal_(lin.weight, gain=out_gain if i == len(linears) - 1 else math.sqrt(2))
        nn.init.zeros_(lin.bias)
    return net


def gaussian_log_prob(u: Tensor, mean: Tensor, log_std: Tensor) -> Tensor:
    """log N(u; mu, diag(sigma^2)) summed over the action dimensions: [B, A] -> [B]."""
    return gaussian_log_density((u - mean) * torch.exp(-log_std), log_std)


def gaussian_entropy(log_std: Tensor) -> Tensor:
    """H(N(mu, diag(sigma^2))) = sum_i (1/2 + 1/2 log 2 pi + log sigma_i): [..., A] -> [...]."""
    return (0.5 + 0.5 * math.log(2.0 * math.pi) + log_std).sum(-1)


class GaussianPolicy(nn.Module):
    """pi_phi(u|s) = N(mu_phi(s), diag(sigma^2)): an `mlp` mean, a state-independent log sigma."""

    def __init__(
        self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], log_std_init: float
    ) -> None:
        super().__init__()
        self.mean = orthogonal_init(mlp(obs_dim, hidden, act_dim), out_gain=0.01)
        self.log_std = nn.Parameter(torch.full((act_dim,), float(log_std_init)))

    def forward(self, obs: Tensor) -> tuple[Tensor, Tensor]:
        """mu, log sigma : [B, A] each."""
        mean = self.mean(obs)
        return mean, self.log_std.expand_as(mean)

    def log_prob_entropy(self, obs: Tensor, u: Tensor) -> tuple[Tensor, Tensor]:
        """log pi_phi(u|s) and H(pi_phi(.|s)) : [B] each."""
        mean, log_std = self(obs)
        return gaussian_log_prob(u, mean, log_std), gaussian_entropy(log_std)


# ----------------------------------------------------------------------------- losses
def gae(
    rewards: Tensor,
    values: Tensor,
    next_values: Tensor,
    terminated: Tensor,
    ends: Tensor,
    gamma: float,
    lam: float,
) -> tuple[Tensor, Tensor]:
    """Generalised advantage estimates (Schulman et al. 2016) of one rollout in time order.

    delta_t = r_t + gamma (1 - d_t) V(s'_t) - V(s_t)
    A_t     = delta_t + gamma lambda (1 - e_t) A_{t+1}

    Inputs: all [T]: rewards r, values V(s_t), next_values V(s'_t), terminated d (0/1), ends e
    (0/1: the sequence breaks after t); Returns advantages A : [T], value targets A + V : [T]
    """
    deltas = rewards + gamma * (1.0 - terminated) * next_values - values
    carry = gamma * lam * (1.0 - ends)
    advantages = torch.empty_like(deltas)
    last = torch.zeros((), dtype=deltas.dtype, device=deltas.device)
    for t in range(deltas.shape[0] - 1, -1, -1):
        last = deltas[t] + carry[t] * last
        advantages[t] = last
    return advantages, advantages + values


def clipped_surrogate_loss(ratio: Tensor, advantages: Tensor, clip_coef: float) -> Tensor:
    """L_clip = -E[min(r A, clip(r, 1 - eps, 1 + eps) A)] (PPO paper, eq. 7, as a loss).

    Inputs: ratio r = pi/pi_old [B], advantages A [B]; Returns a scalar.
    """
    unclipped = ratio * advantages
    clipped = torch.clamp(ratio, 1.0 - clip_coef, 1.0 + clip_coef) * advantages
    return -torch.min(unclipped, clipped).mean()


def value_loss(values: Tensor, returns: Tensor) -> Tensor:
    """L_V = E[1/2 (V_psi(s) - R)^2] with R = A + V_old (CleanRL's 1/2; no value clipping, SB3's
    default). Inputs: [B] each; Returns a scalar."""
    return 0.5 * (values - returns).pow(2).mean()


# ----------------------------------------------------------------------------- the agent
class PPO(OnPolicyAgent):
    """PPO agent (`maisac.agent.OnPolicyAgent`: `maisac.train.train` calls ``learn_epoch`` once per
    epoch, on that epoch's rollout).

    ``seed`` fixes the initial weights and the agent's ``torch.Generator`` (action samples and
    minibatch shuffles); the global torch RNG is not touched.
    """

    algorithm = "ppo"
    metric_names = (
        "actor_loss",
        "critic_loss",
        "entropy",
        "approx_kl",
        "clip_frac",
        "explained_variance",
        "std",
    )
    """What `learn_epoch` reports (the columns of metrics.csv after the environment's)."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        cfg: PPOConfig | None = None,
        *,
        seed: int = 0,
        device: str | torch.device = "cpu",
    ) -> None:
        super().__init__(obs_dim, act_dim, device)
        self.cfg = cfg = cfg if cfg is not None else PPOConfig()
        init_seed, sample_seed = seed_streams(seed, 0x990)
        with seeded_init(init_seed):
            self.policy = GaussianPolicy(obs_dim, act_dim, cfg.hidden, cfg.log_std_init)
            self.critic = orthogonal_init(mlp(obs_dim, cfg.hidden, 1), out_gain=1.0)
        self.policy.to(self.device)
        self.critic.to(self.device)
        self.generator = torch.Generator(self.device).manual_seed(sample_seed)
        params = [*self.policy.parameters(), *self.critic.parameters()]
        # one Adam over policy and value (CleanRL, SB3), eps = 1e-5 as both use
        self.optimizer = torch.optim.Adam(params, lr=cfg.lr, eps=1e-5)

    def value(self, obs: Tensor) -> Tensor:
        """V_psi(s) : [B]."""
        return self.critic(obs).squeeze(-1)

    def act_batch(self, obs: Tensor, deterministic: bool) -> Tensor:
        """Actions [B, A]: a sample u ~ N(mu, sigma^2), not clipped (the rollout stores u;
        `maisac.tasks.to_env_action` clips it to the box), or clip(mu, -1, 1) if
        ``deterministic``."""
        mean, log_std = self.policy(obs)
        if deterministic:
            return mean.clamp(-1.0, 1.0)
        eps = torch.randn(
            mean.shape, generator=self.generator, dtype=mean.dtype, device=self.device
        )
        return mean + log_std.exp() * eps

    def learn_epoch(self, rollout: Rollout) -> tuple[dict[str, float], int]:
        """`learn` on the epoch's transitions, whose episodes end at ``rollout.episode_ends``
        (PPO's own passes and minibatches: ``update_epochs``, ``minibatch_size``)."""
        return self.learn(rollout.transitions, rollout.episode_ends)

    def learn(
        self, rollout: Batch, episode_ends: list[int] | Tensor
    ) -> tuple[dict[str, float], int]:
        """The PPO update on one rollout in time order: GAE, then ``update_epochs`` passes of
        shuffled minibatches. ``episode_ends``: the steps t after which an episode ended
        (terminated or truncated). Raises `NonFiniteError` before applying a non-finite loss.

        Returns means over the gradient steps of actor_loss (L_clip), critic_loss (L_V),
        entropy, approx_kl, clip_frac; explained_variance of the old values; std (mean sigma);
        and the number of gradient steps taken.
        """
        cfg = self.cfg
        n = rollout.rewards.shape[0]
        ends = torch.zeros(n, device=self.device)
        ends[torch.as_tensor(episode_ends, dtype=torch.long, device=self.device)] = 1.0
        ends[-1] = 1.0  # the rollout's last step: nothing stored follows it
        with torch.no_grad():
            # pi_old and V: the networks have not changed since they acted on this rollout
            old_log_prob, _ = self.policy.log_prob_entropy(rollout.obs, rollout.actions)
            values = self.value(rollout.obs)
            next_values = self.value(rollout.next_obs)
            advantages, returns = gae(
                rollout.rewards,
                values,
                next_values,
                rollout.terminated,
                ends,
                cfg.gamma,
                cfg.gae_lambda,
            )
            var_returns = returns.var(unbiased=False)
            explained_variance = 1.0 - (returns - values).var(unbiased=False) / var_returns

        names = ("actor_loss", "critic_loss", "entropy", "approx_kl", "clip_frac")
        sums = {name: torch.zeros((), device=self.device) for name in names}
        steps = 0
        params = [*self.policy.parameters(), *self.critic.parameters()]
        for _ in range(cfg.update_epochs):
            order = torch.randperm(n, generator=self.generator, device=self.device)
            for idx in order.split(cfg.minibatch_size):
                log_prob, entropy = self.policy.log_prob_entropy(
                    rollout.obs[idx], rollout.actions[idx]
                )
                log_ratio = log_prob - old_log_prob[idx]
                ratio = log_ratio.exp()
                adv = advantages[idx]
                if cfg.normalize_advantages and adv.numel() > 1:
                    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                pg_loss = clipped_surrogate_loss(ratio, adv, cfg.clip_coef)
                v_loss = value_loss(self.value(rollout.obs[idx]), returns[idx])
                entropy_mean = entropy.mean()
                check_finite("actor_loss", pg_loss)
                check_finite("critic_loss", v_loss)
                loss = pg_loss - cfg.ent_coef * entropy_mean + cfg.vf_coef * v_loss
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
                self.optimizer.step()

                with torch.no_grad():
                    # k3 estimator of KL(pi_old || pi) (Schulman's blog, CleanRL), for logging
                    sums["approx_kl"] += ((ratio - 1.0) - log_ratio).mean()
                    sums["clip_frac"] += ((ratio - 1.0).abs() > cfg.clip_coef).float().mean()
                sums["actor_loss"] += pg_loss.detach()
                sums["critic_loss"] += v_loss.detach()
                sums["entropy"] += entropy_mean.detach()
                steps += 1
        out = {name: float(value) / steps for name, value in sums.items()}
        out["explained_variance"] = float(explained_variance)
        out["std"] = float(self.policy.log_std.detach().exp().mean())
        return out, steps

    # ------------------------------------------------------------------ persistence
    def state_dict(self) -> dict[str, Any]:
        """Weights (policy incl. log sigma, value), the optimiser and the sample generator."""
        return {
            "policy": self.policy.state_dict(),
            "critic": self.critic.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from `state_dict` (strict: a network of another shape raises)."""
        self.policy.load_state_dict(state["policy"])
        self.critic.load_state_dict(state["critic"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.generator.set_state(state["generator"])

    def parameters_vector(self) -> Tensor:
        """All learnable values (policy mean, log sigma, value network) as one float64 vector."""
        return flat_float64(
            [*self.policy.state_dict().values(), *self.critic.state_dict().values()]
        )
