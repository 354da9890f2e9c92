"""Algorithm 2 loop: smoke runs, metrics, determinism, checkpoints, resume equality (after an
exception and after a SIGKILL), damaged and mismatched checkpoints, the NaN guard."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest
import torch
from helpers import SMALL, CrashAt

import maisac.sac
from maisac.agent import OnPolicyAgent
from maisac.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from maisac.collect import Collector, TrainingDiverged
from maisac.evaluation import agent_policy, evaluate
from maisac.sac import SACConfig
from maisac.tasks import episode_seed, to_env_action
from maisac.train import RunConfig, train


def pendulum():
    return gym.make("Pendulum-v1")


class InfoEnv(gym.Env):
    """A 6-step toy task reporting maisac's info keys: sum rate = 10 (1 + a_0), target 0 sensed
    when a_1 > 0, target 1 always."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    action_space = gym.spaces.Box(-2.0, 2.0, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.np_random.uniform(-1, 1, 3).astype(np.float32), {}

    def step(self, action):
        self.t += 1
        obs = self.np_random.uniform(-1, 1, 3).astype(np.float32)
        info = {
            "sum_rate_mbps": 10.0 * (1.0 + float(action[0])),
            "sensing_ok": np.array([action[1] > 0, True]),
        }
        return obs, -float(np.sum(action**2)), False, self.t >= 6, info


def params(result):
    return result.agent.parameters_vector()


# ----------------------------------------------------------------------------- smoke and metrics
def test_smoke_run_on_pendulum_writes_metrics_and_run_files(tmp_path):
    res = train(pendulum(), SACConfig(**SMALL), RunConfig(seed=0, out_dir=str(tmp_path)))
    assert [r["epoch"] for r in res.metrics] == [1, 2, 3, 4, 5]
    assert res.metrics[0]["updates"] == 0  # 8 steps < 10 warm-up steps: no update yet
    assert res.metrics[1]["updates"] == 8 and res.metrics[-1]["env_steps"] == 40
    assert all(np.isfinite(res.metrics[-1][k]) for k in ("critic_loss", "actor_loss", "alpha"))
    with open(tmp_path / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 5
    for col in ("cumulative_reward", "mean_sum_rate_mbps", "sensing_ok_frac", "alpha"):
        assert col in rows[0]
    for col in ("critic_loss", "actor_loss", "alpha_loss", "wall_time_s"):
        assert col in rows[0]
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["hyperparameters"]["lr"] == 1e-4 and run["hyperparameters"]["hidden"] == [16, 16]
    assert run["env"] == {"id": "Pendulum-v1"} and run["seed"] == 0
    assert run["obs_dim"] == 3 and run["act_dim"] == 1 and "torch" in run["versions"]
    assert load_checkpoint(tmp_path / "checkpoint.pt")["epoch"] == 5


def test_epoch_metrics_of_rate_and_sensing():
    env = InfoEnv()
    actions = iter([np.array([0.0, 1.0]), np.array([1.0, -1.0])] * 6)
    stats = Collector(env, 1, 12).collect(lambda obs: next(actions), None, seed=0, epoch=1)
    s = stats.summary()
    assert stats.steps == 12 and stats.episodes == 2
    # env actions: [-2,2] box: agent 0 -> 0, 1 -> 2: rates 10 and 30, sensing (ok, ok), (no, ok)
    assert s["mean_sum_rate_mbps"] == pytest.approx(20.0)
    assert s["sensing_ok_frac"] == pytest.approx(0.75)
    assert s["sensing_all_ok_frac"] == pytest.approx(0.5)
    assert s["cumulative_reward"] == pytest.approx(-6 * 4.0 - 6 * 8.0)


def test_to_env_action_maps_the_unit_box_onto_the_bounds():
    space = gym.spaces.Box(np.array([-2, 0], np.float32), np.array([2, 10], np.float32))
    out = to_env_action(np.array([[-1.0, -1.0], [0.0, 0.5], [1.0, 1.0]]), space)
    np.testing.assert_allclose(out, [[-2, 0], [0, 7.5], [2, 10]])
    assert out.dtype == np.float32
    with pytest.raises(ValueError, match="bounded"):
        to_env_action(np.zeros(1), gym.spaces.Box(-np.inf, np.inf, (1,)))


def test_episode_seeds_differ_between_epochs_and_episodes():
    seeds = {episode_seed(0, e, i) for e in range(1, 50) for i in range(3)}
    assert len(seeds) == 49 * 3
    assert episode_seed(1, 1, 0) != episode_seed(0, 1, 0)


def test_an_episode_that_ends_inside_an_epoch_is_followed_by_a_reset():
    cfg = SACConfig(**{**SMALL, "steps_per_epoch": 15, "epochs": 2})
    res = train(InfoEnv(), cfg, RunConfig(seed=0))
    assert [r["episodes"] for r in res.metrics] == [2, 2]  # 6 + 6 + 3 (cut, bootstrapped)
    assert len(res.buffer) == 30 and res.buffer.terminated[:30].sum() == 0


def test_episodes_per_epoch_plays_that_many_fresh_episodes_before_one_episodes_updates():
    """episodes_per_epoch = 3 on 6-step episodes: 18 steps an epoch, three episodes from their
    own reset seeds (the same as one-episode epochs' first, then the next `episode_seed`s), and
    K = 6 updates (one episode's steps) unless updates_per_epoch says otherwise."""
    small = {k: v for k, v in SMALL.items() if k not in ("steps_per_epoch", "updates_per_epoch")}
    cfg = SACConfig(**{**small, "episodes_per_epoch": 3, "epochs": 2, "learning_starts": 0})
    seeds: list[int] = []

    class Seeds(InfoEnv):
        config = type("Config", (), {"episode_slots": 6})()  # the length `train` reads

        def reset(self, *, seed=None, options=None):
            seeds.append(seed)
            return super().reset(seed=seed, options=options)

    res = train(Seeds(), cfg, RunConfig(seed=4))
    assert [r["episodes"] for r in res.metrics] == [3, 3]
    assert [r["env_steps"] for r in res.metrics] == [18, 36]
    assert [r["updates"] for r in res.metrics] == [6, 12]
    assert seeds == [episode_seed(4, e, i) for e in (1, 2) for i in range(3)]
    assert len(res.buffer) == 36
    res = train(Seeds(), SACConfig(**{**cfg.to_dict(), "updates_per_epoch": 2}), RunConfig())
    assert [r["updates"] for r in res.metrics] == [2, 4]


def test_episodes_per_epoch_with_steps_per_epoch_is_refused_naming_both():
    cfg = SACConfig(**{**SMALL, "episodes_per_epoch": 2})
    with pytest.raises(ValueError, match="steps_per_epoch.*episodes_per_epoch"):
        train(InfoEnv(), cfg, RunConfig())
    with pytest.raises(ValueError, match="episodes_per_epoch"):
        SACConfig(episodes_per_epoch=0)


def test_a_wave_of_epochs_plays_their_episodes_with_their_seeds_at_its_first_epoch():
    """epochs_per_wave = 2 on a one-copy environment: epochs 1, 3 and 5 play their own episodes
    and the next epoch's (the seeds of one-epoch waves, in the same order), epochs 2 and 4 play
    none and only update; the last wave is cut at the run's end."""
    small = {k: v for k, v in SMALL.items() if k not in ("steps_per_epoch", "updates_per_epoch")}
    cfg = SACConfig(
        **{**small, "episodes_per_epoch": 3, "epochs": 5, "learning_starts": 0,
           "epochs_per_wave": 2}
    )  # fmt: skip
    seeds: list[int] = []

    class Seeds(InfoEnv):
        config = type("Config", (), {"episode_slots": 6})()

        def reset(self, *, seed=None, options=None):
            seeds.append(seed)
            return super().reset(seed=seed, options=options)

    res = train(Seeds(), cfg, RunConfig(seed=4))
    assert [r["episodes"] for r in res.metrics] == [6, 0, 6, 0, 3]
    assert [r["env_steps"] for r in res.metrics] == [36, 36, 72, 72, 90]
    assert [r["updates"] for r in res.metrics] == [6, 12, 18, 24, 30]  # K every epoch
    assert seeds == [episode_seed(4, e, i) for e in range(1, 6) for i in range(3)]
    with pytest.raises(ValueError, match="epochs_per_wave"):
        SACConfig(epochs_per_wave=0)
    with pytest.raises(ValueError, match="epochs_per_wave"):
        SACConfig(**{**SMALL, "epochs_per_wave": 2})  # SMALL cuts epochs by steps_per_epoch


def test_a_wave_of_maisac_epochs_stores_what_its_epochs_would_and_resumes_exactly(tmp_path):
    """On maisac's environment a wave of 2 epochs is one vector environment of 6 copies. Under
    one fixed action its buffer equals the one-epoch waves' (the same episodes, in the same
    order, to the rounding of batched products); a run resumed mid-wave equals the run trained
    straight through."""
    from maisac.buffers import ReplayBuffer
    from maisac.config import ScenarioConfig
    from maisac.env import MAISACEnv

    scenario = ScenarioConfig(episode_slots=5)
    assert Collector(MAISACEnv(scenario), 3, 15, 2).copies.num_envs == 6
    with pytest.raises(ValueError, match="epochs_per_wave"):
        Collector(MAISACEnv(scenario), 3, 10, 2)  # an epoch cut inside an episode
    zero = np.zeros((1, MAISACEnv(scenario).action_space.shape[0]), np.float32)
    bufs = []
    for wave in (1, 2):
        env = MAISACEnv(scenario)
        buf = ReplayBuffer(env.observation_space.shape[0], zero.shape[1], 100, slot_model=0)
        collector = Collector(env, 3, 15, wave)
        for epoch in (1, 2, 3):
            collector.collect(
                lambda obs: zero.repeat(len(obs), 0), buf, seed=0, epoch=epoch, last_epoch=3
            )
        bufs.append(buf)
    assert len(bufs[0]) == len(bufs[1]) == 45
    torch.testing.assert_close(bufs[0].obs[:45], bufs[1].obs[:45], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(bufs[0].rewards[:45], bufs[1].rewards[:45], rtol=1e-5, atol=1e-5)
    straight = train(
        MAISACEnv(scenario),
        _batched_sac(epochs=3, epochs_per_wave=2),
        RunConfig(out_dir=str(tmp_path / "a")),
    )
    assert [r["episodes"] for r in straight.metrics] == [6, 0, 3]
    from maisac.train import StopRequest

    stop = StopRequest()

    def stop_after_one(epoch, row, agent):
        stop.signum = signal.SIGTERM

    part = RunConfig(out_dir=str(tmp_path / "b"))
    cfg = _batched_sac(epochs=3, epochs_per_wave=2)
    stopped = train(MAISACEnv(scenario), cfg, part, callback=stop_after_one, stop=stop)
    assert stopped.epochs_done == 1  # inside the wave of epochs 1-2
    resumed = train(MAISACEnv(scenario), cfg, part, resume=True)
    assert [r["episodes"] for r in resumed.metrics] == [0, 3]
    assert torch.equal(params(straight), params(resumed))


def test_the_maisac_preset_sets_four_episodes_an_epoch_where_the_learner_has_the_field():
    from maisac.presets import learner_config, task_preset

    assert task_preset("maisac/MAISAC-v0") == "maisac" and task_preset("Pendulum-v1") is None
    assert learner_config("sac", "maisac").episodes_per_epoch == 4
    assert learner_config("sac", "maisac").policy_delay == 2
    assert learner_config("sac").policy_delay == 1  # plain SAC: the policy at every update
    assert learner_config("ddpg", "maisac").episodes_per_epoch == 4
    assert not hasattr(learner_config("ppo", "maisac"), "episodes_per_epoch")
    assert learner_config("ppo", "maisac").gamma == 0.9
    assert learner_config("sac").episodes_per_epoch == 1  # plain SAC: the paper's one


def _batched_sac(**over):
    """SAC at the maisac preset (the slot's model in the policy loss), small networks, three
    episodes an epoch (played at once on a bare maisac environment), each epoch its own
    (``epochs_per_wave`` 1: the preset's waves have their own tests)."""
    from maisac.presets import learner_config

    small = {k: v for k, v in SMALL.items() if k not in ("steps_per_epoch", "updates_per_epoch")}
    return learner_config(
        "sac",
        "maisac",
        small,
        {"episodes_per_epoch": 3, "learning_starts": 0, "epochs_per_wave": 1, **over},
    )


def test_an_epoch_of_maisac_episodes_is_stored_as_each_episodes_own_environment_replays_it():
    """Three 5-slot episodes an epoch played at once: the buffer holds them episode by episode,
    and replaying each one's stored actions in a fresh MAISACEnv reset with its `episode_seed`
    gives back its stored observations, rewards, next observations and slot models: real
    (s, a, r, s') transitions."""
    from maisac.config import ScenarioConfig
    from maisac.env import MAISACEnv

    scenario = ScenarioConfig(episode_slots=5)
    cfg = _batched_sac(epochs=2)
    res = train(MAISACEnv(scenario), cfg, RunConfig(seed=3))
    assert [r["episodes"] for r in res.metrics] == [3, 3]
    assert [r["env_steps"] for r in res.metrics] == [15, 30]
    assert [r["updates"] for r in res.metrics] == [5, 10]  # K: one episode's steps
    buf = res.buffer
    assert len(buf) == 30 and buf.terminated[:30].sum() == 0
    rows = buf._split(buf.rows[:30])
    for epoch in (1, 2):
        for episode in range(3):
            env = MAISACEnv(scenario)
            first = 15 * (epoch - 1) + 5 * episode
            obs, _ = env.reset(seed=episode_seed(3, epoch, episode))
            np.testing.assert_allclose(rows.obs[first].numpy(), obs, rtol=1e-5, atol=1e-6)
            for t in range(5):
                i = first + t
                action = rows.actions[i].numpy()
                obs, reward, term, trunc, info = env.step(to_env_action(action, env.action_space))
                assert not term and trunc == (t == 4)
                np.testing.assert_allclose(rows.next_obs[i].numpy(), obs, rtol=1e-5, atol=1e-6)
                if t < 4:
                    assert torch.equal(rows.obs[i + 1], rows.next_obs[i])
                assert rows.rewards[i].item() == pytest.approx(reward, rel=1e-5, abs=1e-5)
                stored = rows.slot_models[i].numpy()
                np.testing.assert_allclose(stored, info["slot_model"], rtol=1e-5, atol=1e-6)


def test_batched_epochs_play_the_one_by_one_episodes_and_resume_exactly(tmp_path):
    """A wrapped maisac environment plays its epochs one copy at a time: the same layouts as the
    bare one's batched epochs (the first observations of its episodes agree) and other actions
    (another noise stream); a batched run resumed after epoch 2 equals the run trained
    straight through."""
    from maisac.collect import Collector, _Copies, _OneCopy
    from maisac.config import ScenarioConfig
    from maisac.env import MAISACEnv

    scenario = ScenarioConfig(episode_slots=5)
    wrapped = gym.wrappers.TransformReward(MAISACEnv(scenario), lambda r: r)
    assert isinstance(Collector(wrapped, 3, 15).copies, _OneCopy)
    assert isinstance(Collector(MAISACEnv(scenario), 3, 15).copies, _Copies)
    assert isinstance(Collector(MAISACEnv(scenario), 3, 10).copies, _OneCopy)  # a cut epoch
    assert isinstance(Collector(pendulum(), 3, 600).copies, _OneCopy)
    one_by_one = train(wrapped, _batched_sac(epochs=3), RunConfig())
    batched = train(MAISACEnv(scenario), _batched_sac(epochs=3), RunConfig())
    starts = torch.arange(0, 45, 5)
    assert torch.allclose(one_by_one.buffer.obs[starts], batched.buffer.obs[starts], atol=1e-6)
    assert not torch.equal(one_by_one.buffer.actions[:45], batched.buffer.actions[:45])
    straight = train(
        MAISACEnv(scenario), _batched_sac(epochs=3), RunConfig(out_dir=str(tmp_path / "a"))
    )
    part = RunConfig(out_dir=str(tmp_path / "b"))
    train(MAISACEnv(scenario), _batched_sac(epochs=2), part)
    resumed = train(MAISACEnv(scenario), _batched_sac(epochs=3), part, resume=True)
    assert torch.equal(params(straight), params(resumed))
    assert [r["cumulative_reward"] for r in straight.metrics[2:]] == [
        r["cumulative_reward"] for r in resumed.metrics
    ]


# ----------------------------------------------------------------------------- determinism
def test_same_seed_same_run_other_seed_other_run():
    cfg = SACConfig(**{**SMALL, "epochs": 3})
    a, b = (train(pendulum(), cfg, RunConfig(seed=1)) for _ in range(2))
    c = train(pendulum(), cfg, RunConfig(seed=2))
    assert torch.equal(params(a), params(b))
    assert [r["cumulative_reward"] for r in a.metrics] == [
        r["cumulative_reward"] for r in b.metrics
    ]
    assert not torch.equal(params(a), params(c))


def test_evaluate_is_deterministic_and_shares_episodes_across_policies():
    res = train(pendulum(), SACConfig(**{**SMALL, "epochs": 2}), RunConfig(seed=0))
    env = pendulum()
    policy = agent_policy(res.agent, env.action_space)
    e1, e2 = evaluate(env, policy, 2, seed=5), evaluate(env, policy, 2, seed=5)
    assert e1["returns"] == e2["returns"] and e1["steps"] == 400
    zero = evaluate(env, lambda obs, e: np.zeros(1, np.float32), 2, seed=5)
    first_obs = [env.reset(seed=5 + i)[0] for i in range(2)]
    assert zero["returns"] != e1["returns"] and len(first_obs) == 2


# ----------------------------------------------------------------------------- resume
def test_resume_after_a_crash_mid_epoch_equals_an_uninterrupted_run(tmp_path):
    cfg = SACConfig(**SMALL)
    full = train(pendulum(), cfg, RunConfig(seed=3, out_dir=str(tmp_path / "full")))

    run = RunConfig(seed=3, out_dir=str(tmp_path / "cut"), checkpoint_every=2)
    with pytest.raises(KeyboardInterrupt):  # stops in epoch 4, step 4: checkpoint is epoch 2
        train(CrashAt(pendulum(), 3 * 8 + 4), cfg, run)
    assert load_checkpoint(tmp_path / "cut" / "checkpoint.pt")["epoch"] == 2
    resumed = train(pendulum(), cfg, run, resume=True)

    assert torch.equal(params(resumed), params(full))
    assert torch.equal(resumed.buffer.obs[:40], full.buffer.obs[:40])
    with open(tmp_path / "cut" / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    with open(tmp_path / "full" / "metrics.csv", newline="") as fh:
        full_rows = list(csv.DictReader(fh))
    assert [r["epoch"] for r in rows] == ["1", "2", "3", "4", "5"]  # epoch 3 written once
    for r, f in zip(rows, full_rows, strict=True):
        assert r["cumulative_reward"] == f["cumulative_reward"]
        assert r["critic_loss"] == f["critic_loss"]
    assert json.loads((tmp_path / "cut" / "run.json").read_text())["resumes"][0]["from_epoch"] == 3


_KILL_SCRIPT = textwrap.dedent(
    """
    import json, os, signal, sys
    import gymnasium as gym
    from maisac.sac import SACConfig
    from maisac.train import RunConfig, train

    class KillAt(gym.Wrapper):
        def __init__(self, env, n):
            super().__init__(env)
            self.n, self.k = n, 0
        def step(self, action):
            self.k += 1
            if self.k == self.n:
                os.kill(os.getpid(), signal.SIGKILL)
            return self.env.step(action)

    out, cfg, n = sys.argv[1], json.loads(sys.argv[2]), int(sys.argv[3])
    run = RunConfig(seed=4, out_dir=out, checkpoint_every=2, threads=1)
    train(KillAt(gym.make("Pendulum-v1"), n), SACConfig(**cfg), run)
    """
)


def test_resume_after_sigkill_equals_an_uninterrupted_run(tmp_path):
    cfg = SACConfig(**SMALL)
    out = tmp_path / "killed"
    proc = subprocess.run(
        [sys.executable, "-c", _KILL_SCRIPT, str(out), json.dumps(cfg.to_dict()), str(4 * 8 + 2)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert load_checkpoint(out / "checkpoint.pt")["epoch"] == 4
    assert not (out / "checkpoint.pt.tmp").exists()
    run = RunConfig(seed=4, out_dir=str(out), checkpoint_every=2, threads=1)
    resumed = train(pendulum(), cfg, run, resume=True)
    full = train(pendulum(), cfg, RunConfig(seed=4, threads=1))
    assert torch.equal(params(resumed), params(full))


def test_resume_may_extend_the_number_of_epochs(tmp_path):
    run = RunConfig(seed=0, out_dir=str(tmp_path))
    train(pendulum(), SACConfig(**{**SMALL, "epochs": 3}), run)
    longer = train(pendulum(), SACConfig(**SMALL), run, resume=True)
    full = train(pendulum(), SACConfig(**SMALL), RunConfig(seed=0))
    assert [r["epoch"] for r in longer.metrics] == [4, 5]
    assert torch.equal(params(longer), params(full))


def test_a_stop_request_ends_the_run_at_its_epoch_with_that_epochs_checkpoint(tmp_path):
    """`StopRequest` set in the middle of epoch 2 of 5 (as `stop_on_signals` does on SIGTERM)
    with checkpoint_every=0 (only the last is due): the run finishes epoch 2 and ends with its
    checkpoint and metrics rows 1-2, and the resume ends equal to an uninterrupted run. A stop
    asked before a resume's first epoch trains nothing and leaves the checkpoint as it was."""
    from maisac.train import StopRequest

    stop = StopRequest()

    class AskAt(gym.Wrapper):
        k = 0

        def step(self, action):
            self.k += 1
            if self.k == 8 + 4:  # epoch 2, step 4
                stop.signum = signal.SIGTERM
            return self.env.step(action)

    run = RunConfig(seed=5, out_dir=str(tmp_path / "s"), checkpoint_every=0)
    cfg = SACConfig(**SMALL)
    stopped = train(AskAt(pendulum()), cfg, run, stop=stop)
    assert (stopped.stopped, stopped.epochs_done) == (signal.SIGTERM, 2)
    assert load_checkpoint(tmp_path / "s" / "checkpoint.pt")["epoch"] == 2
    with open(tmp_path / "s" / "metrics.csv", newline="") as fh:
        assert [r["epoch"] for r in csv.DictReader(fh)] == ["1", "2"]

    again = StopRequest(signal.SIGINT)  # set before the resume's first epoch
    before = (tmp_path / "s" / "checkpoint.pt").read_bytes()
    nothing = train(pendulum(), cfg, run, resume=True, stop=again)
    assert (nothing.stopped, nothing.epochs_done, nothing.metrics) == (signal.SIGINT, 2, [])
    assert (tmp_path / "s" / "checkpoint.pt").read_bytes() == before

    resumed = train(pendulum(), cfg, run, resume=True)
    full = train(pendulum(), cfg, RunConfig(seed=5))
    assert resumed.stopped is None and torch.equal(params(resumed), params(full))
    with open(tmp_path / "s" / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["epoch"] for r in rows] == ["1", "2", "3", "4", "5"]
    for r, f in zip(rows, full.metrics, strict=True):
        assert float(r["cumulative_reward"]) == f["cumulative_reward"]
        loss = f["critic_loss"]  # NaN before learning starts: an empty field
        assert r["critic_loss"] == ("" if math.isnan(loss) else repr(loss))


# ----------------------------------------------------------------------------- bad checkpoints
@pytest.fixture
def finished_run(tmp_path):
    run = RunConfig(seed=0, out_dir=str(tmp_path))
    train(pendulum(), SACConfig(**{**SMALL, "epochs": 2}), run)
    return run, tmp_path / "checkpoint.pt"


def test_truncated_checkpoint_is_refused_clearly(finished_run):
    run, path = finished_run
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="damaged"):
        train(pendulum(), SACConfig(**SMALL), run, resume=True)


def test_flipped_byte_is_detected(finished_run):
    _, path = finished_run
    data = bytearray(path.read_bytes())
    data[len(data) - 100] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="checksum"):
        load_checkpoint(path)


def test_foreign_file_and_missing_checkpoint_are_refused(finished_run, tmp_path):
    run, path = finished_run
    path.write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError, match="not a maisac checkpoint"):
        load_checkpoint(path)
    empty = RunConfig(seed=0, out_dir=str(tmp_path / "nothing"))
    with pytest.raises(CheckpointError, match="no checkpoint"):
        train(pendulum(), SACConfig(**SMALL), empty, resume=True)


def test_mismatched_configuration_is_refused_naming_the_difference(finished_run):
    run, _ = finished_run
    with pytest.raises(CheckpointError, match="hyperparameters.lr"):
        train(pendulum(), SACConfig(**{**SMALL, "lr": 3e-4}), run, resume=True)
    with pytest.raises(CheckpointError, match="seed"):
        train(pendulum(), SACConfig(**SMALL), RunConfig(seed=1, out_dir=run.out_dir), resume=True)
    with pytest.raises(CheckpointError, match="act_dim: checkpoint 1, now 2"):
        train(InfoEnv(), SACConfig(**SMALL), run, resume=True, env_spec={"id": "Pendulum-v1"})


def test_a_checkpoint_older_than_a_new_field_still_resumes(tmp_path):
    """Fields added later (here beam_action, alpha_lr) count at their defaults when the
    checkpoint predates them; a real difference is still refused."""
    from maisac.config import ScenarioConfig
    from maisac.env import MAISACEnv

    scenario = ScenarioConfig(episode_slots=4)
    spec = {"id": "maisac/MAISAC-v0", "scenario": scenario.to_dict()}
    cfg = SACConfig(**{**SMALL, "epochs": 1})
    run = RunConfig(seed=0, out_dir=str(tmp_path))
    train(MAISACEnv(scenario), cfg, run, env_spec=spec)
    path = tmp_path / "checkpoint.pt"
    state = load_checkpoint(path)
    del state["meta"]["env"]["scenario"]["beam_action"]
    del state["meta"]["hyperparameters"]["alpha_lr"]
    save_checkpoint(path, state)
    longer = SACConfig(**{**SMALL, "epochs": 2})
    res = train(MAISACEnv(scenario), longer, run, env_spec=spec, resume=True)
    assert res.epochs_done == 2
    other = scenario.replace(beam_action="absolute", flight_action="residual")
    spec2 = {"id": "maisac/MAISAC-v0", "scenario": other.to_dict()}
    with pytest.raises(CheckpointError, match="env.scenario.beam_action"):
        train(MAISACEnv(other), longer, run, env_spec=spec2, resume=True)
    # a removed learner setting whose value the code still runs is dropped: the run resumes
    state = load_checkpoint(path)
    state["meta"]["hyperparameters"].update(amp_bf16=False, reward_grad_mode="add")
    save_checkpoint(path, state)
    assert train(MAISACEnv(scenario), longer, run, env_spec=spec, resume=True).epochs_done == 2
    state["meta"]["hyperparameters"]["amp_bf16"] = True
    save_checkpoint(path, state)
    with pytest.raises(CheckpointError, match="amp_bf16"):
        train(
            MAISACEnv(scenario),
            SACConfig(**{**SMALL, "epochs": 3}),
            run,
            env_spec=spec,
            resume=True,
        )


def test_a_crash_while_writing_keeps_the_previous_checkpoint(finished_run, monkeypatch):
    _, path = finished_run
    before = path.read_bytes()

    def boom(fd):
        raise OSError("disk full")

    monkeypatch.setattr(os, "fsync", boom)
    with pytest.raises(OSError, match="disk full"):
        save_checkpoint(path, {"format": 1, "anything": torch.zeros(3)})
    assert path.read_bytes() == before
    assert load_checkpoint(path)["epoch"] == 2


def test_a_fresh_run_does_not_overwrite_an_existing_one(finished_run):
    run, _ = finished_run
    with pytest.raises(FileExistsError, match="--resume"):
        train(pendulum(), SACConfig(**SMALL), run)
    res = train(pendulum(), SACConfig(**{**SMALL, "epochs": 1}), run, overwrite=True)
    assert res.metrics[-1]["epoch"] == 1


# ----------------------------------------------------------------------------- NaN guard
def test_nan_loss_raises_with_epoch_and_loss_name(monkeypatch):
    calls = {"n": 0}
    real = maisac.sac.critic_loss

    def poisoned(qf1, qf2, y):
        calls["n"] += 1
        loss = real(qf1, qf2, y)
        return loss * float("nan") if calls["n"] > 8 else loss  # 9th update: epoch 3

    monkeypatch.setattr(maisac.sac, "critic_loss", poisoned)
    with pytest.raises(TrainingDiverged, match="epoch 3: critic_loss is nan") as info:
        train(pendulum(), SACConfig(**SMALL), RunConfig(seed=0))
    assert info.value.epoch == 3 and info.value.name == "critic_loss"


class NanReward(gym.Wrapper):
    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        return obs, float("nan"), term, trunc, info


def test_nan_reward_raises_with_epoch():
    with pytest.raises(TrainingDiverged, match="epoch 1: reward is nan"):
        train(NanReward(pendulum()), SACConfig(**SMALL), RunConfig(seed=0))


def test_nan_reward_of_a_batched_copy_raises_with_epoch(monkeypatch):
    from maisac.env import MAISACEnv, MAISACVectorEnv

    step = MAISACVectorEnv.step

    def nan_in_copy_1(self, actions):
        obs, reward, term, trunc, info = step(self, actions)
        reward[1] = np.nan
        return obs, reward, term, trunc, info

    monkeypatch.setattr(MAISACVectorEnv, "step", nan_in_copy_1)
    with pytest.raises(TrainingDiverged, match="epoch 1: reward is nan.*environment step 0"):
        train(MAISACEnv(episode_slots=5), _batched_sac(), RunConfig(seed=0))


def test_unbounded_or_discrete_actions_are_refused():
    with pytest.raises(ValueError, match="Box"):
        train(gym.make("CartPole-v1"), SACConfig(**SMALL), RunConfig())


# ----------------------------------------------------------------------------- other learners
class CountingAgent(OnPolicyAgent):
    """The smallest agent `train` runs: acts 0, trains by ``learn_epoch`` (the on-policy hook)."""

    algorithm = "counting"
    metric_names = ("epochs_learned",)

    def __init__(self, obs_dim, act_dim, cfg, *, seed, device):
        super().__init__(obs_dim, act_dim, device)
        self.learned = 0

    def act_batch(self, obs, deterministic):
        return torch.zeros(obs.shape[0], self.act_dim)

    def learn_epoch(self, rollout):
        self.learned += 1
        return {"epochs_learned": float(self.learned)}, 0

    def state_dict(self):
        return {"learned": self.learned}

    def load_state_dict(self, state):
        self.learned = state["learned"]

    def parameters_vector(self):
        return torch.tensor([float(self.learned)])


def test_the_loop_runs_any_registered_learner(tmp_path, monkeypatch):
    from maisac import presets

    monkeypatch.setitem(presets.ALGORITHMS, "counting", (SACConfig, CountingAgent))
    cfg = SACConfig(**{**SMALL, "learning_starts": 0, "epochs": 3})
    run = RunConfig(seed=0, out_dir=str(tmp_path), checkpoint_every=1)
    res = train(pendulum(), cfg, run, algorithm="counting")
    assert [r["epochs_learned"] for r in res.metrics] == [1.0, 2.0, 3.0]
    assert load_checkpoint(tmp_path / "checkpoint.pt")["agent"] == {"learned": 3}
    more = train(
        pendulum(),
        SACConfig(**{**SMALL, "learning_starts": 0}),
        run,
        resume=True,
        algorithm="counting",
    )
    assert more.agent.learned == 5


def test_periodic_evaluation_is_logged_and_changes_nothing(tmp_path):
    """eval_every: eval_* columns at the due epochs and the last (NaN elsewhere), equal to
    `evaluate` of the agent then; the trained parameters are bit-identical to a run without it."""
    seen = {}

    def keep(epoch, row, agent):
        if not math.isnan(row["eval_return"]):
            env = gym.make("Pendulum-v1")
            seen[epoch] = evaluate(env, agent_policy(agent, env.action_space), 2, 10_000)

    cfg = SACConfig(**SMALL)
    run = RunConfig(seed=3, out_dir=str(tmp_path / "e"), eval_every=2, eval_episodes=2)
    res = train(pendulum(), cfg, run, callback=keep)
    plain = train(pendulum(), cfg, RunConfig(seed=3))
    torch.testing.assert_close(res.agent.parameters_vector(), plain.agent.parameters_vector(),
                               rtol=0, atol=0)  # fmt: skip
    assert sorted(seen) == [2, 4, 5]
    for row in res.metrics:
        if row["epoch"] in seen:
            assert row["eval_return"] == pytest.approx(seen[row["epoch"]]["mean_return"])
            assert row["eval_s"] > 0
        else:
            assert math.isnan(row["eval_return"]) and row["eval_s"] == 0.0
    with open(tmp_path / "e" / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["eval_return"] != "" for r in rows] == [False, True, False, True, True]
    with pytest.raises(ValueError, match="eval_episodes"):
        RunConfig(eval_every=1, eval_episodes=0)


def test_batched_evaluation_plays_the_same_episodes_as_one_by_one():
    """On a bare MAISACEnv `evaluate` plays the episodes in a vector environment: the same
    numbers for the heuristic, the same up to float rounding for a network (under the
    heuristic's flight: the default "ascent" starts from the last displacement, which holds the
    network's correction, and a rounding difference there can flip its choice of start)."""
    from maisac.env import MAISACEnv

    env = MAISACEnv(episode_slots=12, recluster_slots=4, flight_action="residual")
    heur = lambda obs, e: e.unwrapped.heuristic_action()  # noqa: E731
    one = evaluate(env, heur, 3, 500, batched=False)
    many = evaluate(env, heur, 3, 500)
    assert many["steps"] == one["steps"] == 36
    np.testing.assert_allclose(many["returns"], one["returns"], rtol=1e-12)
    for k in ("mean_sum_rate_mbps", "sensing_ok_frac", "sensing_all_ok_frac"):
        assert many[k] == pytest.approx(one[k], rel=1e-12)
    cfg = SACConfig(hidden=(16, 16), batch_size=8, buffer_size=100, learning_starts=0, epochs=1)
    agent = train(env, cfg, RunConfig(seed=0)).agent
    pol = agent_policy(agent, env.action_space)
    a, b = evaluate(env, pol, 3, 500, batched=False), evaluate(env, pol, 3, 500)
    np.testing.assert_allclose(b["returns"], a["returns"], rtol=1e-4)


def test_reward_grad_actor_stores_the_slot_models_and_trains(tmp_path):
    """With reward_grad_actor the loop gives the agent the environment's slot reward model at
    construction, keeps each slot's model in the buffer, and trains; a resume reloads the
    buffer; an environment without a slot model is refused by name."""
    from maisac.env import MAISACEnv
    from maisac.tasks import SlotReward

    env = MAISACEnv(episode_slots=8)
    hp = {**SMALL, "epochs": 3, "reward_grad_actor": True}
    res = train(env, SACConfig(**hp), RunConfig(seed=0, out_dir=str(tmp_path)))
    assert isinstance(res.agent.slot_reward, SlotReward)
    assert all(np.isfinite(res.metrics[-1][k]) for k in ("critic_loss", "actor_loss"))
    buf = load_checkpoint(tmp_path / "checkpoint.pt")["buffer"]
    assert buf["slot_model"] == env.slot_model_size
    O, A = buf["obs_dim"], buf["act_dim"]
    rows = buf["rows"]
    assert rows.shape[1] == 2 * O + A + 2 + env.slot_model_size
    # the stored model gives the stored reward back (the flight's penalties are zero here)
    models, actions = rows[:, 2 * O + A + 2 :], rows[:, O : O + A]
    torch.testing.assert_close(
        res.agent.slot_reward(models, actions), rows[:, O + A], rtol=1e-4, atol=1e-3
    )
    more = train(
        MAISACEnv(episode_slots=8),
        SACConfig(**{**hp, "epochs": 4}),
        RunConfig(seed=0, out_dir=str(tmp_path)),
        resume=True,
    )
    assert more.metrics[-1]["epoch"] == 4
    with pytest.raises(ValueError, match="reward_grad_actor: PendulumEnv has no model"):
        train(pendulum(), SACConfig(**{**SMALL, "reward_grad_actor": True}), RunConfig(seed=0))


def test_return_per_episode_by_hand():
    from maisac.metrics import return_per_episode

    assert return_per_episode({"cumulative_reward": "12.0", "episodes": "4"}) == 3.0
    assert return_per_episode({"cumulative_reward": 5.0}) == 5.0  # an older row: one episode
    assert return_per_episode({"cumulative_reward": 5.0, "episodes": "0"}) == 5.0
