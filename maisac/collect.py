"""Algorithm 2's inner loop: play an epoch's episodes and store their transitions (`Collector`).

One path for every learner and task. An epoch is played in waves: each wave resets W copies of
the environment with the epoch's next reset seeds (`maisac.tasks.episode_seed`), steps them
together until their episodes end (or the epoch's step budget does), and stores the wave's
transitions episode by episode. On maisac's own environment, an epoch of E whole episodes is one
wave of E copies of a `maisac.env.MAISACVectorEnv`, so E episodes cost about what one does; any
other environment (a gymnasium task, a wrapped maisac environment, an epoch cut by
``steps_per_epoch``) plays waves of one copy, itself. With ``epochs_per_wave`` k > 1 the first
epoch of every k plays the episodes of all k (each with its own epoch's reset seeds), k E
copies at once on maisac's environment, and the other k - 1 play none.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from maisac.buffers import ReplayBuffer
from maisac.metrics import EpochStats
from maisac.tasks import episode_length, episode_seed, to_env_action

__all__ = ["Collector", "TrainingDiverged", "check_step"]


class TrainingDiverged(FloatingPointError):
    """A loss, reward or observation became NaN/inf; says the epoch and the quantity."""

    def __init__(self, epoch: int, name: str, value: float, detail: str = "") -> None:
        msg = f"training diverged at epoch {epoch}: {name} is {value} (not finite)"
        if detail:
            msg += f"; {detail}"
        super().__init__(msg)
        self.epoch, self.name, self.value, self.detail = epoch, name, value, detail

    def __reduce__(self):  # picklable, so a worker process of `maisac reproduce` can raise it
        return (type(self), (self.epoch, self.name, self.value, self.detail))


def check_step(reward: Any, next_obs: np.ndarray, epoch: int, t: int) -> None:
    """`TrainingDiverged` if a step's rewards or observations are not finite."""
    reward = np.asarray(reward, dtype=np.float64).reshape(-1)
    bad = ~np.isfinite(reward)
    if bad.any():
        raise TrainingDiverged(epoch, "reward", float(reward[bad][0]), f"environment step {t}")
    if not np.all(np.isfinite(next_obs)):
        raise TrainingDiverged(epoch, "observation", float("nan"), f"environment step {t}")


class _OneCopy:
    """An environment as a wave of one copy: [1, ...] arrays in and out, info as it is."""

    num_envs = 1

    def __init__(self, env: gym.Env) -> None:
        self.env = env

    def reset(self, seeds: list[int]) -> np.ndarray:
        obs, _ = self.env.reset(seed=seeds[0])
        return np.asarray(obs, dtype=np.float32).reshape(1, -1)

    def step(self, actions: np.ndarray):
        obs, reward, terminated, truncated, info = self.env.step(
            to_env_action(actions[0], self.env.action_space)
        )
        obs = np.asarray(obs, dtype=np.float32).reshape(1, -1)
        flags = np.array([bool(terminated)]), np.array([bool(truncated)])
        return obs, np.array([float(reward)]), *flags, info


class _Copies:
    """A `maisac.env.MAISACVectorEnv` as a wave of its copies (each episode ends at slot T)."""

    def __init__(self, venv: Any) -> None:
        self.venv, self.num_envs = venv, venv.num_envs

    def reset(self, seeds: list[int]) -> np.ndarray:
        obs, _ = self.venv.reset(seed=seeds)
        return np.asarray(obs, dtype=np.float32)

    def step(self, actions: np.ndarray):
        obs, reward, terminated, truncated, info = self.venv.step(
            to_env_action(actions, self.venv.single_action_space)
        )
        obs = np.asarray(obs, dtype=np.float32)
        return obs, np.asarray(reward, dtype=np.float64), terminated, truncated, info


class Collector:
    """Plays an epoch of ``steps`` environment steps, ``episodes`` episodes of ``env`` when the
    epoch is whole episodes, and stores them (module docstring).

    ``collect(act, buffer, seed=, epoch=)``: ``act(obs [W, O]) -> [W, A]`` gives the agent's
    actions in [-1, 1] (stored in ``buffer``, mapped onto the environment's bounds for the step).
    Episode i of the epoch is reset with ``episode_seed(seed, epoch, i)``. A transition is
    stored as terminated only where the environment says so (a time limit or the epoch's budget
    cuts an episode: bootstrap). A buffer with ``slot_model`` also keeps each step's
    ``info['slot_model']``. Raises `TrainingDiverged` on a non-finite reward or observation.

    ``epochs_per_wave`` k > 1 (whole-episode epochs only): ``collect`` at epoch e with
    (e - 1) % k = 0 plays the ``episodes`` of each of epochs e, ..., e + k - 1 (``last_epoch``
    caps the span), episode i of epoch e + j reset with ``episode_seed(seed, e + j, i)``, and
    returns their stats as the epoch's; at the other epochs it plays nothing (empty stats).
    """

    def __init__(self, env: gym.Env, episodes: int, steps: int, epochs_per_wave: int = 1) -> None:
        from maisac.env import MAISACEnv

        self.steps, self.episodes, self.wave = int(steps), int(episodes), int(epochs_per_wave)
        several = self.episodes > 1 or self.wave > 1  # else a wave is the environment itself
        self.whole = several and self.steps == self.episodes * episode_length(env)
        if self.wave > 1 and not self.whole:
            raise ValueError(
                f"epochs_per_wave: {self.wave} needs epochs of whole episodes; {self.steps} "
                f"steps an epoch are not {self.episodes} episodes of {episode_length(env)}"
            )
        self._maisac = type(env) is MAISACEnv and self.whole
        self._env = env
        self._sized: dict[int, Any] = {}
        self.copies: Any = self._copies(self.episodes * self.wave)

    def _copies(self, n: int) -> Any:
        """The wave of ``n`` episodes: a `maisac.env.MAISACVectorEnv` of n copies on maisac's
        own environment (n > 1, made once per size), else the environment itself."""
        from maisac.env import MAISACVectorEnv

        if not (self._maisac and n > 1):
            return _OneCopy(self._env)
        if n not in self._sized:
            env = self._env
            vec = MAISACVectorEnv(n, env.config, dtype=env.dtype, device=env.device)
            self._sized[n] = _Copies(vec)
        return self._sized[n]

    def collect(
        self,
        act: Callable[[np.ndarray], np.ndarray],
        buffer: ReplayBuffer | None,
        *,
        seed: int,
        epoch: int,
        last_epoch: int | None = None,
    ) -> EpochStats:
        stats = EpochStats()
        if self.wave == 1:
            copies, budget = self.copies, self.steps

            def seed_of(n: int) -> int:
                return episode_seed(seed, epoch, n)
        else:
            if (epoch - 1) % self.wave:
                return stats  # this epoch's episodes were played by its wave's first epoch
            left = self.wave if last_epoch is None else last_epoch - epoch + 1
            span = max(1, min(self.wave, left))
            copies, budget = self._copies(self.episodes * span), span * self.steps

            def seed_of(n: int) -> int:  # episode n of the wave: episode n % E of epoch e + n // E
                return episode_seed(seed, epoch + n // self.episodes, n % self.episodes)

        while stats.steps < budget:
            seeds = [seed_of(stats.episodes + i) for i in range(copies.num_envs)]
            columns = self._wave(copies, act, buffer, seeds, stats, epoch, budget)
            if buffer is not None:
                for episode in zip(*columns, strict=True):
                    buffer.add(*episode)
        return stats

    def _wave(
        self, copies, act, buffer, seeds, stats: EpochStats, epoch: int, budget: int
    ) -> list[np.ndarray]:
        """One wave: its copies stepped until their episodes end or the ``budget`` of steps
        does; returns the stored columns, [W, n, ...] each (obs, action, reward, next obs,
        terminated, and the slot models where the buffer keeps them), and counts the wave in
        ``stats``."""
        W, start = copies.num_envs, stats.steps
        models = buffer is not None and bool(buffer.slot_model)
        obs = copies.reset(seeds)
        rows: list[list[np.ndarray]] = []
        returns = np.zeros(W)
        while True:
            action = np.asarray(act(obs), dtype=np.float32).reshape(W, -1)
            next_obs, reward, terminated, truncated, info = copies.step(action)
            check_step(reward, next_obs, epoch, stats.steps)
            row = [obs, action, reward, next_obs, np.asarray(terminated, dtype=np.float64)]
            if models:
                if "slot_model" not in info:
                    raise ValueError(
                        "reward_grad_actor: the environment reports no info['slot_model'] "
                        "(maisac.env.MAISACEnv does)"
                    )
                row.append(np.asarray(info["slot_model"]).reshape(W, -1))
            rows.append(row)
            stats.steps += W
            stats.reward_sum += float(reward.sum())
            stats.add_info(info, copies=W)
            returns += reward
            done = np.asarray(terminated) | np.asarray(truncated)
            if done.all():
                n = len(rows)
                stats.episode_returns.extend(returns.tolist())
                stats.episode_ends.extend(start + e * n + n - 1 for e in range(W))
                stats.episodes += W
                break
            if done.any():
                raise RuntimeError(f"the {W} copies' episodes did not end together")
            if stats.steps >= budget:
                break
            obs = next_obs
        return [np.stack(col, axis=1) for col in zip(*rows, strict=True)]
