"""Tests of the decision process (maisac/env.py): Gymnasium API, constraints, schemes, info."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from maisac.antenna import ma_positions
from maisac.channel import channel, comm_sinr, split_power
from maisac.config import SCHEMES, ScenarioConfig
from maisac.env import ENV_ID, ActionLayout, MAISACEnv, MAISACVectorEnv
from maisac.sensing import select_receiver, target_sensing_sinr

SMALL = dict(episode_slots=12, recluster_slots=4)


def rollout(env, policy, seed, slots=None):
    obs, _ = env.reset(seed=seed)
    out = []
    for _ in range(slots or env.config.episode_slots):
        a = env.heuristic_action() if policy == "heuristic" else env.action_space.sample()
        state = {
            "uav": env.core.uav_pos[0].clone(),
            "r": env.core.r[0].clone(),
            "obs": obs,
        }
        obs, reward, term, trunc, info = env.step(a)
        out.append((state, a, reward, term, trunc, info, obs))
        if trunc:
            break
    return out


# ------------------------------------------------------------------ Gymnasium API
def test_check_env_passes_without_warnings():
    env = MAISACEnv(**SMALL)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, skip_render_check=True)


def test_registered_and_make():
    env = gym.make(ENV_ID, config=ScenarioConfig(**SMALL))
    obs, _ = env.reset(seed=1)
    assert obs.shape == env.observation_space.shape
    venv = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", **SMALL)
    obs, _ = venv.reset(seed=1)
    assert obs.shape == (3, env.observation_space.shape[0])


def test_same_seed_same_episode():
    a = MAISACEnv(**SMALL)
    b = MAISACEnv(**SMALL)
    a.action_space.seed(3)
    b.action_space.seed(3)
    ra, rb = rollout(a, "random", 7), rollout(b, "random", 7)
    for x, y in zip(ra, rb, strict=True):
        np.testing.assert_array_equal(x[6], y[6])
        assert x[2] == y[2]
    c = MAISACEnv(**SMALL)
    c.action_space.seed(3)
    rc = rollout(c, "random", 8)
    assert any(not np.array_equal(x[6], y[6]) for x, y in zip(ra, rc, strict=True))


def test_truncation_after_T_slots():
    env = MAISACEnv(**SMALL)
    steps = rollout(env, "heuristic", 0, slots=100)
    assert len(steps) == SMALL["episode_slots"]
    assert [s[4] for s in steps] == [False] * (len(steps) - 1) + [True]
    assert not any(s[3] for s in steps)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(env.action_space.sample())


@pytest.mark.parametrize("scheme", ["proposed", "scheme2"])
def test_batched_equals_looped(scheme):
    B = 3
    venv = MAISACVectorEnv(B, scheme=scheme, **SMALL)
    envs = [MAISACEnv(scheme=scheme, **SMALL) for _ in range(B)]
    obs, _ = venv.reset(seed=20)
    single = np.stack([e.reset(seed=20 + b)[0] for b, e in enumerate(envs)])
    np.testing.assert_array_equal(obs, single)
    rng = np.random.default_rng(0)
    for t in range(SMALL["episode_slots"]):
        act = rng.uniform(-1.3, 1.3, size=venv.action_space.shape).astype(np.float32)
        if t % 2:
            act = venv.heuristic_action()
        obs, rew, term, trunc, info = venv.step(act)
        outs = [e.step(act[b]) for b, e in enumerate(envs)]
        np.testing.assert_allclose(obs, np.stack([o[0] for o in outs]), rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(rew, [o[1] for o in outs], rtol=1e-9, atol=1e-9)
        np.testing.assert_array_equal(trunc, [o[3] for o in outs])
        np.testing.assert_allclose(
            info["sum_rate_mbps"], [o[4]["sum_rate_mbps"] for o in outs], rtol=1e-9
        )
    # NEXT_STEP autoreset: the step after truncation returns the first observation of a new
    # episode with reward 0.
    obs, rew, term, trunc, info = venv.step(venv.action_space.sample())
    assert not trunc.any() and np.all(rew == 0)
    assert venv.core.t == 0


# ------------------------------------------------------------------ constraints (17a)-(17j)
@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10_000),
    scheme=st.sampled_from(SCHEMES),
    policy=st.sampled_from(["random", "heuristic"]),
)
def test_constraints_hold_along_rollouts(seed, scheme, policy):
    cfg = ScenarioConfig(scheme=scheme, **SMALL)
    env = MAISACEnv(cfg)
    env.action_space.seed(seed)
    steps = rollout(env, policy, seed)
    prev = None
    for state, _a, reward, _te, _tr, info, obs in steps:
        uav = state["uav"].numpy()
        assert np.all(uav[:, :2] >= 0) and np.all(uav[:, :2] <= cfg.area_m)
        assert np.all(uav[:, 2] >= cfg.z_min_m - 1e-9) and np.all(uav[:, 2] <= cfg.z_max_m + 1e-9)
        if prev is not None:
            assert np.all(np.linalg.norm(uav - prev, axis=-1) <= cfg.v_max_m + 1e-9)
        prev = uav
        r = info["antenna_positions"]
        assert np.all(np.abs(r) <= cfg.d_off_m + 1e-12)
        assert np.all(np.diff(r, axis=-1) >= cfg.d_min_m - 1e-12)
        served = np.zeros(cfg.n_uav, dtype=bool)
        served[info["serving_user"]] = True
        served[info["serving_target"]] = True
        np.testing.assert_allclose(info["power_per_uav"][served], cfg.p_max_w, rtol=1e-9)
        np.testing.assert_allclose(info["power_per_uav"][~served], 0.0)
        loads = np.bincount(
            np.concatenate([info["serving_user"], info["serving_target"]]), minlength=cfg.n_uav
        )
        assert loads.max() <= cfg.xi and loads.sum() == cfg.k_users + cfg.k_targets
        assert np.all(info["receiver"] != info["serving_target"])
        assert np.all(np.isfinite(obs)) and math.isfinite(reward)
        assert np.all(info["user_sinr"] >= 0) and np.all(np.isfinite(info["user_sinr"]))
        assert info["speed_violations"] == 0


@pytest.mark.parametrize("beam_action", ["absolute", "mr_residual"])
def test_info_agrees_with_physics_called_directly(beam_action):
    """Recompute one slot from the state with the physics functions and a plain slot loop."""
    cfg = ScenarioConfig(beam_action=beam_action, **SMALL)
    env = MAISACEnv(cfg)
    env.reset(seed=5)
    for _ in range(3):
        env.step(env.action_space.sample())
    core = env.core
    uav, users, targets = core.uav_pos[0], core.user_pos[0], core.target_pos[0]
    axis = core.axis[0]
    res = core.assoc
    a = np.random.default_rng(1).uniform(-1, 1, env.action_space.shape).astype(np.float32)
    clutter_rcs = core.clutter_rcs[0, core.t]
    _, _, _, _, info = env.step(a)

    # Reference: parse the action by hand.
    lay = ActionLayout(cfg.n_uav, cfg.n_antennas, cfg.xi)
    A = torch.as_tensor(a, dtype=torch.float64).reshape(cfg.n_uav, lay.per_uav)
    M, N = cfg.n_antennas, cfg.n_uav
    r = ma_positions(A[:, 3 : 3 + M], cfg.d_off_m, cfg.d_min_m)
    E = cfg.k_targets + cfg.k_users
    from maisac.antenna import cos_steering, steering_vector

    a_t = steering_vector(r, cos_steering(axis, uav, targets), cfg.wavelength_m)
    a_u = steering_vector(r, cos_steering(axis, uav, users), cfg.wavelength_m)
    a_e = torch.cat([a_t, a_u], dim=-2)  # [N, E, M], targets first
    alpha = torch.cat([res.alpha_targets[0], res.alpha_users[0]], dim=-1)
    w = torch.zeros(N, E, M, dtype=torch.complex128)
    logits = torch.zeros(N, E, dtype=torch.float64)
    for n in range(N):
        served = [e for e in range(E) if alpha[n, e] == 1]
        for i, e in enumerate(served):
            block = A[n, 3 + M + i * (2 * M + 1) : 3 + M + (i + 1) * (2 * M + 1)]
            v = torch.complex(block[:M], block[M : 2 * M])
            if beam_action == "mr_residual":  # MR toward entity e, plus the action / sqrt(M)
                v = (a_e[n, e] + v) / math.sqrt(M)
            w[n, e] = v / torch.linalg.vector_norm(v)
            logits[n, e] = block[2 * M]
    p = split_power(logits, alpha, cfg.p_max_w)
    Ks = cfg.k_targets
    h = channel(uav, users, r, axis, cfg.wavelength_m, cfg.beta0)
    gamma = comm_sinr(h, w[:, Ks:], p[:, Ks:], alpha[:, Ks:], cfg.noise_w)
    np.testing.assert_allclose(info["user_sinr"], gamma.numpy(), rtol=1e-6)
    rate = cfg.bandwidth_hz * np.log2(1 + gamma.numpy()).sum() / 1e6
    np.testing.assert_allclose(info["sum_rate_mbps"], rate, rtol=1e-6)

    tx = res.serving_target[0]
    rx = select_receiver(tx, uav, targets, res.cluster_load[0], res.shared[0])
    w_t = w[tx, torch.arange(Ks)]
    p_t = p[tx, torch.arange(Ks)]
    G, _ = target_sensing_sinr(
        a_t, a_u, uav, targets, users, tx, rx, w_t, p_t, cfg.target_rcs_m2, clutter_rcs,
        cfg.kappa2, cfg.noise_w,
    )  # fmt: skip
    np.testing.assert_allclose(info["sensing_sinr"], G.numpy(), rtol=1e-6)
    np.testing.assert_array_equal(info["receiver"], rx.numpy())


# ------------------------------------------------------------------ schemes
def _first_step(env, action):
    env.reset(seed=11)
    before = env.core.uav_pos[0].clone()
    out = env.step(action)
    return before, env.core.uav_pos[0].clone(), out


def test_fa_schemes_ignore_antenna_action():
    for scheme in ("scheme2", "scheme4"):
        env = MAISACEnv(scheme=scheme, **SMALL)
        lay = env.core.layout
        a1 = np.zeros(lay.size, np.float32)
        a2 = a1.copy().reshape(lay.n_uav, lay.per_uav)
        a2[:, 3 : 3 + lay.n_antennas] = np.linspace(-1, 1, lay.n_antennas)
        _, _, o1 = _first_step(env, a1)
        _, _, o2 = _first_step(env, a2.ravel())
        assert o1[1] == o2[1]
        np.testing.assert_array_equal(o1[4]["antenna_positions"], o2[4]["antenna_positions"])
        fa = env.core.fa_r.numpy()
        np.testing.assert_allclose(o1[4]["antenna_positions"], np.broadcast_to(fa, (3, 4)))


def test_ma_scheme_uses_antenna_action():
    env = MAISACEnv(scheme="proposed", **SMALL)
    lay = env.core.layout
    a = np.zeros((lay.n_uav, lay.per_uav), np.float32)
    a[:, 3 : 3 + lay.n_antennas] = np.linspace(-1, 1, lay.n_antennas)
    _, _, out = _first_step(env, a.ravel())
    np.testing.assert_allclose(out[4]["antenna_positions"][0, [0, -1]], [-0.625, 0.625])


def test_fixed_trajectory_follows_circle_whatever_velocity():
    cfg = ScenarioConfig(scheme="scheme3", **SMALL)
    env_a, env_b = MAISACEnv(cfg), MAISACEnv(cfg)
    env_a.reset(seed=0)
    env_b.reset(seed=0)
    lay = env_a.core.layout
    for t in range(1, 6):
        a = np.zeros((lay.n_uav, lay.per_uav), np.float32)
        b = a.copy()
        b[:, :3] = 1.0
        env_a.step(a.ravel())
        env_b.step(b.ravel())
        pa = env_a.core.uav_pos[0].numpy()
        np.testing.assert_allclose(pa, env_b.core.uav_pos[0].numpy())
        c = cfg.area_m / 2
        np.testing.assert_allclose(np.hypot(pa[:, 0] - c, pa[:, 1] - c), cfg.circle_radius_m)
        np.testing.assert_allclose(pa[:, 2], cfg.circle_height_m)
        ang = np.arctan2(pa[:, 1] - c, pa[:, 0] - c)
        want = 2 * np.pi * np.arange(3) / 3 + cfg.v_max_m / cfg.circle_radius_m * t
        np.testing.assert_allclose(np.cos(ang), np.cos(want), atol=1e-9)


def test_no_guidance_without_clustering():
    for scheme in ("scheme1", "scheme2"):
        env = MAISACEnv(scheme=scheme, **SMALL)
        env.reset(seed=3)
        for _ in range(5):
            assert torch.all(env.core.assoc.guidance == 0)
            before = env.core.uav_pos[0].clone()
            env.step(np.zeros(env.action_space.shape, np.float32))
            # Zero velocity action and no guidance: the UAVs hover.
            torch.testing.assert_close(env.core.uav_pos[0], before)


def test_proposed_guidance_moves_uavs_with_zero_action():
    env = MAISACEnv(scheme="proposed", **SMALL)
    env.reset(seed=3)
    F = env.core.assoc.guidance[0].clone()
    before = env.core.uav_pos[0].clone()
    env.step(np.zeros(env.action_space.shape, np.float32))
    disp = env.core.uav_pos[0] - before
    expect = env.config.v_max_m * env.config.guidance_gain * F
    n = torch.linalg.vector_norm(expect, dim=-1, keepdim=True)
    expect = expect * torch.clamp(env.config.v_max_m / n.clamp_min(1e-12), max=1.0)
    torch.testing.assert_close(disp, expect, atol=1e-9, rtol=0)


# ------------------------------------------------------------------ bad actions
def test_bad_actions_raise_clear_errors():
    env = MAISACEnv(**SMALL)
    env.reset(seed=0)
    n = env.action_space.shape[0]
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(n + 1, np.float32))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((1, n), np.float32))
    bad = np.zeros(n, np.float32)
    bad[3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        env.step(bad)
    bad[3] = np.inf
    with pytest.raises(ValueError, match="infinite"):
        env.step(bad)
    venv = MAISACVectorEnv(2, **SMALL)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros(n, np.float32))


def test_out_of_range_actions_are_clipped():
    env = MAISACEnv(**SMALL)
    big = np.random.default_rng(0).uniform(-5, 5, env.action_space.shape)
    _, _, o1 = _first_step(env, big)
    _, _, o2 = _first_step(env, np.clip(big, -1, 1))
    assert o1[1] == o2[1]
    np.testing.assert_array_equal(o1[0], o2[0])


def test_config_errors_name_the_field():
    with pytest.raises(ValueError, match="scheme"):
        MAISACEnv(scheme="nope")
    with pytest.raises(ValueError, match="num_envs"):
        MAISACVectorEnv(0)


# ------------------------------------------------------------------ policies
def test_heuristic_beats_random_on_sum_rate():
    env = MAISACEnv(episode_slots=30)
    env.action_space.seed(0)
    h = np.mean([s[5]["sum_rate_mbps"] for s in rollout(env, "heuristic", 1)])
    r = np.mean([s[5]["sum_rate_mbps"] for s in rollout(env, "random", 1)])
    assert h > 1.5 * r


def test_heuristic_action_is_in_bounds_and_fixed_positions():
    env = MAISACEnv(**SMALL)
    env.reset(seed=0)
    a = env.heuristic_action()
    assert env.action_space.contains(a)
    _, _, _, _, info = env.step(a)
    fa = env.core.fa_r.numpy()
    np.testing.assert_allclose(info["antenna_positions"], np.broadcast_to(fa, (3, 4)), atol=1e-12)


def test_heuristic_beam_is_maximum_ratio():
    """A single UAV-user pair: the heuristic's SINR equals M beta_0 P / (d^2 sigma^2)."""
    cfg = ScenarioConfig(n_uav=2, k_users=1, k_targets=0, attitude_std_deg=0.0, **SMALL)
    env = MAISACEnv(cfg)
    env.reset(seed=2)
    core = env.core
    d = torch.linalg.vector_norm(core.uav_pos[0] - core.user_pos[0, 0], dim=-1)
    n = int(core.assoc.serving_user[0, 0])
    _, _, _, _, info = env.step(env.heuristic_action())
    want = cfg.n_antennas * cfg.beta0 * cfg.p_max_w / (d[n] ** 2 * cfg.noise_w)
    np.testing.assert_allclose(info["user_sinr"][0], want.item(), rtol=1e-9)


# ------------------------------------------------------------------ beam_action="mr_residual"
def test_check_env_passes_with_mr_residual_beams():
    env = MAISACEnv(beam_action="mr_residual", **SMALL)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, skip_render_check=True)


def test_heuristic_is_the_same_policy_under_both_beam_actions():
    """Zero residual = the absolute-mode heuristic's MR beams: same episode, same rewards (up to
    the float32 rounding of the absolute beams in the action)."""
    runs = {}
    for mode in ("absolute", "mr_residual"):
        env = MAISACEnv(beam_action=mode, episode_slots=15)
        runs[mode] = rollout(env, "heuristic", 7)
    for a, b in zip(runs["absolute"], runs["mr_residual"], strict=True):
        np.testing.assert_allclose(a[2], b[2], rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(a[5]["sum_rate_mbps"], b[5]["sum_rate_mbps"], rtol=1e-5)
        np.testing.assert_allclose(a[5]["sensing_sinr"], b[5]["sensing_sinr"], rtol=1e-5)
        np.testing.assert_array_equal(a[5]["serving_user"], b[5]["serving_user"])
    # and its beam part is zero
    env = MAISACEnv(beam_action="mr_residual", **SMALL)
    env.reset(seed=0)
    _, _, beams, _ = env.core.layout.split(torch.as_tensor(env.heuristic_action())[None])
    assert torch.count_nonzero(beams) == 0


def test_mr_residual_single_link_is_maximum_ratio_at_zero_and_worse_otherwise():
    """One UAV-user pair: a zero residual gives M beta_0 P / (d^2 sigma^2) whatever the antenna
    action; a non-zero residual gives less (MR is optimal for one user, no sensing)."""
    cfg = ScenarioConfig(
        n_uav=2, k_users=1, k_targets=0, attitude_std_deg=0.0, beam_action="mr_residual", **SMALL
    )
    env = MAISACEnv(cfg)
    rng = np.random.default_rng(0)
    for _ in range(3):
        env.reset(seed=2)
        core = env.core
        d = torch.linalg.vector_norm(core.uav_pos[0] - core.user_pos[0, 0], dim=-1)
        n = int(core.assoc.serving_user[0, 0])
        a = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        vel, ant, beams, logits = core.layout.split(torch.as_tensor(a, dtype=torch.float64)[None])
        zero = core.layout.join(vel, ant, torch.zeros_like(beams), logits)[0].numpy()
        _, _, _, _, info0 = env.step(zero)
        want = cfg.n_antennas * cfg.beta0 * cfg.p_max_w / (d[n] ** 2 * cfg.noise_w)
        np.testing.assert_allclose(info0["user_sinr"][0], want.item(), rtol=1e-6)
        env.reset(seed=2)
        _, _, _, _, info1 = env.step(a)
        assert info1["user_sinr"][0] < info0["user_sinr"][0]
