"""Link budget of the default scenario (model.md §1), computed with maisac's own equation functions.

Prints three numbers that fix the scale of every later result:

1. the single-antenna SNR of a user straight below a UAV flying at 120 m (eq. 7, 12);
2. the maximum-ratio (MR) SNR of the same link with the default M = 4 antennas;
3. the full-power bistatic sensing SNR of a target 150 m from both the transmitting and the
   receiving UAV, with MR transmit and receive beams and no clutter (eqs. 14-16).

Run:  python examples/link_budget.py
"""

from __future__ import annotations

import math

import torch

from maisac.antenna import (
    array_axis,
    cos_steering,
    fa_positions,
    rotation_matrix,
    steering_vector,
)
from maisac.channel import channel, comm_sinr
from maisac.config import ScenarioConfig, lin_to_db, watt_to_dbm
from maisac.sensing import target_sensing_sinr

DTYPE = torch.float64


def level_axis(cfg: ScenarioConfig, n_uav: int) -> torch.Tensor:
    """Array axis of hovering UAVs (zero attitude), [N, 3]."""
    zero = torch.zeros(n_uav, dtype=DTYPE)
    return array_axis(rotation_matrix(zero, zero, zero), cfg.iota_rad)


def comm_snr(cfg: ScenarioConfig, n_antennas: int, height_m: float) -> float:
    """SNR of one user straight below one UAV at full power, MR beam, linear."""
    uav = torch.tensor([[250.0, 250.0, height_m]], dtype=DTYPE)
    user = torch.tensor([[250.0, 250.0, 0.0]], dtype=DTYPE)
    r = fa_positions(n_antennas, cfg.d_min_m, dtype=DTYPE)[None]  # [N=1, M]
    axis = level_axis(cfg, 1)
    h = channel(uav, user, r, axis, cfg.wavelength_m, cfg.beta0)  # [1, 1, M]
    a = steering_vector(r, cos_steering(axis, uav, user), cfg.wavelength_m)
    w = a / math.sqrt(n_antennas)  # maximum ratio (for M = 1 simply w = 1)
    power = torch.tensor([[cfg.p_max_w]], dtype=DTYPE)
    assoc = torch.ones(1, 1, dtype=DTYPE)
    return comm_sinr(h, w, power, assoc, cfg.noise_w).item()


def sensing_snr(cfg: ScenarioConfig, distance_m: float, height_m: float) -> float:
    """Full-power MR bistatic SNR of a target at `distance_m` from both UAVs, no clutter."""
    half_baseline = math.sqrt(distance_m**2 - height_m**2)
    uav = torch.tensor(
        [[250.0 - half_baseline, 250.0, height_m], [250.0 + half_baseline, 250.0, height_m]],
        dtype=DTYPE,
    )
    target = torch.tensor([[250.0, 250.0, 0.0]], dtype=DTYPE)
    M = cfg.n_antennas
    r = fa_positions(M, cfg.d_min_m, dtype=DTYPE).expand(2, M)
    a_t = steering_vector(r, cos_steering(level_axis(cfg, 2), uav, target), cfg.wavelength_m)
    w = a_t[0] / math.sqrt(M)  # UAV 0 transmits an MR beam toward the target; UAV 1 receives
    gamma, _ = target_sensing_sinr(
        a_t,
        a_u=torch.zeros(2, 0, M, dtype=torch.complex128),  # no users, hence no clutter
        uav_pos=uav,
        target_pos=target,
        user_pos=torch.zeros(0, 3, dtype=DTYPE),
        tx=torch.tensor([0]),
        rx=torch.tensor([1]),
        w=w,
        power=torch.tensor([cfg.p_max_w], dtype=DTYPE),
        target_rcs=cfg.target_rcs_m2,
        clutter_rcs=torch.zeros(0, dtype=DTYPE),
        kappa2=cfg.kappa2,
        noise=cfg.noise_w,
    )
    return gamma.item()


def main() -> None:
    cfg = ScenarioConfig()
    print("maisac link budget, default scenario (model.md §1)")
    print(f"  carrier {cfg.carrier_hz / 1e9:.1f} GHz, wavelength {cfg.wavelength_m:.4f} m")
    print(f"  P_max {cfg.p_max_dbm:.1f} dBm, noise {watt_to_dbm(cfg.noise_w):.1f} dBm total")
    print(f"  beta_0 {lin_to_db(cfg.beta0):.2f} dB, kappa^2 {lin_to_db(cfg.kappa2):.2f} dB")
    print(f"  target RCS {cfg.target_rcs_m2:.1f} m^2, M = {cfg.n_antennas}")
    print()
    snr1 = comm_snr(cfg, n_antennas=1, height_m=120.0)
    snr_mr = comm_snr(cfg, n_antennas=cfg.n_antennas, height_m=120.0)
    snr_s = sensing_snr(cfg, distance_m=150.0, height_m=120.0)
    M = cfg.n_antennas
    rows = [
        ("communication SNR, user 120 m below a UAV, 1 antenna", snr1),
        (f"communication SNR, same user, MR beam, M = {M}", snr_mr),
        (f"sensing SNR, target 150 m from both UAVs, MR tx/rx, M = {M}, no clutter", snr_s),
    ]
    width = max(len(label) for label, _ in rows)
    for label, value in rows:
        print(f"{label:<{width}} : {lin_to_db(value):6.2f} dB")
    print(f"(sensing threshold Gamma_thr = {cfg.gamma_thr_db:.0f} dB; all at full power P_max)")


if __name__ == "__main__":
    main()
