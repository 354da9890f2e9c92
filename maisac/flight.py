"""UAV kinematics (eqs. 17e-17i, docs/model.md §7-8): the flight map of one slot and the fixed
circle of schemes 3 and 4. Batched over leading dimensions, dtype generic; no environment state.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

__all__ = ["fly", "circle_positions"]


def fly(
    uav_pos: Tensor,
    velocity: Tensor,
    guidance: Tensor,
    *,
    v_max: float,
    guidance_gain: float,
    area: float,
    z_min: float,
    z_max: float,
) -> Tensor:
    """One slot of flight (17e-17g, 17i; model.md §7).

    displacement = clip_norm(V (g F_n + v), V),  L' = clip(L + displacement, box)

    with the box [0, A] x [0, A] x [z_min, z_max] (17e-17g) and |displacement| <= V (17i).

    Inputs
        uav_pos : [..., N, 3] metres
        velocity : [..., N, 3], the velocity command v (in [-1, 1] per axis for the paper's
            action; any real)
        guidance : [..., N, 3], the clustering guidance F_n (zeros without clustering)
        v_max : V, metres per slot; guidance_gain : g; area : A, metres; z_min, z_max : metres
    Returns
        [..., N, 3] metres, the positions after the slot
    """
    disp = v_max * (guidance_gain * guidance + velocity)
    n = torch.linalg.vector_norm(disp, dim=-1, keepdim=True)
    disp = disp * torch.clamp(v_max / n.clamp_min(1e-12), max=1.0)
    lo = torch.tensor([0.0, 0.0, z_min], dtype=uav_pos.dtype, device=uav_pos.device)
    hi = torch.tensor([area, area, z_max], dtype=uav_pos.dtype, device=uav_pos.device)
    return torch.maximum(torch.minimum(uav_pos + disp, hi), lo)


def circle_positions(
    t: int,
    n_uav: int,
    *,
    radius: float,
    height: float,
    speed: float,
    centre: float,
    dtype: torch.dtype = torch.float64,
    device: torch.device | str | None = None,
) -> Tensor:
    """The fixed circular trajectory of schemes 3 and 4 at slot t (model.md §8).

    L_n(t) = (c + R cos phi_n, c + R sin phi_n, H),  phi_n = 2 pi n / N + (V / R) t

    Inputs
        t : slot index; n_uav : N; radius : R, metres; height : H, metres; speed : V, metres
        per slot (so the UAVs fly at V along the circle); centre : c, metres (both axes);
        dtype, device : the result's (default float64 on torch's default device)
    Returns
        [N, 3] metres
    """
    n = torch.arange(n_uav, dtype=torch.float64, device=device)
    omega = speed / radius if radius > 0 else 0.0
    phase = 2 * math.pi * n / n_uav + omega * t
    pos = torch.stack(
        [
            centre + radius * torch.cos(phase),
            centre + radius * torch.sin(phase),
            torch.full_like(phase, height),
        ],
        dim=-1,
    )
    return pos.to(dtype)
