"""Environment steps per second: single `MAISACEnv` vs the batched `MAISACVectorEnv`.

Prints steps/s (environment-steps, i.e. B per batched call) at B = 1, 64, 256, with
re-clustering every T_c = 10 slots (the default) and without it (T_c = T: clustering only at
reset, outside the timed loop), and the ratio to the single environment. Target (issue 4):
batched B = 256 at least 20x the single environment, and re-clustering not dominating a step.

    python benchmarks/bench_env.py [--threads 1] [--steps 60] [--dtype float64]
        [--malloc keep|default] [--set flight_action=residual ...] [--device cuda]
        [--batches 1 64 256] [--recluster both|10|none]

``--device`` puts the environments' tensors there (`maisac.env.MAISACVectorEnv`'s ``device``);
a step hands back numpy arrays, so each timed step has waited for the device.

``--set KEY=VALUE`` changes a scenario field of every measurement (e.g. the heuristic's flight,
``flight_action=residual``, about 14 times cheaper a step than the default ``"ascent"``).

``--malloc keep`` (the default, as the ``maisac`` commands run) sets glibc's malloc to keep
freed memory (`maisac.allocator.keep_freed_memory`); ``default`` leaves it as it is.

Last, the floor of a step: the real FLOPs of one B = 256 step's matrix products (the formulas of
`torch.utils.flop_counter`; a complex product counts 4 real multiplications and additions per
complex one) over this core's rate on a 512 x 512 product of the dtype, i.e. the most
env-steps a second that the products alone would allow at that rate, with every other
operation free.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from maisac.allocator import keep_freed_memory
from maisac.cli import parse_overrides
from maisac.config import ScenarioConfig
from maisac.env import MAISACEnv, MAISACVectorEnv


def time_single(cfg: ScenarioConfig, steps: int, dtype, device="cpu") -> float:
    env = MAISACEnv(cfg, dtype=dtype, device=device)
    env.reset(seed=0)
    a = np.zeros(env.action_space.shape, np.float32)
    for _ in range(3):
        env.step(a)
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(a)
    return steps / (time.perf_counter() - t0)


def time_vector(cfg: ScenarioConfig, B: int, steps: int, dtype, device="cpu") -> float:
    env = MAISACVectorEnv(B, cfg, dtype=dtype, device=device)
    env.reset(seed=0)
    a = np.zeros(env.action_space.shape, np.float32)
    for _ in range(3):
        env.step(a)
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(a)
    return B * steps / (time.perf_counter() - t0)


def product_flops(fn) -> tuple[float, float]:
    """(real FLOPs, of which in complex products) of the matrix products ``fn()`` runs."""
    from torch.utils._python_dispatch import TorchDispatchMode
    from torch.utils.flop_counter import flop_registry

    class Products(TorchDispatchMode):
        real = 0.0
        complex = 0.0

        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            kwargs = kwargs or {}
            count = flop_registry.get(func) or flop_registry.get(func._overloadpacket)
            if count is None:  # a composite (matmul in inference mode): count what it runs
                with self:
                    out = func.decompose(*args, **kwargs)
                if out is not NotImplemented:
                    return out
            out = func(*args, **kwargs)
            if count is not None:
                flops = float(count(*args, **kwargs, out_val=out))
                if isinstance(out, torch.Tensor) and out.is_complex():
                    self.complex += 4.0 * flops
                else:
                    self.real += flops
            return out

    with Products() as mode:
        fn()
    return mode.real + mode.complex, mode.complex


def product_rate(dtype, n: int = 512, reps: int = 10, device="cpu") -> float:
    """Real FLOP/s of an n x n product in ``dtype`` on this core, or on ``device`` (the best of
    three timings)."""
    x = torch.randn(n, n, dtype=dtype, device=device)
    y = torch.randn(n, n, dtype=dtype, device=device)
    cuda = torch.device(device).type == "cuda"
    best = float("inf")
    for _ in range(3):
        if cuda:
            torch.cuda.synchronize(device)
        t0 = time.perf_counter()
        for _ in range(reps):
            x @ y
        if cuda:
            torch.cuda.synchronize(device)
        best = min(best, (time.perf_counter() - t0) / reps)
    return 2.0 * n**3 / best


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    p.add_argument("--steps", type=int, default=60, help="timed steps per measurement")
    p.add_argument("--dtype", choices=["float32", "float64"], default="float64")
    p.add_argument(
        "--malloc",
        choices=["keep", "default"],
        default="keep",
        help="keep: malloc keeps freed memory, as the maisac commands run (default); default: "
        "the C library's own settings",
    )
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="a ScenarioConfig field")
    p.add_argument("--device", default="cpu", help="torch device of the environments (cpu)")
    p.add_argument(
        "--batches", type=int, nargs="+", default=[1, 64, 256], help="B of the vector rows"
    )
    p.add_argument(
        "--recluster",
        choices=["both", "10", "none"],
        default="both",
        help="the rows with re-clustering every 10 slots, without it, or both (default)",
    )
    args = p.parse_args()
    try:
        base = ScenarioConfig().replace(**parse_overrides(args.set, "--set"))
    except ValueError as exc:
        p.error(str(exc))
    kept = args.malloc == "keep" and keep_freed_memory()
    torch.set_num_threads(args.threads)
    dtype = getattr(torch, args.dtype)
    T = args.steps + 10  # no truncation inside the timed loop
    print(
        f"torch {torch.__version__}, threads {args.threads}, dtype {args.dtype}, scenario "
        f"{'the default' if not args.set else ' '.join(args.set)}, malloc "
        f"{'keeping freed memory' if kept else 'as the C library sets it'}, device "
        f"{args.device}"
    )
    dev = args.device
    print(f"{'setting':<28}{'steps/s':>12}{'x single':>10}")
    rows = {"with re-clustering (T_c=10)": 10, "without re-clustering": T}
    if args.recluster != "both":
        rows = dict([list(rows.items())[0 if args.recluster == "10" else 1]])
    for label, tc in rows.items():
        cfg = base.replace(episode_slots=T, recluster_slots=tc)
        single = time_single(cfg, args.steps, dtype, dev)
        print(f"single, {label:<20}{single:>12.0f}{1.0:>10.1f}")
        for B in args.batches:
            n = max(10, args.steps // 4 if B >= 64 else args.steps)
            sps = time_vector(cfg, B, n, dtype, dev)
            print(f"B={B:<4} {label:<20}{sps:>12.0f}{sps / single:>10.1f}")
    B = 256
    env = MAISACVectorEnv(B, base, dtype=dtype, device=dev)
    env.reset(seed=0)
    a = np.zeros(env.action_space.shape, np.float32)
    env.step(a)
    flops, in_complex = product_flops(lambda: env.step(a))
    rate = product_rate(dtype, device=dev)
    print(
        f"floor: a B={B} step's matrix products are {flops / B / 1e3:.0f} kFLOP an env-step "
        f"({100 * in_complex / flops:.0f} % in complex products); at {dev}'s "
        f"{rate / 1e9:.1f} GFLOP/s ({args.dtype}, 512 x 512) they alone allow at most "
        f"{rate * B / flops:.0f} env-steps/s"
    )


if __name__ == "__main__":
    main()
