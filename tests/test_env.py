"""Tests of the decision process (maisac/env.py): Gymnasium API, constraints, schemes, info."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
import warnings
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from helpers import flight_for
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from maisac.antenna import ma_positions
from maisac.channel import channel, comm_sinr, split_power
from maisac.config import SCHEMES, ScenarioConfig
from maisac.env import ENV_ID, ActionLayout, MAISACEnv, MAISACVectorEnv
from maisac.flight import fly
from maisac.observation import equal_power_sinr_db
from maisac.scenario import SlotOutcome, SlotPhysics, ground_velocity
from maisac.sensing import select_receiver, target_sensing_sinr

SMALL = dict(episode_slots=12, recluster_slots=4)


def rollout(env, policy, seed, slots=None):
    obs, _ = env.reset(seed=seed)
    out = []
    for _ in range(slots or env.config.episode_slots):
        a = env.heuristic_action() if policy == "heuristic" else env.action_space.sample()
        state = {
            "uav": env.core.state.uav_pos[0].clone(),
            "r": env.core.state.r[0].clone(),
            "obs": obs,
        }
        obs, reward, term, trunc, info = env.step(a)
        out.append((state, a, reward, term, trunc, info, obs))
        if trunc:
            break
    return out


# ------------------------------------------------------------------ Gymnasium API
@pytest.mark.parametrize(
    "readings",
    [
        {},
        {
            "beam_action": "absolute",
            "flight_action": "residual",
            "power_action": "slot",
            "antenna_action": "positions",
        },
        {"power_action": "slot", "antenna_action": "aperture", "flight_action": "residual"},
        {"scheme": "scheme2"},
        {"observation_features": "none"},
        {"flight_action": "ascent", "flight_ascent_steps": 2},
    ],
)
def test_check_env_passes_without_warnings(readings):
    env = MAISACEnv(**SMALL, **readings)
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


def _slnr_loop(h, p_n, noise):
    """Plain-loop SLNR beams: for each UAV n and user k, solve (sum_{j!=k} h_j h_j^H +
    noise / p_n I) w = h_k with numpy, normalise. h [N, K, M] complex numpy, p_n [N]."""
    N, K, M = h.shape
    w = np.zeros_like(h)
    for n in range(N):
        for k in range(K):
            A = noise / p_n[n] * np.eye(M, dtype=complex)
            for j in range(K):
                if j != k:
                    A += np.outer(h[n, j], h[n, j].conj())
            v = np.linalg.solve(A, h[n, k])
            w[n, k] = v / np.linalg.norm(v)
    return w


def _clutter_aware_loop(cfg, uav, targets, users, a_t, a_u, tx, rx, p_t):
    """Plain-loop clutter-aware target beams: w = D^{-1} a_{n,s}, D = sum over clutter users of
    varrho_c^2 |u^H a_{j,c}|^2 a_{n,c} a_{n,c}^H / (varrho_s^2 M) + noise / (p varrho_s^2 M) I."""
    Ks, M = targets.shape[0], a_t.shape[-1]
    w = np.zeros((Ks, M), dtype=complex)
    for s in range(Ks):
        n, j = int(tx[s]), int(rx[s])
        d_nt = np.linalg.norm(targets[s] - uav[n])
        d_jt = np.linalg.norm(targets[s] - uav[j])
        g_t2 = cfg.kappa2 * cfg.target_rcs_m2 / (d_nt**2 * d_jt**2)
        u = a_t[j, s] / np.linalg.norm(a_t[j, s])
        D = cfg.noise_w / (p_t[s] * g_t2 * M) * np.eye(M, dtype=complex)
        for c in range(users.shape[0]):
            d_nc = np.linalg.norm(users[c] - uav[n])
            d_jc = np.linalg.norm(users[c] - uav[j])
            if d_nc + d_jc <= d_nt + d_jt:  # inside the bistatic ellipsoid
                g_c2 = cfg.kappa2 * cfg.clutter_rcs_mean_m2 / (d_nc**2 * d_jc**2)
                gain = abs(np.vdot(u, a_u[j, c])) ** 2
                D += g_c2 * gain / (g_t2 * M) * np.outer(a_u[n, c], a_u[n, c].conj())
        v = np.linalg.solve(D, a_t[n, s])
        w[s] = v / np.linalg.norm(v)
    return w


READINGS = [
    (beam, power, "positions") for beam in ("slnr", "absolute") for power in ("entity", "slot")
] + [
    ("slnr", "entity", "aperture"),
    ("absolute", "slot", "aperture"),
    ("slnr", "entity", "fixed"),
    ("absolute", "entity", "fixed"),
]


@pytest.mark.parametrize("beam_action, power_action, antenna_action", READINGS)
def test_info_agrees_with_physics_called_directly(beam_action, power_action, antenna_action):
    """Recompute one slot from the state with the physics functions and a plain loop that parses
    the action and builds every beam by hand, for every beam, power and antenna reading."""
    cfg = ScenarioConfig(
        beam_action=beam_action,
        flight_action=flight_for(beam_action),
        power_action=power_action,
        antenna_action=antenna_action,
        **SMALL,
    )
    env = MAISACEnv(cfg)
    env.reset(seed=5)
    for _ in range(3):
        env.step(env.action_space.sample())
    state = env.core.state
    uav, users, targets = state.uav_pos[0], state.user_pos[0], state.target_pos[0]
    axis = state.axis[0]
    res = state.assoc
    a = np.random.default_rng(1).uniform(-1, 1, env.action_space.shape).astype(np.float32)
    clutter_rcs = state.clutter_rcs[0]
    _, _, _, _, info = env.step(a)

    # Reference: parse the action by hand.
    M, N, xi = cfg.n_antennas, cfg.n_uav, cfg.xi
    Ks, E = cfg.k_targets, cfg.k_targets + cfg.k_users
    reals = 0 if beam_action == "slnr" else 2 * M
    per_slot = reals + (1 if power_action == "slot" else 0)
    n_ant = {"positions": M, "aperture": 1, "fixed": 0}[antenna_action]
    per_uav = 3 + n_ant + xi * per_slot
    assert env.action_space.shape == (N * per_uav + (E if power_action == "entity" else 0),)
    flat = torch.as_tensor(a, dtype=torch.float64)
    A = flat[: N * per_uav].reshape(N, per_uav)
    if antenna_action == "positions":
        r = ma_positions(A[:, 3 : 3 + M], cfg.d_off_m, cfg.d_min_m)
    elif antenna_action == "fixed":  # the lambda/2 layout, whatever the action
        r = (torch.arange(M, dtype=torch.float64) - (M - 1) / 2).expand(N, M) * cfg.d_min_m
    else:  # one spacing per UAV: d = D_min + (a + 1) / 2 (2 D_off / (M - 1) - D_min)
        d = cfg.d_min_m + (A[:, 3] + 1) / 2 * (2 * cfg.d_off_m / (M - 1) - cfg.d_min_m)
        r = d[:, None] * (torch.arange(M, dtype=torch.float64) - (M - 1) / 2)
    from maisac.antenna import cos_steering, steering_vector

    a_t = steering_vector(r, cos_steering(axis, uav, targets), cfg.wavelength_m)
    a_u = steering_vector(r, cos_steering(axis, uav, users), cfg.wavelength_m)
    alpha = torch.cat([res.alpha_targets[0], res.alpha_users[0]], dim=-1)
    w = torch.zeros(N, E, M, dtype=torch.complex128)
    logits = torch.zeros(N, E, dtype=torch.float64)
    for n in range(N):
        served = [e for e in range(E) if alpha[n, e] == 1]
        for i, e in enumerate(served):
            block = A[n, 3 + n_ant + i * per_slot : 3 + n_ant + (i + 1) * per_slot]
            if reals:
                v = torch.complex(block[:M], block[M : 2 * M])
                w[n, e] = v / torch.linalg.vector_norm(v)
            logits[n, e] = block[-1] if power_action == "slot" else flat[N * per_uav + e]
    p = split_power(logits, alpha, cfg.p_max_w)
    h = channel(uav, users, r, axis, cfg.wavelength_m, cfg.beta0)
    tx = res.serving_target[0]
    rx = select_receiver(tx, uav, targets, res.cluster_load[0], res.shared[0])
    if beam_action == "slnr":  # beams for an equal split of each UAV's P_max
        p_n = cfg.p_max_w / alpha.sum(-1).numpy()
        w[:, Ks:] = torch.as_tensor(_slnr_loop(h.numpy(), p_n, cfg.noise_w))
        w_t = _clutter_aware_loop(
            cfg, uav.numpy(), targets.numpy(), users.numpy(), a_t.numpy(), a_u.numpy(),
            tx.numpy(), rx.numpy(), p_n[tx.numpy()],
        )  # fmt: skip
        w[tx, torch.arange(Ks)] = torch.as_tensor(w_t)
    gamma = comm_sinr(h, w[:, Ks:], p[:, Ks:], alpha[:, Ks:], cfg.noise_w)
    np.testing.assert_allclose(info["user_sinr"], gamma.numpy(), rtol=1e-6)
    rate = cfg.bandwidth_hz * np.log2(1 + gamma.numpy()).sum() / 1e6
    np.testing.assert_allclose(info["sum_rate_mbps"], rate, rtol=1e-6)

    w_t = w[tx, torch.arange(Ks)]
    p_t = p[tx, torch.arange(Ks)]
    G, _ = target_sensing_sinr(
        a_t, a_u, uav, targets, users, tx, rx, w_t, p_t, cfg.target_rcs_m2, clutter_rcs,
        cfg.kappa2, cfg.noise_w,
    )  # fmt: skip
    np.testing.assert_allclose(info["sensing_sinr"], G.numpy(), rtol=1e-6)
    np.testing.assert_array_equal(info["receiver"], rx.numpy())


# ------------------------------------------------------------------ schemes
def _uav_blocks(action: np.ndarray, lay) -> np.ndarray:
    """The per-UAV blocks of a flat action as a writable view [N, per_uav] (velocity first,
    then the antennas); entity power logits, if any, follow them."""
    return action[: lay.n_uav * lay.per_uav].reshape(lay.n_uav, lay.per_uav)


def _first_step(env, action):
    env.reset(seed=11)
    before = env.core.state.uav_pos[0].clone()
    out = env.step(action)
    return before, env.core.state.uav_pos[0].clone(), out


def test_fa_schemes_ignore_antenna_action():
    for scheme in ("scheme2", "scheme4"):
        env = MAISACEnv(scheme=scheme, antenna_action="positions", **SMALL)
        lay = env.core.layout
        M = env.config.n_antennas
        a1 = np.zeros(lay.size, np.float32)
        a2 = a1.copy()
        _uav_blocks(a2, lay)[:, 3 : 3 + M] = np.linspace(-1, 1, M)
        _, _, o1 = _first_step(env, a1)
        _, _, o2 = _first_step(env, a2)
        assert o1[1] == o2[1]
        np.testing.assert_array_equal(o1[4]["antenna_positions"], o2[4]["antenna_positions"])
        fa = env.core.fa_r.numpy()
        np.testing.assert_allclose(o1[4]["antenna_positions"], np.broadcast_to(fa, (3, 4)))


def test_ma_scheme_uses_antenna_action():
    env = MAISACEnv(scheme="proposed", antenna_action="positions", **SMALL)
    lay = env.core.layout
    M = env.config.n_antennas
    a = np.zeros(lay.size, np.float32)
    _uav_blocks(a, lay)[:, 3 : 3 + M] = np.linspace(-1, 1, M)
    _, _, out = _first_step(env, a)
    np.testing.assert_allclose(out[4]["antenna_positions"][0, [0, -1]], [-0.625, 0.625])


@pytest.mark.parametrize("fa, ma", [("scheme2", "scheme1"), ("scheme4", "scheme3")])
def test_with_fixed_arrays_a_fa_scheme_is_its_ma_twin(fa, ma):
    """With antenna_action='fixed' (the default) scheme 2 is scheme 1 and scheme 4 is scheme 3,
    bit for bit, along a random rollout: why `maisac.experiments.serving_run` trains one run
    for both. With moving antennas the twins differ."""

    def rollout(scheme, antenna_action):
        env = MAISACEnv(scheme=scheme, antenna_action=antenna_action, **SMALL)
        obs, _ = env.reset(seed=5)
        rng = np.random.default_rng(0)
        seen = [obs]
        for _ in range(6):
            obs, r, *_, info = env.step(rng.uniform(-1, 1, env.action_space.shape).astype("f4"))
            seen += [obs, np.float64(r), info["sum_rate_mbps"], info["antenna_positions"]]
        return seen

    for a, b in zip(rollout(fa, "fixed"), rollout(ma, "fixed"), strict=True):
        np.testing.assert_array_equal(a, b)
    moved = zip(rollout(fa, "positions"), rollout(ma, "positions"), strict=True)
    assert any(not np.array_equal(a, b) for a, b in moved)


def test_fixed_trajectory_follows_circle_whatever_velocity():
    cfg = ScenarioConfig(scheme="scheme3", **SMALL)
    env_a, env_b = MAISACEnv(cfg), MAISACEnv(cfg)
    env_a.reset(seed=0)
    env_b.reset(seed=0)
    lay = env_a.core.layout
    for t in range(1, 6):
        a = np.zeros(lay.size, np.float32)
        b = a.copy()
        _uav_blocks(b, lay)[:, :3] = 1.0
        env_a.step(a)
        env_b.step(b)
        pa = env_a.core.state.uav_pos[0].numpy()
        np.testing.assert_allclose(pa, env_b.core.state.uav_pos[0].numpy())
        c = cfg.area_m / 2
        np.testing.assert_allclose(np.hypot(pa[:, 0] - c, pa[:, 1] - c), cfg.circle_radius_m)
        np.testing.assert_allclose(pa[:, 2], cfg.circle_height_m)
        ang = np.arctan2(pa[:, 1] - c, pa[:, 0] - c)
        want = 2 * np.pi * np.arange(3) / 3 + cfg.v_max_m / cfg.circle_radius_m * t
        np.testing.assert_allclose(np.cos(ang), np.cos(want), atol=1e-9)


def test_no_guidance_without_clustering():
    for scheme in ("scheme1", "scheme2"):
        env = MAISACEnv(scheme=scheme, flight_action="absolute", **SMALL)
        env.reset(seed=3)
        for _ in range(5):
            assert torch.all(env.core.state.assoc.guidance == 0)
            before = env.core.state.uav_pos[0].clone()
            env.step(np.zeros(env.action_space.shape, np.float32))
            # Zero velocity action and no guidance: the UAVs hover.
            torch.testing.assert_close(env.core.state.uav_pos[0], before)


def test_proposed_guidance_moves_uavs_with_zero_action():
    env = MAISACEnv(scheme="proposed", flight_action="absolute", **SMALL)
    env.reset(seed=3)
    F = env.core.state.assoc.guidance[0].clone()
    before = env.core.state.uav_pos[0].clone()
    env.step(np.zeros(env.action_space.shape, np.float32))
    disp = env.core.state.uav_pos[0] - before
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
@pytest.mark.parametrize(
    "beam_action, key, factor",
    [("absolute", "sum_rate_mbps", 1.5), ("slnr", "reward", 1.0), ("wmmse", "reward", 1.0)],
)
def test_heuristic_beats_random(beam_action, key, factor):
    # With beams in the action, random beams are far from maximum ratio; under 'slnr' and
    # 'wmmse' both policies have the same beams and layouts, and a random split moves power
    # between users and targets: random loses on the reward (20).
    env = MAISACEnv(
        episode_slots=30, beam_action=beam_action, flight_action=flight_for(beam_action)
    )
    env.action_space.seed(0)
    pick = (lambda s: s[2]) if key == "reward" else (lambda s: s[5][key])  # noqa: E731
    h = np.mean([pick(s) for s in rollout(env, "heuristic", 1)])
    r = np.mean([pick(s) for s in rollout(env, "random", 1)])
    assert h > factor * r


@pytest.mark.parametrize("beam_action, power_action, antenna_action", READINGS)
def test_heuristic_action_is_in_bounds_and_fixed_positions(
    beam_action, power_action, antenna_action
):
    env = MAISACEnv(
        beam_action=beam_action,
        flight_action=flight_for(beam_action),
        power_action=power_action,
        antenna_action=antenna_action,
        **SMALL,
    )
    env.reset(seed=0)
    a = env.heuristic_action()
    assert env.action_space.contains(a)
    parts = env.core.layout.split(torch.as_tensor(a, dtype=torch.float64)[None])
    assert torch.count_nonzero(parts.logits) == 0  # equal power
    assert (parts.beams is None) == (beam_action == "slnr")
    _, _, _, _, info = env.step(a)
    fa = env.core.fa_r.numpy()
    np.testing.assert_allclose(info["antenna_positions"], np.broadcast_to(fa, (3, 4)), atol=1e-12)


@pytest.mark.parametrize("beam_action", ["slnr", "absolute"])
def test_heuristic_beam_is_maximum_ratio(beam_action):
    """A single UAV-user pair: the heuristic's SINR equals M beta_0 P / (d^2 sigma^2) under every
    beam reading (a lone user's SLNR beam is maximum ratio: nobody to leak to)."""
    cfg = ScenarioConfig(
        n_uav=2,
        k_users=1,
        k_targets=0,
        attitude_std_deg=0.0,
        beam_action=beam_action,
        flight_action=flight_for(beam_action),
        **SMALL,
    )
    env = MAISACEnv(cfg)
    env.reset(seed=2)
    state = env.core.state
    d = torch.linalg.vector_norm(state.uav_pos[0] - state.user_pos[0, 0], dim=-1)
    n = int(state.assoc.serving_user[0, 0])
    _, _, _, _, info = env.step(env.heuristic_action())
    want = cfg.n_antennas * cfg.beta0 * cfg.p_max_w / (d[n] ** 2 * cfg.noise_w)
    np.testing.assert_allclose(info["user_sinr"][0], want.item(), rtol=1e-9)


@pytest.mark.parametrize("beam_action, power_action, antenna_action", READINGS)
def test_action_layout_split_join_round_trip(beam_action, power_action, antenna_action):
    cfg = ScenarioConfig(
        beam_action=beam_action,
        power_action=power_action,
        antenna_action=antenna_action,
        flight_action=flight_for(beam_action),
    )
    lay = ActionLayout.of(cfg)
    N, M, xi, E = cfg.n_uav, cfg.n_antennas, cfg.xi, cfg.k_targets + cfg.k_users
    beams = 0 if beam_action == "slnr" else 2 * M
    slot_logits = 1 if power_action == "slot" else 0
    n_ant = {"positions": M, "aperture": 1, "fixed": 0}[antenna_action]
    assert lay.size == N * (3 + n_ant + xi * (beams + slot_logits)) + (E - E * slot_logits)
    x = torch.rand(5, lay.size, dtype=torch.float64) * 2 - 1
    parts = lay.split(x)
    assert parts.velocity.shape == (5, N, 3) and parts.antennas.shape == (5, N, n_ant)
    assert parts.logits.shape == ((5, N, xi) if power_action == "slot" else (5, E))
    assert parts.beams is None if beam_action == "slnr" else parts.beams.shape == (5, N, xi, M)
    torch.testing.assert_close(lay.join(*parts), x)
    if power_action == "entity":  # the entity logits close the action, in entity order
        torch.testing.assert_close(parts.logits, x[:, -E:])


def test_entity_power_follows_the_entity_whatever_its_slot():
    """power_action='entity': entity e's logit sets e's share at whichever UAV serves it."""
    env = MAISACEnv(**SMALL)
    env.reset(seed=3)
    core = env.core
    E = env.config.k_targets + env.config.k_users
    logits = torch.linspace(-1, 1, E, dtype=torch.float64)[None]
    alpha = core.state.alpha
    p = core.layout.power.watts(logits, alpha)
    for n in range(env.config.n_uav):
        served = alpha[0, n].bool()
        if served.any():
            want = env.config.p_max_w * torch.softmax(logits[0, served], dim=0)
            torch.testing.assert_close(p[0, n, served], want)
        assert torch.all(p[0, n, ~served] == 0)


# ------------------------------------------------------------------ reward (20), term by term
def _hand_slot(**overrides):
    """Two UAVs 15 m apart (< D_0 = 20 m), one user under UAV 0, one far target nearer UAV 1;
    one antenna, no attitude, no clutter, nearest-UAV association (scheme1), no flight."""
    cfg = ScenarioConfig(
        scheme="scheme1", n_uav=2, k_users=1, k_targets=1, n_antennas=1, attitude_std_deg=0.0,
        clutter_rcs_mean_m2=0.0, episode_slots=3, flight_action="absolute", **overrides,
    )  # fmt: skip
    env = MAISACEnv(cfg)
    env.reset(seed=0)
    core = env.core
    f64 = torch.float64
    core.enter_slot(  # slot 0 at these positions, with their association
        torch.tensor([[[100.0, 100.0, 100.0], [115.0, 100.0, 100.0]]], dtype=f64),
        torch.tensor([[[100.0, 100.0, 0.0]]], dtype=f64),
        torch.tensor([[[300.0, 250.0, 0.0]]], dtype=f64),
        core.state.ground_vel,
        core.state.r,
    )
    action = np.zeros(env.action_space.shape, np.float32)  # no velocity: the UAVs stay put
    return env, cfg, action


def _hand_reward(cfg):
    """Reward (20) of `_hand_slot` from the closed forms: user served by UAV 0 at full power
    (M = 1: SINR = P beta_0 / (d^2 sigma^2)), target sensed by UAV 1 (transmitter, the nearer)
    and UAV 0 (receiver) at full power (Gamma = P varrho^2 / sigma^2), one UAV pair closer than
    D_0. Returns the reward and its three terms."""
    P, noise = cfg.p_max_w, cfg.noise_w
    gamma = P * cfg.beta0 / (100.0**2 * noise)
    d_tx = math.dist((115.0, 100.0, 100.0), (300.0, 250.0, 0.0))
    d_rx = math.dist((100.0, 100.0, 100.0), (300.0, 250.0, 0.0))
    Gamma = P * cfg.kappa2 * cfg.target_rcs_m2 / (d_tx**2 * d_rx**2) / noise
    se = math.log2(1.0 + gamma)
    sense = (
        cfg.f1 * min(cfg.gamma_thr / Gamma, cfg.sensing_ratio_cap) if Gamma < cfg.gamma_thr else 0.0
    )
    col = cfg.f_col * 1
    return se - sense - col, se, sense, col, Gamma


@pytest.mark.parametrize(
    "weights",
    [{}, {"f1": 2.0, "f_col": 3.0}, {"f1": 0.5, "f_col": 0.0, "sensing_ratio_cap": 1e6}],
)
def test_reward_terms_signs_and_weights_on_a_hand_built_slot(weights):
    env, cfg, action = _hand_slot(**weights)
    assert env.core.state.assoc.serving_user[0].tolist() == [0]
    assert env.core.state.assoc.serving_target[0].tolist() == [1]
    _, reward, _, _, info = env.step(action)
    want, se, sense, col, Gamma = _hand_reward(cfg)
    assert Gamma < cfg.gamma_thr and sense > 0  # the sensing term is active, and below the cap
    assert info["collisions"] == 1 and "speed_violations" not in info  # f2 removed (issue 29)
    assert info["spectral_efficiency"] == pytest.approx(se, rel=1e-9)
    assert info["sensing_sinr"][0] == pytest.approx(Gamma, rel=1e-9)
    assert info["sensing_penalty"] == pytest.approx(sense, rel=1e-9)
    assert reward == pytest.approx(want, rel=1e-9)
    # each term with its own sign: rate adds, the sensing and collision penalties subtract
    assert reward == pytest.approx(se - sense - col, rel=1e-9)


def test_reward_sensing_term_is_capped_and_vanishes_above_the_threshold():
    env, cfg, action = _hand_slot(sensing_ratio_cap=2.0)
    _, reward, _, _, info = env.step(action)
    want, se, _, col, Gamma = _hand_reward(cfg)
    assert cfg.gamma_thr / Gamma > 2.0  # the cap binds: the penalty is f_1 * cap
    assert info["sensing_penalty"] == pytest.approx(cfg.f1 * 2.0)
    env, cfg, action = _hand_slot(gamma_thr_db=-60.0)  # now the target is well above threshold
    _, reward, _, _, info = env.step(action)
    want, se, sense, col, Gamma = _hand_reward(cfg)
    assert Gamma >= cfg.gamma_thr and sense == 0.0 and info["sensing_penalty"] == 0.0
    assert reward == pytest.approx(se - col, rel=1e-9)


def test_gymnasium_module_prefix_form_registers_in_a_fresh_process():
    """gym.make("maisac:maisac/MAISAC-v0") imports `maisac` first, which registers the id."""
    code = (
        "import gymnasium as gym\n"
        "env = gym.make('maisac:maisac/MAISAC-v0', episode_slots=3)\n"
        "obs, _ = env.reset(seed=0)\n"
        "print(obs.shape[0], env.action_space.shape[0])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["397", "21"]  # the default action: 3 x 3 velocity, 12 logits


@pytest.mark.parametrize("scale", [1.0, 0.25])
def test_residual_flight_zero_action_is_the_heuristic_and_corrections_add(scale):
    """flight_action='residual': the zero action flies as the heuristic does (the heuristic's
    velocity part is then zero), and a correction a adds V a to the heuristic's command before
    the clip to V."""
    runs = {}
    for fa in ("absolute", "residual"):
        env = MAISACEnv(flight_action=fa, **SMALL)
        runs[fa] = rollout(env, "heuristic", 4)
    for a, b in zip(runs["absolute"], runs["residual"], strict=True):
        np.testing.assert_allclose(a[0]["uav"], b[0]["uav"], rtol=1e-6)
        assert a[2] == pytest.approx(b[2], rel=1e-6)
    env = MAISACEnv(flight_action="residual", flight_residual_scale=scale, **SMALL)
    env.reset(seed=4)
    core, cfg = env.core, env.config
    lay = core.layout
    assert np.all(_uav_blocks(env.heuristic_action(), lay)[:, :3] == 0)
    h = core.heuristic_velocity()[0].numpy()
    F = core.state.assoc.guidance[0].numpy()
    a = np.zeros(lay.size, np.float32)
    _uav_blocks(a, lay)[:, :3] = [0.0, 0.0, 1.0]  # at scale 1: cancel the heuristic's descent
    before = core.state.uav_pos[0].numpy().copy()
    env.step(a)
    cmd = cfg.v_max_m * (cfg.guidance_gain * F + h + scale * np.array([0.0, 0.0, 1.0]))
    norm = np.linalg.norm(cmd, axis=-1, keepdims=True)
    want = cmd * np.minimum(1.0, cfg.v_max_m / norm)  # clip_norm to V (17i)
    want[:, 2] = np.maximum(want[:, 2], cfg.z_min_m - before[:, 2])  # the altitude box (17g)
    np.testing.assert_allclose(core.state.uav_pos[0].numpy() - before, want, atol=1e-9)


# ---------------------------------------------------------------------------- per-slot views
def test_slot_beams_puts_each_served_entity_in_its_slot():
    """Loop reference: slot i of UAV n holds the beam of the i-th entity (targets first) that n
    serves; unoccupied slots are zero."""
    env = MAISACVectorEnv(3, episode_slots=6)
    env.reset(seed=7)
    core = env.core
    E = core.cfg.k_targets + core.cfg.k_users
    g = torch.Generator().manual_seed(0)
    ent = torch.complex(
        torch.randn(3, core.cfg.n_uav, E, 4, generator=g, dtype=torch.float64),
        torch.randn(3, core.cfg.n_uav, E, 4, generator=g, dtype=torch.float64),
    )
    got = core.physics.slot_beams(core.state, ent)
    alpha = core.state.alpha
    for b in range(3):
        for n in range(core.cfg.n_uav):
            served = [e for e in range(E) if alpha[b, n, e]]
            for i in range(core.cfg.xi):
                want = ent[b, n, served[i]] if i < len(served) else torch.zeros(4)
                torch.testing.assert_close(got[b, n, i], want.to(got.dtype))


def test_an_expanded_slot_state_evaluates_like_the_copy_it_repeats():
    """`SlotState.expand` repeats one copy's slot for many candidate actions (the optimiser's):
    frozen, expanded views of the same tensors, scored like the copy itself (to rounding: a
    batched matmul over another batch shape may round its last bit differently); another
    reading of the same slot is another `SlotPhysics`."""
    env = MAISACVectorEnv(
        2,
        episode_slots=6,
        beam_action="absolute",
        flight_action="residual",
        antenna_action="positions",
    )
    env.reset(seed=3)
    env.step(env.heuristic_action())  # a slot after one flight step
    core = env.core
    state, physics = core.state, core.physics
    env.action_space.seed(0)
    act = torch.as_tensor(env.action_space.sample(), dtype=torch.float64)
    _, ant, beams, logits = core.layout.split(act)
    r = physics.antenna_positions(state, ant)
    full = physics.evaluate(state, r, beams, logits)
    view = state.expand(1, 3)
    assert view.B == 3 and view.t == state.t
    assert view.uav_pos.data_ptr() == state.uav_pos[1].data_ptr()  # a view, not a copy
    rep = lambda x: x[1:2].expand(3, *x.shape[1:])  # noqa: E731
    out = physics.evaluate(view, rep(r), rep(beams), rep(logits))
    for k in ("user_sinr", "sensing_sinr", "power", "beams", "comm_gains"):
        torch.testing.assert_close(getattr(out, k), rep(getattr(full, k)), rtol=1e-13, atol=0)
    # another reading of the same slot: SLNR beams need no beams in the action
    slnr = SlotPhysics(core.cfg.replace(beam_action="slnr"))
    assert slnr.layout.beams.per_slot == 0
    assert torch.isfinite(
        slnr.evaluate(state.expand(0, 1), r[:1], None, logits[:1]).user_sinr
    ).all()
    with pytest.raises(dataclasses.FrozenInstanceError):
        view.uav_pos = state.uav_pos
    with pytest.raises(ValueError, match="b:"):
        state.expand(2, 2)
    with pytest.raises(ValueError, match="copies"):
        state.expand(0, 0)


def test_evaluate_returns_a_typed_outcome_with_documented_shapes():
    env = MAISACVectorEnv(
        2, episode_slots=4, beam_action="absolute", flight_action="residual", power_action="slot"
    )
    env.reset(seed=1)
    cfg, core = env.config, env.core
    _, ant, beams, logits = core.layout.split(torch.as_tensor(env.heuristic_action()).double())
    out = core.physics.evaluate(core.state, core.state.r, beams, logits)
    assert isinstance(out, SlotOutcome)
    B, N, Kc, Ks, M = 2, cfg.n_uav, cfg.k_users, cfg.k_targets, cfg.n_antennas
    shapes = {
        "user_sinr": (B, Kc), "user_rate": (B, Kc), "sensing_sinr": (B, Ks),
        "receiver": (B, Ks), "clutter": (B, Ks, Kc), "power": (B, N, Ks + Kc),
        "beams": (B, N, Ks + Kc, M), "comm_gains": (B, N, Kc, Kc), "sensing_gains": (B, Ks),
        "clutter_gains": (B, Ks),
    }  # fmt: skip
    assert SlotOutcome._fields == tuple(shapes)
    for name, shape in shapes.items():
        assert tuple(getattr(out, name).shape) == shape, name
    norms = out.beams.abs().square().sum(-1)[out.power > 0]  # the served pairs' unit beams
    torch.testing.assert_close(norms, torch.ones_like(norms))


@pytest.mark.parametrize(
    "overrides", [{}, {"n_antennas": 2, "k_users": 6}, {"n_uav": 4, "k_targets": 0}]
)
def test_observation_size_is_the_sum_of_its_parts(overrides):
    from maisac.env import observation_parts

    env = MAISACEnv(episode_slots=4, **overrides)
    obs, _ = env.reset(seed=0)
    sizes = [n for _, n in observation_parts(env.config)]
    assert obs.shape == (sum(sizes),) == env.observation_space.shape
    if not overrides:
        assert sum(sizes) == 397  # the documented default
        bare = env.config.replace(observation_features="none")
        assert sum(n for _, n in observation_parts(bare)) == 385
    # the first part is the user channels of eq. (7), scaled by z_min / sqrt(beta0)
    cfg = env.config
    state = env.core.state
    h = channel(state.uav_pos, state.user_pos, state.r, state.axis,
                cfg.wavelength_m, cfg.beta0)[0] * (cfg.z_min_m / math.sqrt(cfg.beta0))  # fmt: skip
    want = torch.view_as_real(h).movedim(-1, 0).reshape(-1).numpy().astype(np.float32)
    np.testing.assert_allclose(obs[: sizes[0]], np.clip(want, -1, 1), rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize(
    "readings",
    [
        {},
        {"beam_action": "absolute", "flight_action": "residual", "power_action": "slot"},
        {"antenna_action": "positions"},
    ],
)
def test_equal_power_sinr_part_is_what_the_heuristic_then_gets(readings):
    """The observation's last K_s + K_c entries are, in dB / 20, the SINRs that the heuristic's
    action (equal power) then earns in the step, targets relative to Gamma_thr. Without clutter
    the observation's mean RCS and the slot's draw agree, so they match exactly."""
    env = MAISACEnv(episode_slots=6, clutter_rcs_mean_m2=0.0, **readings)
    cfg = env.config
    E = cfg.k_targets + cfg.k_users
    obs, _ = env.reset(seed=3)
    for _ in range(5):
        feat = obs[-E:].astype(np.float64) * 20.0
        obs, _, _, _, info = env.step(env.heuristic_action())
        with np.errstate(divide="ignore"):  # an SINR of 0 (the beams give it no power): -inf dB
            want = 10 * np.log10(np.concatenate([info["sensing_sinr"] / cfg.gamma_thr,
                                                 info["user_sinr"]]))  # fmt: skip
        np.testing.assert_allclose(feat, np.clip(want, -20, 20), rtol=0, atol=2e-5)
    # with clutter, the observation uses the mean RCS: the users' part is unchanged and every
    # target's part is a fixed function of the geometry, not of the slot's draw
    env = MAISACEnv(episode_slots=6, **readings)
    env.reset(seed=3)
    core = env.core
    heur = core.heuristic_action()
    x = equal_power_sinr_db(core.physics, core.state, heur)
    other = replace(core.state, clutter_rcs=core.state.clutter_rcs * 7.0)  # another draw
    torch.testing.assert_close(equal_power_sinr_db(core.physics, other, heur), x, rtol=0, atol=0)


@pytest.mark.parametrize(
    "readings", [{}, {"antenna_sweeps": 1}, {"antenna_score_iters": 1}, {"beam_action": "slnr"}]
)
def test_the_layout_scores_sinrs_are_the_observations_own(readings):
    """Where the layout score used the slot's own beams, the observation takes the chosen
    layout's equal-split SINRs from it (`SlotPhysics.choose_layout`); they are what
    `equal_power_sinr_db` computes, exactly, at random actions. With the score's beams not the
    slot's (``antenna_score_iters`` != ``wmmse_iters``) they are computed apart."""
    env = MAISACVectorEnv(3, ScenarioConfig(episode_slots=5, **readings))
    core = env.core
    env.reset(seed=4)
    rng = np.random.default_rng(0)
    shared = readings.get("antenna_score_iters") is None
    for _ in range(4):
        obs, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        heur = core.heuristic_action()
        r = core.slot_layout(core.layout.split(heur.to(core.dtype)).antennas)
        want = equal_power_sinr_db(core.physics, core.state, heur, r)
        assert (core._layout_sinr is not None) == shared
        E = core.cfg.k_targets + core.cfg.k_users
        got = torch.as_tensor(obs[:, -E:], dtype=torch.float64) * 20.0
        torch.testing.assert_close(got, want.clamp(-20, 20), rtol=0, atol=2e-5)
        if shared:
            torch.testing.assert_close(core._layout_sinr, want, rtol=0, atol=1e-12)


def test_observation_without_features_is_the_state_alone():
    a = MAISACEnv(episode_slots=4)
    b = MAISACEnv(episode_slots=4, observation_features="none")
    oa, _ = a.reset(seed=1)
    ob, _ = b.reset(seed=1)
    np.testing.assert_array_equal(oa[: ob.size], ob)
    assert oa.size == ob.size + a.config.k_targets + a.config.k_users
    with pytest.raises(ValueError, match="observation_features"):
        MAISACEnv(observation_features="sinrs")


SPACE_SEED = 0


@pytest.mark.parametrize(
    "readings",
    [
        {},
        {"beam_action": "slnr"},
        {
            "beam_action": "absolute",
            "flight_action": "residual",
            "power_action": "slot",
            "antenna_action": "positions",
        },
        {"antenna_action": "aperture"},
    ],
)
def test_slot_model_gives_the_steps_reward_at_any_action(readings):
    """The slot model a step reports, evaluated at any other action (random beams, power
    logits, antenna entries and velocity), is the reward `step` returns for that action, less the
    collision penalty (the flight's), to rounding, also from float32 rows; its gradient is zero on
    the velocity and the central difference of that value on the other entries."""
    import copy

    env = MAISACEnv(episode_slots=6, **readings)
    env.reset(seed=7)
    env.action_space.seed(SPACE_SEED)  # the actions drawn below, the same every run
    env.step(env.action_space.sample() * 0.5)
    known = env.slot_entries().numpy()
    cfg = env.config
    assert known.sum() == env.action_space.shape[0] - 3 * cfg.n_uav  # all but the velocity
    a = np.asarray(env.action_space.sample() * 0.8, dtype=np.float64)
    info = copy.deepcopy(env).step(a)[4]
    model = info["slot_model"]
    assert model.shape == (env.slot_model_size,) and model.dtype == np.float64
    rng = np.random.default_rng(0)
    for _ in range(4):
        b = rng.uniform(-1, 1, a.shape)
        _, r, _, _, inf_b = copy.deepcopy(env).step(b)
        want = r + cfg.f_col * inf_b["collisions"]
        got = env.slot_model_reward(model, b).item()
        assert got == pytest.approx(want, rel=1e-10, abs=1e-10)
        got32 = env.slot_model_reward(model.astype(np.float32), b.astype(np.float32)).item()
        assert got32 == pytest.approx(want, rel=1e-3, abs=1e-3)
    x = torch.tensor(a, requires_grad=True)
    (g,) = torch.autograd.grad(env.slot_model_reward(model, x), x)
    assert (g.numpy()[~known] == 0).all()  # the velocity moves the next slot, not this one
    assert (g.numpy()[known] != 0).sum() >= known.sum() // 2  # the rest enters

    def central(j, eps):  # of the model's value, which equals the step's reward (above)
        up, down = a.copy(), a.copy()
        up[j] += eps
        down[j] -= eps
        return (env.slot_model_reward(model, up) - env.slot_model_reward(model, down)) / (2 * eps)

    eps = 2e-4  # the WMMSE iterations amplify rounding: smaller steps measure it, not the slope
    scale = float(g.abs().max())
    for j in np.flatnonzero(known)[:: max(1, known.sum() // 8)]:
        # Richardson's extrapolation of two central differences cancels their eps^2 term (the
        # reward oscillates fast in the antenna entries); to 1e-4 of the gradient's largest
        # entry, the order of the differences' rounding on the small entries
        fd = (4 * central(j, eps / 2) - central(j, eps)) / 3
        assert g[j].item() == pytest.approx(fd.item(), rel=1e-4, abs=1e-4 * scale)
    with pytest.raises(ValueError, match="model: needs"):
        env.slot_model_reward(model[:-1], a)


def test_slot_model_step_db_adds_the_gradient_of_a_logistic_step_and_not_its_value():
    """With step_db = tau, the gradient minus the exact one is the central difference of
    -f_1 sum_ks sigmoid((Gamma_thr,dB - Gamma_ks,dB) / tau), computed by hand from the sensing
    SINRs that `step` reports; the value is unchanged (`SlotPhysics.sensing_step_surrogate`)."""
    import copy

    env = MAISACEnv(episode_slots=6)
    env.reset(seed=5)
    env.action_space.seed(SPACE_SEED)
    env.step(env.action_space.sample() * 0.5)
    a = np.asarray(env.action_space.sample() * 0.8, dtype=np.float64)
    cfg = env.config
    tau = 6.0  # wide, so that every target's term is well above rounding
    model = copy.deepcopy(env).step(a)[4]["slot_model"]

    def stand_in(action):
        gamma = copy.deepcopy(env).step(action)[4]["sensing_sinr"]
        x = (cfg.gamma_thr_db - 10 * np.log10(gamma)) / tau
        return -cfg.f1 * np.sum(1 / (1 + np.exp(-x)))

    grads = {}
    for t in (0.0, tau):
        x = torch.tensor(a, requires_grad=True)
        value = env.slot_model_reward(model, x, t)
        (grads[t],) = torch.autograd.grad(value, x)
        grads[t, "value"] = value.item()
    assert grads[tau, "value"] == grads[0.0, "value"]
    diff = (grads[tau] - grads[0.0]).numpy()
    eps = 1e-6
    checked = 0
    for j in np.flatnonzero(env.power_entries().numpy()):
        up, down = a.copy(), a.copy()
        up[j] += eps
        down[j] -= eps
        fd = (stand_in(up) - stand_in(down)) / (2 * eps)
        assert diff[j] == pytest.approx(fd, rel=1e-4, abs=1e-7)
        checked += abs(fd) > 1e-3
    assert checked >= 3  # the term is not zero everywhere: the test can fail
    with pytest.raises(ValueError, match="step_db"):
        env.slot_model_reward(model, a, -1.0)


def test_both_envs_expose_the_slot_model_contract():
    """config, dtype, slot_model_size, slot_entries and an unconditional info['slot_model']
    ([S] for MAISACEnv, [B, S] float64 for the vector env); the removed keys are gone."""
    env = MAISACEnv(episode_slots=3)
    venv = MAISACVectorEnv(2, env.config, dtype=torch.float32)
    assert venv.config == env.config and env.dtype == torch.float64
    assert venv.dtype == torch.float32
    # the slot's geometry: 3N + 3K_c + 3K_s positions, 3N axes, NM antennas, NE association,
    # 2 K_s transmitters and receivers, K_c clutter RCS
    assert env.slot_model_size == venv.slot_model_size == 9 + 27 + 9 + 9 + 12 + 36 + 6 + 9
    assert torch.equal(env.slot_entries(), venv.slot_entries())
    assert env.slot_entries().shape == env.action_space.shape
    env.reset(seed=0)
    venv.reset(seed=0)
    info = env.step(env.action_space.sample())[4]
    vinfo = venv.step(venv.action_space.sample())[4]
    assert info["slot_model"].shape == (env.slot_model_size,)
    assert vinfo["slot_model"].shape == (2, venv.slot_model_size)
    assert info["slot_model"].dtype == vinfo["slot_model"].dtype == np.float64
    for gone in ("speed_violations", "reward_action_grad"):
        assert gone not in info and gone not in vinfo
    for name in ("reward_gradient", "reward_grad_step_db", "report_slot_model"):
        with pytest.raises(ValueError, match=name):  # removed switches: unknown config fields
            MAISACEnv(**{name: True})


def test_repeat_each_repeats_every_copy_in_a_row():
    """`SlotState.repeat_each(C)`: row b * C + c is copy b (what `SlotPhysics.layout_score`
    scores C candidate layouts of every copy on), equal to `expand` of that copy."""
    env = MAISACVectorEnv(3, episode_slots=4)
    env.reset(seed=2)
    state = env.core.state
    rep = state.repeat_each(2)
    assert rep.B == 6 and rep.t == state.t
    for b in range(3):
        one = state.expand(b, 2)
        for name in ("uav_pos", "user_pos", "target_pos", "axis", "r", "clutter_rcs"):
            torch.testing.assert_close(getattr(rep, name)[2 * b : 2 * b + 2], getattr(one, name))
        torch.testing.assert_close(rep.alpha[2 * b : 2 * b + 2], one.alpha)
    with pytest.raises(ValueError, match="copies"):
        state.repeat_each(0)


# ---------------------------------------------------------------------------- imagined copies
@pytest.mark.parametrize("scheme", ["proposed", "scheme1"])
def test_imagined_copies_step_like_the_core_until_it_reclusters(scheme):
    """`ScenarioCore.imagine(c)`: each copy repeated c times steps as the core does (the same
    draws, the same per-slot association) for as long as the core does not re-cluster; the
    core itself is untouched."""
    # the heuristic's flight: the imagined copies fly the heuristic's command
    cfg = ScenarioConfig(
        scheme=scheme, episode_slots=8, recluster_slots=4, flight_action="residual"
    )
    env = MAISACVectorEnv(2, cfg)
    env.reset(seed=11)
    env.step(env.heuristic_action())  # slot 1
    core = env.core
    before = core.state.uav_pos.clone()
    img = core.imagine(3)
    assert img.B == 6 and img.t == core.t
    for _ in range(2):  # slots 1, 2 -> 3: no re-clustering before slot 4
        a_img, a = img.heuristic_action(), core.heuristic_action()
        torch.testing.assert_close(a_img, a.repeat_interleave(3, dim=0), rtol=1e-12, atol=1e-12)
        _, r_img, _, i_img = img.step(a_img)
        torch.testing.assert_close(core.state.uav_pos, before)  # untouched so far
        _, r, _, info = core.step(a)
        before = core.state.uav_pos.clone()
        np.testing.assert_allclose(r_img, np.repeat(r, 3), rtol=1e-12)
        np.testing.assert_array_equal(i_img["serving_user"], np.repeat(info["serving_user"], 3, 0))


def test_an_imagined_core_may_change_the_readings_only():
    env = MAISACVectorEnv(1, ScenarioConfig(episode_slots=4))
    env.reset(seed=0)
    img = env.core.imagine(2, env.config.replace(antenna_action="fixed"))
    assert img.cfg.antenna_action == "fixed"
    with pytest.raises(ValueError, match="k_users"):
        env.core.imagine(2, env.config.replace(k_users=5))
    with pytest.raises(RuntimeError, match="reset"):
        MAISACVectorEnv(1, ScenarioConfig(episode_slots=4)).core.imagine(2)


def test_uav_next_flies_the_given_positions_and_refuses_a_broken_flight():
    cfg = ScenarioConfig(episode_slots=4)
    env = MAISACVectorEnv(2, cfg)
    env.reset(seed=2)
    core = env.core
    pos = core.state.uav_pos.clone()
    step = torch.zeros_like(pos)
    step[..., 0] = cfg.v_max_m  # exactly V along x, inside the box for these seeds
    new = (pos + step).clamp(max=cfg.area_m)
    core.step(core.heuristic_action(), uav_next=new)
    torch.testing.assert_close(core.state.uav_pos, new)
    pos = core.state.uav_pos.clone()
    far = pos.clone()
    far[0, 0, 1] += 1.01 * cfg.v_max_m if far[0, 0, 1] < cfg.area_m / 2 else -1.01 * cfg.v_max_m
    with pytest.raises(ValueError, match="uav_next.*17i"):
        core.step(core.heuristic_action(), uav_next=far)
    out = pos.clone()
    out[1, 1, 2] = cfg.z_max_m + 1.0
    with pytest.raises(ValueError, match="uav_next.*box"):
        core.step(core.heuristic_action(), uav_next=out)
    with pytest.raises(ValueError, match="uav_next.*shape"):
        core.step(core.heuristic_action(), uav_next=pos[:1])


def test_imagined_copies_without_the_draws_see_only_the_current_slot():
    """``knows_draws=False``: later attitudes zero, the clutter at its mean, the ground entities
    at their current velocities through the redraws; the current slot and the core untouched."""
    cfg = ScenarioConfig(episode_slots=30, user_resample_slots=5)
    env = MAISACVectorEnv(2, cfg)
    env.reset(seed=4)
    for _ in range(3):
        env.step(env.heuristic_action())
    core = env.core
    img = core.imagine(2, knows_draws=False)
    d, t = img.draw, core.t
    assert torch.equal(
        d.attitude[:, : t + 1], core.draw.attitude.repeat_interleave(2, 0)[:, : t + 1]
    )
    assert bool((d.attitude[:, t + 1 :] == 0).all())
    assert bool((d.clutter_rcs[:, t + 1 :] == cfg.clutter_rcs_mean_m2).all())
    assert not bool((core.draw.attitude[:, t + 1 :] == 0).all())  # the core keeps its draws
    v = core.state.ground_vel.repeat_interleave(2, 0)
    for slot in (5, 10, 25):
        torch.testing.assert_close(ground_velocity(cfg, d, slot), v)
    torch.testing.assert_close(img.state.uav_pos, core.state.uav_pos.repeat_interleave(2, 0))
    known = core.imagine(2)
    torch.testing.assert_close(known.draw.attitude, core.draw.attitude.repeat_interleave(2, 0))


# ---------------------------------------------------------------------------- the flight's model
@pytest.mark.parametrize(
    "readings",
    [
        dict(flight_residual_scale=1.0),
        dict(flight_action="absolute"),
        dict(scheme="scheme1"),
        dict(antenna_action="fixed", beam_action="slnr"),
    ],
)
def test_the_flight_model_is_the_next_slots_reward_where_the_action_flies(readings):
    """flight_model_weight w: the model's reward at the action taken is the slot's own plus w
    times the next slot's se - penalty under the heuristic's slot decisions (the environment's
    own next step, to rounding), and 0 after the episode's last slot."""
    import copy

    readings = {"flight_action": "residual", **readings}  # the flight model needs no ascent
    cfg = ScenarioConfig(episode_slots=4, recluster_slots=3, flight_model_weight=0.5, **readings)
    env = MAISACVectorEnv(2, cfg)
    env.reset(seed=7)
    env.action_space.seed(1)
    own = SlotPhysics(cfg.replace(flight_model_weight=0.0))
    G = own.slot_model_size
    assert env.slot_model_size == 2 * G + 3 * cfg.n_uav + 1
    for t in range(cfg.episode_slots):
        a = env.action_space.sample()
        _, reward, _, _, info = env.step(a)
        model = torch.as_tensor(info["slot_model"])
        act = torch.as_tensor(a, dtype=torch.float64)
        value = env.slot_model_reward(model, act).numpy()
        mine = own.slot_model_reward(model[:, :G], act).numpy()
        np.testing.assert_allclose(mine - cfg.f_col * info["collisions"], reward, rtol=1e-12)
        if t == cfg.episode_slots - 1:
            assert bool((model[:, -1] == 0).all())
            np.testing.assert_allclose(value, mine, rtol=1e-12)
            break
        nxt = copy.deepcopy(env)
        _, _, _, _, info1 = nxt.step(nxt.heuristic_action())
        want = info1["spectral_efficiency"] - info1["sensing_penalty"]
        np.testing.assert_allclose((value - mine) / 0.5, want, rtol=1e-12, atol=1e-12)


def test_the_flight_model_is_differentiable_in_the_velocity():
    cfg = ScenarioConfig(
        episode_slots=4,
        flight_model_weight=1.0,
        flight_residual_scale=0.5,
        flight_action="residual",
    )
    env = MAISACVectorEnv(1, cfg)
    env.reset(seed=2)
    _, _, _, _, info = env.step(env.heuristic_action())
    model = torch.as_tensor(info["slot_model"])
    vel = env.core.layout.split(torch.zeros(1, env.core.layout.size)).velocity
    lay = env.core.layout

    def f(v):
        act = lay.join(
            v,
            lay.split(torch.zeros(1, lay.size, dtype=v.dtype)).antennas,
            None,
            lay.power.zero(1, v.dtype),
        )
        return env.slot_model_reward(model, act)

    v = (
        0.3
        * torch.randn(vel.shape, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    ).requires_grad_()
    assert torch.autograd.gradcheck(f, (v,), eps=1e-6, atol=1e-5, rtol=1e-4)
    assert float(torch.autograd.grad(f(v).sum(), v)[0].abs().sum()) > 0


def test_the_flight_model_refuses_the_circle_and_free_beams():
    with pytest.raises(ValueError, match="flight_model_weight"):
        ScenarioConfig(scheme="scheme3", flight_action="residual", flight_model_weight=1.0)
    with pytest.raises(ValueError, match="flight_model_weight"):
        ScenarioConfig(beam_action="absolute", flight_action="residual", flight_model_weight=1.0)


def test_the_flight_model_replaces_the_critics_on_the_velocity_only_in_replace_mode():
    lay = ActionLayout.of(ScenarioConfig())
    vel = ~lay.slot_entries()
    assert int(vel.sum()) == 3 * ScenarioConfig().n_uav
    for mode, weight, want in (
        ("add", 1.0, ~vel),
        ("replace", 1.0, vel | ~vel),
        ("replace", 0.0, ~vel),
    ):
        env = MAISACEnv(
            ScenarioConfig(
                flight_model_weight=weight, flight_model_mode=mode, flight_action="residual"
            )
        )
        assert torch.equal(env.slot_entries(), want)
    with pytest.raises(ValueError, match="flight_model_mode"):
        ScenarioConfig(flight_model_mode="both")


# ---------------------------------------------------------------------------- the ascent flight
@pytest.mark.parametrize("starts,steps,rounds", [(1, 6, 1), (3, 2, 1), (5, 0, 1), (4, 0, 3)])
def test_the_ascent_flight_is_never_below_the_heuristics_on_its_model_and_is_flown(
    starts, steps, rounds
):
    """flight_action='ascent': u* in [-1, 1], the one-step model at u* at least its value at
    every start (u = 0, the heuristic's flight, among them; with steps 0 and one round it is the
    best start), and the zero action flies h + u* through the flight map."""
    cfg = ScenarioConfig(
        flight_action="ascent",
        episode_slots=5,
        flight_ascent_steps=steps,
        flight_ascent_starts=starts,
        flight_ascent_rounds=rounds,
    )
    env = MAISACVectorEnv(3, cfg)
    env.reset(seed=8)
    env.step(env.heuristic_action())
    core = env.core
    u = core.ascent_velocity()
    assert u.shape == (3, cfg.n_uav, 3) and float(u.abs().max()) <= 1.0
    # the same model, rebuilt here, scores u* at least as high as 0 (and higher somewhere)
    st, g = core.state, cfg.guidance_gain
    box = dict(v_max=cfg.v_max_m, guidance_gain=g, area=cfg.area_m, z_min=cfg.z_min_m,
               z_max=cfg.z_max_m)  # fmt: skip
    h = core.heuristic_velocity()
    offset = cfg.v_max_m * (g * st.assoc.guidance + h)
    img = core.imagine(1, knows_draws=False)
    img.advance(fly(st.uav_pos, h, st.assoc.guidance, **box), st.r)
    nxt = img.state.geometry(r=core.slot_layout(torch.zeros(3, 0, dtype=torch.float64)))
    score = lambda v: core.physics.flight_reward(st.geometry(), nxt, offset, v, 1.0, scale=1.0)  # noqa: E731
    assert bool((score(u) >= score(torch.zeros_like(u)) - 1e-9).all())
    assert bool((score(u) > score(torch.zeros_like(u)) + 1e-6).any())
    z0 = core.ascent_starts(starts, offset / cfg.v_max_m, torch.float64)
    assert z0.shape == (starts, 3, cfg.n_uav, 3)
    start_vals = torch.stack([score(torch.tanh(z)) for z in z0])  # [starts, B]
    assert bool((score(u) >= start_vals.max(0).values - 1e-9).all())
    if steps == 0 and rounds == 1:
        torch.testing.assert_close(score(u), start_vals.max(0).values, rtol=1e-12, atol=1e-9)
    if steps == 0 and rounds > 1:  # each round scores the design around the best so far
        best = torch.tanh(z0)[start_vals.argmax(0), torch.arange(3)]
        best_val = start_vals.max(0).values
        for rnd in range(1, rounds):
            zr = core.refined_starts(starts, best, 0.9 / 2**rnd)
            vals = torch.stack([score(torch.tanh(z)) for z in zr])
            j = vals.argmax(0)
            better = vals.max(0).values > best_val
            best = torch.where(better.view(-1, 1, 1), torch.tanh(zr)[j, torch.arange(3)], best)
            best_val = torch.maximum(best_val, vals.max(0).values)
        torch.testing.assert_close(u, best, rtol=1e-12, atol=1e-12)
        torch.testing.assert_close(score(u), best_val, rtol=1e-12, atol=1e-9)
    pos = st.uav_pos.clone()
    env.step(env.heuristic_action())
    want = fly(pos, h + u, st.assoc.guidance, **box)
    torch.testing.assert_close(core.state.uav_pos, want, rtol=1e-12, atol=1e-9)


def test_a_flight_value_is_added_to_the_ascents_objective_at_the_flown_positions():
    """`ScenarioCore.flight_value`: called with the flown positions of every start's rows and
    the next slot's geometry, it is added to the one-step model, so a value that pays for
    height flies every UAV at least as high as the model alone does (a metre higher on
    average); None is the one-step model alone, unchanged."""
    cfg = ScenarioConfig(flight_action="ascent", episode_slots=5, flight_ascent_starts=3)
    env = MAISACVectorEnv(2, cfg)
    env.reset(seed=4)
    env.step(env.heuristic_action())
    core = env.core
    plain = core.ascent_velocity()
    seen = []

    def value(pos, geom):
        seen.append((pos.shape, geom.uav_pos.shape, geom.user_pos.shape))
        return 1e4 * pos[..., 2].sum(-1)  # 10^4 a metre of height: far above the slot's reward

    core.flight_value = value
    lifted = core.ascent_velocity()
    assert seen and all(s == ((6, cfg.n_uav, 3), (6, cfg.n_uav, 3), (6, cfg.k_users, 3))
                        for s in seen)  # fmt: skip
    st, h = core.state, core.heuristic_velocity()
    box = dict(v_max=cfg.v_max_m, guidance_gain=cfg.guidance_gain, area=cfg.area_m,
               z_min=cfg.z_min_m, z_max=cfg.z_max_m)  # fmt: skip
    z_plain = fly(st.uav_pos, h + plain, st.assoc.guidance, **box)[..., 2]
    z_lifted = fly(st.uav_pos, h + lifted, st.assoc.guidance, **box)[..., 2]
    assert bool((z_lifted >= z_plain - 1e-9).all()) and float((z_lifted - z_plain).mean()) > 1.0
    core.flight_value = None
    torch.testing.assert_close(core.ascent_velocity(), plain, rtol=0, atol=0)


def test_the_ascent_starts_are_the_heuristic_the_last_displacement_and_a_fixed_design():
    """`ascent_starts`: u = 0 first, then the displacement the copy flew last slot (relative to
    the heuristic's offset; 0 before the first flight), then the same Sobol design each call,
    centred on it, every start within [-0.9, 0.9]."""
    cfg = ScenarioConfig(flight_action="ascent", episode_slots=5, flight_ascent_starts=6)
    env = MAISACVectorEnv(2, cfg)
    env.reset(seed=3)
    core = env.core
    offset = torch.rand(2, cfg.n_uav, 3, dtype=torch.float64) * 0.4 - 0.2
    z = core.ascent_starts(6, offset, torch.float64)
    assert torch.equal(z[0], torch.zeros_like(z[0])) and torch.equal(z[1], z[0])
    pos = core.state.uav_pos.clone()
    env.step(env.heuristic_action())
    last = (core.state.uav_pos - pos) / cfg.v_max_m
    z = core.ascent_starts(6, offset, torch.float64)
    assert torch.equal(z[0], torch.zeros_like(z[0]))
    torch.testing.assert_close(torch.tanh(z[1]), (last - offset).clamp(-0.9, 0.9))
    assert float(torch.tanh(z).abs().max()) <= 0.9 + 1e-12
    # the design is the same every call, centred on the last displacement
    z2 = core.ascent_starts(6, offset + 0.01, torch.float64)
    d1 = torch.tanh(z[2:]) - (last - offset)
    d2 = torch.tanh(z2[2:]) - (last - offset - 0.01)
    inside = (torch.tanh(z[2:]).abs() < 0.89) & (torch.tanh(z2[2:]).abs() < 0.89)
    torch.testing.assert_close(d1[inside], d2[inside])
    assert bool(inside.any())


def test_the_ascent_rounds_rescore_the_design_around_the_best_command_at_half_the_radius():
    """`refined_starts`: the best command first, then the same Sobol design as `ascent_starts`
    (up to its centre and radius) around it, inside (-1, 1); and ``flight_ascent_rounds`` is
    validated."""
    cfg = ScenarioConfig(flight_action="ascent", episode_slots=5, flight_ascent_starts=6)
    env = MAISACVectorEnv(2, cfg)
    env.reset(seed=3)
    core = env.core
    best = torch.rand(2, cfg.n_uav, 3, dtype=torch.float64) * 0.6 - 0.3
    z = core.refined_starts(6, best, 0.45)
    assert z.shape == (6, 2, cfg.n_uav, 3)
    torch.testing.assert_close(torch.tanh(z[0]), best, rtol=1e-12, atol=1e-12)
    d = torch.tanh(z[1:]) - best
    assert float(d.abs().max()) <= 0.45 + 1e-9 and float(d.abs().max()) > 0.1
    # the design of `ascent_starts` (radius 0.9, centred on the last displacement) scaled by 1/2
    first = core.ascent_starts(7, torch.zeros_like(best), torch.float64)[2:]
    torch.testing.assert_close(d, torch.tanh(first) / 2, rtol=1e-9, atol=1e-12)
    edge = core.refined_starts(4, torch.full_like(best, 0.99), 0.45)
    assert float(torch.tanh(edge).abs().max()) < 1.0 and bool(torch.isfinite(edge).all())
    with pytest.raises(ValueError, match="flight_ascent_rounds"):
        ScenarioConfig(flight_ascent_rounds=0)


def test_the_ascent_flight_refuses_free_beams_and_the_flight_model():
    with pytest.raises(ValueError, match="flight_action"):
        ScenarioConfig(flight_action="ascent", beam_action="absolute")
    with pytest.raises(ValueError, match="flight_model_weight"):
        ScenarioConfig(flight_action="ascent", flight_model_weight=1.0)
