"""The learners' transition storage: `ReplayBuffer` (off-policy: SAC, DDPG) and `RolloutBuffer`
(on-policy: PPO, CMA-ES), the `Batch` they hand out, and the `Rollout` on-policy learners train on.

Learner layer, shared: it imports no learner, no training loop, no physics or environment module.
Both buffers store the agent's actions (in [-1, 1]^A for the tanh policies), and checkpoints
hold either one through ``state_dict`` / ``load_state_dict``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor

__all__ = ["Batch", "ReplayBuffer", "RolloutBuffer", "Rollout"]


# ----------------------------------------------------------------------------- off-policy
class Batch(NamedTuple):
    """A batch of transitions (s, a, r, s', d): [B, O], [B, A], [B], [B, O], [B] (d as 0/1), and
    where the buffer keeps them, the slots' reward models [B, S] (the environment's
    ``info['slot_model']``), else None."""

    obs: Tensor
    actions: Tensor
    rewards: Tensor
    next_obs: Tensor
    terminated: Tensor
    slot_models: Tensor | None = None


class ReplayBuffer:
    """The experience replay buffer M: a ring of preallocated float32 rows.

    One row per transition, packed as [s (O) | a (A) | r | d | s' (O)], so that drawing a batch is
    a single gather; ``obs``, ``actions``, ``rewards``, ``terminated``, ``next_obs`` are column
    views of the store (and of a sampled `Batch`). ``add`` takes one transition or a batch of
    them (leading axis, e.g. from a vector env); ``sample`` draws uniformly with replacement
    using the given ``torch.Generator``; ``state_dict`` holds only the filled rows. With
    ``slot_model=S`` each row also keeps the environment's S-real model of the slot's reward
    (`maisac.env.MAISACEnv`'s ``info['slot_model']``), for the learners' ``reward_grad_actor``.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        capacity: int,
        device: str | torch.device = "cpu",
        slot_model: int = 0,
    ) -> None:
        if capacity < 1:
            raise ValueError(f"capacity: must be >= 1 (got {capacity})")
        self.obs_dim, self.act_dim, self.capacity = int(obs_dim), int(act_dim), int(capacity)
        self.device = torch.device(device)
        if slot_model < 0:
            raise ValueError(f"slot_model: must be >= 0 (got {slot_model})")
        self.slot_model = int(slot_model)
        self.width = 2 * self.obs_dim + self.act_dim + 2 + slot_model
        # torch.empty: pages are committed by the OS only when written, so a 1e6 capacity is cheap
        self.rows = torch.empty((capacity, self.width), dtype=torch.float32, device=self.device)
        self.pos = 0
        self.size = 0
        self.added = 0
        """Transitions added since the buffer was made (never reset, kept by checkpoints): a
        checkpoint's buffer files (`maisac.checkpoint.BufferFiles`) tell from it which rows
        changed since they were last written."""

    def __len__(self) -> int:
        return self.size

    def _split(self, rows: Tensor) -> Batch:
        O, A = self.obs_dim, self.act_dim
        S = self.slot_model
        obs, actions, rewards, terminated, next_obs, model = rows.split([O, A, 1, 1, O, S], dim=-1)
        return Batch(
            obs,
            actions,
            rewards.squeeze(-1),
            next_obs,
            terminated.squeeze(-1),
            model if S else None,
        )

    @property
    def obs(self) -> Tensor:
        return self._split(self.rows).obs

    @property
    def actions(self) -> Tensor:
        return self._split(self.rows).actions

    @property
    def rewards(self) -> Tensor:
        return self._split(self.rows).rewards

    @property
    def next_obs(self) -> Tensor:
        return self._split(self.rows).next_obs

    @property
    def terminated(self) -> Tensor:
        return self._split(self.rows).terminated

    def add(self, obs, action, reward, next_obs, terminated, slot_model=None) -> None:
        """Store (s, a, r, s', d): arrays or tensors, one transition or [n, ...] of them, and the
        slot's reward model (required exactly when the buffer keeps it)."""

        def column(x, width: int) -> Tensor:
            return torch.as_tensor(np.asarray(x), dtype=torch.float32, device="cpu").reshape(
                -1, width
            )

        obs = column(obs, self.obs_dim)
        n = obs.shape[0]
        parts = [
            obs,
            column(action, self.act_dim),
            column(reward, 1),
            column(terminated, 1),
            column(next_obs, self.obs_dim),
        ]
        if (slot_model is not None) != bool(self.slot_model):
            raise ValueError(
                "add: slot_model must be given exactly when the buffer keeps slot models "
                f"(slot_model={self.slot_model})"
            )
        if slot_model is not None:
            parts.append(column(slot_model, self.slot_model))
        if any(p.shape[0] != n for p in parts):
            raise ValueError(f"add: fields hold {[p.shape[0] for p in parts]} transitions")
        rows = torch.cat(parts, dim=1)[-self.capacity :]  # a batch longer than the ring: newest
        n = rows.shape[0]
        idx = (self.pos + torch.arange(n, device="cpu")) % self.capacity
        self.rows[idx.to(self.device)] = rows.to(self.device)
        self.pos = (self.pos + n) % self.capacity
        self.size = min(self.size + n, self.capacity)
        self.added += n

    def sample(self, batch_size: int, generator: torch.Generator | None = None) -> Batch:
        """B transitions drawn uniformly with replacement from the filled part."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        idx = torch.randint(0, self.size, (batch_size,), generator=generator, device=self.device)
        return self._split(self.rows[idx])

    def state_dict(self, rows: bool = True) -> dict[str, Any]:
        """Sizes, ring position, the count of transitions added and the filled rows (a copy, not
        a view of the whole store); ``rows=False`` leaves the rows out (a checkpoint writes
        them to its own files, `maisac.checkpoint.BufferFiles`)."""
        state = {
            "obs_dim": self.obs_dim,
            "act_dim": self.act_dim,
            "capacity": self.capacity,
            "slot_model": self.slot_model,
            "pos": self.pos,
            "size": self.size,
            "added": self.added,
        }
        if rows:
            state["rows"] = self.rows[: self.size].clone()
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from `state_dict`; another shape or capacity raises ``ValueError``."""
        # checkpoints from before a column had none of it
        state = {"reward_grads": False, "slot_model": 0, **state}
        if state["reward_grads"]:
            raise ValueError(
                "replay buffer reward_grads: the checkpoint keeps the stored reward gradients, "
                "which were removed (reward_grad_source='stored')"
            )
        for key in ("obs_dim", "act_dim", "capacity", "slot_model"):
            if state[key] != getattr(self, key):
                raise ValueError(
                    f"replay buffer {key} mismatch: checkpoint {state[key]}, "
                    f"this run {getattr(self, key)}"
                )
        size, rows = int(state["size"]), state["rows"]
        if tuple(rows.shape) != (size, self.width):
            raise ValueError(f"replay buffer rows: shape {tuple(rows.shape)} is wrong")
        self.rows[:size] = rows.to(self.device)
        self.pos, self.size = int(state["pos"]), size
        self.added = int(state.get("added", size))  # checkpoints from before the count: size


# ----------------------------------------------------------------------------- on-policy
class Rollout(NamedTuple):
    """What an on-policy learner trains on after an epoch (`OnPolicyAgent.learn_epoch`)."""

    transitions: Batch
    """The epoch's T transitions in time order, each field [T, ...]."""
    episode_ends: list[int]
    """Steps t (0-based) at which an episode ended, terminated or truncated: where the stored
    sequence breaks (its last step always does, listed or not)."""
    reward_sum: float
    """The epoch's cumulative reward (the return of its episode when it is one episode)."""


class RolloutBuffer(ReplayBuffer):
    """An on-policy learner's storage (PPO, CMA-ES): the epoch's T transitions in time order.

    `maisac.train.train` clears it before each epoch (capacity T, so the ring never wraps),
    fills it, and hands the learner `rollout` of it.
    """

    def clear(self) -> None:
        """Forget every stored transition (before each epoch)."""
        self.pos = self.size = 0

    def contents(self) -> Batch:
        """The filled rows as one `Batch` of views, in the order added while the ring has not
        wrapped (`clear`, then at most ``capacity`` transitions)."""
        return self._split(self.rows[: self.size])

    def rollout(self, episode_ends: list[int], reward_sum: float) -> Rollout:
        """The stored transitions with where their episodes ended and their reward sum (the
        epoch's `maisac.metrics.EpochStats`)."""
        return Rollout(self.contents(), list(episode_ends), float(reward_sum))
