"""Time the association of maisac.assoc (model.md §6, Algorithm 1).

Prints the median time of one re-clustering (HDBSCAN, centroids, Hungarian assignment, targets;
`HDBSCANAssociator.recluster`) and of one per-slot association (`step` on a slot that does not
re-cluster: users, guidance), for K_c = 9, 100 and 1000 users, N = 3 UAVs, K_s = 3 targets, one
environment (B = 1), and for a batch of B = 256 environments with K_c = 9 (re-clustering loops
over the environments, as scikit-learn has no batch axis; the per-slot association is batched);
also the nearest-UAV association of schemes 1 and 2. Users are in the default layout
(3 Gaussian hotspots, sigma 40 m, in the 500 m square).

By default xi = K_c + K_s, so no load cap binds and the association is one nearest-UAV pass;
``--tight`` uses the config's default xi = ceil((K_c + K_s) / N) + 2, where a cap may bind and the
closest-pair-first loop runs (up to K steps).

``--threads 1`` runs torch single-threaded: on a busy shared machine torch's multi-threaded
element-wise kernels (used from a few thousand elements on) can stall for milliseconds.

Run: ``python benchmarks/bench_assoc.py [--tight] [--threads T] [--seed 0]``
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import numpy as np
import sklearn
import torch

from maisac.assoc import HDBSCANAssociator, NearestAssociator
from maisac.config import ScenarioConfig


def layout(rng: np.random.Generator, cfg: ScenarioConfig, n_env: int):
    """UAVs uniform at 80-120 m; users in hotspots; targets uniform. float64 tensors."""
    area = cfg.area_m
    uav = np.concatenate(
        [
            rng.uniform(0, area, (n_env, cfg.n_uav, 2)),
            rng.uniform(cfg.z_min_m, cfg.z_max_m, (n_env, cfg.n_uav, 1)),
        ],
        axis=-1,
    )
    centres = rng.uniform(0, area, (n_env, cfg.n_hotspots, 2))
    pick = rng.integers(0, cfg.n_hotspots, (n_env, cfg.k_users))
    users = np.take_along_axis(centres, pick[..., None], axis=1)
    users = np.clip(users + rng.normal(0, cfg.hotspot_sigma_m, users.shape), 0, area)
    targets = rng.uniform(0, area, (n_env, cfg.k_targets, 2))

    def ground(xy):
        return np.concatenate([xy, np.zeros(xy.shape[:-1] + (1,))], axis=-1)

    return (torch.as_tensor(a) for a in (uav, ground(users), ground(targets)))


def median_time(fn, min_repeats: int = 5, min_seconds: float = 0.3) -> float:
    """Median wall time of ``fn()`` in seconds, after one warm-up call."""
    fn()
    times: list[float] = []
    start = time.perf_counter()
    while len(times) < min_repeats or time.perf_counter() - start < min_seconds:
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def fmt(seconds: float) -> str:
    return f"{seconds * 1e3:9.3f} ms"


def time_case(cfg: ScenarioConfig, n_env: int, rng: np.random.Generator) -> tuple[float, ...]:
    """(re-clustering, HDBSCAN slot, nearest slot) median seconds on one random layout.

    A slot is ``step(1, ...)``: t = 1 does not re-cluster (T_c = 10)."""
    uav, users, targets = layout(rng, cfg, n_env)
    hdb, near = HDBSCANAssociator(cfg), NearestAssociator(cfg)
    hdb.recluster(uav, users, targets)
    return (
        median_time(lambda: hdb.recluster(uav, users, targets), min_repeats=3),
        median_time(lambda: hdb.step(1, uav, users, targets)),
        median_time(lambda: near.step(1, uav, users, targets)),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tight", action="store_true", help="default xi instead of xi = K")
    parser.add_argument(
        "--threads", type=int, default=None, help="torch threads (default: torch's)"
    )
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    print(
        f"python {platform.python_version()}, torch {torch.__version__} "
        f"({torch.get_num_threads()} threads), numpy {np.__version__}, "
        f"scikit-learn {sklearn.__version__}, {platform.processor() or platform.machine()}"
    )
    print(f"N = 3, K_s = 3, xi = {'default' if args.tight else 'K_c + K_s'}, median of >= 5 runs")
    rng = np.random.default_rng(args.seed)
    cases = [(9, 1), (100, 1), (1000, 1), (9, 256)]
    print(f"{'K_c':>5} {'B':>4} {'re-cluster':>12} {'slot (HDBSCAN)':>15} {'slot (nearest)':>15}")
    for k_users, n_env in cases:
        max_load = None if args.tight else k_users + 3
        cfg = ScenarioConfig(k_users=k_users, k_targets=3, max_load=max_load)
        recluster, slot, slot_near = time_case(cfg, n_env, rng)
        print(f"{k_users:>5} {n_env:>4} {fmt(recluster):>12} {fmt(slot):>15} {fmt(slot_near):>15}")


if __name__ == "__main__":
    main()
