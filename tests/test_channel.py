"""Communication model (model.md §4): distance, eq. (7) channel, eqs. (10)-(12) SINR, eq. (13) rate,
and the per-UAV power split of eq. (8) / (17a).

The SINR reference is a plain Python loop over users and beams written from eqs. (10)-(12) with
the h_{m,k} Reading (model.md §4) of the inter-UAV term; hand-case channels are built with numpy.
"""

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from maisac.antenna import cos_steering, fa_positions, steering_vector
from maisac.channel import (
    channel,
    comm_sinr,
    distance,
    los_channel,
    rate,
    slnr_beams,
    split_power,
    wmmse_beams,
    wmmse_step,
)
from maisac.config import ScenarioConfig

F64 = torch.float64
C128 = torch.complex128
CFG = ScenarioConfig()
LAMBDA, BETA0, NOISE, P_MAX = CFG.wavelength_m, CFG.beta0, CFG.noise_w, CFG.p_max_w


def t64(x):
    return torch.as_tensor(x, dtype=F64)


def crandn(rng, *shape):
    return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)


def unit(x):
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def random_assoc(rng, N, K):
    """alpha [N, K] with exactly one 1 per user (17j)."""
    alpha = np.zeros((N, K))
    alpha[rng.integers(0, N, size=K), np.arange(K)] = 1.0
    return alpha


def loop_sinr(h, w, p, alpha, noise):
    """Eqs. (10)-(12) for one scene, h/w [N, K, M], p/alpha [N, K]; the h_{m,k} Reading in (11)."""
    N, K, _ = h.shape
    gamma = []
    for k in range(K):
        (n,) = [i for i in range(N) if alpha[i, k] == 1]
        signal = abs(np.vdot(h[n, k], w[n, k])) ** 2 * p[n, k]
        intra = sum(
            alpha[n, l] * abs(np.vdot(h[n, k], w[n, l])) ** 2 * p[n, l] for l in range(K) if l != k
        )
        inter = sum(
            alpha[m, l] * abs(np.vdot(h[m, k], w[m, l])) ** 2 * p[m, l]
            for m in range(N)
            if m != n
            for l in range(K)
            if l != k
        )
        gamma.append(signal / (intra + inter + noise))
    return np.array(gamma)


# ---------------------------------------------------------------------------- distance, eq. (7)


def test_distance_hand_case():
    uav = t64([[0.0, 0.0, 120.0], [30.0, 40.0, 120.0]])
    users = t64([[0.0, 0.0, 0.0], [30.0, 40.0, 0.0]])
    d = distance(uav, users)
    assert d.shape == (2, 2)
    np.testing.assert_allclose(d.numpy(), [[120.0, 130.0], [130.0, 120.0]])  # 5-12-13 triangle


def test_channel_against_numpy():
    rng = np.random.default_rng(0)
    N, K, M = 3, 5, 4
    uav = rng.uniform([0, 0, 80], [500, 500, 120], size=(N, 3))
    users = np.concatenate([rng.uniform(0, 500, size=(K, 2)), np.zeros((K, 1))], axis=1)
    r = rng.uniform(-0.6, 0.6, size=(N, M))
    ang = rng.uniform(-math.pi, math.pi, size=N)
    axis = np.stack([np.cos(ang), np.sin(ang), np.zeros(N)], axis=1)
    h = channel(t64(uav), t64(users), t64(r), t64(axis), LAMBDA, BETA0).numpy()
    assert h.shape == (N, K, M)
    for n in range(N):
        for k in range(K):
            diff = users[k] - uav[n]
            d = np.linalg.norm(diff)
            cos_t = axis[n] @ diff / d
            ref = math.sqrt(BETA0) / d * np.exp(1j * 2 * np.pi / LAMBDA * r[n] * cos_t)
            np.testing.assert_allclose(h[n, k], ref, rtol=1e-12)


def test_channel_single_antenna_is_free_space_amplitude():
    uav = t64([[250.0, 250.0, 120.0]])
    user = t64([[250.0, 250.0, 0.0]])
    h = channel(uav, user, t64([[0.0]]), t64([[1.0, 0.0, 0.0]]), LAMBDA, BETA0)
    assert h.dtype == C128
    assert h.item() == pytest.approx(math.sqrt(BETA0) / 120.0, rel=1e-14)


# ---------------------------------------------------------------------------- SINR hand cases


def test_single_user_no_interference():
    rng = np.random.default_rng(1)
    M, p = 4, 0.7
    uav = t64([[100.0, 200.0, 95.0], [400.0, 50.0, 110.0]])  # UAV 1 serves nobody
    user = t64([[160.0, 230.0, 0.0]])
    r = t64(rng.uniform(-0.6, 0.6, size=(2, M)))
    axis = t64([[math.cos(0.4), math.sin(0.4), 0.0], [1.0, 0.0, 0.0]])
    h = channel(uav, user, r, axis, LAMBDA, BETA0)
    w = unit(crandn(rng, 2, 1, M))
    power = t64([[p], [0.9]])  # UAV 1's entry is not associated: it must not radiate
    assoc = t64([[1.0], [0.0]])
    gamma = comm_sinr(h, torch.as_tensor(w), power, assoc, NOISE)
    # reference: a from numpy, SINR = p beta0 |a^H w|^2 / (d^2 sigma^2)
    d = math.dist([100, 200, 95], [160, 230, 0])
    cos_t = (60 * math.cos(0.4) + 30 * math.sin(0.4)) / d
    a = np.exp(1j * 2 * np.pi / LAMBDA * r.numpy()[0] * cos_t)
    expected = p * BETA0 * abs(np.vdot(a, w[0, 0])) ** 2 / (d**2 * NOISE)
    assert gamma.shape == (1,)
    assert gamma.item() == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("M", [1, 4, 8])
def test_maximum_ratio_beam_gain(M):
    uav = t64([[120.0, 80.0, 100.0]])
    user = t64([[300.0, 10.0, 0.0]])
    r = fa_positions(M, LAMBDA / 2, dtype=F64)[None]
    axis = t64([[0.0, 1.0, 0.0]])
    a = steering_vector(r, cos_steering(axis, uav, user), LAMBDA)
    h = channel(uav, user, r, axis, LAMBDA, BETA0)
    w = a / math.sqrt(M)
    d2 = 180.0**2 + 70.0**2 + 100.0**2
    gain = torch.einsum("...m,...m->...", h.conj(), w).abs().square().item()
    assert gain == pytest.approx(M * BETA0 / d2, rel=1e-12)
    gamma = comm_sinr(h, w, t64([[P_MAX]]), t64([[1.0]]), NOISE)
    assert gamma.item() == pytest.approx(P_MAX * M * BETA0 / (d2 * NOISE), rel=1e-12)


def test_two_users_one_uav_hand_case():
    # M = 1, h = (1, 2), w = 1: gamma_0 = 1 * 1 / (4 * 1 ... ) written out by hand.
    h = torch.tensor([[[1.0 + 0j], [2.0j]]], dtype=C128)  # [N=1, K=2, M=1]
    w = torch.ones(1, 2, 1, dtype=C128)
    p = t64([[0.25, 0.75]])
    assoc = t64([[1.0, 1.0]])
    gamma = comm_sinr(h, w, p, assoc, 0.5).numpy()
    # user 0: signal |1|^2 * 0.25, interference |1|^2 * 0.75; user 1: 4 * 0.75 over 4 * 0.25
    np.testing.assert_allclose(gamma, [0.25 / (0.75 + 0.5), 3.0 / (1.0 + 0.5)])


# ---------------------------------------------------------------------------- SINR vs loop


@pytest.mark.parametrize("N, K, M", [(2, 1, 1), (2, 3, 2), (3, 9, 4), (4, 6, 3), (3, 12, 8)])
def test_comm_sinr_against_loop(N, K, M):
    rng = np.random.default_rng(10 * N + K + M)
    h = crandn(rng, N, K, M) * 1e-4
    w = unit(crandn(rng, N, K, M))
    p = rng.uniform(0.0, 1.0, size=(N, K))  # nonzero also where alpha = 0: must be ignored
    alpha = random_assoc(rng, N, K)
    noise = 1e-9
    gamma = comm_sinr(torch.as_tensor(h), torch.as_tensor(w), t64(p), t64(alpha), noise)
    np.testing.assert_allclose(gamma.numpy(), loop_sinr(h, w, p, alpha, noise), rtol=1e-10)


def test_comm_sinr_inter_uav_term_uses_users_own_channel():
    # Two UAVs, one user each. UAV 1's beam to user 1 reaches user 0 through h_{1,0} (model.md §4).
    # With h_{1,0} = 0 user 0 sees no interference at all, whatever h_{1,1} is (paper's typo
    # h_{m,l} would give interference |h_{1,1}^H w_{1,1}|^2 p).
    h = torch.tensor([[[1.0 + 0j], [0.0]], [[0.0], [3.0]]], dtype=C128)  # [N, K, M=1]
    w = torch.ones(2, 2, 1, dtype=C128)
    assoc = t64([[1.0, 0.0], [0.0, 1.0]])
    p = t64([[1.0, 0.0], [0.0, 1.0]])
    gamma = comm_sinr(h, w, p, assoc, 0.1).numpy()
    np.testing.assert_allclose(gamma, [10.0, 90.0])


def test_comm_sinr_batched_equals_looped():
    rng = np.random.default_rng(11)
    B1, B2, N, K, M = 2, 3, 3, 5, 4
    h = torch.as_tensor(crandn(rng, B1, B2, N, K, M))
    w = torch.as_tensor(unit(crandn(rng, B1, B2, N, K, M)))
    p = t64(rng.uniform(0, 1, size=(B1, B2, N, K)))
    alpha = t64(np.stack([[random_assoc(rng, N, K) for _ in range(B2)] for _ in range(B1)]))
    gamma = comm_sinr(h, w, p, alpha, 0.1)
    assert gamma.shape == (B1, B2, K)
    for i in range(B1):
        for j in range(B2):
            torch.testing.assert_close(
                gamma[i, j], comm_sinr(h[i, j], w[i, j], p[i, j], alpha[i, j], 0.1)
            )


def test_comm_sinr_no_users():
    h = torch.zeros(3, 0, 4, dtype=C128)
    gamma = comm_sinr(h, h, torch.zeros(3, 0, dtype=F64), torch.zeros(3, 0, dtype=F64), NOISE)
    assert gamma.shape == (0,)


# ---------------------------------------------------------------------------- properties


@st.composite
def scene(draw, max_n=4, max_k=8, max_m=6):
    N = draw(st.integers(1, max_n))
    K = draw(st.integers(1, max_k))
    M = draw(st.integers(1, max_m))
    seed = draw(st.integers(0, 2**31 - 1))
    return N, K, M, np.random.default_rng(seed)


@given(case=scene(), same_spot=st.booleans())
def test_comm_sinr_finite_and_non_negative(case, same_spot):
    N, K, M, rng = case
    uav = rng.uniform([0, 0, 80], [500, 500, 120], size=(N, 3))
    users = np.concatenate([rng.uniform(0, 500, size=(K, 2)), np.zeros((K, 1))], axis=1)
    if same_spot:  # a user straight below a UAV and two users on the same spot
        users[0, :2] = uav[0, :2]
        users[-1] = users[0]
    r = rng.uniform(-0.625, 0.625, size=(N, M))
    ang = rng.uniform(-math.pi, math.pi, size=N)
    axis = np.stack([np.cos(ang), np.sin(ang), np.zeros(N)], axis=1)
    h = channel(t64(uav), t64(users), t64(r), t64(axis), LAMBDA, BETA0)
    w = torch.as_tensor(unit(crandn(rng, N, K, M)))
    alpha = t64(random_assoc(rng, N, K))
    p = split_power(t64(rng.normal(0, 3, size=(N, K))), alpha, P_MAX)
    gamma = comm_sinr(h, w, p, alpha, NOISE)
    assert gamma.shape == (K,)
    assert torch.all(torch.isfinite(gamma)) and torch.all(gamma >= 0)
    R = rate(gamma, CFG.bandwidth_hz)
    assert torch.all(torch.isfinite(R)) and torch.all(R >= 0)


@settings(max_examples=50)
@given(
    N=st.integers(1, 4),
    K=st.integers(1, 7),
    seed=st.integers(0, 2**31 - 1),
    p_max=st.floats(1e-3, 10.0),
    use_bool=st.booleans(),
)
def test_split_power_sums_to_p_max_per_serving_uav(N, K, seed, p_max, use_bool):
    rng = np.random.default_rng(seed)
    served = rng.random((N, K)) < 0.5  # any pattern, including UAVs that serve nobody
    logits = rng.uniform(-30, 30, size=(N, K))
    assoc = torch.as_tensor(served) if use_bool else t64(served.astype(float))
    p = split_power(t64(logits), assoc, p_max).numpy()
    assert p.shape == (N, K)
    assert np.all(p >= 0)
    assert np.all(p[~served] == 0.0)
    for n in range(N):
        if served[n].any():
            assert p[n].sum() == pytest.approx(p_max, rel=1e-12)
            e = np.exp(logits[n, served[n]] - logits[n, served[n]].max())
            np.testing.assert_allclose(p[n, served[n]], p_max * e / e.sum(), rtol=1e-10, atol=0)
        else:
            assert p[n].sum() == 0.0


def test_split_power_equal_logits_share_equally():
    assoc = t64([[1, 1, 0, 1], [0, 0, 0, 0]])
    p = split_power(torch.zeros(2, 4, dtype=F64), assoc, 1.0).numpy()
    np.testing.assert_allclose(p, [[1 / 3, 1 / 3, 0, 1 / 3], [0, 0, 0, 0]])


def test_rate_hand_cases():
    gamma = t64([0.0, 1.0, 3.0, 1023.0])
    np.testing.assert_allclose(rate(gamma, 20e6).numpy(), [0.0, 20e6, 40e6, 200e6])
    rng = np.random.default_rng(3)
    g = rng.exponential(50.0, size=10)
    np.testing.assert_allclose(rate(t64(g), 1e6).numpy(), 1e6 * np.log2(1 + g), rtol=1e-13)


# ---------------------------------------------------------------------------- gradients, dtypes


def _small_scene(rng, N=2, K=3, M=3):
    uav = t64(rng.uniform([0, 0, 80], [60, 60, 120], size=(N, 3)))
    users = t64(np.concatenate([rng.uniform(0, 60, size=(K, 2)), np.zeros((K, 1))], axis=1))
    ang = rng.uniform(-math.pi, math.pi, size=N)
    axis = t64(np.stack([np.cos(ang), np.sin(ang), np.zeros(N)], axis=1))
    r = t64(np.sort(rng.uniform(-0.3, 0.3, size=(N, M)), axis=-1))
    w = torch.as_tensor(unit(crandn(rng, N, K, M)))
    alpha = t64(random_assoc(rng, N, K))
    p = t64(rng.uniform(0.2, 1.0, size=(N, K)))
    return uav, users, axis, r, w, alpha, p


def test_comm_sinr_gradcheck_beams_power_positions():
    rng = np.random.default_rng(4)
    uav, users, axis, r, w, alpha, p = _small_scene(rng)
    # noise chosen so the SINRs are of order one (finite differences stay well conditioned)
    noise = BETA0 / 100.0**2

    def f(w, r, p):
        h = channel(uav, users, r, axis, LAMBDA, BETA0)
        return comm_sinr(h, w, p, alpha, noise)

    inputs = (w.clone().requires_grad_(), r.clone().requires_grad_(), p.clone().requires_grad_())
    assert torch.autograd.gradcheck(f, inputs)


def test_channel_gradcheck_geometry():
    # Not needed by the optimisers (they move beams, power and antennas), but a detached or
    # wrong distance would show here first.
    rng = np.random.default_rng(6)
    uav, users, axis, r, *_ = _small_scene(rng)

    def f(uav, users):
        return channel(uav, users, r, axis, LAMBDA, BETA0) * 100.0

    assert torch.autograd.gradcheck(
        f, (uav.clone().requires_grad_(), users.clone().requires_grad_())
    )


@pytest.mark.parametrize(
    "real, cplx", [(torch.float32, torch.complex64), (torch.float64, torch.complex128)]
)
def test_dtype_follows_input(real, cplx):
    rng = np.random.default_rng(5)
    uav, users, axis, r, w, alpha, p = (
        x.to(cplx if x.is_complex() else real) for x in _small_scene(rng)
    )
    h = channel(uav, users, r, axis, LAMBDA, BETA0)
    assert distance(uav, users).dtype == real
    assert h.dtype == cplx
    gamma = comm_sinr(h, w, p, alpha, NOISE)
    assert gamma.dtype == real
    assert rate(gamma, 20e6).dtype == real
    assert split_power(p, alpha, 1.0).dtype == real


# ------------------------------------------------------------------ SLNR beams (beam_action slnr)
def slnr(h, w, p, noise):
    """SLNR of unit beam w from one UAV whose channels are h [K, M] toward user 0:
    p |h_0^H w|^2 / (p sum_{j != 0} |h_j^H w|^2 + noise)."""
    g = np.abs(h.conj() @ w) ** 2
    return p * g[0] / (p * g[1:].sum() + noise)


def test_slnr_beam_of_a_lone_user_is_maximum_ratio():
    # No one to leak to: A = (noise / p) I, w = h / |h| whatever the noise.
    rng = np.random.default_rng(0)
    h = crandn(rng, 2, 1, 4) * 1e-4
    w = slnr_beams(torch.as_tensor(h), t64(np.full((2, 1), 0.3)), NOISE).numpy()
    np.testing.assert_allclose(w, unit(h), atol=1e-12)


def test_slnr_beam_without_noise_is_zero_forcing():
    # M >= K and a vanishing noise: the beam nulls every other user (leakage -> 0).
    rng = np.random.default_rng(1)
    h = crandn(rng, 1, 3, 4) * 1e-4
    w = slnr_beams(torch.as_tensor(h), t64(np.ones((1, 3))), 1e-30).numpy()
    g = np.abs(np.einsum("nkm,nlm->nkl", h.conj(), w)) ** 2  # g[n, k, l] = |h_k^H w_l|^2
    off = g[0][~np.eye(3, dtype=bool)]
    assert off.max() < 1e-12 * g[0].diagonal().min()


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), K=st.integers(2, 8), M=st.integers(1, 6))
def test_slnr_beam_beats_every_other_beam_on_its_ratio(seed, K, M):
    """The closed form maximises the SLNR: no random unit beam, nor maximum ratio, does better."""
    rng = np.random.default_rng(seed)
    h = crandn(rng, 1, K, M) * rng.uniform(1e-6, 1e-3, size=(1, K, 1))
    p, noise = 0.25, 1e-14
    w = slnr_beams(torch.as_tensor(h), t64(np.full((1, K), p)), noise).numpy()
    np.testing.assert_allclose(np.linalg.norm(w, axis=-1), 1.0, atol=1e-12)
    best = slnr(h[0], w[0, 0], p, noise)
    rivals = [unit(h[0, 0])] + [unit(crandn(rng, M)) for _ in range(20)]
    assert all(slnr(h[0], v, p, noise) <= best * (1 + 1e-9) for v in rivals)


def test_slnr_beams_batched_equals_looped_and_scale_free():
    rng = np.random.default_rng(2)
    h = torch.as_tensor(crandn(rng, 3, 2, 5, 4) * 1e-5)  # [B, N, K, M]
    p = t64(rng.uniform(0.1, 1.0, size=(3, 2, 5)))
    w = slnr_beams(h, p, NOISE)
    for b in range(3):
        for n in range(2):
            torch.testing.assert_close(w[b, n], slnr_beams(h[b, n][None], p[b, n][None], NOISE)[0])
    # scaling h by c is scaling the noise by 1 / c^2 (the beam depends on h only through SNRs)
    torch.testing.assert_close(slnr_beams(1e3 * h, p, NOISE), slnr_beams(h, p, NOISE * 1e-6))


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), K=st.integers(1, 9), M=st.integers(1, 6))
def test_slnr_beams_one_power_a_uav_is_one_solve_with_the_same_beams(seed, K, M):
    """power [..., N, 1] (one solve a UAV, Sherman-Morrison) gives the beams, and their
    gradient, of the K solves at that power for every beam."""
    rng = np.random.default_rng(seed)
    h = torch.as_tensor(crandn(rng, 2, 3, K, M) * rng.uniform(1e-6, 1e-3, size=(2, 3, K, 1)))
    p = t64(rng.uniform(0.05, 1.0, size=(2, 3, 1)))
    h1 = h.clone().requires_grad_(True)
    h2 = h.clone().requires_grad_(True)
    w_one = slnr_beams(h1, p, NOISE)
    w_each = slnr_beams(h2, p.expand(2, 3, K), NOISE)
    # unit-norm beams that may differ by the rounding the K solves' matrices amplify:
    # A_k = noise / p I + H^H H - h_k h_k^H (SNRs up to 1e8 here give cond(A_k) up to ~1e12)
    c = h.mH @ h + NOISE / p[..., None] * torch.eye(M, dtype=h.dtype)
    a_k = c[..., None, :, :] - h[..., :, None].conj() * h[..., None, :]
    cond = float(torch.linalg.cond(a_k).max())
    torch.testing.assert_close(w_one, w_each, rtol=0, atol=1e-9 + 10 * cond * 2.2e-16)
    probe = torch.as_tensor(crandn(rng, 2, 3, K, M))
    (g1,) = torch.autograd.grad((w_one * probe).real.sum(), h1)
    (g2,) = torch.autograd.grad((w_each * probe).real.sum(), h2)
    torch.testing.assert_close(g1, g2, rtol=1e-5, atol=1e-5 * float(g2.abs().max()))


def test_slnr_beams_gradcheck_and_float32():
    rng = np.random.default_rng(3)
    uav, users, axis, r, *_ = _small_scene(rng, N=2, K=3, M=3)
    p = t64(np.full((2, 3), 0.3))
    noise = BETA0 / 100.0**2 * 0.3  # SNRs of order one: well-conditioned finite differences

    def f(r):
        return slnr_beams(channel(uav, users, r, axis, LAMBDA, BETA0), p, noise)

    assert torch.autograd.gradcheck(f, (r.clone().requires_grad_(),))
    p_uav = t64(np.full((2, 1), 0.3))  # one power a UAV: the one-solve form

    def f_uav(r):
        return slnr_beams(channel(uav, users, r, axis, LAMBDA, BETA0), p_uav, noise)

    assert torch.autograd.gradcheck(f_uav, (r.clone().requires_grad_(),))
    # float32 at the real magnitudes (|h| ~ 1e-4, noise 1e-14 W): finite and unit norm
    h32 = channel(uav, users, r, axis, LAMBDA, BETA0).to(torch.complex64)
    w32 = slnr_beams(h32, p.float(), NOISE)
    assert w32.dtype == torch.complex64
    torch.testing.assert_close(
        torch.linalg.vector_norm(w32, dim=-1), torch.ones(2, 3), atol=1e-5, rtol=0
    )


def test_channel_is_los_channel_of_the_steering_vector_and_distance():
    rng = np.random.default_rng(7)
    uav, users, axis, r, *_ = _small_scene(rng)
    a = steering_vector(r, cos_steering(axis, uav, users), LAMBDA)
    want = los_channel(a, distance(uav, users), BETA0)
    torch.testing.assert_close(channel(uav, users, r, axis, LAMBDA, BETA0), want)
    d = distance(uav, users).numpy()
    want_abs = np.broadcast_to(np.sqrt(BETA0) / d[..., None], want.shape)
    np.testing.assert_allclose(np.abs(want.numpy()), want_abs, rtol=1e-12)


# ------------------------------------------------------------------------- WMMSE (beyond the paper)
def _wsr(h, v, assoc, weight, noise):
    """sum_k mu_k log2(1 + gamma_k) of precoders v (eqs. 10-12 through `comm_sinr`)."""
    p = v.abs().square().sum(-1)
    live = p > 0
    w = torch.where(live.unsqueeze(-1), v / torch.sqrt(torch.where(live, p, 1.0)).unsqueeze(-1), 0)
    gamma = comm_sinr(h, w, p, assoc, noise)
    return (weight * torch.log2(1 + gamma)).sum(-1)


def _random_ibc(rng, N=2, K=4, M=3, snr_scale=1e-5):
    """A small interfering broadcast channel: h [N, K, M], an association with every UAV
    serving someone, budgets and weights."""
    h = torch.as_tensor(crandn(rng, N, K, M) * snr_scale, dtype=C128)
    alpha = np.zeros((N, K))
    alpha[np.arange(K) % N, np.arange(K)] = 1
    return h, t64(alpha), t64(rng.uniform(0.5, 1.5, N)), t64(rng.uniform(0.5, 2.0, K))


def test_wmmse_step_for_a_lone_user_is_maximum_ratio_and_the_beams_spend_the_budget():
    rng = np.random.default_rng(0)
    h = torch.as_tensor(crandn(rng, 1, 1, 4) * 1e-5, dtype=C128)
    v0 = torch.as_tensor(crandn(rng, 1, 1, 4), dtype=C128)
    v = wmmse_step(h, v0, t64([[1.0]]), t64([0.7]), t64([1.3]), NOISE, newton=30)
    cos = (h.conj() * v).sum(-1).abs() / (torch.linalg.vector_norm(h) * torch.linalg.vector_norm(v))
    assert cos.item() == pytest.approx(1.0, abs=1e-9)  # v parallel to h: maximum ratio
    assert v.abs().square().sum().item() <= 0.7 * (1 + 1e-9)  # within the budget
    w, p = wmmse_beams(h, v0, t64([[1.0]]), t64([0.7]), t64([1.3]), NOISE, iters=3)
    cos = (h.conj() * w).sum(-1).abs() / torch.linalg.vector_norm(h)
    assert cos.item() == pytest.approx(1.0, abs=1e-9)
    assert p.item() == pytest.approx(0.7, rel=1e-12)


def test_wmmse_with_orthogonal_channels_leaves_no_interference():
    """Users of one UAV whose channels are orthogonal (M >= K): every beam ends orthogonal to
    the other users' channels, so each SINR is its SNR."""
    M, K = 4, 3
    q, _ = np.linalg.qr(crandn(np.random.default_rng(1), M, M))
    h = torch.as_tensor(q[:, :K].T[None] * 1e-5, dtype=C128)  # [1, K, M], orthogonal rows
    alpha = torch.ones(1, K, dtype=F64)
    v0 = torch.as_tensor(crandn(np.random.default_rng(2), 1, K, M), dtype=C128)
    w, p = wmmse_beams(h, v0, alpha, t64([1.0]), torch.ones(K, dtype=F64), NOISE, iters=5)
    g = torch.einsum("nkm,nlm->kl", h.conj(), w).abs().square()
    off = g - torch.diag(torch.diagonal(g))
    assert off.max().item() < 1e-12 * torch.diagonal(g).min().item()
    assert p.sum().item() == pytest.approx(1.0, rel=1e-12)


def test_wmmse_fixed_point_is_a_stationary_point_of_the_weighted_sum_rate():
    """Iterated to convergence (exact multipliers), the precoders satisfy the KKT conditions of
    max sum_k mu_k log2(1 + gamma_k) s.t. sum_l |v_{n,l}|^2 <= P_n: the gradient with respect
    to each UAV's precoders is lam_n >= 0 times them (the constraint active), so its part
    orthogonal to them vanishes (Shi et al. 2011, Theorem 3)."""
    rng = np.random.default_rng(3)
    h, alpha, budget, weight = _random_ibc(rng)
    v = torch.as_tensor(crandn(rng, *h.shape), dtype=C128) * alpha.unsqueeze(-1)
    for _ in range(3000):
        v = wmmse_step(h, v, alpha, budget, weight, NOISE, newton=40)
    vr = torch.view_as_real(v).clone().requires_grad_(True)
    (g,) = torch.autograd.grad(_wsr(h, torch.view_as_complex(vr), alpha, weight, NOISE), vr)
    g = torch.view_as_complex(g) * alpha.unsqueeze(-1)  # served pairs only
    for n in range(h.shape[0]):
        gn, vn = g[n].flatten(), v[n].flatten()
        lam = (vn.conj() * gn).sum().real / vn.abs().square().sum()
        assert lam.item() > 0  # the budget binds
        resid = torch.linalg.vector_norm(gn - lam * vn) / torch.linalg.vector_norm(gn)
        assert resid.item() < 1e-6
        assert vn.abs().square().sum().item() == pytest.approx(budget[n].item(), rel=1e-8)
    # and the iterations raised the weighted sum rate above the random start's
    v0 = torch.as_tensor(crandn(rng, *h.shape), dtype=C128) * alpha.unsqueeze(-1)
    assert _wsr(h, v, alpha, weight, NOISE) > _wsr(h, v0, alpha, weight, NOISE)


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1), N=st.integers(1, 3), K=st.integers(1, 6), M=st.integers(1, 5)
)
def test_wmmse_beams_spend_each_budget_with_unit_beams(seed, N, K, M):
    """Whatever the channels: unit beams on served pairs, zero elsewhere, each serving UAV's
    powers summing to its budget, finite everywhere (a UAV that serves no one spends nothing)."""
    rng = np.random.default_rng(seed)
    h = torch.as_tensor(crandn(rng, N, K, M) * 10 ** rng.uniform(-7, -3), dtype=C128)
    alpha = t64(random_assoc(rng, N, K))
    budget = t64(rng.uniform(0.1, 2.0, N))
    v0 = torch.as_tensor(crandn(rng, N, K, M), dtype=C128)
    w, p = wmmse_beams(h, v0, alpha, budget, t64(rng.uniform(0.2, 3.0, K)), NOISE, iters=4)
    assert torch.isfinite(torch.view_as_real(w)).all() and torch.isfinite(p).all()
    served = alpha.sum(-1) > 0
    torch.testing.assert_close(p.sum(-1)[served], budget[served], rtol=1e-10, atol=0)
    assert (p[~served] == 0).all() and (p[alpha == 0] == 0).all()
    norms = torch.linalg.vector_norm(w, dim=-1)
    torch.testing.assert_close(norms[p > 0], torch.ones_like(norms[p > 0]), rtol=1e-10, atol=0)


def test_wmmse_beams_gradcheck():
    rng = np.random.default_rng(4)
    h, alpha, budget, weight = _random_ibc(rng, N=2, K=3, M=2, snr_scale=1.0)
    v0 = torch.as_tensor(crandn(rng, *h.shape), dtype=C128)
    noise = 0.1  # channels of order one, so that gradcheck's steps are small against them

    def f(h, budget, weight):
        w, p = wmmse_beams(h, v0, alpha, budget, weight, noise, iters=2)
        root = torch.sqrt(torch.where(p > 0, p, 1.0)) * (p > 0)
        return _wsr(h, w * root.unsqueeze(-1), alpha, torch.ones(3, dtype=F64), noise)

    args = (
        h.clone().requires_grad_(True),
        budget.requires_grad_(True),
        weight.requires_grad_(True),
    )
    assert torch.autograd.gradcheck(f, args, eps=1e-6, atol=1e-5, rtol=1e-4)


@pytest.mark.parametrize("dims", [(-1,), (-1, -2), (-2,), (-1, -3)])
def test_the_squared_magnitude_sums_are_the_plain_ones(dims):
    """`_sum_abs2` (one reduction over the real view) equals |z|^2 summed over ``dims``, on a
    conjugate view and a transposed (non-contiguous) tensor too; `_abs2` equals |z|^2 with a
    zero, not NaN, gradient at z = 0; `_unit` gives v / ||v||."""
    from maisac.channel import _abs2, _sum_abs2, _unit

    g = torch.Generator().manual_seed(0)
    z = torch.randn(2, 3, 4, 5, dtype=torch.complex128, generator=g)
    for x in (z, z.conj(), z.transpose(-1, -2)):
        want = x.abs().square().sum(dims)
        torch.testing.assert_close(_sum_abs2(x, dims), want, rtol=1e-13, atol=0)
        torch.testing.assert_close(_abs2(x), x.abs().square(), rtol=1e-13, atol=0)
    zero = torch.zeros(3, dtype=torch.complex128, requires_grad=True)
    _abs2(zero).sum().backward()
    assert torch.equal(zero.grad, torch.zeros_like(zero.grad))
    v = z[..., 0, :]
    torch.testing.assert_close(_unit(v), v / torch.linalg.vector_norm(v, dim=-1, keepdim=True))
    with pytest.raises(ValueError, match="dim"):
        _sum_abs2(z, (1,))
