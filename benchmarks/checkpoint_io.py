"""Seconds to write and read a training checkpoint's replay buffer: the whole buffer inside the
checkpoint (format 1, as before 18 December 2026) against its chunk files beside it (format 2,
`maisac.checkpoint.BufferFiles`), which a later checkpoint rewrites only where rows changed.

A buffer of --rows transitions of --width floats (the paper-length default run ends at 960 000
rows of 1120 floats, 4.3 GB; the literal action's rows are 1273 floats), then --new-rows more
(one checkpoint period: 8 000 at four episodes an epoch and a checkpoint every 10 epochs):

    python benchmarks/checkpoint_io.py --rows 200000 --width 1120 --new-rows 8000

Prints each write's and read's seconds and the bytes written. Needs about three times the
buffer's size in memory (the buffer, format 1's copy and its serialised bytes).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import torch

from maisac.buffers import ReplayBuffer
from maisac.checkpoint import (
    CHECKPOINT_FORMAT,
    BufferFiles,
    buffer_dir,
    load_checkpoint,
    save_checkpoint,
)


def _size(path: Path) -> int:
    if path.is_dir():
        return sum(p.stat().st_size for p in path.iterdir())
    return path.stat().st_size if path.exists() else 0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--rows", type=int, default=200_000, help="transitions stored (200 000)")
    p.add_argument("--width", type=int, default=1120, help="floats per transition (1120)")
    p.add_argument("--new-rows", type=int, default=8_000, help="added before the second write")
    p.add_argument("--dir", default=None, help="where to write (a temporary folder)")
    args = p.parse_args()
    for name in ("rows", "width", "new_rows"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')}: must be >= 1 (got {getattr(args, name)})")
    act = 183
    obs = (args.width - act - 2) // 2
    slot = args.width - (2 * obs + act + 2)
    buf = ReplayBuffer(obs, act, args.rows + args.new_rows, slot_model=slot)
    g = torch.Generator().manual_seed(0)
    for a in range(0, args.rows, 50_000):  # fill in blocks (one add would copy all of it)
        n = min(50_000, args.rows - a)
        buf.rows[a : a + n] = torch.rand((n, buf.width), generator=g)
    buf.pos = buf.size = buf.added = args.rows
    gb = args.rows * buf.width * 4 / 1e9
    print(f"buffer: {args.rows} rows x {buf.width} floats = {gb:.2f} GB; torch {torch.__version__}")
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")

    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        old, new = Path(tmp) / "format1" / "checkpoint.pt", Path(tmp) / "format2" / "checkpoint.pt"
        old.parent.mkdir()
        new.parent.mkdir()

        def format1() -> None:
            save_checkpoint(old, {"format": 1, "buffer": buf.state_dict()})

        files = BufferFiles(new)

        def format2() -> None:
            state = files.write(buf)
            save_checkpoint(new, {"format": CHECKPOINT_FORMAT, "buffer": state})
            files.prune()

        def timed(label: str, fn, path: Path) -> None:
            before = _size(path) + _size(buffer_dir(path))
            t = time.perf_counter()
            fn()
            s = time.perf_counter() - t
            after = _size(path) + _size(buffer_dir(path))
            disk = f"on disk {after / 1e9:6.2f} GB (was {before / 1e9:.2f})"
            print(f"{label:<44} {s:7.2f} s   {disk}")

        timed("format 1, write", format1, old)
        timed("format 2, first write (every chunk)", format2, new)
        n = args.new_rows
        buf.add(
            torch.rand((n, obs)),
            torch.rand((n, act)),
            torch.rand(n),
            torch.rand((n, obs)),
            torch.zeros(n),
            slot_model=torch.rand((n, slot)),
        )
        timed(f"format 1, write after {n} new rows", format1, old)
        timed(f"format 2, write after {n} new rows", format2, new)
        for label, path in (("format 1, read", old), ("format 2, read", new)):
            t = time.perf_counter()
            rows = load_checkpoint(path)["buffer"]["rows"]
            print(f"{label:<44} {time.perf_counter() - t:7.2f} s   ({rows.shape[0]} rows)")
            assert torch.equal(rows, buf.rows[: buf.size])
            del rows
        t = time.perf_counter()
        load_checkpoint(new, buffer_rows=False)
        label = "format 2, read without the rows (evaluate)"
        print(f"{label:<44} {time.perf_counter() - t:7.2f} s")


if __name__ == "__main__":
    main()
