"""Bistatic sensing model (model.md §5): eq. (14) gain and channel, the clutter ellipsoid, eq. (16)
sensing SINR, the scene-level SINR of every target, and the receiver-UAV rule.

References: closed forms written out by hand, numpy for the matrices, and a plain Python loop over
targets and clutter users for `target_sensing_sinr`.
"""

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from maisac.antenna import cos_steering, fa_positions, steering_vector
from maisac.config import ScenarioConfig
from maisac.sensing import (
    bistatic_gain,
    bistatic_scene,
    clutter_aware_beam,
    clutter_mask,
    receive_beam,
    select_receiver,
    sensing_channel,
    sensing_ok_fraction,
    sensing_sinr,
    target_sensing_sinr,
)

F64 = torch.float64
C128 = torch.complex128
CFG = ScenarioConfig()
LAMBDA, KAPPA2, NOISE = CFG.wavelength_m, CFG.kappa2, CFG.noise_w


def t64(x):
    return torch.as_tensor(x, dtype=F64)


def crandn(rng, *shape):
    return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)


def unit(x):
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def random_steering(rng, *shape):
    return np.exp(1j * rng.uniform(-np.pi, np.pi, size=shape))


def ground(rng, K, lo=0.0, hi=500.0):
    return np.concatenate([rng.uniform(lo, hi, size=(K, 2)), np.zeros((K, 1))], axis=1)


# ---------------------------------------------------------------------------- eq. (14)


def test_bistatic_gain_closed_form():
    # varrho = sqrt(kappa^2 eps / (d_tx^2 d_rx^2)); kappa^2 = 4, eps = 9, d = 2, 3: sqrt(36/36) = 1
    assert bistatic_gain(t64(2.0), t64(3.0), 9.0, 4.0).item() == pytest.approx(1.0)
    rng = np.random.default_rng(0)
    d_tx, d_rx = rng.uniform(80, 600, size=(2, 3, 5))
    rcs = rng.exponential(1.0, size=5)
    g = bistatic_gain(t64(d_tx), t64(d_rx), t64(rcs), KAPPA2).numpy()
    np.testing.assert_allclose(g, np.sqrt(KAPPA2 * rcs / (d_tx**2 * d_rx**2)), rtol=1e-13)


def test_sensing_channel_hand_case():
    # H = varrho a_rx a_tx^H: H[i, j] = varrho a_rx[i] conj(a_tx[j]).
    a_rx = torch.tensor([1.0, 1j], dtype=C128)
    a_tx = torch.tensor([1.0, -1j], dtype=C128)
    H = sensing_channel(t64(2.0), a_rx, a_tx)
    expected = 2.0 * np.array([[1 * 1, 1 * 1j], [1j * 1, 1j * 1j]])
    np.testing.assert_allclose(H.numpy(), expected, atol=1e-15)
    # It maps the transmitter's own steering vector onto the receiver's: H a_tx = varrho M a_rx
    np.testing.assert_allclose((H @ a_tx).numpy(), 2.0 * 2 * a_rx.numpy(), atol=1e-15)


def test_sensing_channel_against_numpy_batched():
    rng = np.random.default_rng(1)
    a_rx, a_tx = random_steering(rng, 2, 3, 4), random_steering(rng, 2, 3, 4)
    gain = rng.uniform(0.1, 1.0, size=(2, 3))
    H = sensing_channel(t64(gain), torch.as_tensor(a_rx), torch.as_tensor(a_tx)).numpy()
    assert H.shape == (2, 3, 4, 4)
    for i in range(2):
        for j in range(3):
            ref = gain[i, j] * np.outer(a_rx[i, j], a_tx[i, j].conj())
            np.testing.assert_allclose(H[i, j], ref, atol=1e-15)


def test_receive_beam_is_normalised_steering():
    rng = np.random.default_rng(2)
    a = random_steering(rng, 3, 4)
    u = receive_beam(torch.as_tensor(a)).numpy()
    np.testing.assert_allclose(u, a / 2.0, atol=1e-15)  # |a| = sqrt(M) = 2
    np.testing.assert_allclose(np.linalg.norm(u, axis=-1), 1.0)


# ---------------------------------------------------------------------------- clutter ellipsoid


def test_clutter_mask_hand_points():
    tx, rx = t64([0.0, 0.0, 100.0]), t64([200.0, 0.0, 100.0])
    target = t64([100.0, 150.0, 0.0])  # d_tx + d_rx = 2 * sqrt(100^2 + 150^2 + 100^2) = 412.3
    users = t64(
        [
            [100.0, 0.0, 0.0],  # midpoint under the two UAVs: 2 * 141.4 = 282.8, inside
            [100.0, 150.0, 0.0],  # on the target: on the boundary, inside
            [100.0, 149.0, 0.0],  # just inside
            [100.0, -149.0, 0.0],  # mirror image, just inside
            [100.0, 151.0, 0.0],  # just outside
            [400.0, 400.0, 0.0],  # far away
            [0.0, 0.0, 0.0],  # straight under the transmitter: 100 + 223.6, inside
        ]
    )
    mask = clutter_mask(tx, rx, target, users)
    assert mask.dtype == torch.bool
    assert mask.tolist() == [True, True, True, True, False, False, True]


@settings(max_examples=60)
@given(seed=st.integers(0, 2**31 - 1), K=st.integers(1, 12))
def test_clutter_mask_is_exactly_the_ellipsoid(seed, K):
    rng = np.random.default_rng(seed)
    tx, rx = rng.uniform([0, 0, 80], [500, 500, 120], size=(2, 3))
    target = ground(rng, 1)[0]
    users = ground(rng, K)
    mask = clutter_mask(t64(tx), t64(rx), t64(target), t64(users)).numpy()
    d_u = np.linalg.norm(users - tx, axis=1) + np.linalg.norm(users - rx, axis=1)
    d_t = np.linalg.norm(target - tx) + np.linalg.norm(target - rx)
    margin = 1e-9 * d_t
    assert not np.any(mask & (d_u > d_t + margin))  # never a user outside
    assert np.all(mask[d_u < d_t - margin])  # every user inside


def test_clutter_mask_batches_over_targets():
    rng = np.random.default_rng(3)
    tx, rx = t64(rng.uniform([0, 0, 80], [500, 500, 120], size=(2, 4, 3)))  # [K_s, 3] each
    targets, users = t64(ground(rng, 4)), t64(ground(rng, 9))
    mask = clutter_mask(tx, rx, targets, users.unsqueeze(-3))
    assert mask.shape == (4, 9)
    for s in range(4):
        assert torch.equal(mask[s], clutter_mask(tx[s], rx[s], targets[s], users))


# ---------------------------------------------------------------------------- eq. (16)


def test_sensing_sinr_without_clutter_closed_form():
    rng = np.random.default_rng(4)
    M, p, varrho, noise = 4, 0.6, 3e-7, 1e-14
    a_rx, a_tx = random_steering(rng, M), random_steering(rng, M)
    u = receive_beam(torch.as_tensor(a_rx))
    w = unit(crandn(rng, M))
    H = sensing_channel(t64(varrho), torch.as_tensor(a_rx), torch.as_tensor(a_tx))
    H_c = sensing_channel(t64([1.0, 2.0]), *torch.as_tensor(random_steering(rng, 2, 2, M)))
    mask = torch.zeros(2, dtype=torch.bool)  # candidates present but outside: ignored
    gamma = sensing_sinr(H, H_c, mask, u, torch.as_tensor(w), t64(p), noise).item()
    expected = (
        p * varrho**2 * abs(np.vdot(u.numpy(), a_rx)) ** 2 * abs(np.vdot(a_tx, w)) ** 2 / noise
    )
    assert gamma == pytest.approx(expected, rel=1e-12)
    # and with maximum-ratio transmit and receive beams: p varrho^2 M^2 / sigma^2
    w_mr = torch.as_tensor(a_tx / math.sqrt(M))
    gamma_mr = sensing_sinr(H, H_c, mask, u, w_mr, t64(p), noise).item()
    assert gamma_mr == pytest.approx(p * varrho**2 * M**2 / noise, rel=1e-12)


def test_sensing_sinr_with_clutter_against_numpy():
    rng = np.random.default_rng(5)
    M, C, p, noise = 3, 5, 0.8, 1e-3
    a_rx, a_tx = random_steering(rng, M), random_steering(rng, M)
    ac_rx, ac_tx = random_steering(rng, C, M), random_steering(rng, C, M)
    g_c = rng.uniform(0.1, 1.0, size=C)
    mask = np.array([True, False, True, True, False])
    u = a_rx / math.sqrt(M)
    w = unit(crandn(rng, M))
    H = sensing_channel(t64(0.9), torch.as_tensor(a_rx), torch.as_tensor(a_tx))
    H_c = sensing_channel(t64(g_c), torch.as_tensor(ac_rx), torch.as_tensor(ac_tx))
    gamma = sensing_sinr(
        H, H_c, torch.as_tensor(mask), torch.as_tensor(u), torch.as_tensor(w), t64(p), noise
    ).item()
    sig = p * abs(u.conj() @ (0.9 * np.outer(a_rx, a_tx.conj())) @ w) ** 2
    clut = sum(
        p * abs(u.conj() @ (g_c[c] * np.outer(ac_rx[c], ac_tx[c].conj())) @ w) ** 2
        for c in range(C)
        if mask[c]
    )
    assert gamma == pytest.approx(sig / (clut + noise), rel=1e-12)


# ---------------------------------------------------------------------------- scene-level SINR


def loop_target_sinr(a_t, a_u, uav, targets, users, tx, rx, w, p, rcs_t, rcs_c, kappa2, noise):
    """Eqs. (14)-(16) target by target, clutter user by clutter user (numpy, one scene)."""
    K_s, K_c = len(targets), len(users)
    gamma, mask = np.zeros(K_s), np.zeros((K_s, K_c), dtype=bool)
    for s in range(K_s):
        n, j = tx[s], rx[s]
        dn, dj = np.linalg.norm(uav[n] - targets[s]), np.linalg.norm(uav[j] - targets[s])
        varrho = math.sqrt(kappa2 * rcs_t[s] / (dn**2 * dj**2))
        H = varrho * np.outer(a_t[j, s], a_t[n, s].conj())
        u = a_t[j, s] / np.linalg.norm(a_t[j, s])
        signal = p[s] * abs(u.conj() @ H @ w[s]) ** 2
        clutter = 0.0
        for c in range(K_c):
            cn, cj = np.linalg.norm(uav[n] - users[c]), np.linalg.norm(uav[j] - users[c])
            if cn + cj <= dn + dj:
                mask[s, c] = True
                varrho_c = math.sqrt(kappa2 * rcs_c[c] / (cn**2 * cj**2))
                H_c = varrho_c * np.outer(a_u[j, c], a_u[n, c].conj())
                clutter += p[s] * abs(u.conj() @ H_c @ w[s]) ** 2
        gamma[s] = signal / (clutter + noise)
    return gamma, mask


def random_sensing_scene(rng, N, K_s, K_c, M, area=300.0):
    uav = rng.uniform([0, 0, 80], [area, area, 120], size=(N, 3))
    targets, users = ground(rng, K_s, hi=area), ground(rng, K_c, hi=area)
    tx = rng.integers(0, N, size=K_s)
    rx = (tx + rng.integers(1, N, size=K_s)) % N  # any UAV but the transmitter
    return dict(
        a_t=random_steering(rng, N, K_s, M),
        a_u=random_steering(rng, N, K_c, M),
        uav=uav,
        targets=targets,
        users=users,
        tx=tx,
        rx=rx,
        w=unit(crandn(rng, K_s, M)),
        p=rng.uniform(0.1, 1.0, size=K_s),
        rcs_t=rng.uniform(5.0, 15.0, size=K_s),
        rcs_c=rng.exponential(1.0, size=K_c),
    )


def call_target_sinr(sc, kappa2=KAPPA2, noise=NOISE):
    return target_sensing_sinr(
        torch.as_tensor(sc["a_t"]),
        torch.as_tensor(sc["a_u"]),
        t64(sc["uav"]),
        t64(sc["targets"]),
        t64(sc["users"]),
        torch.as_tensor(sc["tx"]),
        torch.as_tensor(sc["rx"]),
        torch.as_tensor(sc["w"]),
        t64(sc["p"]),
        t64(sc["rcs_t"]),
        t64(sc["rcs_c"]),
        kappa2,
        noise,
    )


@pytest.mark.parametrize(
    "N, K_s, K_c, M", [(2, 1, 1, 1), (3, 3, 9, 4), (4, 2, 12, 3), (3, 5, 20, 8)]
)
def test_target_sensing_sinr_against_loop(N, K_s, K_c, M):
    rng = np.random.default_rng(100 * N + 10 * K_s + M)
    sc = random_sensing_scene(rng, N, K_s, K_c, M)
    gamma, mask = call_target_sinr(sc)
    ref_gamma, ref_mask = loop_target_sinr(**sc, kappa2=KAPPA2, noise=NOISE)
    assert gamma.shape == (K_s,) and mask.shape == (K_s, K_c)
    np.testing.assert_array_equal(mask.numpy(), ref_mask)
    np.testing.assert_allclose(gamma.numpy(), ref_gamma, rtol=1e-10)
    if K_c >= 9:
        assert ref_mask.any()  # the clutter term is exercised


def test_target_sensing_sinr_no_users_is_clutter_free():
    rng = np.random.default_rng(7)
    sc = random_sensing_scene(rng, 3, 3, 0, 4)
    gamma, mask = call_target_sinr(sc)
    assert mask.shape == (3, 0)
    ref, _ = loop_target_sinr(**sc, kappa2=KAPPA2, noise=NOISE)
    np.testing.assert_allclose(gamma.numpy(), ref, rtol=1e-12)


def test_target_sensing_sinr_batched_equals_looped():
    rng = np.random.default_rng(8)
    scenes = [random_sensing_scene(rng, 3, 3, 9, 4) for _ in range(6)]
    batch = {
        k: np.stack([s[k] for s in scenes]).reshape(2, 3, *scenes[0][k].shape) for k in scenes[0]
    }
    gamma, mask = call_target_sinr(batch)
    assert gamma.shape == (2, 3, 3) and mask.shape == (2, 3, 3, 9)
    for i, s in enumerate(scenes):
        g1, m1 = call_target_sinr(s)
        torch.testing.assert_close(gamma.reshape(6, 3)[i], g1)
        assert torch.equal(mask.reshape(6, 3, 9)[i], m1)


def test_target_sensing_sinr_scalar_target_rcs_broadcasts():
    rng = np.random.default_rng(9)
    sc = random_sensing_scene(rng, 3, 2, 5, 4)
    sc["rcs_t"] = np.full(2, 10.0)
    g_vec, _ = call_target_sinr(sc)
    args = dict(sc)
    g_scalar, _ = target_sensing_sinr(
        torch.as_tensor(args["a_t"]),
        torch.as_tensor(args["a_u"]),
        t64(args["uav"]),
        t64(args["targets"]),
        t64(args["users"]),
        torch.as_tensor(args["tx"]),
        torch.as_tensor(args["rx"]),
        torch.as_tensor(args["w"]),
        t64(args["p"]),
        10.0,
        t64(args["rcs_c"]),
        KAPPA2,
        NOISE,
    )
    torch.testing.assert_close(g_scalar, g_vec)


@given(seed=st.integers(0, 2**31 - 1), N=st.integers(2, 4), K_c=st.integers(0, 10))
def test_target_sensing_sinr_finite_and_non_negative(seed, N, K_c):
    rng = np.random.default_rng(seed)
    sc = random_sensing_scene(rng, N, 3, K_c, 4)
    if K_c:
        sc["users"][0] = sc["targets"][0]  # a user on top of a target
    gamma, _ = call_target_sinr(sc)
    assert torch.all(torch.isfinite(gamma)) and torch.all(gamma >= 0)


# ---------------------------------------------------------------------------- receiver rule


def ref_receiver(tx, uav, target, load, shared):
    """model.md §5 in plain Python: a sharing UAV other than tx (closest), else fewest users,
    ties to the closest."""
    others = [j for j in range(len(uav)) if j != tx]
    dist = {j: math.dist(uav[j], target) for j in others}
    sharing = [j for j in others if shared[j]]
    if sharing:
        return min(sharing, key=dist.get)
    return min(others, key=lambda j: (load[j], dist[j]))


def _select(tx, uav, targets, load, shared):
    return select_receiver(
        torch.as_tensor(tx), t64(uav), t64(targets), torch.as_tensor(load), torch.as_tensor(shared)
    ).tolist()


def test_select_receiver_prefers_a_sharing_uav():
    uav = [[0, 0, 100], [10, 0, 100], [200, 0, 100], [100, 0, 100]]
    target = [[0, 0, 0]]
    # UAVs 2 and 3 share one cluster; UAV 1 is closer and less loaded, but 3 is the sharing one
    # closest to the target.
    assert _select([0], uav, target, [1, 0, 7, 7], [False, False, True, True]) == [3]
    # the transmitter shares its cluster with UAV 2: UAV 2 receives
    assert _select([0], uav, target, [4, 0, 4, 9], [True, False, True, False]) == [2]


def test_select_receiver_fewest_users_then_closest():
    uav = [[0, 0, 100], [10, 0, 100], [300, 0, 100], [200, 0, 100]]
    target = [[0, 0, 0]]
    none = [False] * 4
    assert _select([0], uav, target, [0, 5, 2, 3], none) == [2]  # fewest, although farthest
    assert _select([0], uav, target, [0, 5, 2, 2], none) == [3]  # tie on load: the closer
    assert _select([0], uav, target, [9, 1, 1, 1], none) == [1]  # all tied: the closest
    # the transmitter has the fewest users and is closest, but is never chosen
    assert _select([1], uav, target, [3, 0, 3, 5], none) == [0]


def test_select_receiver_two_uavs_is_the_other():
    uav = [[0, 0, 100], [50, 0, 100]]
    assert _select([0, 1, 1], uav, [[0, 0, 0]] * 3, [0, 9], [False, False]) == [1, 0, 0]
    assert _select([0, 1], uav, [[0, 0, 0]] * 2, [3, 3], [True, True]) == [1, 0]


def test_select_receiver_refuses_one_uav():
    with pytest.raises(ValueError, match="2 UAVs"):
        _select([0], [[0, 0, 100]], [[0, 0, 0]], [0], [False])


@settings(max_examples=60)
@given(
    seed=st.integers(0, 2**31 - 1),
    N=st.integers(2, 5),
    K_s=st.integers(1, 4),
    max_load=st.integers(0, 4),
)
def test_select_receiver_matches_rule_and_never_the_transmitter(seed, N, K_s, max_load):
    rng = np.random.default_rng(seed)
    uav = rng.uniform([0, 0, 80], [500, 500, 120], size=(N, 3))
    targets = ground(rng, K_s)
    tx = rng.integers(0, N, size=K_s)
    load = rng.integers(0, max_load + 1, size=N)
    shared = rng.random(N) < 0.3
    rx = _select(tx, uav, targets, load, shared)
    for s in range(K_s):
        assert 0 <= rx[s] < N and rx[s] != tx[s]
        assert rx[s] == ref_receiver(tx[s], uav, targets[s], load, shared)
        if N == 2:
            assert rx[s] == 1 - tx[s]


def test_select_receiver_batched_equals_looped():
    rng = np.random.default_rng(10)
    B, N, K_s = 5, 3, 3
    uav = rng.uniform([0, 0, 80], [500, 500, 120], size=(B, N, 3))
    targets = np.stack([ground(rng, K_s) for _ in range(B)])
    tx = rng.integers(0, N, size=(B, K_s))
    load = rng.integers(0, 3, size=(B, N))
    shared = rng.random((B, N)) < 0.3
    rx = _select(tx, uav, targets, load, shared)
    for b in range(B):
        assert rx[b] == _select(tx[b], uav[b], targets[b], load[b], shared[b])


# ---------------------------------------------------------------------------- gradients, dtypes


def _steered_scene(rng, N=3, K_s=2, K_c=4, M=3):
    """Small scene whose steering vectors come from antenna positions r, with clutter present."""
    uav = t64(rng.uniform([0, 0, 80], [60, 60, 100], size=(N, 3)))
    targets, users = t64(ground(rng, K_s, hi=60)), t64(ground(rng, K_c, hi=60))
    ang = rng.uniform(-math.pi, math.pi, size=N)
    axis = t64(np.stack([np.cos(ang), np.sin(ang), np.zeros(N)], axis=1))
    r = t64(np.sort(rng.uniform(-0.3, 0.3, size=(N, M)), axis=-1))
    tx = torch.arange(K_s) % N
    rx = (tx + 1) % N
    w = torch.as_tensor(unit(crandn(rng, K_s, M)))
    p = t64(rng.uniform(0.2, 1.0, size=K_s))
    rcs_c = t64(rng.exponential(1.0, size=K_c) + 0.5)
    return uav, targets, users, axis, r, tx, rx, w, p, rcs_c


def test_target_sensing_sinr_gradcheck_beams_power_positions():
    rng = np.random.default_rng(11)
    uav, targets, users, axis, r, tx, rx, w, p, rcs_c = _steered_scene(rng)
    # noise of the order of one target's echo, so the SINRs are of order one
    noise = KAPPA2 * 10.0 / 100.0**4

    def f(w, r, p):
        a_t = steering_vector(r, cos_steering(axis, uav, targets), LAMBDA)
        a_u = steering_vector(r, cos_steering(axis, uav, users), LAMBDA)
        gamma, mask = target_sensing_sinr(
            a_t, a_u, uav, targets, users, tx, rx, w, p, 10.0, rcs_c, KAPPA2, noise
        )
        assert mask.any()  # the clutter term takes part in the gradient
        return gamma

    inputs = (w.clone().requires_grad_(), r.clone().requires_grad_(), p.clone().requires_grad_())
    assert torch.autograd.gradcheck(f, inputs)


@pytest.mark.parametrize(
    "real, cplx", [(torch.float32, torch.complex64), (torch.float64, torch.complex128)]
)
def test_dtype_follows_input(real, cplx):
    rng = np.random.default_rng(12)
    uav, targets, users, axis, r, tx, rx, w, p, rcs_c = _steered_scene(rng)
    uav, targets, users, axis, r, p, rcs_c = (
        x.to(real) for x in (uav, targets, users, axis, r, p, rcs_c)
    )
    w = w.to(cplx)
    a_t = steering_vector(r, cos_steering(axis, uav, targets), LAMBDA)
    a_u = steering_vector(r, cos_steering(axis, uav, users), LAMBDA)
    assert a_t.dtype == cplx
    gamma, mask = target_sensing_sinr(
        a_t, a_u, uav, targets, users, tx, rx, w, p, 10.0, rcs_c, KAPPA2, NOISE
    )
    assert gamma.dtype == real and mask.dtype == torch.bool
    assert bistatic_gain(uav[:, 0], uav[:, 1], 10.0, KAPPA2).dtype == real
    H = sensing_channel(p, a_t[0], a_t[1])
    assert H.dtype == cplx
    assert receive_beam(a_t).dtype == cplx


def test_full_power_mr_sensing_snr_default_scenario():
    # Two UAVs at 120 m, target 150 m from both (90 m horizontally), MR beams, no clutter:
    # Gamma = P kappa^2 eps M^2 / (d^4 sigma^2) = 30 - 51.04 + 10 - 87.04 + 12.04 + 110 dB
    M = CFG.n_antennas
    uav = t64([[160.0, 250.0, 120.0], [340.0, 250.0, 120.0]])
    target = t64([[250.0, 250.0, 0.0]])
    axis = t64([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    r = fa_positions(M, CFG.d_min_m, dtype=F64).expand(2, M)
    a_t = steering_vector(r, cos_steering(axis, uav, target), LAMBDA)
    w = a_t[0] / math.sqrt(M)  # MR transmit beam of UAV 0 toward the target
    gamma, _ = target_sensing_sinr(
        a_t,
        torch.zeros(2, 0, M, dtype=C128),
        uav,
        target,
        torch.zeros(0, 3, dtype=F64),
        torch.tensor([0]),
        torch.tensor([1]),
        w,
        t64([CFG.p_max_w]),
        CFG.target_rcs_m2,
        torch.zeros(0, dtype=F64),
        KAPPA2,
        NOISE,
    )
    expected = CFG.p_max_w * KAPPA2 * CFG.target_rcs_m2 * M**2 / (150.0**4 * NOISE)
    assert gamma.item() == pytest.approx(expected, rel=1e-12)
    assert 10 * math.log10(gamma.item()) == pytest.approx(23.96, abs=0.01)


# ---------------------------------------------------------------------------- clutter-aware beam
def _scene_and_steering(rng, N=3, K_s=2, K_c=6, M=4, hi=80):
    uav = t64(rng.uniform([0, 0, 80], [hi, hi, 100], size=(N, 3)))
    targets, users = t64(ground(rng, K_s, hi=hi)), t64(ground(rng, K_c, hi=hi))
    ang = rng.uniform(-math.pi, math.pi, size=N)
    axis = t64(np.stack([np.cos(ang), np.sin(ang), np.zeros(N)], axis=1))
    r = t64(np.sort(rng.uniform(-0.6, 0.6, size=(N, M)), axis=-1))
    tx = torch.arange(K_s) % N
    rx = (tx + 1) % N
    a_t = steering_vector(r, cos_steering(axis, uav, targets), LAMBDA)
    a_u = steering_vector(r, cos_steering(axis, uav, users), LAMBDA)
    return uav, targets, users, tx, rx, a_t, a_u, r, axis


def test_clutter_aware_beam_without_clutter_is_maximum_ratio():
    rng = np.random.default_rng(20)
    uav, targets, users, tx, rx, a_t, a_u, *_ = _scene_and_steering(rng)
    scene = bistatic_scene(a_t, a_u, uav, targets, users, tx, rx)
    scene = scene._replace(mask=torch.zeros_like(scene.mask))
    w = clutter_aware_beam(scene, t64([0.2, 0.2]), 10.0, 1.0, KAPPA2, NOISE)
    M = a_t.shape[-1]
    torch.testing.assert_close(w, scene.a_tx_t / math.sqrt(M))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), M=st.integers(1, 6))
def test_clutter_aware_beam_reaches_the_closed_form_and_beats_other_beams(seed, M):
    """At the mean clutter RCS its sensing SINR (16) is a^H D^{-1} a, and neither maximum ratio
    nor any random unit beam does better."""
    rng = np.random.default_rng(seed)
    uav, targets, users, tx, rx, a_t, a_u, *_ = _scene_and_steering(rng, M=M)
    scene = bistatic_scene(a_t, a_u, uav, targets, users, tx, rx)
    p, mean_rcs, noise = t64([0.3, 0.1]), 1.0, NOISE * 1e4  # clutter and noise both matter
    w = clutter_aware_beam(scene, p, 10.0, mean_rcs, KAPPA2, noise)
    rcs = torch.full((users.shape[0],), mean_rcs, dtype=F64)

    def gamma(beam):
        g, _ = target_sensing_sinr(
            a_t, a_u, uav, targets, users, tx, rx, beam, p, 10.0, rcs, KAPPA2, noise, scene=scene
        )
        return g.numpy()

    best = gamma(w)
    for s in range(2):  # the closed form, from the definitions of (14) and (16) with numpy
        n, j = int(tx[s]), int(rx[s])
        d = lambda a, b: np.linalg.norm(a - b)  # noqa: E731
        g_t2 = KAPPA2 * 10.0 / (d(uav[n], targets[s]) * d(uav[j], targets[s])) ** 2
        u = a_t[j, s].numpy() / math.sqrt(M)
        D = noise / (p[s].item() * g_t2 * M) * np.eye(M, dtype=complex)
        for c in np.flatnonzero(scene.mask[s].numpy()):
            g_c2 = KAPPA2 * mean_rcs / (d(uav[n], users[c]) * d(uav[j], users[c])) ** 2
            a_nc = a_u[n, c].numpy()
            D += (
                g_c2
                * abs(np.vdot(u, a_u[j, c].numpy())) ** 2
                / (g_t2 * M)
                * np.outer(a_nc, a_nc.conj())
            )
        a = a_t[n, s].numpy()
        assert best[s] == pytest.approx(np.real(a.conj() @ np.linalg.solve(D, a)), rel=1e-9)
    rivals = [scene.a_tx_t / math.sqrt(M)] + [
        torch.as_tensor(unit(crandn(rng, 2, M))) for _ in range(10)
    ]
    for v in rivals:
        assert np.all(gamma(v) <= best * (1 + 1e-9))


def test_clutter_aware_beam_gradcheck_positions():
    rng = np.random.default_rng(21)
    uav, targets, users, tx, rx, a_t, a_u, r, axis = _scene_and_steering(rng, M=3, hi=60)
    noise = KAPPA2 * 10.0 / 100.0**4

    def f(r):
        a_t = steering_vector(r, cos_steering(axis, uav, targets), LAMBDA)
        a_u = steering_vector(r, cos_steering(axis, uav, users), LAMBDA)
        scene = bistatic_scene(a_t, a_u, uav, targets, users, tx, rx)
        assert scene.mask.any()
        return clutter_aware_beam(scene, t64([0.3, 0.3]), 10.0, 1.0, KAPPA2, noise)

    assert torch.autograd.gradcheck(f, (r.clone().requires_grad_(),))


def test_target_sensing_sinr_takes_a_precomputed_scene():
    rng = np.random.default_rng(22)
    uav, targets, users, tx, rx, a_t, a_u, *_ = _scene_and_steering(rng)
    w = torch.as_tensor(unit(crandn(rng, 2, 4)))
    p, rcs = t64([0.2, 0.4]), t64(rng.exponential(1.0, size=6))
    args = (a_t, a_u, uav, targets, users, tx, rx, w, p, 10.0, rcs, KAPPA2, NOISE)
    scene = bistatic_scene(a_t, a_u, uav, targets, users, tx, rx)
    g0, m0 = target_sensing_sinr(*args)
    g1, m1 = target_sensing_sinr(*args, scene=scene)
    torch.testing.assert_close(g0, g1)
    assert torch.equal(m0, m1) and torch.equal(m1, scene.mask)


# ----------------------------------------------------------------------------- the sensing metric
def test_sensing_ok_fraction_is_met_over_pairs_and_one_without_targets():
    assert sensing_ok_fraction(3, 4) == 0.75
    assert sensing_ok_fraction(0, 0) == 1.0  # no targets: nothing missed
    ok = np.array([[True, False], [True, True]])
    assert sensing_ok_fraction(ok.sum(), ok.size) == pytest.approx(ok.mean())
    empty = np.zeros((5, 0), dtype=bool)
    assert sensing_ok_fraction(empty.sum(), empty.size) == 1.0


def test_every_report_uses_the_one_sensing_definition_without_targets(tmp_path):
    """Training metrics, evaluation, the recorder and the optimiser all report 1.0 for a scenario
    without targets (they used to say 1.0, NaN and 1.0)."""
    from maisac.env import MAISACEnv
    from maisac.evaluation import evaluate
    from maisac.metrics import EpochStats
    from maisac.optimise import _ok_fraction
    from maisac.record import record_episode

    stats = EpochStats()
    stats.add_info({"sensing_ok": np.zeros(0, dtype=bool)})
    assert stats.summary()["sensing_ok_frac"] == 1.0
    assert _ok_fraction({"sensing_ok": np.zeros(0, dtype=bool)}) == 1.0
    cfg = ScenarioConfig(k_targets=0, episode_slots=3)
    env = MAISACEnv(cfg)
    heuristic = lambda obs, env: env.unwrapped.heuristic_action()  # noqa: E731
    res = evaluate(env, heuristic, episodes=2, seed=0)
    assert res["sensing_ok_frac"] == 1.0 and res["sensing_all_ok_frac"] == 1.0
    summary = record_episode(MAISACEnv(cfg), "heuristic", tmp_path / "e.rrd", seed=0)
    assert summary["sensing_satisfaction"] == 1.0
    assert not math.isnan(summary["sensing_satisfaction"])
