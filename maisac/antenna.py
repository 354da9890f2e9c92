"""Antenna model, paper Section II-B and model.md §3: attitude, compensation, steering, positions.

Every function is PyTorch, broadcasts over leading batch axes ``...``, follows the dtype and device
of its inputs and is differentiable where the maths is. Letters: ``N`` UAVs, ``K`` ground
entities, ``M`` antennas (see the package docstring).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from maisac.config import COMPENSATIONS

__all__ = [
    "rotation_matrix",
    "compensation_angle",
    "array_axis",
    "COMPENSATIONS",
    "cos_steering",
    "steering_vector",
    "fa_positions",
    "ma_positions",
    "ma_action",
    "aperture_positions",
    "aperture_action",
]


def rotation_matrix(roll: Tensor, pitch: Tensor, yaw: Tensor) -> Tensor:
    """Attitude rotation of the array, eq. (4).

    R = R_z(yaw) R_y(pitch) R_x(roll)  (roll phi about x, pitch psi about y, yaw varsigma about z)

    Inputs
        roll, pitch, yaw : [...], real, radians (broadcast together)
    Returns
        R : [..., 3, 3], same dtype
    """
    roll, pitch, yaw = torch.broadcast_tensors(roll, pitch, yaw)
    cf, sf = torch.cos(roll), torch.sin(roll)
    cp, sp = torch.cos(pitch), torch.sin(pitch)
    cy, sy = torch.cos(yaw), torch.sin(yaw)
    rows = [
        [cp * cy, cy * sp * sf - sy * cf, cy * sp * cf + sy * sf],
        [cp * sy, sy * sp * sf + cy * cf, sy * sp * cf - cy * sf],
        [-sp, sf * cp, cf * cp],
    ]
    return torch.stack([torch.stack(r, dim=-1) for r in rows], dim=-2)


def _hover_axis(iota: Tensor | float, like: Tensor) -> Tensor:
    """v = (cos iota, sin iota, 0), [..., 3], on `like`'s dtype and device."""
    iota = torch.as_tensor(iota, dtype=like.dtype, device=like.device)
    return torch.stack([torch.cos(iota), torch.sin(iota), torch.zeros_like(iota)], dim=-1)


def compensation_angle(R: Tensor, iota: Tensor | float = 0.0) -> Tensor:
    """Active rotation mu that brings the array back to a horizontal plane, eq. (5).

    P = -(R v)_z,  Q = ((R l) x (R v))_z,  mu = f(P, Q) = atan2(P, Q)
    with v = (cos iota, sin iota, 0) the hovering array direction and l = e_z its rotation axis.
    The five cases of (5) are exactly atan2 (model.md §3); P = Q = 0 (zero attitude) gives mu = 0.

    Inputs
        R : [..., 3, 3], real, attitude rotation from `rotation_matrix`
        iota : [...] or float, radians, hovering array azimuth
    Returns
        mu : [...], radians in (-pi, pi]
    """
    v = _hover_axis(iota, R)
    u = (R @ v.unsqueeze(-1)).squeeze(-1)  # R v
    a = R[..., :, 2]  # R l with l = e_z
    P = -u[..., 2]
    Q = torch.linalg.cross(a, u, dim=-1)[..., 2]
    level = (P == 0) & (Q == 0)  # no tilt to undo; atan2(-0., -0.) would give -pi
    return torch.where(level, torch.zeros_like(P), torch.atan2(P, Q))


def array_axis(R: Tensor, iota: Tensor | float = 0.0, mode: str = "level") -> Tensor:
    """Compensated array direction u' after the rotation mu of eq. (5) (docs/model.md, Reading).

    mode "level" (the default Reading):
        u' = (u_x, u_y, 0) / |(u_x, u_y)|   with u = R v  (R v projected on the ground plane)
    mode "body_normal" (eq. 5 read literally):
        u = R v,  a = R l,  u' = u cos mu + (a x u) sin mu   (Rodrigues, u perpendicular to a)

    Both give a unit u' with u'_z = 0 for any attitude within +-60 deg: the array lies in a plane
    parallel to the ground, which is what (5) is for. "level" keeps the azimuth within a few
    degrees of iota (plus the attitude's yaw), as the paper's "does not require large rotations"
    asks. Rotating about the body normal a can only reach the level line of the tilted body
    plane, so under small random attitude the azimuth of the "body_normal" axis follows the tilt
    (about atan2(pitch, roll) for iota = 0) rather than iota: the array points in an almost
    uniformly random horizontal direction each slot.

    Inputs
        R : [..., 3, 3], real
        iota : [...] or float, radians
        mode : "level" or "body_normal"
    Returns
        axis : [..., 3], unit, horizontal
    """
    v = _hover_axis(iota, R)
    u = (R @ v.unsqueeze(-1)).squeeze(-1)
    if mode == "level":
        flat = u * torch.tensor([1.0, 1.0, 0.0], dtype=u.dtype, device=u.device)
        return flat / torch.linalg.vector_norm(flat, dim=-1, keepdim=True)
    if mode != "body_normal":
        raise ValueError(f"mode: must be one of {COMPENSATIONS}, got {mode!r}")
    a = R[..., :, 2]
    mu = compensation_angle(R, iota).unsqueeze(-1)
    return u * torch.cos(mu) + torch.linalg.cross(a, u, dim=-1) * torch.sin(mu)


def cos_steering(axis: Tensor, uav_pos: Tensor, point_pos: Tensor) -> Tensor:
    """cos of the steering angle between each UAV's array axis and each ground point (model.md §3).

    cos theta_{n,k} = u'_n . (L_k - L_n) / |L_k - L_n|

    Inputs
        axis : [..., N, 3], unit array directions (from `array_axis`)
        uav_pos : [..., N, 3], metres
        point_pos : [..., K, 3], metres
    Returns
        cos_theta : [..., N, K], in [-1, 1]
    """
    diff = point_pos.unsqueeze(-3) - uav_pos.unsqueeze(-2)  # [..., N, K, 3]
    dist = torch.linalg.vector_norm(diff, dim=-1)
    return (diff * axis.unsqueeze(-2)).sum(-1) / dist


def steering_vector(r: Tensor, cos_theta: Tensor, wavelength: float) -> Tensor:
    """Far-field steering vector of a linear (movable) array, eq. (6).

    a_m = exp(j 2 pi / lambda * r_m * cos theta)

    Inputs
        r : [..., N, M], metres, antenna offsets along the array axis
        cos_theta : [..., N, K], from `cos_steering`
        wavelength : float, metres
    Returns
        a : [..., N, K, M], complex (complex64 for float32 inputs, complex128 for float64)
    """
    phase = (2.0 * math.pi / wavelength) * cos_theta.unsqueeze(-1) * r.unsqueeze(-2)
    return torch.complex(torch.cos(phase), torch.sin(phase))


def fa_positions(
    M: int, spacing: float, *, dtype: torch.dtype | None = None, device=None
) -> Tensor:
    """Fixed uniform linear array centred on 0 (schemes 2 and 4; model.md §3).

    r_m = (m - (M - 1) / 2) * spacing,  m = 0 .. M-1

    Inputs
        M : int, antennas
        spacing : float, metres (lambda / 2 = D_min in the paper)
    Returns
        r : [M], metres
    """
    if M < 1:
        raise ValueError(f"M: must be >= 1, got {M}")
    m = torch.arange(M, dtype=dtype or torch.get_default_dtype(), device=device)
    return (m - (M - 1) / 2.0) * spacing


def ma_positions(action: Tensor, d_off: float, d_min: float) -> Tensor:
    """Map an action in [-1, 1]^M to movable-antenna positions that meet (17c) and (17d).

    y = sort(-D_off + (a + 1) / 2 * (2 D_off - (M - 1) D_min)),  r_m = y_m + (m - 1) D_min

    so that -D_off <= r_1 < ... < r_M <= D_off and r_{m+1} - r_m >= D_min (model.md §3). The action
    is clamped to [-1, 1] first, so any finite input gives feasible positions.

    Inputs
        action : [..., M], real
        d_off : float, metres, largest offset from the array centre
        d_min : float, metres, smallest neighbour spacing
    Returns
        r : [..., M], metres, sorted
    """
    M = action.shape[-1]
    span = 2.0 * d_off - (M - 1) * d_min
    if span < 0:
        raise ValueError(
            f"d_min: (M - 1) * d_min = {(M - 1) * d_min} exceeds 2 * d_off = {2 * d_off}"
        )
    a = action.clamp(-1.0, 1.0)
    y = torch.sort(-d_off + (a + 1.0) / 2.0 * span, dim=-1).values
    steps = torch.arange(M, dtype=action.dtype, device=action.device) * d_min
    return y + steps


def ma_action(r: Tensor, d_off: float, d_min: float) -> Tensor:
    """The antenna action that `ma_positions` maps to the feasible positions r (its inverse).

    a = 2 (y + D_off) / (2 D_off - (M - 1) D_min) - 1,  y_m = sort(r)_m - (m - 1) D_min

    Inputs
        r : [..., M], metres, meeting (17c) and (17d) (sorted or not)
        d_off, d_min : float, metres
    Returns
        a : [..., M] in [-1, 1] (up to rounding), with ``ma_positions(a) == sort(r)``; zeros when
            (M - 1) D_min = 2 D_off leaves a single layout
    """
    M = r.shape[-1]
    span = 2.0 * d_off - (M - 1) * d_min
    if span < 0:
        raise ValueError(
            f"d_min: (M - 1) * d_min = {(M - 1) * d_min} exceeds 2 * d_off = {2 * d_off}"
        )
    if span == 0:  # one feasible layout: every action maps to it
        return torch.zeros_like(r)
    steps = torch.arange(M, dtype=r.dtype, device=r.device) * d_min
    y = torch.sort(r, dim=-1).values - steps
    return 2.0 * (y + d_off) / span - 1.0


def aperture_positions(action: Tensor, M: int, d_off: float, d_min: float) -> Tensor:
    """A uniform linear array whose spacing one action sets, within (17c) and (17d) (beyond the
    paper: the antenna action of ``antenna_action='aperture'``, model.md §3).

    d = D_min + (a + 1) / 2 (2 D_off / (M - 1) - D_min),  r_m = (m - (M - 1) / 2) d

    a = -1 is the fixed half-wavelength array (`fa_positions` with spacing D_min), a = +1 spreads
    the M antennas over the whole segment [-D_off, D_off]. The action is clamped to [-1, 1]
    first, so any finite input gives feasible positions. One antenna (M = 1) sits at 0.

    Inputs
        action : [...], real, one per array
        M : int, antennas
        d_off, d_min : float, metres
    Returns
        r : [..., M], metres, sorted, centred on 0
    """
    if M < 1:
        raise ValueError(f"M: must be >= 1, got {M}")
    if M > 1 and (M - 1) * d_min > 2 * d_off:
        raise ValueError(f"d_min: (M - 1) * d_min = {(M - 1) * d_min} exceeds 2 * d_off")
    m = torch.arange(M, dtype=action.dtype, device=action.device) - (M - 1) / 2.0
    if M == 1:
        return torch.zeros(*action.shape, 1, dtype=action.dtype, device=action.device)
    d_max = 2.0 * d_off / (M - 1)
    d = d_min + (action.clamp(-1.0, 1.0) + 1.0) / 2.0 * (d_max - d_min)
    return d.unsqueeze(-1) * m


def aperture_action(r: Tensor, d_off: float, d_min: float) -> Tensor:
    """The action that `aperture_positions` maps to the uniform layout r (its inverse).

    a = 2 (d - D_min) / (2 D_off / (M - 1) - D_min) - 1,  d = r_2 - r_1

    Inputs
        r : [..., M], metres, a uniform linear array centred on 0 as `aperture_positions` gives
        d_off, d_min : float, metres
    Returns
        a : [...] in [-1, 1] (up to rounding); -1 for M = 1 or when D_min is the only spacing
    """
    M = r.shape[-1]
    if M == 1:
        return torch.full(r.shape[:-1], -1.0, dtype=r.dtype, device=r.device)
    den = 2.0 * d_off / (M - 1) - d_min
    if den < 0:
        raise ValueError(f"d_min: (M - 1) * d_min = {(M - 1) * d_min} exceeds 2 * d_off")
    if den == 0:
        return torch.full(r.shape[:-1], -1.0, dtype=r.dtype, device=r.device)
    return 2.0 * (r[..., 1] - r[..., 0] - d_min) / den - 1.0
