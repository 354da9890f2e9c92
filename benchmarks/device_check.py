"""The simulator and the batched optimiser on a device against the CPU: the same numbers?

    python benchmarks/device_check.py --device cuda [--episodes 4] [--slots 20]

1. The same episodes (``--episodes`` copies of a `maisac.env.MAISACVectorEnv`, seeds 10000 + i,
   ``--slots`` slots of the default scenario, float64), played with the same actions (the
   heuristic's plus a fixed random correction) on the CPU and on the device: the largest
   difference of the rewards, relative to their scale, and of the observations.
2. `maisac.optimise.optimise_slots` on the slot models of those episodes (the CPU's), on each
   device: the largest difference of the objectives it reaches.

The clustering (scikit-learn's HDBSCAN) runs on the CPU in both. In float64 the two devices
round differently in the last bits only, so the differences should be near 1e-12; a layout or
beam choice between near-equal candidates could still flip and show as a larger difference in
one slot. Prints each figure and PASS where it is below ``--tol`` (default 1e-6); exits 1
otherwise. Takes about a minute on the CPU at the defaults.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
import torch

from maisac.config import ScenarioConfig
from maisac.env import MAISACVectorEnv
from maisac.optimise import OptimiserSettings, optimise_slots
from maisac.tasks import check_device


def play(cfg: ScenarioConfig, episodes: int, device: str) -> dict[str, np.ndarray | float]:
    """The episodes on ``device``: rewards [T, B], observations [T + 1, B, obs], slot models
    [T B, S], actions [T B, A] and the seconds the steps took."""
    env = MAISACVectorEnv(episodes, cfg, device=device)
    obs, _ = env.reset(seed=10_000)
    rng = np.random.default_rng(0)
    out = {"reward": [], "obs": [obs], "model": [], "action": []}
    t0 = time.perf_counter()
    for _ in range(cfg.episode_slots):
        a = np.clip(
            env.heuristic_action() + 0.3 * rng.uniform(-1, 1, env.action_space.shape), -1, 1
        )
        obs, r, _, _, info = env.step(a.astype(np.float32))
        out["reward"].append(r)
        out["obs"].append(obs)
        out["model"].append(info["slot_model"])
        out["action"].append(a)
    seconds = time.perf_counter() - t0
    res = {k: np.stack(v) for k, v in out.items()}
    res["model"] = res["model"].reshape(-1, res["model"].shape[-1])
    res["action"] = res["action"].reshape(-1, res["action"].shape[-1])
    res["seconds"] = seconds
    return res


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--device", default="cuda", help="the device checked against the CPU")
    p.add_argument("--episodes", type=int, default=4)
    p.add_argument("--slots", type=int, default=20)
    p.add_argument("--iters", type=int, default=30, help="optimise_slots' Adam steps")
    p.add_argument("--tol", type=float, default=1e-6)
    args = p.parse_args()
    try:
        dev = check_device(args.device)
    except ValueError as exc:
        p.error(f"--{exc}")
    torch.set_num_threads(1)
    cfg = ScenarioConfig(episode_slots=args.slots)
    print(f"torch {torch.__version__}; {args.episodes} episodes of {args.slots} slots; {dev}")
    cpu, other = play(cfg, args.episodes, "cpu"), play(cfg, args.episodes, str(dev))
    scale = max(1.0, float(np.abs(cpu["reward"]).max()))
    checks = {
        "rewards (relative)": float(np.abs(cpu["reward"] - other["reward"]).max()) / scale,
        "observations": float(np.abs(cpu["obs"] - other["obs"]).max()),
    }
    print(f"steps: cpu {cpu['seconds']:.2f} s, {dev} {other['seconds']:.2f} s")
    settings = OptimiserSettings(iters=args.iters)
    objs, secs = [], []
    for d in ("cpu", str(dev)):
        models = torch.as_tensor(cpu["model"], device=d)
        acts = torch.as_tensor(cpu["action"], dtype=torch.float64, device=d)
        t0 = time.perf_counter()
        _, obj = optimise_slots(cfg, models, acts, settings)
        objs.append(obj.cpu().numpy())
        secs.append(time.perf_counter() - t0)
    print(
        f"optimise_slots ({len(cpu['model'])} slots, {args.iters} steps): cpu {secs[0]:.2f} s, "
        f"{dev} {secs[1]:.2f} s"
    )
    a, b = objs
    checks["optimise_slots objective (relative)"] = float(np.abs(a - b).max()) / max(
        1.0, float(np.abs(a).max())
    )
    ok = True
    for name, value in checks.items():
        passed = value <= args.tol
        ok &= passed
        print(f"{'PASS' if passed else 'FAIL'}  {name}: largest difference {value:.3g}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
