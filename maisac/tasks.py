"""What the training loop needs of a task: building its environment from a run's saved spec, the
checks of its spaces and device, the mapping of the agent's [-1, 1] actions onto its bounds, its
episode length and reset seeds, and maisac's model of a slot's reward (`SlotReward`).

Orchestration layer: it knows maisac's environment (`maisac.env`) and any gymnasium task.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch

from maisac.config import check_device
from maisac.env import ENV_ID

__all__ = [
    "ENV_ID",
    "make_env",
    "check_spaces",
    "check_device",
    "episode_length",
    "episode_seed",
    "to_env_action",
    "SlotReward",
]


def make_env(env_spec: dict[str, Any], device: str = "cpu") -> gym.Env:
    """Build the environment that ``env_spec`` describes (the dict saved in run.json).

    ``{"id": "maisac/MAISAC-v0", "scenario": {...ScenarioConfig fields...}}`` builds
    `maisac.env.MAISACEnv` with its tensors on ``device`` (not part of the spec: where a run
    simulates does not change what it simulates); any other id goes to
    ``gymnasium.make(id, **kwargs)``, which runs on the CPU (another ``device`` is refused).
    """
    env_id = env_spec["id"]
    if env_id == ENV_ID:
        from maisac.config import ScenarioConfig
        from maisac.env import MAISACEnv

        scenario = env_spec.get("scenario")
        return MAISACEnv(
            ScenarioConfig.from_saved(scenario) if scenario is not None else None, device=device
        )
    if check_device(device).type != "cpu":
        raise ValueError(f"device: {env_id!r} is a gymnasium environment, which runs on the CPU")
    try:
        return gym.make(env_id, **env_spec.get("kwargs", {}))
    except gym.error.Error as exc:
        raise ValueError(f"environment {env_id!r} cannot be made: {exc}") from exc


def check_spaces(env: gym.Env) -> None:
    """ValueError unless ``env`` has a bounded 1-D Box action space and a Box observation space
    (what `train` and the agents need)."""
    _action_bounds(env.action_space)
    if not isinstance(env.observation_space, gym.spaces.Box):
        raise ValueError(f"needs a Box observation space, got {env.observation_space}")


def episode_length(env: gym.Env) -> int:
    """T: the environment's episode length (maisac: ``episode_slots``; else the TimeLimit)."""
    config = getattr(env.unwrapped, "config", None)
    slots = getattr(config, "episode_slots", None)
    if isinstance(slots, int):
        return slots
    spec = env.spec
    if spec is not None and spec.max_episode_steps:
        return int(spec.max_episode_steps)
    raise ValueError(
        "the environment does not give its episode length; set steps_per_epoch explicitly"
    )


def _action_bounds(space: gym.Space) -> tuple[np.ndarray, np.ndarray]:
    if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
        raise ValueError(f"SAC needs a 1-D Box action space, got {space}")
    if not (np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
        raise ValueError(f"SAC needs bounded actions (tanh policy), got {space}")
    return space.low.astype(np.float64), space.high.astype(np.float64)


def to_env_action(action, space: gym.spaces.Box) -> np.ndarray:
    """Map an agent action in [-1, 1]^A onto the Box [low, high]: low + (a + 1)/2 (high - low)."""
    low, high = _action_bounds(space)
    # outside [-1, 1] (PPO's unsquashed Gaussian samples): clipped, as SB3 and CleanRL clip PPO's
    # actions at the environment; tanh policies never leave the box
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    return (low + 0.5 * (a + 1.0) * (high - low)).astype(space.dtype)


def episode_seed(seed: int, epoch: int, episode: int = 0) -> int:
    """Reset seed of episode ``episode`` within epoch ``epoch`` of a run seeded ``seed``."""
    return int(np.random.SeedSequence([seed, epoch, episode]).generate_state(1)[0])


class SlotReward:
    """maisac's model of a slot's reward for a learner (`maisac.agent.SlotRewardModel`; SAC's and
    DDPG's ``reward_grad_actor``): ``slot_reward(models, actions)`` [B] from stored
    ``info['slot_model']`` rows [B, S] and actions in [-1, 1]^A [B, A] (the maisac action is its
    own bounds), differentiable in every entry but the velocity (``known``, [A] bool), computed in
    float64 and returned in the actions' dtype (`maisac.env.MAISACEnv.slot_model_reward`), with
    the sensing step seen through a logistic of scale ``step_db`` (0: exact)."""

    def __init__(self, env: gym.Env, step_db: float = 0.0) -> None:
        inner = env.unwrapped
        if not hasattr(inner, "slot_model_reward"):
            raise ValueError(
                f"reward_grad_actor: {type(inner).__name__} has no model of its slot's reward "
                "(only maisac's environment has); set reward_grad_actor=false"
            )
        self.env = inner
        self.step_db = float(step_db)
        self.known = inner.slot_entries()
        self.size = int(inner.slot_model_size)

    def __call__(self, models: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        value = self.env.slot_model_reward(models.double(), actions.double(), self.step_db)
        return value.to(actions.dtype)
