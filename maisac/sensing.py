"""Bistatic sensing model, paper Section II-D and model.md §5: gain, channel, clutter, SINR, beams.

One UAV n (the target's associated UAV) transmits a sensing beam, another UAV j receives the echo
with u = a_{j,ks} / |a_{j,ks}|; users inside the bistatic ellipsoid through the target scatter
clutter. PyTorch, batched over leading axes ``...``, dtype/device generic, differentiable in the
beams, power and antenna positions. Letters: ``N`` UAVs, ``K`` ground entities, ``M`` antennas;
``K_s`` targets and ``K_c`` users where both appear.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from maisac.channel import _abs2, _unit, distance

__all__ = [
    "bistatic_gain",
    "sensing_channel",
    "receive_beam",
    "clutter_mask",
    "sensing_sinr",
    "sensing_gains",
    "sensing_sinr_of_gains",
    "BistaticScene",
    "bistatic_scene",
    "target_sensing_sinr",
    "target_sensing_gains",
    "clutter_aware_beam",
    "select_receiver",
    "sensing_ok_fraction",
]


def bistatic_gain(d_tx: Tensor, d_rx: Tensor, rcs: Tensor | float, kappa2: float) -> Tensor:
    """Bistatic path amplitude of a scatterer, eq. (14).

    varrho = sqrt(kappa^2 epsilon / (d_tx^2 d_rx^2))

    Inputs
        d_tx, d_rx : [...], metres, transmitter-scatterer and scatterer-receiver distances
        rcs : [...] or float, m^2, radar cross-section epsilon
        kappa2 : float, reference gain kappa^2
    Returns
        varrho : [...], real amplitude
    """
    return torch.sqrt(kappa2 * torch.as_tensor(rcs, dtype=d_tx.dtype, device=d_tx.device)) / (
        d_tx * d_rx
    )


def sensing_channel(gain: Tensor, a_rx: Tensor, a_tx: Tensor) -> Tensor:
    """Bistatic channel matrix through one scatterer, eq. (14), model.md §5 Reading.

    H = varrho a_{j,k} a_{n,k}^H   (receiver j's steering times transmitter n's, conj.-transposed)

    The paper prints a_n a_j^H, which has the same shape but maps the transmit beam through the
    receiver's array; the receive-then-transmit order is the physical one.

    Inputs
        gain : [...], real varrho (from `bistatic_gain`)
        a_rx : [..., M], complex, receiver's steering vector toward the scatterer
        a_tx : [..., M], complex, transmitter's steering vector toward the scatterer
    Returns
        H : [..., M, M], complex
    """
    return gain[..., None, None] * a_rx.unsqueeze(-1) * a_tx.conj().unsqueeze(-2)


def receive_beam(a_rx: Tensor) -> Tensor:
    """Matched receive beam of eq. (16): u = a_{j,ks} / |a_{j,ks}|_2.

    Inputs
        a_rx : [..., M], complex
    Returns
        u : [..., M], complex, unit norm
    """
    return _unit(a_rx)


def clutter_mask(tx_pos: Tensor, rx_pos: Tensor, target_pos: Tensor, user_pos: Tensor) -> Tensor:
    """Users inside the bistatic ellipsoid through the target (model.md §5).

    c is clutter  <=>  |L_tx - L_c| + |L_c - L_rx| <= |L_tx - L_t| + |L_t - L_rx|

    Its trace on the ground is the paper's ellipse with the two UAVs as foci through the target.

    Inputs
        tx_pos, rx_pos, target_pos : [..., 3], metres
        user_pos : [..., K, 3], metres
    Returns
        mask : [..., K], bool
    """
    d_u = torch.linalg.vector_norm(
        user_pos - tx_pos.unsqueeze(-2), dim=-1
    ) + torch.linalg.vector_norm(user_pos - rx_pos.unsqueeze(-2), dim=-1)
    d_t = torch.linalg.vector_norm(target_pos - tx_pos, dim=-1) + torch.linalg.vector_norm(
        target_pos - rx_pos, dim=-1
    )
    return d_u <= d_t.unsqueeze(-1)


def sensing_sinr(
    H_t: Tensor,
    H_c: Tensor,
    mask: Tensor,
    u: Tensor,
    w: Tensor,
    power: Tensor,
    noise: float,
) -> Tensor:
    """Sensing SINR of one target, eq. (16), model.md §5.

    Gamma = p |u^H H w|^2 / (sum_{c in clutter} p |u^H H_c w|^2 + sigma_s^2)

    Inputs
        H_t : [..., M, M], complex, target channel (`sensing_channel`)
        H_c : [..., C, M, M], complex, channel through each candidate clutter user
        mask : [..., C], bool, which candidates are inside the ellipsoid (`clutter_mask`)
        u : [..., M], complex, unit receive beam (`receive_beam`)
        w : [..., M], complex, unit transmit beam
        power : [...], watts
        noise : float, watts, sigma_s^2
    Returns
        Gamma : [...], linear SINR
    """
    return sensing_sinr_of_gains(*sensing_gains(H_t, H_c, mask, u, w), power, noise)


def sensing_gains(
    H_t: Tensor, H_c: Tensor, mask: Tensor, u: Tensor, w: Tensor
) -> tuple[Tensor, Tensor]:
    """The beam gains of eq. (16): the target's |u^H H w|^2 and the clutter's
    sum_{c in clutter} |u^H H_c w|^2 (`sensing_sinr` = `sensing_sinr_of_gains` of these).

    Inputs as `sensing_sinr`. Returns (signal gain, clutter gain), each [...], real.
    """
    uH = u.conj().unsqueeze(-2)  # [..., 1, M]
    sig = _abs2((uH @ H_t @ w.unsqueeze(-1)).squeeze(-1).squeeze(-1))
    clut = _abs2((uH.unsqueeze(-3) @ H_c @ w[..., None, :, None]).squeeze(-1).squeeze(-1))
    return sig, (clut * mask.to(clut.dtype)).sum(-1)


def sensing_sinr_of_gains(sig: Tensor, clut: Tensor, power: Tensor, noise: float) -> Tensor:
    """Eq. (16) from the beam gains (`sensing_gains`): Gamma = p sig / (p clut + sigma_s^2).

    Inputs: sig, clut, power [...] (watts); noise (watts). Returns Gamma [...], linear.
    """
    return power * sig / (power * clut + noise)


def _gather_uav(x: Tensor, idx: Tensor, tail: int) -> Tensor:
    """Pick one UAV per item: x [..., S, N, *tail], idx [..., S] long -> [..., S, *tail] (the
    leading dimensions broadcast)."""
    dim = x.dim() - 1 - tail
    index = idx.reshape(*idx.shape, 1, *([1] * tail))
    return torch.take_along_dim(x, index, dim).squeeze(dim)


class BistaticScene(NamedTuple):
    """What eqs. (14)-(16) need of one slot, per target s with transmitter n = tx_s and receiver
    j = rx_s (`bistatic_scene`). Shapes: ``...`` batch, ``K_s`` targets, ``K_c`` users."""

    a_tx_t: Tensor
    """[..., K_s, M] a_{n,s}, the transmitter's steering vector toward the target"""
    a_rx_t: Tensor
    """[..., K_s, M] a_{j,s}, the receiver's"""
    d_tx_t: Tensor
    """[..., K_s] metres, transmitter to target"""
    d_rx_t: Tensor
    """[..., K_s] metres, target to receiver"""
    a_tx_c: Tensor
    """[..., K_s, K_c, M] a_{n,c}, the transmitter's steering vector toward each user"""
    a_rx_c: Tensor
    """[..., K_s, K_c, M] a_{j,c}"""
    d_tx_c: Tensor
    """[..., K_s, K_c] metres"""
    d_rx_c: Tensor
    """[..., K_s, K_c] metres"""
    mask: Tensor
    """[..., K_s, K_c] bool, users inside the target's bistatic ellipsoid (`clutter_mask`)"""


def bistatic_scene(
    a_t: Tensor,
    a_u: Tensor,
    uav_pos: Tensor,
    target_pos: Tensor,
    user_pos: Tensor,
    tx: Tensor,
    rx: Tensor,
) -> BistaticScene:
    """Pick, for every target, its transmitter's and receiver's steering vectors and distances
    toward the target and every user, and the target's clutter users (model.md §5 geometry).

    Inputs
        a_t : [..., N, K_s, M], complex, every UAV's steering vector toward every target
        a_u : [..., N, K_c, M], complex, every UAV's steering vector toward every user
        uav_pos : [..., N, 3]; target_pos : [..., K_s, 3]; user_pos : [..., K_c, 3], metres
        tx, rx : [..., K_s], long, transmitter and receiver UAV of each target (tx != rx)
    Returns
        `BistaticScene`
    """
    K_s = target_pos.shape[-2]
    d_t = distance(uav_pos, target_pos).transpose(-1, -2)  # [..., K_s, N]
    d_u = distance(uav_pos, user_pos)  # [..., N, K_c]
    a_t_s = a_t.transpose(-2, -3)  # [..., K_s, N, M]
    a_u_s = a_u.unsqueeze(-4).expand(*a_u.shape[:-3], K_s, *a_u.shape[-3:])  # [..., K_s, N, K_c, M]
    d_u_s = d_u.unsqueeze(-3).expand(*d_u.shape[:-2], K_s, *d_u.shape[-2:])  # [..., K_s, N, K_c]
    pos_s = uav_pos.unsqueeze(-3).expand(*uav_pos.shape[:-2], K_s, *uav_pos.shape[-2:])
    tx_pos, rx_pos = _gather_uav(pos_s, tx, 1), _gather_uav(pos_s, rx, 1)  # [..., K_s, 3]
    return BistaticScene(
        a_tx_t=_gather_uav(a_t_s, tx, 1),
        a_rx_t=_gather_uav(a_t_s, rx, 1),
        d_tx_t=_gather_uav(d_t, tx, 0),
        d_rx_t=_gather_uav(d_t, rx, 0),
        a_tx_c=_gather_uav(a_u_s, tx, 2),
        a_rx_c=_gather_uav(a_u_s, rx, 2),
        d_tx_c=_gather_uav(d_u_s, tx, 1),
        d_rx_c=_gather_uav(d_u_s, rx, 1),
        mask=clutter_mask(tx_pos, rx_pos, target_pos, user_pos.unsqueeze(-3)),
    )


def target_sensing_sinr(
    a_t: Tensor,
    a_u: Tensor,
    uav_pos: Tensor,
    target_pos: Tensor,
    user_pos: Tensor,
    tx: Tensor,
    rx: Tensor,
    w: Tensor,
    power: Tensor,
    target_rcs: Tensor | float,
    clutter_rcs: Tensor,
    kappa2: float,
    noise: float,
    scene: BistaticScene | None = None,
) -> tuple[Tensor, Tensor]:
    """Sensing SINR of every target from the scene, eqs. (14)-(16), model.md §5.

    For target s with transmitter n = tx_s and receiver j = rx_s: H_s = varrho_s a_{j,s} a_{n,s}^H,
    u_s = a_{j,s} / |a_{j,s}|, clutter H_c = varrho_c a_{j,c} a_{n,c}^H for the users c inside the
    ellipsoid of (n, j, s), and Gamma_s from `sensing_sinr`. Clutter phases do not enter: (16)
    adds clutter powers, so only the RCS (a power) matters.

    Inputs
        a_t : [..., N, K_s, M], complex, every UAV's steering vector toward every target
        a_u : [..., N, K_c, M], complex, every UAV's steering vector toward every user
        uav_pos : [..., N, 3]; target_pos : [..., K_s, 3]; user_pos : [..., K_c, 3], metres
        tx, rx : [..., K_s], long, transmitter and receiver UAV of each target (tx != rx)
        w : [..., K_s, M], complex, unit transmit beam of tx_s toward target s
        power : [..., K_s], watts on that beam
        target_rcs : [..., K_s] or float, m^2
        clutter_rcs : [..., K_c], m^2, each user's RCS this slot
        kappa2 : float; noise : float, watts
        scene : `bistatic_scene` of these inputs, if the caller has it already
    Returns
        Gamma : [..., K_s], linear SINR
        mask : [..., K_s, K_c], bool, clutter users of each target
    """
    if scene is None:
        scene = bistatic_scene(a_t, a_u, uav_pos, target_pos, user_pos, tx, rx)
    sig, clut = target_sensing_gains(scene, w, target_rcs, clutter_rcs, kappa2)
    return sensing_sinr_of_gains(sig, clut, power, noise), scene.mask


def target_sensing_gains(
    scene: BistaticScene,
    w: Tensor,
    target_rcs: Tensor | float,
    clutter_rcs: Tensor,
    kappa2: float,
) -> tuple[Tensor, Tensor]:
    """Every target's signal and clutter gains of eq. (16) (`sensing_gains`) in a slot's
    `BistaticScene`, with the channels of `target_sensing_sinr` (whose Gamma is
    `sensing_sinr_of_gains` of these): [..., K_s] each. w [..., K_s, M]; RCS as there."""
    H_t = sensing_channel(
        bistatic_gain(scene.d_tx_t, scene.d_rx_t, target_rcs, kappa2), scene.a_rx_t, scene.a_tx_t
    )
    H_c = sensing_channel(
        bistatic_gain(scene.d_tx_c, scene.d_rx_c, clutter_rcs.unsqueeze(-2), kappa2),
        scene.a_rx_c,
        scene.a_tx_c,
    )
    return sensing_gains(H_t, H_c, scene.mask, receive_beam(scene.a_rx_t), w)


def clutter_aware_beam(
    scene: BistaticScene,
    power: Tensor,
    target_rcs: Tensor | float,
    clutter_rcs_mean: float,
    kappa2: float,
    noise: float,
) -> Tensor:
    """Transmit beam toward each target that maximises its sensing SINR (16) against the clutter
    expected at the mean clutter RCS (beyond the paper: the target beam of ``beam_action='slnr'``,
    docs/model.md).

    With the matched receive beam u = a_{j,s} / |a_{j,s}| of (16), Gamma is a ratio of two
    quadratic forms in w; its maximiser over unit w is

        w = D^{-1} a_{n,s} / |D^{-1} a_{n,s}|,
        D = sum_{c in clutter} (varrho_c^2 |u^H a_{j,c}|^2 / (varrho_s^2 M)) a_{n,c} a_{n,c}^H
            + (sigma_s^2 / (p varrho_s^2 M)) I

    with varrho from (14) at the target RCS and at the clutter RCS's mean (the transmitter knows
    where its users are, not this slot's draw of their RCS); at that RCS it reaches
    Gamma = a_{n,s}^H D^{-1} a_{n,s}. Without clutter it is maximum ratio, a_{n,s} / sqrt(M).

    Inputs
        scene : `BistaticScene` of the slot
        power : [..., K_s], watts the beam is assumed to carry (> 0)
        target_rcs : [..., K_s] or float, m^2
        clutter_rcs_mean : float, m^2
        kappa2 : float; noise : float, watts
    Returns
        w : [..., K_s, M], complex, unit norm
    """
    M = scene.a_tx_t.shape[-1]
    g_t2 = bistatic_gain(scene.d_tx_t, scene.d_rx_t, target_rcs, kappa2).square()  # [..., K_s]
    g_c2 = bistatic_gain(scene.d_tx_c, scene.d_rx_c, clutter_rcs_mean, kappa2).square()
    u = receive_beam(scene.a_rx_t)
    rx_gain = _abs2((scene.a_rx_c @ u.conj().unsqueeze(-1)).squeeze(-1))  # |u^H a_{j,c}|^2
    weight = g_c2 * rx_gain * scene.mask.to(g_c2.dtype) / (M * g_t2).unsqueeze(-1)
    a_c = scene.a_tx_c
    D = (a_c * weight.to(a_c.dtype).unsqueeze(-1)).transpose(-1, -2) @ a_c.conj()
    reg = noise / (power * M * g_t2)
    eye = torch.eye(M, dtype=D.dtype, device=D.device)
    D = D + reg[..., None, None] * eye
    v = torch.linalg.solve(D, scene.a_tx_t.unsqueeze(-1)).squeeze(-1)
    return _unit(v)


def select_receiver(
    tx: Tensor,
    uav_pos: Tensor,
    target_pos: Tensor,
    cluster_load: Tensor,
    shared: Tensor,
) -> Tensor:
    """Receiver UAV j != n of each target's bistatic pair (Section II-D, model.md §5).

    If some UAVs other than n share a cluster with another UAV, j is the one of them closest to
    the target; otherwise j is the UAV other than n whose assigned cluster has the fewest users,
    ties to the one closest to the target. Without clustering (all loads 0, none shared) this is
    the UAV other than n closest to the target.

    Inputs
        tx : [..., K_s], long, transmitter (the target's associated UAV)
        uav_pos : [..., N, 3]; target_pos : [..., K_s, 3], metres
        cluster_load : [..., N], users in each UAV's assigned cluster (0 if none)
        shared : [..., N], bool, the UAV's cluster is also assigned to another UAV
    Returns
        rx : [..., K_s], long
    """
    N = uav_pos.shape[-2]
    if N < 2:
        raise ValueError("uav_pos: bistatic sensing needs at least 2 UAVs")
    d = distance(uav_pos, target_pos).transpose(-1, -2)  # [..., K_s, N]
    not_tx = torch.arange(N, device=tx.device) != tx.unsqueeze(-1)  # [..., K_s, N]
    pref = shared.unsqueeze(-2) & not_tx
    use_shared = pref.any(-1, keepdim=True)
    load = cluster_load.to(d.dtype).unsqueeze(-2)
    scale = d.amax(dim=-1, keepdim=True) + 1.0  # distance never outweighs one user of load
    cost = torch.where(use_shared, d, load * scale + d)
    allowed = torch.where(use_shared, pref, not_tx)
    cost = cost.masked_fill(~allowed, torch.inf)
    return cost.argmin(dim=-1)


def sensing_ok_fraction(met: float, pairs: int) -> float:
    """The fraction of targets meeting Gamma_thr: ``met`` of ``pairs`` (slot, target) pairs with
    Gamma_ks >= Gamma_thr (an info's ``sensing_ok`` gives ``ok.sum()`` and ``ok.size``).

    No targets (``pairs == 0``): 1.0. No requirement is missed, just as the reward's sensing
    penalty (20) is then 0 and "every target met" is true; the one definition of training metrics
    (`maisac.metrics.EpochStats`), evaluation, the recorder and the optimiser's reports.
    """
    return float(met) / pairs if pairs else 1.0
