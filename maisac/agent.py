"""The learner interface that `maisac.train.train` runs, and what every learner's set-up shares.

Learner layer, shared: it imports no learner, no training loop, no physics or environment module
(from `maisac.config` only the two checks every config makes).

The interface: a learner subclasses one of

- `OffPolicyAgent` (SAC, DDPG): after each epoch's T environment steps the loop calls
  ``update(batch)`` K times, on batches it samples from the replay buffer with the agent's
  ``generator``;
- `OnPolicyAgent` (PPO, CMA-ES): after each epoch the loop calls ``learn_epoch(rollout)`` once,
  on that epoch's own transitions (`maisac.buffers.Rollout`);

and so is an `Agent`: built as ``cls(obs_dim, act_dim, cfg, seed=..., device=...)``, with
``act`` (through its ``act_batch``), ``state_dict`` / ``load_state_dict`` (the checkpoint),
``parameters_vector``, the class attributes ``algorithm`` and ``metric_names``, and
``metrics_without_update`` (what the loop logs in an epoch without a training step).

Set-up pieces: `seed_streams` and `seeded_init` (each learner's weights and its own generator come
from the run's seed, the global torch RNG untouched); `HyperparameterDict` and
`check_common_fields` (every learner's hyperparameter dataclass).
"""

from __future__ import annotations

import abc
import contextlib
import math
from collections.abc import Iterator
from dataclasses import asdict, fields
from typing import Any, ClassVar, Protocol

import numpy as np
import torch
from torch import Tensor

from maisac.buffers import Batch, Rollout
from maisac.config import check_known_fields, check_rule

__all__ = [
    "Agent",
    "OffPolicyAgent",
    "OnPolicyAgent",
    "SlotRewardModel",
    "seed_streams",
    "seeded_init",
    "HyperparameterDict",
    "check_common_fields",
    "check_field_types",
    "check_hidden",
]


# ----------------------------------------------------------------------------- the interface
class Agent(abc.ABC):
    """A learner as `maisac.train.train`, `maisac.evaluation.evaluate` and the checkpoints use it.

    Actions live in [-1, 1]^dim(A) (`maisac.tasks.to_env_action` maps them onto the environment's
    bounds and clips what lies outside, e.g. PPO's Gaussian samples).
    """

    algorithm: ClassVar[str]
    """The name `maisac.presets.ALGORITHMS` lists the learner under (saved in run.json)."""
    metric_names: ClassVar[tuple[str, ...]]
    """What its training step reports: the columns of metrics.csv after the environment's."""

    def __init__(self, obs_dim: int, act_dim: int, device: str | torch.device) -> None:
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        self.device = torch.device(device)

    @torch.no_grad()
    def act(self, obs: Any, deterministic: bool = False) -> Tensor:
        """Action(s) for observation(s) [O] or [B, O] (an array or a tensor): `act_batch` on them
        as a float32 [B, O] batch on the agent's device; [A] for a single observation."""
        batch = torch.as_tensor(np.asarray(obs), dtype=torch.float32, device=self.device)
        action = self.act_batch(batch.reshape(-1, self.obs_dim), deterministic)
        return action[0] if batch.dim() == 1 else action

    @abc.abstractmethod
    def act_batch(self, obs: Tensor, deterministic: bool) -> Tensor:
        """[B, O] -> [B, A]: the exploring action (sampled where the policy is stochastic), or the
        policy's deterministic one (evaluation) if ``deterministic``. Called without autograd."""

    def metrics_without_update(self) -> dict[str, float]:
        """Values of `metric_names` that mean something before any training step; the loop logs
        them in epochs without one (warm-up). None by default; SAC's alpha."""
        return {}

    @abc.abstractmethod
    def state_dict(self) -> dict[str, Any]:
        """Everything that decides the learner's future (weights, optimisers, generators)."""

    @abc.abstractmethod
    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from `state_dict` (strict: another network size raises)."""

    @abc.abstractmethod
    def parameters_vector(self) -> Tensor:
        """The learned values as one flat float64 vector (compared bit for bit by the tests)."""


class SlotRewardModel(Protocol):
    """The slot's reward as a function of the action, from the slot's stored model (beyond the
    paper; model.md §10): what SAC's and DDPG's ``reward_grad_actor`` policy loss evaluates at the
    policy's own action. `maisac.tasks.SlotReward` is maisac's."""

    size: int
    """S, the reals of one slot's model (the environment's ``info['slot_model']``)."""
    known: Tensor
    """[A] bool: the action entries the reward depends on (all but the velocity)."""

    def __call__(self, models: Tensor, actions: Tensor) -> Tensor:
        """[B] rewards from models [B, S] and actions [B, A] in [-1, 1], differentiable in the
        actions' ``known`` entries."""


class OffPolicyAgent(Agent):
    """A learner trained on batches sampled from a replay buffer (SAC, DDPG).

    ``slot_reward``: the slot's reward model (`SlotRewardModel`), given at construction exactly
    when the config asks for it (`slot_reward_step_db` is not None); the loop then keeps each
    transition's slot model in the replay buffer (`maisac.buffers.Batch.slot_models`)."""

    generator: torch.Generator
    """The agent's own random stream (policy noise); the loop draws the replay batches with it."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        device: str | torch.device,
        slot_reward: SlotRewardModel | None = None,
        wants_slot_reward: bool = False,
    ) -> None:
        super().__init__(obs_dim, act_dim, device)
        if wants_slot_reward and slot_reward is None:
            raise ValueError(
                "reward_grad_actor: needs the slot's reward model, slot_reward= at construction "
                "(maisac.tasks.SlotReward(env); only maisac's environment has one), or set "
                "reward_grad_actor=false"
            )
        if slot_reward is not None and not wants_slot_reward:
            raise ValueError("slot_reward: given, but reward_grad_actor is false (nothing uses it)")
        self.slot_reward = slot_reward

    @classmethod
    def slot_reward_step_db(cls, cfg: Any) -> float | None:
        """None when ``cfg`` trains without the slot's reward model; else the scale (dB) of the
        sensing step's stand-in that the model's gradient takes (0: exact), for the loop to build
        it (`maisac.tasks.SlotReward`)."""
        return None

    def slot_models(self, batch: Batch) -> Tensor | None:
        """The batch's slot models [B, S] when the agent has a slot reward (None otherwise); a
        batch without them is a ``ValueError``."""
        if self.slot_reward is None:
            return None
        if batch.slot_models is None:
            raise ValueError(
                "reward_grad_actor: needs batches with slot_models (a replay buffer "
                "made with slot_model=S)"
            )
        return batch.slot_models

    @staticmethod
    def slot_rows(models: Tensor, actions: Tensor, rows: int) -> tuple[Tensor, Tensor]:
        """The first ``rows`` of a batch's slot models and actions (0: all of them): the
        sub-batch on which the policy loss evaluates the slot's reward (``reward_grad_batch``;
        the replay batch is a uniform sample, so its first rows are one too)."""
        if rows <= 0 or rows >= len(models):
            return models, actions
        return models[:rows], actions[:rows]

    @abc.abstractmethod
    def update(self, batch: Batch) -> dict[str, Tensor]:
        """One training iteration on ``batch``; returns the `metric_names` as detached scalars.
        Raises `maisac.nets.NonFiniteError` before applying a non-finite loss."""


class OnPolicyAgent(Agent):
    """A learner trained once per epoch on that epoch's own transitions (PPO, CMA-ES)."""

    @abc.abstractmethod
    def learn_epoch(self, rollout: Rollout) -> tuple[dict[str, float], int]:
        """Train on the epoch's ``rollout``; returns the `metric_names` and the number of updates
        made (gradient steps; CMA-ES: generations told). Raises `maisac.nets.NonFiniteError`
        before applying a non-finite loss."""


# ----------------------------------------------------------------------------- seeding
def seed_streams(seed: int, tag: int) -> tuple[int, int]:
    """Two independent seeds from the run's ``seed`` and a learner's own ``tag``: one for the
    initial weights (`seeded_init`), one for the learner's generator (its noise)."""
    init_seed, stream_seed = np.random.SeedSequence([seed, tag]).generate_state(2)
    return int(init_seed), int(stream_seed)


@contextlib.contextmanager
def seeded_init(seed: int) -> Iterator[None]:
    """Networks built inside the block get their initial weights from ``seed``, drawn on the
    CPU (whatever torch's default device), so that a seed gives the same weights on every
    device they are then moved to; the global torch RNG is as it was before the block
    (``torch.random.fork_rng``)."""
    with torch.random.fork_rng(devices=[]), torch.device("cpu"):
        torch.manual_seed(seed)
        yield


# ----------------------------------------------------------------------------- hyperparameters
def check_field_types(cfg: Any, skip: tuple[str, ...] = ()) -> None:
    """Check (and normalise) a hyperparameter dataclass's fields against their annotations.

    ``bool`` fields must be bools; ``int`` fields ints (9.0 from JSON becomes 9); ``float`` fields
    finite numbers (stored as float); ``X | None`` also takes None. Raises ``ValueError`` naming
    the field.
    """
    for f in fields(cfg):
        name, value, kind = f.name, getattr(cfg, f.name), str(f.type)
        if name in skip or (value is None and "None" in kind):
            continue
        if kind == "bool":
            if not isinstance(value, bool):
                raise ValueError(f"{name}: must be a bool, got {value!r}")
        elif kind.startswith("int"):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
                object.__setattr__(cfg, name, value)
            if not isinstance(value, int) or isinstance(value, bool):
                raise ValueError(f"{name}: must be an int, got {value!r}")
        elif kind.startswith("float"):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{name}: must be a number, got {value!r}")
            value = float(value)
            object.__setattr__(cfg, name, value)
            if not math.isfinite(value):
                raise ValueError(f"{name}: must be finite, got {value!r}")


def check_hidden(cfg: Any) -> None:
    """Normalise ``cfg.hidden`` to a tuple of positive ints (an int or a JSON list works too);
    ``ValueError`` otherwise."""
    hidden = (cfg.hidden,) if isinstance(cfg.hidden, int) else cfg.hidden
    if isinstance(hidden, (list, tuple)):
        hidden = tuple(hidden)
        object.__setattr__(cfg, "hidden", hidden)
    if (
        not isinstance(hidden, tuple)
        or not hidden
        or not all(isinstance(h, int) and not isinstance(h, bool) and h >= 1 for h in hidden)
    ):
        raise ValueError(f"hidden: must be a sequence of positive ints, got {cfg.hidden!r}")


class HyperparameterDict:
    """``to_dict`` / ``from_dict`` for a frozen hyperparameter dataclass with a ``hidden`` tuple
    (every learner's config)."""

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable dict of the fields (``hidden`` as a list)."""
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]):
        """Build from a dict; unknown keys raise ``ValueError`` naming them."""
        check_known_fields(cls, data, cls.__name__)
        return cls(**data)

    @classmethod
    def from_saved(cls, data: dict[str, Any], batched: bool = True):
        """`from_dict` for the settings a run saved (run.json, a checkpoint): a field removed
        since (`REMOVED_FIELDS`) is dropped where its saved value is what the code does now, and
        refused with a ``ValueError`` naming it where it is not (the run could not continue as
        it began). ``batched``: the run's environment plays an epoch's episodes at once
        (maisac's own; `maisac.collect.Collector`)."""
        data = dict(data)
        for name, (same, why) in REMOVED_FIELDS.items():
            if name in data and name not in {f.name for f in fields(cls)}:
                value = data.pop(name)
                if not same(data, value, batched):
                    raise ValueError(
                        f"{name}: {value!r} was removed ({why}); this run's settings can no "
                        "longer be trained or resumed as they were"
                    )
        return cls.from_dict(data)


def _slot_loss_off(data: dict[str, Any]) -> bool:
    return not data.get("reward_grad_actor", False)


def _batched_as_now(data: dict[str, Any], value: Any, batched: bool) -> bool:
    whole = data.get("steps_per_epoch") is None and data.get("episodes_per_epoch", 1) > 1
    return bool(value) == (batched and whole) or data.get("episodes_per_epoch", 1) == 1


REMOVED_FIELDS: dict[str, tuple[Any, str]] = {
    "reward_grad_source": (
        lambda d, v, b: v == "model" or _slot_loss_off(d),
        "the stored reward gradient; the slot's model is the one source",
    ),
    "reward_grad_mode": (
        lambda d, v, b: v == "replace" or _slot_loss_off(d),
        "'add'; the slot's reward replaces the critics' gradient on every entry but the velocity",
    ),
    "reward_grad_weight": (
        lambda d, v, b: v == 1.0 or _slot_loss_off(d),
        "a weight on the slot's reward other than 1",
    ),
    "reward_grad_recent": (
        lambda d, v, b: v is None or _slot_loss_off(d),
        "a policy batch of the newest transitions",
    ),
    "fused_critics": (lambda d, v, b: v is True, "the twin critics as two separate networks"),
    "amp_bf16": (lambda d, v, b: v is False, "bfloat16 autocast"),
    "collect_batched": (
        _batched_as_now,
        "the one-by-one collection of maisac's episodes; an epoch's episodes are played at once",
    ),
}
"""Hyperparameters that were measured and removed: name -> (is the saved value what the code
does now: ``same(saved settings, value, batched)``, what was removed); read by
`HyperparameterDict.from_saved`."""


_LOOP_RULES = (
    ("lr", lambda v: v > 0, "must be > 0"),
    ("batch_size", lambda v: v >= 1, "must be >= 1"),
    ("epochs", lambda v: v >= 1, "must be >= 1"),
    ("steps_per_epoch", lambda v: v is None or v >= 1, "must be None or >= 1"),
    ("updates_per_epoch", lambda v: v is None or v >= 0, "must be None or >= 0"),
    ("episodes_per_epoch", lambda v: v >= 1, "must be >= 1"),
    ("epochs_per_wave", lambda v: v >= 1, "must be >= 1"),
    ("gamma", lambda v: 0.0 <= v <= 1.0, "must be in [0, 1]"),
    ("tau", lambda v: 0.0 < v <= 1.0, "must be in (0, 1]"),
    ("learning_starts", lambda v: v >= 0, "must be >= 0"),
    # the slot's reward in the policy loss (SAC, DDPG; model.md §10)
    ("reward_grad_step_db", lambda v: math.isfinite(v) and v >= 0, "must be a finite number >= 0"),
    ("reward_grad_batch", lambda v: v >= 0, "must be >= 0 (0: the whole batch)"),
)


def check_common_fields(cfg: Any) -> None:
    """The checks every learner's config shares (hidden sizes, field types, and the fields of
    `maisac.train.train`'s loop that several learners have: lr, batch_size, epochs,
    steps_per_epoch, updates_per_epoch, episodes_per_epoch, epochs_per_wave, gamma, tau,
    learning_starts, buffer_size; and SAC's and DDPG's reward_grad_step_db and
    reward_grad_batch), applied to the fields that ``cfg`` has. Each learner adds the checks of
    its own fields."""
    check_hidden(cfg)
    check_field_types(cfg, skip=("hidden",))
    for name, ok, rule in _LOOP_RULES:
        if hasattr(cfg, name):
            check_rule(cfg, ok(getattr(cfg, name)), name, rule)
    if getattr(cfg, "epochs_per_wave", 1) > 1:
        check_rule(
            cfg,
            getattr(cfg, "steps_per_epoch", None) is None,
            "epochs_per_wave",
            "must be 1 when steps_per_epoch is set (a wave plays whole episodes)",
        )
    if hasattr(cfg, "buffer_size") and hasattr(cfg, "batch_size"):
        check_rule(cfg, cfg.buffer_size >= cfg.batch_size, "buffer_size", "must be >= batch_size")
