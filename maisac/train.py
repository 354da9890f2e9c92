"""The training loop of Algorithm 2, its metrics, checkpoints and resume, and policy evaluation.

Algorithm 2, for epoch e = 1 .. N_epoch: reset the environment, act for T_step slots storing
(s, a, r, s', d) in the replay buffer, then run K training iterations (`SAC.update`). It works on
the maisac environment and on any gymnasium environment with a bounded Box action space; the
agent acts in [-1, 1]^dim(A) and `to_env_action` maps that box onto the environment's bounds.

Reproducibility: the agent's weights and policy noise come from its own ``torch.Generator``
(seeded from ``RunConfig.seed``), warm-up actions from the loop's generator, and the environment
is reset at epoch e, episode i, with the seed `episode_seed(seed, e, i)`; nothing depends on the
environment's internal random state across epochs. A checkpoint (written atomically at the end of
an epoch) holds the networks, optimisers, alpha, replay buffer, every generator and the global
torch/numpy/python RNG states, and the epoch counter, so a resumed run finishes with the same
parameters, bit for bit, as an uninterrupted run with the same seed and thread count.

Reused by the other learners: `train` runs any agent registered in `ALGORITHMS`, through the
interface of `maisac.agent`: an `OffPolicyAgent` (SAC, DDPG) gets the replay buffer and K
``update(batch)`` calls per epoch, an `OnPolicyAgent` (PPO, CMA-ES) a `RolloutBuffer` of just the
epoch's T transitions and one ``learn_epoch(rollout)`` call, the rollout saying where its
episodes ended and its reward sum. The pieces `collect_epoch`, `run_updates`,
`save_checkpoint` / `load_checkpoint`, `MetricsWriter`, `Progress`, `evaluate`, `make_env` and
`to_env_action` also stand alone.

`_train` reads top to bottom: open or resume the run (`_Run.open`), then per epoch collect,
learn, log (metrics row, periodic evaluation, progress) and checkpoint. The checkpoint file and
the RNG states it carries live in `maisac.checkpoint`, the metrics (`EpochStats`, metrics.csv,
the progress line) in `maisac.metrics`; their names are importable from here too.

Files in a run folder: ``run.json`` (algorithm, hyperparameters, run settings, environment and
scenario, versions, command), ``scenario.json`` (maisac only, loadable by ``--scenario``),
``metrics.csv`` (one row per epoch, written as it ends), ``checkpoint.pt`` (the latest) and
``checkpoint.buffer/`` (its replay buffer's rows, `maisac.checkpoint.BufferFiles`).
"""

from __future__ import annotations

import copy
import dataclasses
import os
import platform
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from maisac.agent import OffPolicyAgent, OnPolicyAgent
from maisac.buffers import ReplayBuffer, RolloutBuffer
from maisac.checkpoint import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_NAME,
    BufferFiles,
    CheckpointError,
    buffer_dir,
    compare_meta,
    global_rng_state,
    load_checkpoint,
    save_checkpoint,
    set_global_rng_state,
)
from maisac.cmaes import CMAES, CMAESConfig
from maisac.ddpg import DDPG, DDPGConfig
from maisac.env import ENV_ID
from maisac.metrics import EpochStats, MetricsWriter, Progress, return_per_episode
from maisac.nets import NonFiniteError
from maisac.ppo import PPO, PPOConfig
from maisac.runfolder import (
    RunFolderBusy,
    RunFolderError,
    make_folder,
    read_json_file,
    read_run_json,
    run_folder_lock,
    to_json,
    write_text_atomic,
)
from maisac.sac import SAC, SACConfig

__all__ = [
    "ALGORITHMS",
    "TASK_HYPERPARAMETERS",
    "task_hyperparameters",
    "RunConfig",
    "TrainResult",
    "TrainingDiverged",
    "CheckpointError",
    "RunFolderError",
    "RunFolderBusy",
    "check_device",
    "check_spaces",
    "train",
    "collect_epoch",
    "run_updates",
    "RolloutBuffer",
    "epoch_steps",
    "epoch_updates",
    "EpochStats",
    "evaluate",
    "agent_policy",
    "make_env",
    "to_env_action",
    "episode_length",
    "episode_seed",
    "save_checkpoint",
    "load_checkpoint",
    "load_agent",
    "MetricsWriter",
    "return_per_episode",
    "Progress",
    "MAISAC_ENV_ID",
    "CHECKPOINT_NAME",
    "BufferFiles",
    "buffer_dir",
]

MAISAC_ENV_ID = ENV_ID
"""`maisac.env.ENV_ID` (the one definition of the id), under the name the CLI imports."""
ALGORITHMS: dict[str, tuple[type, type]] = {
    "sac": (SACConfig, SAC),
    "ddpg": (DDPGConfig, DDPG),
    "ppo": (PPOConfig, PPO),
    "cmaes": (CMAESConfig, CMAES),
}
"""Learners the loop and the CLI know: name -> (hyperparameter dataclass, agent class)."""

TASK_HYPERPARAMETERS: dict[str, dict[str, Any]] = {
    ENV_ID: {
        "gamma": 0.9,
        "reward_grad_actor": True,
        "reward_grad_source": "model",
        "reward_grad_mode": "replace",
        "reward_grad_weight": 1.0,
        "reward_grad_step_db": 1.0,
        "episodes_per_epoch": 4,
    },
}
"""Defaults a task sets for every learner whose config has the field, under a profile's and the
user's own settings (`maisac train`, `maisac reproduce`). maisac: a discount of 0.9 instead of
the usual 0.99, because the power split and the antenna positions decide only the slot's own
reward: with 0.99 the critic's Q is about 100 rewards and the part those actions move is about
1 % of it, with 0.9 about 10 % (model.md §10, the README's measurements); and SAC's policy loss
takes the slot's reward on the power logits from the environment's model of the slot, at the
policy's own action, in place of the critics' gradient there (the critics' was at chance
level), with the sensing step seen through a 1 dB logistic (`maisac.sac.SACConfig`'s
``reward_grad_*``; DDPG's actor loss takes the same, `maisac.ddpg.DDPGConfig`; model.md §10);
and an epoch of four episodes, four random layouts, before the same K = 200 updates (SAC's and
DDPG's ``episodes_per_epoch``): with one, SAC's policy fitted the 100 layouts of its buffer and
its power split earned on fresh layouts a fifth of what it earned on those (README)."""


def task_hyperparameters(
    algorithm: str, env_id: str, presets: dict[str, Any] | None = None, task: bool = True
) -> dict[str, Any]:
    """The `TASK_HYPERPARAMETERS` of ``env_id`` (unless ``task`` is False: a resumed run's saved
    settings already hold them), then a profile's ``presets``, each where ``algorithm``'s config
    has the field (PPO has no replay buffer): the one base of ``maisac train``'s and
    ``maisac reproduce``'s learner settings, before the user's ``--hp``."""
    config_cls, _ = ALGORITHMS[algorithm]
    names = {f.name for f in dataclasses.fields(config_cls)}
    hp = dict(TASK_HYPERPARAMETERS.get(env_id, {})) if task else {}
    hp.update(presets or {})
    return {k: v for k, v in hp.items() if k in names}


# ----------------------------------------------------------------------------- settings
@dataclass(frozen=True)
class RunConfig:
    """Settings of one run that are not hyperparameters (saved in run.json all the same)."""

    seed: int = 0
    """Seeds the weights, the policy noise, the warm-up actions and every episode's reset."""
    out_dir: str | None = None
    """Run folder (run.json, metrics.csv, checkpoint.pt). None: keep everything in memory."""
    checkpoint_every: int = 10
    """Write a checkpoint every this many epochs (and after the last one). 0: only the last."""
    device: str = "cpu"
    """Torch device of the networks and the replay buffer."""
    threads: int | None = None
    """torch.set_num_threads for this run; None leaves torch's choice. Bit-identical resume needs
    the same thread count as the original run."""
    progress: bool = False
    """Print a progress line to stderr."""
    eval_every: int = 0
    """Evaluate the deterministic policy every this many epochs (and after the last one) on
    ``eval_episodes`` episodes of a separate copy of the environment, reset with seeds
    ``eval_seed + i`` (`evaluate`); metrics.csv gets eval_return, eval_sum_rate_mbps,
    eval_sensing_ok_frac and eval_s. It draws from no training random state, so a run is the same
    with or without it. 0: never."""
    eval_episodes: int = 5
    """Episodes per periodic evaluation (``eval_every``)."""
    eval_seed: int = 10_000
    """Reset seed of the first periodic-evaluation episode (the same as `evaluate`'s default, so
    the curve ends on the episodes ``maisac evaluate`` plays)."""

    def __post_init__(self) -> None:
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise ValueError(f"seed: must be an int >= 0 (got {self.seed!r})")
        if self.checkpoint_every < 0:
            raise ValueError(f"checkpoint_every: must be >= 0 (got {self.checkpoint_every!r})")
        if self.threads is not None and self.threads < 1:
            raise ValueError(f"threads: must be None or >= 1 (got {self.threads!r})")
        if self.eval_every < 0:
            raise ValueError(f"eval_every: must be >= 0 (got {self.eval_every!r})")
        if self.eval_episodes < 1:
            raise ValueError(f"eval_episodes: must be >= 1 (got {self.eval_episodes!r})")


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


@dataclass
class TrainResult:
    """What `train` returns: the trained agent, its buffer, every epoch's metrics."""

    agent: Any
    buffer: ReplayBuffer
    metrics: list[dict[str, Any]] = field(default_factory=list)
    out_dir: Path | None = None
    epochs_done: int = 0


# ----------------------------------------------------------------------------- environments
def make_env(env_spec: dict[str, Any]) -> gym.Env:
    """Build the environment that ``env_spec`` describes (the dict saved in run.json).

    ``{"id": "maisac/MAISAC-v0", "scenario": {...ScenarioConfig fields...}}`` builds
    `maisac.env.MAISACEnv`; any other id goes to ``gymnasium.make(id, **kwargs)``.
    """
    env_id = env_spec["id"]
    if env_id == ENV_ID:
        from maisac.config import ScenarioConfig
        from maisac.env import MAISACEnv

        scenario = env_spec.get("scenario")
        return MAISACEnv(ScenarioConfig.from_saved(scenario) if scenario is not None else None)
    try:
        return gym.make(env_id, **env_spec.get("kwargs", {}))
    except gym.error.Error as exc:
        raise ValueError(f"environment {env_id!r} cannot be made: {exc}") from exc


def _maisac_env(env: gym.Env, attribute: str, message: str) -> Any:
    """``env.unwrapped`` if it has ``attribute`` (maisac's environment), else ValueError with
    ``message`` (its ``{name}``: the environment's class)."""
    inner = env.unwrapped
    if not hasattr(inner, attribute):
        raise ValueError(message.format(name=type(inner).__name__))
    return inner


def enable_reward_gradient(env: gym.Env, step_db: float = 0.0) -> None:
    """Ask ``env`` to report ``info['reward_action_grad']`` (`maisac.env.MAISACEnv`'s
    ``reward_gradient``), with the sensing step seen through a logistic of scale ``step_db``
    (its ``reward_grad_step_db``; 0: the exact gradient), for a learner with
    ``reward_grad_actor``; an environment that cannot is an error naming the setting."""
    inner = _maisac_env(
        env,
        "reward_gradient",
        "reward_grad_actor: {name} cannot report the gradient of its reward in the action (only "
        "maisac's environment can); set reward_grad_actor=false",
    )
    inner.reward_gradient = True
    inner.reward_grad_step_db = step_db


class SlotReward:
    """The environment's model of a slot's reward for a learner (SAC's
    ``reward_grad_source='model'``): ``slot_reward(models, actions)`` [B] from stored
    ``info['slot_model']`` rows [B, S] and actions in [-1, 1]^A [B, A] (the maisac action is
    its own bounds), differentiable in the actions' power logits (``known``, [A] bool), computed
    in float64 and returned in the actions' dtype (`maisac.env.ScenarioCore.slot_model_reward`)."""

    def __init__(self, env: gym.Env, step_db: float = 0.0) -> None:
        inner = _maisac_env(
            env,
            "report_slot_model",
            "reward_grad_source='model': {name} has no model of its slot's reward (only "
            "maisac's environment has); set reward_grad_actor=false (SAC: or "
            "reward_grad_source='stored')",
        )
        inner.report_slot_model = True
        self.core = inner.core
        self.step_db = float(step_db)
        self.known = self.core.layout.logit_entries()
        self.size = self.core.slot_model_size

    def __call__(self, models: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        value = self.core.slot_model_reward(models.double(), actions.double(), self.step_db)
        return value.to(actions.dtype)


def check_spaces(env: gym.Env) -> None:
    """ValueError unless ``env`` has a bounded 1-D Box action space and a Box observation space
    (what `train` and the agents need)."""
    _action_bounds(env.action_space)
    if not isinstance(env.observation_space, gym.spaces.Box):
        raise ValueError(f"needs a Box observation space, got {env.observation_space}")


def check_device(device: str) -> torch.device:
    """``torch.device(device)`` if this machine can put a tensor there, else ValueError naming
    it (a name torch does not know, or a CUDA/MPS device on a build or machine without one)."""
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError, ValueError) as exc:
        raise ValueError(
            f"device: {device!r} is not a torch device (e.g. cpu, cuda, cuda:1, mps)"
        ) from exc
    if dev.type != "cpu":
        try:
            torch.empty(1, device=dev)
        except Exception as exc:  # AssertionError on a CPU-only build, RuntimeError otherwise
            raise ValueError(f"device: {device!r} is not available here ({exc})") from exc
    return dev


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


# ----------------------------------------------------------------------------- collection
def epoch_steps(cfg: Any, env: gym.Env) -> int:
    """T, environment steps per epoch: ``steps_per_epoch`` (SAC, DDPG) or ``rollout_steps``
    (PPO) where the config has it and it is set, else ``episodes_per_epoch`` (SAC, DDPG; 1
    where the config has none) times the episode length (always one episode for CMA-ES).
    ValueError if both ``steps_per_epoch`` and ``episodes_per_epoch`` > 1 are given."""
    episodes = int(getattr(cfg, "episodes_per_epoch", 1))
    if episodes > 1 and getattr(cfg, "steps_per_epoch", None) is not None:
        raise ValueError(
            f"steps_per_epoch: {cfg.steps_per_epoch} and episodes_per_epoch: {episodes} both "
            "set the epoch's length; give one of them"
        )
    for name in ("steps_per_epoch", "rollout_steps"):
        value = getattr(cfg, name, None)
        if value is not None:
            return int(value)
    return episodes * episode_length(env)


def epoch_updates(cfg: Any, steps: int) -> int:
    """K, gradient steps after an epoch of ``steps`` environment steps (SAC, DDPG):
    ``updates_per_epoch`` if set, else one per step of one of the epoch's episodes, ``steps /
    episodes_per_epoch`` (one update per transition when the epoch is one episode, Algorithm 2
    as SB3 and CleanRL run it; with several episodes the same K on more data)."""
    value = getattr(cfg, "updates_per_epoch", None)
    if value is not None:
        return int(value)
    return steps // int(getattr(cfg, "episodes_per_epoch", 1))


def _check_step(reward: Any, next_obs: np.ndarray, epoch: int, t: int) -> None:
    """`TrainingDiverged` if a step's reward (a number, or one per batched copy) or observation
    is not finite."""
    reward = np.asarray(reward, dtype=np.float64).reshape(-1)
    bad = ~np.isfinite(reward)
    if bad.any():
        raise TrainingDiverged(epoch, "reward", float(reward[bad][0]), f"environment step {t}")
    if not np.all(np.isfinite(next_obs)):
        raise TrainingDiverged(epoch, "observation", float("nan"), f"environment step {t}")


def collect_epoch(
    env: gym.Env,
    act: Callable[[np.ndarray], np.ndarray],
    buffer: ReplayBuffer | None,
    *,
    steps: int,
    seed: int,
    epoch: int,
) -> EpochStats:
    """Act for ``steps`` environment steps from a fresh reset (Algorithm 2, inner loop).

    ``act(obs)`` returns the agent's action in [-1, 1]^A (stored in ``buffer``), mapped onto the
    environment's bounds for the step. An episode that ends inside the epoch is followed by a
    reset with the next `episode_seed`; the epoch's last transition is stored as not terminated
    (it is a time-limit cut: bootstrap). Only ``terminated`` stops bootstrapping, never
    ``truncated`` (maisac episodes always end by truncation).

    Raises `TrainingDiverged` if the environment returns a non-finite reward or observation.
    """
    stats = EpochStats()
    episode = 0
    obs, _ = env.reset(seed=episode_seed(seed, epoch, episode))
    obs = np.asarray(obs, dtype=np.float32).reshape(-1)
    episode_return = 0.0
    for t in range(steps):
        action = np.asarray(act(obs), dtype=np.float32)
        next_obs, reward, terminated, truncated, info = env.step(
            to_env_action(action, env.action_space)
        )
        next_obs = np.asarray(next_obs, dtype=np.float32).reshape(-1)
        reward = float(reward)
        _check_step(reward, next_obs, epoch, t)
        if buffer is not None:
            grad = None
            if buffer.reward_grads:
                if "reward_action_grad" not in info:
                    raise ValueError(
                        "reward_grad_actor: the environment reports no "
                        "info['reward_action_grad'] (maisac.env.MAISACEnv does)"
                    )
                grad = info["reward_action_grad"]
            model = info["slot_model"] if buffer.slot_model else None
            buffer.add(obs, action, reward, next_obs, float(terminated), grad, model)
        stats.steps += 1
        stats.reward_sum += reward
        stats.add_info(info)
        episode_return += reward
        if terminated or truncated:
            stats.episodes += 1
            stats.episode_returns.append(episode_return)
            stats.episode_ends.append(t)
            episode_return = 0.0
            if t + 1 < steps:
                episode += 1
                obs, _ = env.reset(seed=episode_seed(seed, epoch, episode))
                obs = np.asarray(obs, dtype=np.float32).reshape(-1)
                continue
        obs = next_obs
    return stats


def batched_copies(env: gym.Env, cfg: Any) -> Any:
    """The `maisac.env.MAISACVectorEnv` that ``collect_batched`` plays an epoch in: one copy of
    ``env``'s scenario per episode of the epoch (``cfg.episodes_per_epoch``), reporting what
    ``env`` reports (the reward's gradient, the slot's model; call it after
    `enable_reward_gradient` and `SlotReward`). ValueError naming ``collect_batched`` unless
    ``env`` is a bare `maisac.env.MAISACEnv` (a wrapper's work would be bypassed) and the epoch
    is whole episodes (``steps_per_epoch`` None)."""
    from maisac.env import MAISACEnv, MAISACVectorEnv

    if type(env) is not MAISACEnv:
        what = "" if isinstance(env.unwrapped, MAISACEnv) else " (only maisac's environment has)"
        raise ValueError(
            f"collect_batched: {type(env).__name__} has no batched copies{what}; train on a bare "
            "maisac.env.MAISACEnv or set collect_batched=false"
        )
    if getattr(cfg, "steps_per_epoch", None) is not None:
        raise ValueError(
            f"collect_batched plays whole episodes; steps_per_epoch: {cfg.steps_per_epoch} "
            "must be None (give episodes_per_epoch)"
        )
    venv = MAISACVectorEnv(cfg.episodes_per_epoch, env.config, dtype=env.core.dtype)
    for name in ("reward_gradient", "reward_grad_step_db", "report_slot_model"):
        setattr(venv.core, name, getattr(env.core, name))
    return venv


def collect_epoch_batched(
    venv: Any,
    act: Callable[[np.ndarray], np.ndarray],
    buffer: ReplayBuffer | None,
    *,
    seed: int,
    epoch: int,
) -> EpochStats:
    """`collect_epoch` for an epoch of E whole episodes played at once (``collect_batched``).

    Copy e of ``venv`` (a `maisac.env.MAISACVectorEnv` of E copies, `batched_copies`) plays
    episode e of the epoch, reset with ``episode_seed(seed, epoch, e)`` as `collect_epoch`
    resets it; ``act(obs [E, O])`` returns the E actions [E, A] in [-1, 1]. The transitions go
    into ``buffer`` episode by episode (episode 0's T first, as `collect_epoch` stores them);
    none is terminated (the episodes' last ones are time-limit cuts: bootstrap).

    Raises `TrainingDiverged` if a copy returns a non-finite reward or observation.
    """
    E, T = venv.num_envs, venv.config.episode_slots
    obs, _ = venv.reset(seed=[episode_seed(seed, epoch, e) for e in range(E)])
    obs = np.asarray(obs, dtype=np.float32)
    keep = buffer is not None
    grads = keep and buffer.reward_grads
    models = keep and bool(buffer.slot_model)
    columns: dict[str, list[np.ndarray]] = {k: [] for k in ("obs", "action", "reward", "next")}
    columns.update(grad=[], model=[])
    stats = EpochStats()
    returns = np.zeros(E)
    for t in range(T):
        action = np.asarray(act(obs), dtype=np.float32).reshape(E, -1)
        next_obs, reward, _, truncated, info = venv.step(
            to_env_action(action, venv.single_action_space)
        )
        next_obs = np.asarray(next_obs, dtype=np.float32)
        reward = np.asarray(reward, dtype=np.float64)
        _check_step(reward, next_obs, epoch, t)
        if keep:
            for name, value in (("obs", obs), ("action", action), ("reward", reward)):
                columns[name].append(value)
            columns["next"].append(next_obs)
            if grads:
                if "reward_action_grad" not in info:
                    raise ValueError(
                        "reward_grad_actor: the environment reports no info['reward_action_grad']"
                    )
                columns["grad"].append(info["reward_action_grad"])
            if models:
                columns["model"].append(info["slot_model"])
        stats.steps += E
        stats.reward_sum += float(reward.sum())
        stats.add_info(info, copies=E)
        returns += reward
        obs = next_obs
    if not np.all(truncated):
        raise RuntimeError(f"collect_batched: the episodes did not end after their {T} slots")
    if keep:
        stacked = {k: np.stack(v, axis=1) for k, v in columns.items() if v}  # [E, T, ...]
        for e in range(E):
            buffer.add(
                stacked["obs"][e],
                stacked["action"][e],
                stacked["reward"][e],
                stacked["next"][e],
                np.zeros(T),
                stacked["grad"][e] if grads else None,
                stacked["model"][e] if models else None,
            )
    stats.episodes = E
    stats.episode_returns = returns.tolist()
    stats.episode_ends = [e * T + T - 1 for e in range(E)]
    return stats


def _versions() -> dict[str, str]:
    import maisac

    return {
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": np.__version__,
        "gymnasium": gym.__version__,
        "maisac": maisac.__version__,
    }


# ----------------------------------------------------------------------------- the loop
def run_updates(
    agent: OffPolicyAgent, buffer: ReplayBuffer, n_updates: int, batch_size: int | None
) -> tuple[dict[str, float], int]:
    """The K training iterations of Algorithm 2: ``agent.update`` on K sampled batches (an
    `OffPolicyAgent`; an `OnPolicyAgent` trains by ``learn_epoch`` instead).

    Returns the mean over the iterations of everything ``update`` reports, and the number of
    gradient steps taken. A `NonFiniteError` from the agent propagates with ``.update`` set to the
    iteration (1-based).
    """
    sums: dict[str, torch.Tensor] = {}
    recent = agent.actor_batch_recent  # SAC's reward_grad_recent
    for k in range(n_updates):
        try:
            batch = buffer.sample(batch_size, agent.generator)
            if recent is None:
                out = agent.update(batch)
            else:
                out = agent.update(batch, buffer.sample(batch_size, agent.generator, recent))
        except NonFiniteError as exc:
            exc.update = k + 1
            raise
        for name, value in out.items():
            sums[name] = sums[name] + value if name in sums else value.clone()
    return {name: float(total) / n_updates for name, total in sums.items()}, n_updates


def train(
    env: gym.Env,
    cfg: Any | None = None,
    run: RunConfig | None = None,
    *,
    algorithm: str = "sac",
    env_spec: dict[str, Any] | None = None,
    resume: bool = False,
    overwrite: bool = False,
    callback: Callable[[int, dict[str, Any], Any], None] | None = None,
    command: list[str] | None = None,
) -> TrainResult:
    """Train ``algorithm`` on ``env`` by Algorithm 2; returns the agent and the metrics.

    Inputs
        env : a gymnasium env with a bounded 1-D Box action space (flattened Box observations)
        cfg : the algorithm's hyperparameters (`SACConfig` for "sac"); None: its defaults
        run : seed, output folder, checkpoint period, device, threads, progress
        env_spec : how to rebuild ``env`` (saved in run.json and checked on resume), e.g.
            ``{"id": "maisac/MAISAC-v0", "scenario": config.to_dict()}``
        resume : continue from ``run.out_dir/checkpoint.pt`` up to ``cfg.epochs`` (which may
            grow; one at or below the checkpoint's epoch is refused, and one equal to it trains
            nothing); a missing, damaged or mismatched checkpoint raises `CheckpointError`, a
            damaged run.json, scenario.json or metrics.csv `RunFolderError` naming the file
            (never a silent fresh start). run.json then records the epochs and run settings of
            this call (``hyperparameters.epochs``, ``run``) and the resume.
        overwrite : allow a fresh run in a folder that already holds one
        callback : ``callback(epoch, row, agent)`` after each epoch's metrics and checkpoint
    Raises
        TrainingDiverged with the epoch and the loss (or reward) that became NaN/inf.
        RunFolderBusy when another process trains in ``run.out_dir`` (`run_folder_lock`).
    """
    run = run if run is not None else RunConfig()
    check_device(run.device)  # what the run cannot do is refused before its folder is made
    check_spaces(env)
    if run.out_dir is None:
        if resume:
            raise CheckpointError("resume needs an output folder (RunConfig.out_dir)")
        return _train(env, cfg, run, algorithm, env_spec, resume, overwrite, callback, command)
    out = Path(run.out_dir)
    if resume and not out.is_dir():
        raise CheckpointError(f"no checkpoint at {out / CHECKPOINT_NAME} (no folder {out})")
    make_folder(out, "out_dir")
    with run_folder_lock(out):
        return _train(env, cfg, run, algorithm, env_spec, resume, overwrite, callback, command)


def _train(
    env: gym.Env,
    cfg: Any | None,
    run: RunConfig,
    algorithm: str,
    env_spec: dict[str, Any] | None,
    resume: bool,
    overwrite: bool,
    callback: Callable[[int, dict[str, Any], Any], None] | None,
    command: list[str] | None,
) -> TrainResult:
    """`train`'s body, with the run folder (if any) created and locked: open or resume the run,
    then per epoch collect, learn, log and checkpoint."""
    state = _Run(env, cfg, run, algorithm, env_spec)
    if not state.open(resume, overwrite, command):  # a resume with nothing left to train
        return TrainResult(state.agent, state.buffer, [], state.out, state.checkpoint_epoch or 0)
    state.start_clock()
    for epoch in range(state.start_epoch, state.cfg.epochs + 1):
        t0 = time.perf_counter()
        stats = state.collect(epoch)
        t1 = time.perf_counter()
        means = state.learn(epoch, stats)
        t2 = time.perf_counter()
        row = state.log(epoch, stats, means, collect_s=t1 - t0, update_s=t2 - t1)
        state.checkpoint(epoch, row)
        if callback is not None:
            callback(epoch, row, state.agent)
    return TrainResult(state.agent, state.buffer, state.metrics, state.out, state.cfg.epochs)


class _Run:
    """One run of `_train`: its agent, buffer, generator and folder, and the steps of Algorithm 2
    that `_train` calls in order (`open`, `start_clock`, then per epoch `collect`, `learn`, `log`,
    `checkpoint`)."""

    def __init__(
        self,
        env: gym.Env,
        cfg: Any | None,
        run: RunConfig,
        algorithm: str,
        env_spec: dict[str, Any] | None,
    ) -> None:
        config_cls, agent_cls = ALGORITHMS[algorithm]
        cfg = cfg if cfg is not None else config_cls()
        if run.threads is not None:
            torch.set_num_threads(run.threads)
        obs_dim = int(np.prod(env.observation_space.shape))
        act_dim = int(env.action_space.shape[0])
        steps = epoch_steps(cfg, env)
        on_policy = issubclass(agent_cls, OnPolicyAgent)
        # SAC's loop fields; a config without them (PPO, CMA-ES) has no warm-up and no replay
        n_updates = epoch_updates(cfg, steps)
        if env_spec is None:
            env_spec = {"id": env.spec.id if env.spec is not None else type(env.unwrapped).__name__}
        self.env, self.cfg, self.run, self.env_spec = env, cfg, run, env_spec
        self.act_dim, self.steps, self.on_policy = act_dim, steps, on_policy
        self.n_updates = n_updates
        self.learning_starts = getattr(cfg, "learning_starts", 0)
        self.batch_size = getattr(cfg, "batch_size", None)

        self.agent = agent_cls(obs_dim, act_dim, cfg, seed=run.seed, device=run.device)
        if on_policy:
            self.buffer = RolloutBuffer(obs_dim, act_dim, steps, device=run.device)
        else:
            grads = self.agent.uses_reward_grads
            if grads:
                enable_reward_gradient(env, self.agent.reward_grad_step_db)
            model_size = 0
            if self.agent.uses_slot_model:
                self.agent.slot_reward = SlotReward(env, self.agent.reward_grad_step_db)
                model_size = self.agent.slot_reward.size
            self.buffer = ReplayBuffer(
                obs_dim,
                act_dim,
                cfg.buffer_size,
                device=run.device,
                reward_grads=grads,
                slot_model=model_size,
            )
        # after the reward's gradient and the slot's model are switched on: the copies report them
        batched = getattr(cfg, "collect_batched", False)
        self.collect_env = batched_copies(env, cfg) if batched else None
        self.loop_generator = torch.Generator().manual_seed(
            int(np.random.SeedSequence([run.seed, 0x100F]).generate_state(1)[0])
        )
        self.meta = {
            "algorithm": algorithm,
            "hyperparameters": cfg.to_dict(),
            "env": env_spec,
            "obs_dim": obs_dim,
            "act_dim": act_dim,
            "seed": run.seed,
            "steps_per_epoch": steps,
            "updates_per_epoch": None if on_policy else n_updates,  # on-policy: the agent's choice
        }

        self.out = Path(run.out_dir) if run.out_dir is not None else None
        self.ckpt_path = self.out / CHECKPOINT_NAME if self.out is not None else None
        self.buffer_files = BufferFiles(self.ckpt_path) if self.ckpt_path is not None else None
        self.metrics_writer: MetricsWriter | None = None
        self.start_epoch, self.global_step, self.n_updates_done, self.wall_before = 1, 0, 0, 0.0
        self.checkpoint_epoch: int | None = None  # the epoch the checkpoint on disk holds
        self.metrics: list[dict[str, Any]] = []

    # ------------------------------------------------------------------ open or resume the run
    def open(self, resume: bool, overwrite: bool, command: list[str] | None) -> bool:
        """Resume from the folder's checkpoint, or start the run's files afresh (in memory: no
        files). False when a resume finds nothing left to train (every file left as it is)."""
        if resume:
            return self._resume(command)
        if self.out is not None:
            self._start_folder(overwrite, command)
        return True

    def _resume(self, command: list[str] | None) -> bool:
        out, ckpt_path, cfg = self.out, self.ckpt_path, self.cfg
        assert out is not None and ckpt_path is not None  # train() checked
        if not ckpt_path.exists() and (out / "run.json").exists():
            raise CheckpointError(
                f"no checkpoint at {ckpt_path}: the run in {out} stopped before writing its "
                "first one; start it afresh (--force)"
            )
        state = load_checkpoint(ckpt_path, buffer_rows=False)  # its rows once it fits the run
        done = int(state["epoch"])
        if cfg.epochs < done:
            raise ValueError(
                f"epochs: the run in {out} has done {done} epochs; epochs = {cfg.epochs} would "
                f"not continue it (give more than {done} to extend it)"
            )
        compare_meta(state["meta"], self.meta, ckpt_path, ALGORITHMS)
        read_run_json(out)
        _check_scenario_json(out, self.env_spec)
        metrics_path = out / "metrics.csv"
        kept_rows = MetricsWriter.check_for_resume(metrics_path, done)
        buffer_state = state["buffer"]
        if "chunks" in buffer_state and "rows" not in buffer_state:
            buffer_state = {**buffer_state, "rows": self.buffer_files.read(buffer_state)}
        try:
            self.agent.load_state_dict(state["agent"])
            self.buffer.load_state_dict(buffer_state)
            self.buffer_files.adopt(buffer_state)
        except (RuntimeError, ValueError, KeyError) as exc:
            raise CheckpointError(f"{ckpt_path} does not fit this run: {exc}") from exc
        self.checkpoint_epoch = done
        if cfg.epochs == done:  # nothing to train: leave every file as it is
            return False
        self.loop_generator.set_state(state["loop_generator"])
        set_global_rng_state(state["global_rng"])
        self.start_epoch = done + 1
        self.global_step = int(state["global_step"])
        self.n_updates_done = int(state["updates"])
        self.wall_before = float(state["wall_time_s"])
        self.metrics_writer = MetricsWriter(metrics_path)
        self.metrics_writer.keep_rows(kept_rows)
        _note_resume(out, self.start_epoch, cfg.epochs, self.run, command)
        return True

    def _start_folder(self, overwrite: bool, command: list[str] | None) -> None:
        out, ckpt_path = self.out, self.ckpt_path
        assert out is not None and ckpt_path is not None
        existing = [p for p in (ckpt_path, out / "metrics.csv") if p.exists()]
        if existing and not overwrite:
            raise FileExistsError(
                f"{out} already holds a run ({existing[0].name}); resume it (--resume) "
                "or overwrite it (--force)"
            )
        for p in existing:
            p.unlink()
        if buffer_dir(ckpt_path).is_dir():  # the overwritten run's buffer files
            shutil.rmtree(buffer_dir(ckpt_path))
        _write_run_json(out, self.meta, self.run, command)
        if self.env_spec.get("scenario") is not None:
            write_text_atomic(
                out / "scenario.json",
                to_json(self.env_spec["scenario"], indent=2, sort_keys=True) + "\n",
            )
        self.metrics_writer = MetricsWriter(out / "metrics.csv")

    def start_clock(self) -> None:
        """The progress line, the evaluation copy of the environment, and the wall clock."""
        run = self.run
        self.progress = Progress(self.cfg.epochs, self.start_epoch - 1, enabled=run.progress)
        self.eval_env = _eval_copy(self.env, self.env_spec) if run.eval_every else None
        self.eval_s_total = 0.0  # evaluation time is not training time (wall_time_s leaves it out)
        self.t_start = time.perf_counter()

    # ------------------------------------------------------------------ one epoch
    def act(self, obs: np.ndarray) -> np.ndarray:
        """The action of the next environment step, [A] for an observation [O] (or of the next
        steps of E batched copies, [E, A] for [E, O]): uniform random before learning starts."""
        n = 1 if obs.ndim == 1 else obs.shape[0]
        warm_up = self.global_step < self.learning_starts
        self.global_step += n
        if warm_up:
            shape = (self.act_dim,) if obs.ndim == 1 else (n, self.act_dim)
            return (torch.rand(shape, generator=self.loop_generator) * 2.0 - 1.0).numpy()
        return self.agent.act(obs).cpu().numpy()

    def collect(self, epoch: int) -> EpochStats:
        """The epoch's T environment steps (an on-policy buffer holds only this epoch's)."""
        if self.on_policy:
            self.buffer.clear()
        try:
            if self.collect_env is not None:
                return collect_epoch_batched(
                    self.collect_env, self.act, self.buffer, seed=self.run.seed, epoch=epoch
                )
            return collect_epoch(
                self.env, self.act, self.buffer, steps=self.steps, seed=self.run.seed, epoch=epoch
            )
        except TrainingDiverged as exc:
            raise self.diverged(exc, epoch, exc.detail) from exc

    def learn(self, epoch: int, stats: EpochStats) -> dict[str, float]:
        """K updates (off-policy) or one ``learn_epoch`` (on-policy), once learning has started;
        the means of what the agent reports (empty before)."""
        means: dict[str, float] = {}
        if self.global_step >= self.learning_starts:
            try:
                if self.on_policy:
                    rollout = self.buffer.rollout(stats.episode_ends, stats.reward_sum)
                    means, k_done = self.agent.learn_epoch(rollout)
                else:
                    means, k_done = run_updates(
                        self.agent, self.buffer, self.n_updates, self.batch_size
                    )
            except NonFiniteError as exc:
                where = f"update {getattr(exc, 'update', '?')}/{self.n_updates}"
                raise self.diverged(exc, epoch, where) from exc  # type: ignore[arg-type]
            self.n_updates_done += k_done
        return means

    def log(
        self,
        epoch: int,
        stats: EpochStats,
        means: dict[str, float],
        *,
        collect_s: float,
        update_s: float,
    ) -> dict[str, Any]:
        """The epoch's metrics row (with the periodic evaluation when due), written to
        metrics.csv and the progress line."""
        agent, run = self.agent, self.run
        row: dict[str, Any] = {
            "epoch": epoch,
            "env_steps": self.global_step,
            "updates": self.n_updates_done,
        }
        row.update(stats.summary())
        row["episodes"] = stats.episodes
        standing = agent.metrics_without_update() if not means else {}  # warm-up epochs
        for name in agent.metric_names:
            row[name] = means.get(name, standing.get(name, float("nan")))
        row["collect_s"] = collect_s
        row["update_s"] = update_s
        row["wall_time_s"] = (
            self.wall_before + (time.perf_counter() - self.t_start) - self.eval_s_total
        )
        if self.eval_env is not None:
            row.update(_periodic_eval(agent, self.eval_env, run, epoch, epoch == self.cfg.epochs))
            self.eval_s_total += row["eval_s"]
        self.metrics.append(row)
        if self.metrics_writer is not None:
            self.metrics_writer.write(row)
        self.progress.update(epoch, row)
        return row

    def checkpoint(self, epoch: int, row: dict[str, Any]) -> None:
        """Write checkpoint.pt when due (every ``checkpoint_every`` epochs and after the last)."""
        run = self.run
        last_epoch = epoch == self.cfg.epochs
        if self.ckpt_path is None or not (
            last_epoch or (run.checkpoint_every and epoch % run.checkpoint_every == 0)
        ):
            return
        buffer_state = self.buffer_files.write(self.buffer)  # the chunks whose rows changed
        save_checkpoint(
            self.ckpt_path,
            {
                "format": CHECKPOINT_FORMAT,
                "meta": self.meta,
                "epoch": epoch,
                "global_step": self.global_step,
                "updates": self.n_updates_done,
                "wall_time_s": row["wall_time_s"],
                "agent": self.agent.state_dict(),
                "buffer": buffer_state,
                "loop_generator": self.loop_generator.get_state(),
                "global_rng": global_rng_state(),
            },
        )
        self.buffer_files.prune()  # the replaced checkpoint's chunks, now that none names them
        self.checkpoint_epoch = epoch

    def diverged(self, exc: TrainingDiverged, epoch: int, where: str = "") -> TrainingDiverged:
        """The error with where it happened and what is left to resume from."""
        if self.ckpt_path is None:
            left = ""
        elif self.checkpoint_epoch is None:
            left = f"no checkpoint was written yet (the run stopped in epoch {epoch})"
        else:
            left = f"the last good checkpoint is {self.ckpt_path} (epoch {self.checkpoint_epoch})"
        detail = "; ".join(x for x in (where, left) if x)
        return TrainingDiverged(epoch, exc.name, exc.value, detail)


def _eval_copy(env: gym.Env, env_spec: dict[str, Any]) -> gym.Env:
    """A second environment like ``env`` for the periodic evaluation: rebuilt from ``env_spec``
    where it names a registered environment, else a deep copy."""
    if env_spec.get("id") == ENV_ID or env_spec.get("id") in gym.registry:
        return make_env(env_spec)
    return copy.deepcopy(env)


def _periodic_eval(
    agent: Any, env: gym.Env, run: RunConfig, epoch: int, last: bool
) -> dict[str, float]:
    """The eval_* columns of one epoch's row: `evaluate` of the deterministic policy when the
    epoch is due (``run.eval_every``, and the last epoch), NaN otherwise."""
    nan = float("nan")
    if not (last or epoch % run.eval_every == 0):
        keys = ("eval_return", "eval_sum_rate_mbps", "eval_sensing_ok_frac", "eval_s")
        return {k: nan for k in keys[:-1]} | {"eval_s": 0.0}
    t0 = time.perf_counter()
    res = evaluate(env, agent_policy(agent, env.action_space), run.eval_episodes, run.eval_seed)
    return {
        "eval_return": res["mean_return"],
        "eval_sum_rate_mbps": res["mean_sum_rate_mbps"],
        "eval_sensing_ok_frac": res["sensing_ok_frac"],
        "eval_s": time.perf_counter() - t0,
    }


def _write_run_json(out: Path, meta: dict, run: RunConfig, command: list[str] | None) -> None:
    data = {
        **meta,
        "run": asdict(run),
        "versions": _versions(),
        "command": command,
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "resumes": [],
    }
    write_text_atomic(out / "run.json", to_json(data, indent=2) + "\n")


def _note_resume(
    out: Path, start_epoch: int, epochs: int, run: RunConfig, command: list[str] | None
) -> None:
    """Record a resume in run.json: its settings become the run's (the epochs asked for, so a
    plain ``--resume`` continues to them; ``run``, so a copied folder names itself), and
    ``resumes`` keeps each call's from_epoch, epochs and command."""
    data = read_run_json(out)
    data["hyperparameters"] = {**data["hyperparameters"], "epochs": epochs}
    data["run"] = asdict(run)
    data.setdefault("resumes", []).append(
        {
            "at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "from_epoch": start_epoch,
            "epochs": epochs,
            "command": command,
        }
    )
    write_text_atomic(out / "run.json", to_json(data, indent=2) + "\n")


def _check_scenario_json(out: Path, env_spec: dict[str, Any]) -> None:
    """On resume: the folder's scenario.json must hold the run's scenario (run.json's); a
    missing, unreadable or different one is reported, naming the file."""
    scenario = env_spec.get("scenario")
    if scenario is None:
        return
    path = out / "scenario.json"
    fix = "it should hold run.json's env.scenario; restore it from a copy of the run"
    saved = read_json_file(path, "", fix)
    from maisac.config import ScenarioConfig

    try:  # fields added since the file was written: `ScenarioConfig.from_saved`
        saved = ScenarioConfig.from_saved(saved).to_dict()
        scenario = ScenarioConfig.from_dict(scenario).to_dict()
    except (ValueError, TypeError) as exc:
        raise RunFolderError(f"{path} is damaged ({exc}); {fix}") from exc
    diffs = sorted(k for k in set(saved) | set(scenario) if saved.get(k) != scenario.get(k))
    if diffs:
        raise RunFolderError(
            f"{path} differs from the run's scenario in {', '.join(diffs[:5])}"
            f"{' ...' if len(diffs) > 5 else ''}; {fix}"
        )


def load_agent(run: str | os.PathLike) -> tuple[Any, dict[str, Any], Path]:
    """The trained agent of a run folder (its checkpoint.pt) or of a checkpoint file.

    Returns (agent, checkpoint state, checkpoint path); the environment to use is
    ``make_env(state["meta"]["env"])``. A damaged checkpoint or an agent that does not load
    raises `CheckpointError`.
    """
    path = Path(run)
    ckpt_path = path / CHECKPOINT_NAME if path.is_dir() else path
    state = load_checkpoint(ckpt_path, buffer_rows=False)  # the agent only
    meta = state["meta"]
    config_cls, agent_cls = ALGORITHMS[meta["algorithm"]]
    cfg = config_cls.from_dict(meta["hyperparameters"])
    agent = agent_cls(meta["obs_dim"], meta["act_dim"], cfg, seed=meta["seed"])
    try:
        agent.load_state_dict(state["agent"])
    except (RuntimeError, KeyError) as exc:
        raise CheckpointError(f"{ckpt_path}: the agent does not load: {exc}") from exc
    return agent, state, ckpt_path


# ----------------------------------------------------------------------------- evaluation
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
        venv = MAISACVectorEnv(episodes, env.unwrapped.config, dtype=env.unwrapped.core.dtype)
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
