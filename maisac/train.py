"""The training loop of Algorithm 2: a run's folder, its epochs, metrics, checkpoints and resume.

Algorithm 2, for epoch e = 1 .. N_epoch: play the epoch's episodes from fresh resets storing
(s, a, r, s', d) in the replay buffer (`maisac.collect.Collector`), then run K training
iterations (``update``). It works on the maisac environment and on any gymnasium environment
with a bounded Box action space; the agent acts in [-1, 1]^dim(A) and
`maisac.tasks.to_env_action` maps that box onto the environment's bounds.

Reproducibility: the agent's weights and policy noise come from its own ``torch.Generator``
(seeded from ``RunConfig.seed``), warm-up actions from the loop's generator, and episode i of
epoch e is reset with `maisac.tasks.episode_seed` (seed, e, i); nothing depends on the
environment's internal random state across epochs. A checkpoint (written atomically at the end of
an epoch) holds the networks, optimisers, alpha, replay buffer, every generator and the global
torch/numpy/python RNG states, and the epoch counter, so a resumed run finishes with the same
parameters, bit for bit, as an uninterrupted run with the same seed and thread count.

Every learner of `maisac.presets.ALGORITHMS` runs here through the interface of `maisac.agent`:
an `OffPolicyAgent` (SAC, DDPG) gets the replay buffer and K ``update(batch)`` calls per epoch
(and, with ``reward_grad_actor``, the slot's reward model `maisac.tasks.SlotReward` at
construction), an `OnPolicyAgent` (PPO, CMA-ES) a `RolloutBuffer` of just the epoch's
transitions and one ``learn_epoch(rollout)`` call.

`_train` reads top to bottom: open or resume the run (`_Run.open`), then per epoch collect,
learn, log (metrics row, periodic evaluation, progress) and checkpoint. The checkpoint file and
the RNG states it carries live in `maisac.checkpoint`, the metrics (`EpochStats`, metrics.csv,
the progress line) in `maisac.metrics`, evaluation in `maisac.evaluation`.

Stopping: `train` given a `StopRequest` (``maisac train`` sets one on SIGINT and SIGTERM,
`stop_on_signals`) ends after the epoch in progress with that epoch's checkpoint, so that
metrics.csv and the checkpoint agree and a resume trains no epoch twice.

Files in a run folder: ``run.json`` (algorithm, preset, hyperparameters, run settings,
environment and scenario, versions, command), ``scenario.json`` (maisac only, loadable by
``--scenario``), ``metrics.csv`` (one row per epoch, written as it ends), ``checkpoint.pt`` (the
latest) and ``checkpoint.buffer/`` (its replay buffer's rows, `maisac.checkpoint.BufferFiles`).
"""

from __future__ import annotations

import contextlib
import os
import platform
import shutil
import signal
import threading
import time
from collections.abc import Callable, Iterator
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
from maisac.collect import Collector, TrainingDiverged
from maisac.evaluation import EVAL_COLUMNS, evaluation_columns, evaluation_copy
from maisac.metrics import EpochStats, MetricsWriter, Progress
from maisac.nets import NonFiniteError
from maisac.presets import ALGORITHMS
from maisac.runfolder import (
    LOCK_NAME,
    RunFolderError,
    make_folder,
    read_json_file,
    read_run_json,
    run_folder_lock,
    to_json,
    write_text_atomic,
)
from maisac.tasks import SlotReward, check_device, check_spaces, episode_length

__all__ = [
    "RunConfig",
    "TrainResult",
    "train",
    "run_updates",
    "epoch_steps",
    "epoch_updates",
    "StopRequest",
    "Interrupted",
    "stop_on_signals",
]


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


@dataclass
class TrainResult:
    """What `train` returns: the trained agent, its buffer, every epoch's metrics."""

    agent: Any
    buffer: ReplayBuffer
    metrics: list[dict[str, Any]] = field(default_factory=list)
    out_dir: Path | None = None
    epochs_done: int = 0
    stopped: int | None = None
    """The signal (`StopRequest`) that stopped the run after epoch ``epochs_done``, before the
    epochs asked for; None: the run trained every epoch asked for (or had none left)."""


# ----------------------------------------------------------------------------- stopping
class Interrupted(KeyboardInterrupt):
    """A second SIGINT or SIGTERM while `stop_on_signals` waits for an epoch to end: the run stops
    at once (``signum``: the signal). The checkpoint on disk stays the last one written whole."""

    def __init__(self, signum: int) -> None:
        super().__init__(f"signal {signum}")
        self.signum = signum


@dataclass
class StopRequest:
    """Asks `train` to stop: set ``signum`` and the run ends after the epoch in progress, writing
    that epoch's checkpoint (whatever ``checkpoint_every`` says), so that a resume trains none
    of the epochs metrics.csv shows again. `stop_on_signals` sets it on SIGINT and SIGTERM."""

    signum: int | None = None

    def __bool__(self) -> bool:
        return self.signum is not None


def signal_name(signum: int) -> str:
    """``SIGTERM`` for 15 (the number where it has no name)."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def _ignored(signum: int) -> bool:
    return signal.getsignal(signum) is signal.SIG_IGN


@contextlib.contextmanager
def stop_on_signals(
    signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM), what: str = "maisac train"
) -> Iterator[StopRequest]:
    """While the block runs, the first of ``signals`` sets the yielded `StopRequest` (and says so
    in one line on stderr) instead of stopping the process: `train` given it ends after the
    epoch in progress with that epoch's checkpoint. A second one raises `Interrupted` at once.
    The previous handlers come back after the block. Off the main thread (where Python cannot
    set handlers) the request is never set and the signals do what they did; an ignored signal
    stays ignored."""
    request = StopRequest()
    if threading.current_thread() is not threading.main_thread():
        yield request
        return

    def handler(signum: int, frame: Any) -> None:
        if request.signum is not None:
            raise Interrupted(signum)
        request.signum = signum
        # os.write, not print: the handler may run in the middle of a print to stderr (and
        # on a terminal, in the middle of the progress line)
        line = (
            f"{what}: {signal_name(signum)}: finishing the epoch in progress, then writing its "
            "checkpoint (a second signal stops at once)\n"
        )
        if os.isatty(2):
            line = "\n" + line
        with contextlib.suppress(OSError):
            os.write(2, line.encode())

    # a signal ignored (a job started in the background without job control ignores SIGINT)
    # stays ignored
    previous = {s: signal.signal(s, handler) for s in signals if not _ignored(s)}
    try:
        yield request
    finally:
        for s, old in previous.items():
            signal.signal(s, old if old is not None else signal.SIG_DFL)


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
    for k in range(n_updates):
        try:
            out = agent.update(buffer.sample(batch_size, agent.generator))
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
    preset: str | None = None,
    env_spec: dict[str, Any] | None = None,
    resume: bool = False,
    overwrite: bool = False,
    callback: Callable[[int, dict[str, Any], Any], None] | None = None,
    command: list[str] | None = None,
    stop: StopRequest | None = None,
) -> TrainResult:
    """Train ``algorithm`` on ``env`` by Algorithm 2; returns the agent and the metrics.

    Inputs
        env : a gymnasium env with a bounded 1-D Box action space (flattened Box observations)
        cfg : the algorithm's hyperparameters (`maisac.sac.SACConfig` for "sac"); None: its
            defaults. `maisac.presets.learner_config` resolves them from a preset.
        run : seed, output folder, checkpoint period, device, threads, progress
        preset : the name of the preset ``cfg`` came from (`maisac.presets.PRESETS`), recorded
            in run.json; None: none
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
        stop : once set (`StopRequest`, `stop_on_signals`), the run ends after the epoch in
            progress, writing that epoch's checkpoint, and returns with ``stopped`` set (a
            resumed run asked to stop before its first epoch ends at once, its checkpoint as it
            was)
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
        return _train(
            env, cfg, run, (algorithm, preset), env_spec, resume, overwrite, callback, command, stop
        )
    out = Path(run.out_dir)
    if resume and not out.is_dir():
        raise CheckpointError(f"no checkpoint at {out / CHECKPOINT_NAME} (no folder {out})")
    make_folder(out, "out_dir")
    with run_folder_lock(out):
        return _train(
            env, cfg, run, (algorithm, preset), env_spec, resume, overwrite, callback, command, stop
        )


def _train(
    env: gym.Env,
    cfg: Any | None,
    run: RunConfig,
    learner: tuple[str, str | None],
    env_spec: dict[str, Any] | None,
    resume: bool,
    overwrite: bool,
    callback: Callable[[int, dict[str, Any], Any], None] | None,
    command: list[str] | None,
    stop: StopRequest | None = None,
) -> TrainResult:
    """`train`'s body, with the run folder (if any) created and locked: open or resume the run,
    then per epoch collect, learn, log and checkpoint (and stop early when ``stop`` is set)."""
    state = _Run(env, cfg, run, learner, env_spec)
    if not state.open(resume, overwrite, command):  # a resume with nothing left to train
        return TrainResult(state.agent, state.buffer, [], state.out, state.checkpoint_epoch or 0)
    state.start_clock()
    for epoch in range(state.start_epoch, state.cfg.epochs + 1):
        if stop and state.checkpoint_epoch == epoch - 1:  # asked before this call's first epoch
            return TrainResult(
                state.agent, state.buffer, state.metrics, state.out, epoch - 1, stop.signum
            )
        t0 = time.perf_counter()
        stats = state.collect(epoch)
        t1 = time.perf_counter()
        means = state.learn(epoch, stats)
        t2 = time.perf_counter()
        row = state.log(epoch, stats, means, collect_s=t1 - t0, update_s=t2 - t1)
        state.checkpoint(epoch, row)
        if callback is not None:
            callback(epoch, row, state.agent)
        if stop and epoch < state.cfg.epochs:  # the epoch in progress is done: stop at it
            state.checkpoint(epoch, row, force=True)
            return TrainResult(
                state.agent, state.buffer, state.metrics, state.out, epoch, stop.signum
            )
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
        learner: tuple[str, str | None],
        env_spec: dict[str, Any] | None,
    ) -> None:
        algorithm, preset = learner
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

        if on_policy:
            self.agent = agent_cls(obs_dim, act_dim, cfg, seed=run.seed, device=run.device)
            self.buffer = RolloutBuffer(obs_dim, act_dim, steps, device=run.device)
        else:
            step_db = agent_cls.slot_reward_step_db(cfg)
            slot_reward = SlotReward(env, step_db) if step_db is not None else None
            self.agent = agent_cls(
                obs_dim, act_dim, cfg, seed=run.seed, device=run.device, slot_reward=slot_reward
            )
            model_size = 0 if slot_reward is None else slot_reward.size
            self.buffer = ReplayBuffer(
                obs_dim, act_dim, cfg.buffer_size, device=run.device, slot_model=model_size
            )
        self.collector = Collector(
            env,
            int(getattr(cfg, "episodes_per_epoch", 1)),
            steps,
            int(getattr(cfg, "epochs_per_wave", 1)),
        )
        self.loop_generator = torch.Generator().manual_seed(
            int(np.random.SeedSequence([run.seed, 0x100F]).generate_state(1)[0])
        )
        self.meta = {
            "algorithm": algorithm,
            "preset": preset,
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
        kept_rows = MetricsWriter.check_for_resume(metrics_path, done, state.get("metrics_row"))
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
        others = sorted(p.name for p in out.iterdir() if p.name != LOCK_NAME)
        if others and not existing and not (out / "run.json").exists():
            shown = ", ".join(others[:3]) + (" ..." if len(others) > 3 else "")
            raise FileExistsError(
                f"{out} is not empty and holds no run ({shown}); train into an empty folder "
                "or into a run's own (--resume, --force)"
            )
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
                fsync=True,
            )
        self.metrics_writer = MetricsWriter(out / "metrics.csv")

    def start_clock(self) -> None:
        """The progress line, the evaluation copy of the environment, and the wall clock."""
        run = self.run
        self.progress = Progress(self.cfg.epochs, self.start_epoch - 1, enabled=run.progress)
        self.eval_env = evaluation_copy(self.env, self.env_spec) if run.eval_every else None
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
            u = torch.rand(shape, generator=self.loop_generator, device="cpu")
            return (u * 2.0 - 1.0).numpy()
        return self.agent.act(obs).cpu().numpy()

    def collect(self, epoch: int) -> EpochStats:
        """The epoch's T environment steps (an on-policy buffer holds only this epoch's)."""
        if self.on_policy:
            self.buffer.clear()
        try:
            return self.collector.collect(
                self.act, self.buffer, seed=self.run.seed, epoch=epoch, last_epoch=self.cfg.epochs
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
            if epoch == self.cfg.epochs or epoch % run.eval_every == 0:
                evaluated = evaluation_columns(
                    agent, self.eval_env, run.eval_episodes, run.eval_seed
                )
                row.update(evaluated)
            else:
                row.update({k: float("nan") for k in EVAL_COLUMNS[:-1]} | {"eval_s": 0.0})
            self.eval_s_total += row["eval_s"]
        self.metrics.append(row)
        if self.metrics_writer is not None:
            self.metrics_writer.write(row)
        self.progress.update(epoch, row)
        return row

    def checkpoint(self, epoch: int, row: dict[str, Any], force: bool = False) -> None:
        """Write checkpoint.pt when due (every ``checkpoint_every`` epochs and after the last), or
        when ``force``d (a run asked to stop), unless it holds this epoch already. metrics.csv is
        synced to disk first, so that a checkpoint never outlives the rows it stands for."""
        run = self.run
        every = run.checkpoint_every
        due = epoch == self.cfg.epochs or (every and epoch % every == 0)
        if self.ckpt_path is None or not (due or force) or self.checkpoint_epoch == epoch:
            return
        if self.metrics_writer is not None:
            self.metrics_writer.sync()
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
                "metrics_row": self.metrics_writer.format_row(row) if self.metrics_writer else None,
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


def _write_run_json(out: Path, meta: dict, run: RunConfig, command: list[str] | None) -> None:
    data = {
        **meta,
        "run": asdict(run),
        "versions": _versions(),
        "command": command,
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "resumes": [],
    }
    write_text_atomic(out / "run.json", to_json(data, indent=2) + "\n", fsync=True)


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
    write_text_atomic(out / "run.json", to_json(data, indent=2) + "\n", fsync=True)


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
