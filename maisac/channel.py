"""Communication model, paper Section II-C and model.md §4: LoS channel, SINR, rate, power split.

PyTorch, batched over leading axes ``...``, dtype/device generic and differentiable in beams,
power and antenna positions. Letters: ``N`` UAVs, ``K`` ground entities, ``M`` antennas.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor

from maisac.antenna import cos_steering, steering_vector

__all__ = [
    "distance",
    "los_channel",
    "channel",
    "comm_sinr",
    "comm_gains",
    "comm_sinr_of_gains",
    "rate",
    "split_power",
    "slnr_beams",
    "wmmse_step",
    "wmmse_beams",
]


def distance(uav_pos: Tensor, point_pos: Tensor) -> Tensor:
    """3-D distance from each UAV to each ground point (below eq. 7).

    d_{n,k} = |L_n - L_k|  (ground points have z = 0)

    Inputs
        uav_pos : [..., N, 3], metres
        point_pos : [..., K, 3], metres
    Returns
        d : [..., N, K], metres
    """
    return torch.linalg.vector_norm(point_pos.unsqueeze(-3) - uav_pos.unsqueeze(-2), dim=-1)


def los_channel(a: Tensor, d: Tensor, beta0: float) -> Tensor:
    """Line-of-sight free-space channel from a steering vector and a distance, eq. (7).

    h_{n,k} = sqrt(beta_0 / d_{n,k}^2) a_{n,k}

    Inputs
        a : [..., N, K, M], complex, steering vectors (eq. 6)
        d : [..., N, K], metres
        beta0 : float, linear gain at 1 m
    Returns
        h : [..., N, K, M], complex
    """
    return a * (math.sqrt(beta0) / d).unsqueeze(-1)


def channel(
    uav_pos: Tensor,
    point_pos: Tensor,
    r: Tensor,
    axis: Tensor,
    wavelength: float,
    beta0: float,
) -> Tensor:
    """Line-of-sight free-space channel from each UAV's array to each ground point, eq. (7), from
    positions: `distance`, `cos_steering` and `steering_vector`, then `los_channel`.

    h_{n,k} = sqrt(beta_0 / d_{n,k}^2) a_{n,k}

    Inputs
        uav_pos : [..., N, 3], metres
        point_pos : [..., K, 3], metres
        r : [..., N, M], metres, antenna positions
        axis : [..., N, 3], unit compensated array directions
        wavelength : float, metres
        beta0 : float, linear gain at 1 m
    Returns
        h : [..., N, K, M], complex
    """
    a = steering_vector(r, cos_steering(axis, uav_pos, point_pos), wavelength)
    return los_channel(a, distance(uav_pos, point_pos), beta0)


def comm_sinr(h: Tensor, w: Tensor, power: Tensor, assoc: Tensor, noise: float) -> Tensor:
    """Downlink SINR of every communication user, eqs. (10)-(12), model.md §4 Reading of h_{m,k}.

    gamma_k = sum_n alpha_{n,k} |h_{n,k}^H w_{n,k}|^2 p_{n,k} / (I_k + sigma_c^2)
    I_k = sum_{(n',l) != (n,k), alpha_{n',l} = 1} |h_{n',k}^H w_{n',l}|^2 p_{n',l}

    Every active beam other than user k's own reaches k through k's own channel h_{n',k}: the
    intra-UAV term (n' = n) and the inter-UAV term (n' != n) of (11). The paper prints h_{m,l}
    in the inter-UAV term; the physical channel to user k is h_{m,k} (model.md §4 Reading).

    Inputs
        h : [..., N, K, M], complex, channels (eq. 7)
        w : [..., N, K, M], complex, unit-norm beam from UAV n to user k
        power : [..., N, K], watts given to beam (n, k) (rho * P_max)
        assoc : [..., N, K], alpha in {0, 1}, one 1 per user (17j)
        noise : float, watts, sigma_c^2
    Returns
        gamma : [..., K], linear SINR
    """
    return comm_sinr_of_gains(comm_gains(h, w), power, assoc, noise)


def comm_gains(h: Tensor, w: Tensor) -> Tensor:
    """The beam gains of eq. (11): g[..., n, k, l] = |h_{n,k}^H w_{n,l}|^2, user k receiving
    UAV n's beam meant for user l (`comm_sinr` = `comm_sinr_of_gains` of these).

    Inputs: h, w [..., N, K, M] complex (as `comm_sinr`). Returns g [..., N, K, K], real.
    """
    return _abs2(h.conj() @ w.transpose(-1, -2))


def comm_sinr_of_gains(g: Tensor, power: Tensor, assoc: Tensor, noise: float) -> Tensor:
    """Eqs. (10)-(12) from the beam gains (`comm_gains`): gamma_k = sum_n alpha_{n,k} g_{n,k,k}
    p_{n,k} / (sum_{(n,l) != (n,k)} alpha_{n,l} g_{n,k,l} p_{n,l} + sigma_c^2). For fixed beams
    the SINR is a ratio of two linear forms in the powers.

    Inputs: g [..., N, K, K]; power, assoc [..., N, K]; noise (watts). Returns gamma [..., K].
    """
    K = g.shape[-1]
    rx = g * (power * assoc).unsqueeze(-2)  # only active beams (alpha_{n,l} = 1) radiate
    own = torch.eye(K, dtype=rx.dtype, device=rx.device)
    signal = (rx * own).sum(dim=(-3, -1))  # l = k: only k's serving UAV has alpha_{n,k} = 1
    interference = (rx * (1.0 - own)).sum(dim=(-3, -1))  # every beam l != k, every UAV
    return signal / (interference + noise)


def rate(sinr: Tensor, bandwidth: float) -> Tensor:
    """Achievable rate, eq. (13): R_k = B log2(1 + gamma_k).

    Inputs
        sinr : [...], linear
        bandwidth : float, Hz
    Returns
        R : [...], bit/s
    """
    return bandwidth * torch.log2(1.0 + sinr)


def split_power(logits: Tensor, assoc: Tensor, p_max: float) -> Tensor:
    """Each UAV's power budget split over the entities it serves, eq. (8), (17a), model.md §4.

    p_{n,k} = P_max * softmax_{k : alpha_{n,k} = 1}(logits_{n,k}),  0 where alpha_{n,k} = 0

    One budget per UAV, shared by its communication and sensing beams (model.md §4 Reading), so a
    UAV that serves anything radiates exactly P_max and one that serves nothing radiates 0.

    Inputs
        logits : [..., N, K], real, any values
        assoc : [..., N, K], {0, 1} (or bool), which entities UAV n serves
        p_max : float, watts
    Returns
        p : [..., N, K], watts
    """
    served = assoc.bool()
    masked = logits.masked_fill(~served, torch.finfo(logits.dtype).min)
    return p_max * torch.softmax(masked, dim=-1) * served.to(logits.dtype)


def slnr_beams(h: Tensor, power: Tensor, noise: float) -> Tensor:
    """Signal-to-leakage-and-noise-ratio (SLNR) beam of every UAV toward every user (beyond the
    paper: the beam of ``beam_action='slnr'``, docs/model.md).

    w_{n,k} = A_{n,k}^{-1} h_{n,k} / |A_{n,k}^{-1} h_{n,k}|,
    A_{n,k} = sum_{j != k} h_{n,j} h_{n,j}^H + (sigma^2 / p_{n,k}) I

    maximises SLNR_{n,k}(w) = p |h_{n,k}^H w|^2 / (p sum_{j != k} |h_{n,j}^H w|^2 + sigma^2) over
    unit w (Sadek, Tarighat and Sayed, IEEE Trans. Wireless Commun. 6(5), 2007): the power beam
    (n, k) delivers to its user against the power it leaks to every other user, of any UAV,
    through their own channels h_{n,j} (the interference of eq. 11). It needs only UAV n's own
    channels. The result does not depend on the scale of h (the solve runs on h divided by its
    largest entry per UAV) and is differentiable in h.

    Where every beam of a UAV assumes the same power (``power`` of shape [..., N, 1]), one solve
    a UAV gives them all: with C_n = sum_j h_{n,j} h_{n,j}^H + (sigma^2 / p_n) I, A_{n,k} = C_n -
    h_{n,k} h_{n,k}^H and, by the Sherman-Morrison formula, A_{n,k}^{-1} h_{n,k} = C_n^{-1}
    h_{n,k} / (1 - h_{n,k}^H C_n^{-1} h_{n,k}), a positive multiple of C_n^{-1} h_{n,k} (A_{n,k}
    is positive definite), so w_{n,k} is C_n^{-1} h_{n,k} normalised: the same beams as K solves.

    Inputs
        h : [..., N, K, M], complex, channels (eq. 7)
        power : [..., N, K], watts the beam is assumed to carry (> 0), or [..., N, 1]: one power
            for every beam of a UAV (one solve a UAV)
        noise : float, watts, sigma_c^2
    Returns
        w : [..., N, K, M], complex, unit norm
    """
    M = h.shape[-1]
    tiny = torch.finfo(h.real.dtype).tiny
    # the beams do not depend on the scale, so it carries no gradient
    scale = _abs2(h).amax(dim=(-1, -2), keepdim=True).clamp_min(tiny).sqrt().detach()
    hs = h / scale  # [..., N, K, M]
    reg = noise / (power * scale.squeeze(-1).square())  # sigma^2 / p in the scaled units
    eye = torch.eye(M, dtype=h.dtype, device=h.device)
    if power.shape[-1] == 1:
        gram = hs.transpose(-1, -2) @ hs.conj()  # sum_j h_j h_j^H [..., N, M, M]
        C = gram + reg[..., None] * eye
        v = torch.linalg.solve(C, hs.transpose(-1, -2)).transpose(-1, -2)
    else:
        outer = hs.unsqueeze(-1) * hs.conj().unsqueeze(-2)  # h_{n,k} h_{n,k}^H [..., N, K, M, M]
        gram = outer.sum(-3, keepdim=True)  # sum over every user j
        A = gram - outer + reg.expand(hs.shape[:-1])[..., None, None] * eye
        v = torch.linalg.solve(A, hs.unsqueeze(-1)).squeeze(-1)
    return _unit(v)


def _abs2(z: Tensor) -> Tensor:
    """|z|^2 elementwise, as the real part of z z^*: the value of ``z.abs().square()`` without
    its square root, whose gradient at z = 0 is 0 * inf (the WMMSE iterations reach exact
    zeros)."""
    return (z * z.conj()).real


def _sum_abs2(z: Tensor, dim: tuple[int, ...]) -> Tensor:
    """sum over the (negative) dimensions ``dim`` of |z|^2: `_abs2` summed, in one reduction
    over the real view (re and im together), several times faster than `_abs2` then a sum."""
    if not all(d < 0 for d in dim):
        raise ValueError(f"dim: needs negative dimensions (the real view adds one), got {dim}")
    return torch.view_as_real(z.resolve_conj()).square().sum((-1, *(d - 1 for d in dim)))


def _unit(v: Tensor) -> Tensor:
    """v / ||v|| along the last dimension (complex v [..., M]): `_sum_abs2`'s reduction, much
    faster than the complex ``torch.linalg.vector_norm`` on this CPU at the batched sizes."""
    return v * _sum_abs2(v, (-1,)).rsqrt().unsqueeze(-1)


def _power_multiplier_solve(A: Tensor, b: Tensor, served: Tensor, budget: Tensor, newton: int):
    """Solve (A + lam I) x_k = b_k for every served k with lam >= 0 the smallest multiplier
    for which sum_k |x_k|^2 <= budget (`wmmse_step`'s per-UAV power constraint).

    Newton on phi(lam) = P(lam)^(-1/2) - budget^(-1/2), P(lam) = sum_k |x_k(lam)|^2 (the
    trust-region secular equation of More and Sorensen, 1983: phi is nearly linear in lam, so
    Newton from lam = 0 converges in a few steps without overshoot), a fixed number of steps so
    that the result is differentiable; lam is clamped at 0 (the constraint inactive).

    Inputs: A [..., M, M] Hermitian PSD; b [..., K, M]; served [..., K] {0, 1}; budget [...]
    (> 0); newton: steps. Returns x [..., K, M] (zero where not served).
    """
    M = A.shape[-1]
    eye = torch.eye(M, dtype=A.dtype, device=A.device)
    info = torch.finfo(budget.dtype)
    tr = torch.diagonal(A, dim1=-2, dim2=-1).real.sum(-1).clamp_min(info.tiny)
    # a ridge far below the multipliers that matter, above the dtype's rounding of A
    ridge = (max(1e-10, 1e3 * info.eps) * tr / M)[..., None, None]
    B = (b * served.unsqueeze(-1)).transpose(-1, -2)  # [..., M, K]
    lam = torch.zeros_like(budget)
    # cholesky_ex: a non-finite input (a NaN action) gives NaN out, not an exception here; the
    # environment refuses such actions before they reach the physics
    for _ in range(newton):
        L = torch.linalg.cholesky_ex(A + (lam[..., None, None] + ridge) * eye).L
        X = torch.cholesky_solve(B, L)
        Q = torch.linalg.solve_triangular(L, X, upper=False)
        P = _sum_abs2(X, (-1, -2)).clamp_min(info.tiny)
        S = _sum_abs2(Q, (-1, -2)).clamp_min(info.tiny)
        lam = (lam + (P / S) * (torch.sqrt(P / budget) - 1.0)).clamp_min(0.0)
    L = torch.linalg.cholesky_ex(A + (lam[..., None, None] + ridge) * eye).L
    return torch.cholesky_solve(B, L).transpose(-1, -2)


def wmmse_step(
    h: Tensor,
    v: Tensor,
    assoc: Tensor,
    budget: Tensor,
    weight: Tensor,
    noise: float,
    newton: int = 1,
) -> Tensor:
    """One iteration of weighted-MMSE precoding for the downlink of eqs. (10)-(12) (beyond the
    paper: the user beams of ``beam_action='wmmse'``, docs/model.md §10; Shi, Razaviyayn, Luo
    and He, IEEE Trans. Signal Process. 59(9), 2011, the interfering broadcast channel with
    single-antenna receivers).

    With precoders v_{n,l} = sqrt(p_{n,l}) w_{n,l} and c_{k,l} = h_{n(l),k}^H v_l (user k
    receiving user l's beam from l's UAV n(l)):

        T_k = sum_l |c_{k,l}|^2 + sigma^2,   g_k = c_{k,k}^* / T_k  (MMSE receiver)
        e_k = 1 - |c_{k,k}|^2 / T_k,         u_k = 1 / e_k = 1 + gamma_k  (MSE weight)
        v_{n,l} = (sum_k mu_k u_k |g_k|^2 h_{n,k} h_{n,k}^H + lam_n I)^{-1} mu_l u_l g_l^* h_{n,l}

    for every user l that UAV n serves, the sum running over every user k (UAV n's beams reach
    all of them), with lam_n >= 0 the smallest multiplier that keeps sum_l |v_{n,l}|^2 <=
    budget_n (`_power_multiplier_solve`). The fixed points are the stationary points of the
    weighted sum rate sum_k mu_k log2(1 + gamma_k) under the per-UAV budgets (Shi et al.,
    Theorem 3). Scale-free: it runs on h divided by its largest entry per batch element.

    Inputs
        h : [..., N, K, M], complex, channels (eq. 7)
        v : [..., N, K, M], complex, current precoders (zero where UAV n does not serve k)
        assoc : [..., N, K], alpha in {0, 1}
        budget : [..., N], watts UAV n may spend on its users (> 0 where it serves one)
        weight : [..., K], mu_k >= 0, the users' priorities in the weighted sum rate
        noise : float, watts, sigma_c^2
        newton : Newton steps of the multiplier search (1 by default: `wmmse_beams` scales
            each UAV's precoders to its budget at the end, and 2 to 8 steps changed the sum of
            log2(1 + SINR) by less than 1 % on the heuristic's slots)
    Returns
        v : [..., N, K, M], complex, the next precoders (zero where UAV n does not serve k)
    """
    return _wmmse_scaled_step(_WmmseSetup.of(h, assoc, budget, noise), v, weight, newton)


class _WmmseSetup(NamedTuple):
    """What every `wmmse_step` of one channel computes the same: the channels divided by their
    largest entry per batch element, the noise in those units, the association as reals and
    each UAV's budget (1 where it serves no one)."""

    hs: Tensor
    hk: Tensor
    """hs with the users first: [..., K, N M], the rows of c = hk^* vk^T"""
    ns: Tensor
    a: Tensor
    safe: Tensor

    @classmethod
    def of(cls, h: Tensor, assoc: Tensor, budget: Tensor, noise: float) -> _WmmseSetup:
        tiny = torch.finfo(h.real.dtype).tiny
        # scale-free, so the scale carries no gradient
        scale = _abs2(h).amax(dim=(-1, -2, -3), keepdim=True).clamp_min(tiny).sqrt().detach()
        hs = h / scale
        ns = noise / scale.squeeze(-1).squeeze(-1).square()  # [..., 1]
        N, K, M = h.shape[-3:]
        hk = hs.transpose(-3, -2).reshape(*h.shape[:-3], K, N * M)
        a = assoc.to(h.real.dtype)
        served = a.sum(-1) > 0
        safe = torch.where(served, budget, torch.ones_like(budget))
        return cls(hs, hk, ns, a, safe)


def _wmmse_scaled_step(setup: _WmmseSetup, v: Tensor, weight: Tensor, newton: int) -> Tensor:
    """`wmmse_step` on a prepared channel (`_WmmseSetup`): the iteration itself."""
    hs, hk, ns, a = setup.hs, setup.hk, setup.ns, setup.a
    tiny = torch.finfo(hs.real.dtype).tiny
    N, K, M = hs.shape[-3:]
    # c_{k,l} = sum_{n,m} conj(hs_{n,k,m}) v_{n,l,m}: one matmul over the (n, m) pairs
    vk = (v * a.unsqueeze(-1)).transpose(-3, -2).reshape(*hs.shape[:-3], K, N * M)
    c = hk.conj() @ vk.transpose(-1, -2)  # [..., K, K]
    T = _sum_abs2(c, (-1,)) + ns
    ckk = torch.diagonal(c, dim1=-2, dim2=-1)
    g = ckk.conj() / T
    u = T / (T - _abs2(ckk)).clamp_min(tiny * T)  # 1 / e_k = 1 + gamma_k
    coef = weight * u * _abs2(g)  # [..., K]
    A = (hs * coef.unsqueeze(-2).unsqueeze(-1)).transpose(-1, -2) @ hs.conj()  # [..., N, M, M]
    b = (weight * u * g.conj()).unsqueeze(-2).unsqueeze(-1) * hs  # [..., N, K, M]
    x = _power_multiplier_solve(A, b, a, setup.safe, newton)
    return x * a.unsqueeze(-1)


def wmmse_beams(
    h: Tensor,
    v0: Tensor,
    assoc: Tensor,
    budget: Tensor,
    weight: Tensor,
    noise: float,
    iters: int,
    newton: int = 1,
) -> tuple[Tensor, Tensor]:
    """``iters`` iterations of `wmmse_step` from the precoders v0, each UAV's precoders then
    scaled to spend exactly its budget (what eq. 8 radiates): the unit beams w [..., N, K, M]
    and their powers p [..., N, K] (watts, sum_k p_{n,k} = budget_n where UAV n serves a user;
    zero where it does not serve k). Inputs as `wmmse_step`; differentiable in h, v0, budget and
    weight."""
    v = v0 * assoc.to(v0.real.dtype).unsqueeze(-1)
    setup = _WmmseSetup.of(h, assoc, budget, noise)  # the same for every iteration
    for _ in range(iters):
        v = _wmmse_scaled_step(setup, v, weight, newton)
    # each UAV's precoders first brought to unit total power by a constant (detached) factor:
    # the same beams and split, but a direction's gradient, 1 / |v|, stays finite where the
    # iterations left a UAV's precoders tiny; then safe denominators (1 where a UAV spends
    # nothing, a pair carries nothing), so that no gradient of an unselected branch is 0 * inf
    raw = _sum_abs2(v, (-1, -2)).detach()[..., None, None]
    v = v * torch.where(raw > 0, raw, 1.0).rsqrt()
    p = _sum_abs2(v, (-1,))  # [..., N, K]
    spent = p.sum(-1, keepdim=True)
    some = spent > 0
    f = torch.where(some, budget.unsqueeze(-1) / torch.where(some, spent, 1.0), 0.0)
    # a pair whose power the iterations drove below 1e-20 of its UAV's is dropped (zero power,
    # zero beam): its direction carries nothing, and normalising it would have an unbounded
    # gradient
    live = (assoc > 0) & (p > 1e-20 * spent)
    norm = torch.sqrt(torch.where(live, p, 1.0))
    w = torch.where(live.unsqueeze(-1), v / norm.unsqueeze(-1), 0.0)
    return w, torch.where(live, p, 0.0) * f
