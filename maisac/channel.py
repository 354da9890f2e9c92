"""Communication model, paper Section II-C and SPEC §4: LoS channel, SINR, rate, power split.

PyTorch, batched over leading axes ``...``, dtype/device generic and differentiable in beams,
power and antenna positions. Letters: ``N`` UAVs, ``K`` ground entities, ``M`` antennas.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from maisac.antenna import cos_steering, steering_vector

__all__ = ["distance", "channel", "comm_sinr", "rate", "split_power"]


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


def channel(
    uav_pos: Tensor,
    point_pos: Tensor,
    r: Tensor,
    axis: Tensor,
    wavelength: float,
    beta0: float,
) -> Tensor:
    """Line-of-sight free-space channel from each UAV's array to each ground point, eq. (7).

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
    d = distance(uav_pos, point_pos)
    a = steering_vector(r, cos_steering(axis, uav_pos, point_pos), wavelength)
    return a * (math.sqrt(beta0) / d).unsqueeze(-1)


def comm_sinr(h: Tensor, w: Tensor, power: Tensor, assoc: Tensor, noise: float) -> Tensor:
    """Downlink SINR of every communication user, eqs. (10)-(12), SPEC §4 Reading of h_{m,k}.

    gamma_k = sum_n alpha_{n,k} |h_{n,k}^H w_{n,k}|^2 p_{n,k} / (I_k + sigma_c^2)
    I_k = sum_{(n',l) != (n,k), alpha_{n',l} = 1} |h_{n',k}^H w_{n',l}|^2 p_{n',l}

    Every active beam other than user k's own reaches k through k's own channel h_{n',k}: the
    intra-UAV term (n' = n) and the inter-UAV term (n' != n) of (11). The paper prints h_{m,l}
    in the inter-UAV term; the physical channel to user k is h_{m,k} (SPEC §4 Reading).

    Inputs
        h : [..., N, K, M], complex, channels (eq. 7)
        w : [..., N, K, M], complex, unit-norm beam from UAV n to user k
        power : [..., N, K], watts given to beam (n, k) (rho * P_max)
        assoc : [..., N, K], alpha in {0, 1}, one 1 per user (17j)
        noise : float, watts, sigma_c^2
    Returns
        gamma : [..., K], linear SINR
    """
    K = h.shape[-2]
    # g[..., n, k, l] = |h_{n,k}^H w_{n,l}|^2: user k receiving UAV n's beam meant for l.
    g = torch.einsum("...nkm,...nlm->...nkl", h.conj(), w).abs().square()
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
    """Each UAV's power budget split over the entities it serves, eq. (8), (17a), SPEC §4.

    p_{n,k} = P_max * softmax_{k : alpha_{n,k} = 1}(logits_{n,k}),  0 where alpha_{n,k} = 0

    One budget per UAV, shared by its communication and sensing beams (SPEC §4 Reading), so a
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
