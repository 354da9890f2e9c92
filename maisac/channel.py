"""Communication model, paper Section II-C and model.md §4: LoS channel, SINR, rate, power split.

PyTorch, batched over leading axes ``...``, dtype/device generic and differentiable in beams,
power and antenna positions. Letters: ``N`` UAVs, ``K`` ground entities, ``M`` antennas.
"""

from __future__ import annotations

import math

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
    return torch.einsum("...nkm,...nlm->...nkl", h.conj(), w).abs().square()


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

    Inputs
        h : [..., N, K, M], complex, channels (eq. 7)
        power : [..., N, K], watts the beam is assumed to carry (> 0)
        noise : float, watts, sigma_c^2
    Returns
        w : [..., N, K, M], complex, unit norm
    """
    M = h.shape[-1]
    scale = h.abs().amax(dim=(-1, -2), keepdim=True).clamp_min(torch.finfo(h.real.dtype).tiny)
    hs = h / scale  # [..., N, K, M]
    outer = hs.unsqueeze(-1) * hs.conj().unsqueeze(-2)  # h_{n,k} h_{n,k}^H  [..., N, K, M, M]
    gram = outer.sum(-3, keepdim=True)  # sum over every user j
    reg = noise / (power * scale.squeeze(-1).square())  # sigma^2 / p in the scaled units
    eye = torch.eye(M, dtype=h.dtype, device=h.device)
    A = gram - outer + reg[..., None, None] * eye
    v = torch.linalg.solve(A, hs.unsqueeze(-1)).squeeze(-1)
    return v / torch.linalg.vector_norm(v, dim=-1, keepdim=True)
