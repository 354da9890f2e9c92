"""Time of one full SINR evaluation of the physics core, per environment (issue 2).

One evaluation is everything the environment computes each slot from a state and an action,
for a batch of B independent environments of the default scenario (N = 3, K_c = 9, K_s = 3,
M = 4):

    attitude -> R (eq. 4) -> compensated array axis (eq. 5)
    action   -> movable-antenna positions (17c/17d)
    logits   -> per-UAV power split (eq. 8, 17a), users and targets sharing one budget
    channel to every user (eq. 6-7) and comm_sinr of every user (eqs. 10-12)
    steering to every target and user, target_sensing_sinr of every target (eqs. 14-16)

Inputs are random but fixed; the timed call runs under ``torch.inference_mode``. Each number is
the median over repeats of the mean time of a block of calls after a warm-up.

Run:  python benchmarks/bench_physics.py [--threads 1] [--batches 1,64,1024] [--repeats 7]
"""

from __future__ import annotations

import argparse
import math
import platform
import statistics
import time

import torch

from maisac.antenna import (
    array_axis,
    cos_steering,
    ma_positions,
    rotation_matrix,
    steering_vector,
)
from maisac.channel import channel, comm_sinr, split_power
from maisac.config import ScenarioConfig
from maisac.sensing import target_sensing_sinr


def make_scene(cfg: ScenarioConfig, batch: int, dtype: torch.dtype, seed: int = 0) -> dict:
    """Random inputs of one evaluation for `batch` environments."""
    g = torch.Generator().manual_seed(seed)
    N, K_c, K_s, M = cfg.n_uav, cfg.k_users, cfg.k_targets, cfg.n_antennas
    cplx = torch.complex64 if dtype == torch.float32 else torch.complex128

    def rand(*shape):
        return torch.rand(*shape, generator=g, dtype=torch.float64).to(dtype)

    def ground(K):
        xy = rand(batch, K, 2) * cfg.area_m
        return torch.cat([xy, torch.zeros(batch, K, 1, dtype=dtype)], dim=-1)

    def unit_beam(*shape):
        w = torch.randn(*shape, 2, generator=g, dtype=torch.float64)
        w = torch.view_as_complex(w).to(cplx)
        return w / torch.linalg.vector_norm(w, dim=-1, keepdim=True)

    uav = torch.cat(
        [rand(batch, N, 2) * cfg.area_m, cfg.z_min_m + rand(batch, N, 1) * 40.0], dim=-1
    )
    tx = torch.randint(0, N, (batch, K_s), generator=g)
    serving_user = torch.randint(0, N, (batch, K_c), generator=g)
    assoc_users = torch.nn.functional.one_hot(serving_user, N).transpose(-1, -2).to(dtype)
    assoc_targets = torch.nn.functional.one_hot(tx, N).transpose(-1, -2).to(dtype)
    return dict(
        attitude=torch.deg2rad(torch.randn(batch, N, 3, generator=g, dtype=torch.float64) * 3.0).to(
            dtype
        ),
        action=rand(batch, N, M) * 2 - 1,
        logits=torch.randn(batch, N, K_c + K_s, generator=g, dtype=torch.float64).to(dtype),
        assoc=torch.cat([assoc_users, assoc_targets], dim=-1),  # [B, N, K_c + K_s]
        uav=uav,
        users=ground(K_c),
        targets=ground(K_s),
        w_users=unit_beam(batch, N, K_c, M),
        w_targets=unit_beam(batch, K_s, M),
        tx=tx,
        rx=(tx + 1 + torch.randint(0, N - 1, (batch, K_s), generator=g)) % N,
        clutter_rcs=(-torch.log(rand(batch, K_c))) * cfg.clutter_rcs_mean_m2,
    )


def evaluate(cfg: ScenarioConfig, s: dict) -> tuple[torch.Tensor, torch.Tensor]:
    """One full SINR evaluation: communication SINR of every user, sensing SINR of every target."""
    K_c = cfg.k_users
    lam = cfg.wavelength_m
    att = s["attitude"]
    R = rotation_matrix(att[..., 0], att[..., 1], att[..., 2])
    axis = array_axis(R, cfg.iota_rad)
    r = ma_positions(s["action"], cfg.d_off_m, cfg.d_min_m)
    power = split_power(s["logits"], s["assoc"], cfg.p_max_w)  # [B, N, K_c + K_s]
    p_users = power[..., :K_c]
    p_targets = torch.gather(power[..., K_c:], -2, s["tx"].unsqueeze(-2)).squeeze(-2)

    h = channel(s["uav"], s["users"], r, axis, lam, cfg.beta0)
    gamma_c = comm_sinr(h, s["w_users"], p_users, s["assoc"][..., :K_c], cfg.noise_w)

    a_t = steering_vector(r, cos_steering(axis, s["uav"], s["targets"]), lam)
    a_u = steering_vector(r, cos_steering(axis, s["uav"], s["users"]), lam)
    gamma_s, _ = target_sensing_sinr(
        a_t,
        a_u,
        s["uav"],
        s["targets"],
        s["users"],
        s["tx"],
        s["rx"],
        s["w_targets"],
        p_targets,
        cfg.target_rcs_m2,
        s["clutter_rcs"],
        cfg.kappa2,
        cfg.noise_w,
    )
    return gamma_c, gamma_s


def time_call(fn, repeats: int, min_block_s: float = 0.05) -> float:
    """Median over `repeats` blocks of the mean seconds per call; block size set by a probe."""
    for _ in range(3):  # warm-up
        fn()
    t0 = time.perf_counter()
    fn()
    once = time.perf_counter() - t0
    n = max(1, math.ceil(min_block_s / max(once, 1e-7)))
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        samples.append((time.perf_counter() - t0) / n)
    return statistics.median(samples)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1, help="torch.set_num_threads (default 1)")
    parser.add_argument("--batches", default="1,64,1024", help="comma-separated batch sizes")
    parser.add_argument("--repeats", type=int, default=7, help="timed blocks per case (median)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    batches = [int(b) for b in args.batches.split(",")]

    cfg = ScenarioConfig()
    print(
        f"maisac physics benchmark: N={cfg.n_uav}, K_c={cfg.k_users}, K_s={cfg.k_targets}, "
        f"M={cfg.n_antennas}; torch {torch.__version__}, {args.threads} thread(s), "
        f"{platform.processor() or platform.machine()}"
    )
    print(f"{'dtype':<8} {'batch':>6} {'us/call':>12} {'us/env':>10}")
    for dtype in (torch.float32, torch.float64):
        for batch in batches:
            scene = make_scene(cfg, batch, dtype)
            with torch.inference_mode():
                gamma_c, gamma_s = evaluate(cfg, scene)
                assert gamma_c.shape == (batch, cfg.k_users)
                assert gamma_s.shape == (batch, cfg.k_targets)
                assert torch.isfinite(gamma_c).all() and torch.isfinite(gamma_s).all()
                sec = time_call(lambda s=scene: evaluate(cfg, s), args.repeats)
            name = str(dtype).removeprefix("torch.")
            print(f"{name:<8} {batch:>6} {sec * 1e6:>12.1f} {sec * 1e6 / batch:>10.2f}")


if __name__ == "__main__":
    main()
