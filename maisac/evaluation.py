"""Playing a policy: `evaluate` (whole episodes, batched on maisac's environment), the trained
agent's deterministic policy (`agent_policy`), and a run's agent loaded from its checkpoint
(`load_agent`)."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from maisac.agent import OffPolicyAgent
from maisac.checkpoint import CHECKPOINT_NAME, CheckpointError, load_checkpoint
from maisac.metrics import EpochStats
from maisac.presets import ALGORITHMS
from maisac.tasks import ENV_ID, to_env_action

__all__ = ["evaluate", "agent_policy", "load_agent"]


def load_agent(run: str | os.PathLike, device: str = "cpu") -> tuple[Any, dict[str, Any], Path]:
    """The trained agent of a run folder (its checkpoint.pt) or of a checkpoint file, its
    networks on ``device``.

    Returns (agent, checkpoint state, checkpoint path); the environment to use is
    ``make_env(state["meta"]["env"])``. A damaged checkpoint or an agent that does not load
    raises `CheckpointError`.
    """
    path = Path(run)
    ckpt_path = path / CHECKPOINT_NAME if path.is_dir() else path
    state = load_checkpoint(ckpt_path, buffer_rows=False)  # the agent only
    meta = state["meta"]
    config_cls, agent_cls = ALGORITHMS[meta["algorithm"]]
    try:
        cfg = config_cls.from_saved(meta["hyperparameters"], batched=meta["env"]["id"] == ENV_ID)
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{ckpt_path}: hyperparameters: {exc}") from exc
    # acting needs no slot reward: the policy's own network decides (the loss is training's)
    if issubclass(agent_cls, OffPolicyAgent) and agent_cls.slot_reward_step_db(cfg) is not None:
        cfg = dataclasses.replace(cfg, reward_grad_actor=False)
    agent = agent_cls(meta["obs_dim"], meta["act_dim"], cfg, seed=meta["seed"], device=device)
    try:
        agent.load_state_dict(state["agent"])
    except (RuntimeError, KeyError) as exc:
        raise CheckpointError(f"{ckpt_path}: the agent does not load: {exc}") from exc
    return agent, state, ckpt_path


def _evaluation_record(returns: list[float], total: EpochStats, seed: int) -> dict[str, Any]:
    """`evaluate`'s result from the episodes' returns and their pooled per-slot statistics."""
    summary = total.summary()
    return {
        "episodes": len(returns),
        "seed": seed,
        "mean_return": float(np.mean(returns)),
        "std_return": float(np.std(returns)),
        "returns": returns,
        "mean_sum_rate_mbps": summary["mean_sum_rate_mbps"],
        "sensing_ok_frac": summary["sensing_ok_frac"],
        "sensing_all_ok_frac": summary["sensing_all_ok_frac"],
        "steps": total.steps,
    }


def _evaluate_batched(
    venv: Any, policy: Callable[[np.ndarray, Any], np.ndarray], seed: int
) -> dict[str, Any]:
    """`evaluate` on a `MAISACVectorEnv` of B copies: episode i is copy i, seeded seed + i."""
    B = venv.num_envs
    obs, _ = venv.reset(seed=seed)
    venv.action_space.seed(seed)
    returns = np.zeros(B)
    total = EpochStats()
    for _ in range(venv.config.episode_slots):
        action = np.asarray(policy(np.asarray(obs, dtype=np.float32), venv))
        obs, reward, _, truncated, info = venv.step(action.reshape(B, -1))
        returns += reward
        total.steps += B
        total.add_info(info, copies=B)
        if truncated.all():
            break
    return _evaluation_record(returns.tolist(), total, seed)


def agent_policy(agent: Any, space: gym.spaces.Box) -> Callable[[np.ndarray, gym.Env], np.ndarray]:
    """The agent's deterministic policy tanh(mu(s)) as ``policy(obs, env) -> env action``."""

    def policy(obs: np.ndarray, env: gym.Env) -> np.ndarray:
        return to_env_action(agent.act(obs, deterministic=True).cpu().numpy(), space)

    return policy


def evaluate(
    env: gym.Env,
    policy: Callable[[np.ndarray, gym.Env], np.ndarray],
    episodes: int = 10,
    seed: int = 10_000,
    batched: bool | None = None,
) -> dict[str, Any]:
    """Play ``episodes`` full episodes, episode i reset with seed ``seed + i``.

    ``policy(obs, env)`` returns an action in the environment's own bounds (e.g. `agent_policy`,
    or ``lambda obs, env: env.unwrapped.heuristic_action()``); the same ``seed`` gives every
    policy the same episodes.

    ``batched`` (None: whenever ``env`` is a bare `maisac.env.MAISACEnv`) plays all episodes at
    once in a `maisac.env.MAISACVectorEnv`, whose copy i is the episode seeded ``seed + i``, so
    100 episodes cost about as much as a few played one by one. ``policy`` then gets observations
    [episodes, O] and the vector environment (whose ``heuristic_action()`` and ``action_space``
    are batched; its action space is seeded with ``seed``), and must return [episodes, A].
    Deterministic policies give the same episodes either way (the heuristic: the same numbers;
    a network: up to the rounding of batched matrix products).

    Returns mean_return, std_return, returns, mean_sum_rate_mbps, sensing_ok_frac,
    sensing_all_ok_frac, steps.
    """
    from maisac.env import MAISACEnv, MAISACVectorEnv

    if batched is None:
        batched = type(env) is MAISACEnv
    if batched:
        if not isinstance(env.unwrapped, MAISACEnv):
            raise ValueError("evaluate: batched=True needs a maisac environment")
        inner = env.unwrapped
        venv = MAISACVectorEnv(episodes, inner.config, dtype=inner.dtype, device=inner.device)
        return _evaluate_batched(venv, policy, seed)
    returns = []
    total = EpochStats()
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        ret, done = 0.0, False
        while not done:
            action = policy(np.asarray(obs, dtype=np.float32).reshape(-1), env)
            obs, reward, terminated, truncated, info = env.step(action)
            ret += float(reward)
            total.steps += 1
            total.add_info(info)
            done = terminated or truncated
        returns.append(ret)
    return _evaluation_record(returns, total, seed)


def evaluation_copy(env: gym.Env, env_spec: dict[str, Any]) -> gym.Env:
    """A second environment like ``env`` for a run's periodic evaluation: rebuilt from
    ``env_spec`` where it names a registered environment, else a deep copy."""
    import copy

    from maisac.tasks import make_env

    if env_spec.get("id") == ENV_ID or env_spec.get("id") in gym.registry:
        return make_env(env_spec)
    return copy.deepcopy(env)


EVAL_COLUMNS = ("eval_return", "eval_sum_rate_mbps", "eval_sensing_ok_frac", "eval_s")
"""The columns a periodic evaluation adds to metrics.csv (`evaluation_columns`)."""


def evaluation_columns(agent: Any, env: gym.Env, episodes: int, seed: int) -> dict[str, float]:
    """The eval_* columns of a metrics row: `evaluate` of the agent's deterministic policy on
    ``episodes`` episodes seeded ``seed + i``, and its seconds."""
    import time

    t0 = time.perf_counter()
    res = evaluate(env, agent_policy(agent, env.action_space), episodes, seed)
    return {
        "eval_return": res["mean_return"],
        "eval_sum_rate_mbps": res["mean_sum_rate_mbps"],
        "eval_sensing_ok_frac": res["sensing_ok_frac"],
        "eval_s": time.perf_counter() - t0,
    }
