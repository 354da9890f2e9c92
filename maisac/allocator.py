"""The process's memory allocator, set for batched physics (issue 32; docs/results.md, Speed).

At batch 64 and more the environment's temporaries are megabytes each. glibc's malloc gives
such blocks back to the kernel when they are freed (they lie above its mmap threshold, or at the
top of a heap it trims), so every next operation faults its output's pages in again.
`keep_freed_memory` tells malloc to keep freed memory for reuse instead: on this project's
machine a B = 256 environment step then runs about 30 % faster. The ``maisac`` commands (and
their worker processes) call it at start; a script or notebook that imports maisac may call it
too. The price is that the process keeps its peak memory until it ends.
``MAISAC_MALLOC=default`` in the environment leaves the allocator as it is.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

__all__ = ["keep_freed_memory"]

_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3  # glibc's malloc.h
_SETTINGS = (
    (_M_MMAP_THRESHOLD, 1 << 30),  # blocks up to 1 GiB come from the heap, not from mmap
    (_M_TRIM_THRESHOLD, 1 << 34),  # the heap's free top is returned only past 16 GiB
    (_M_TOP_PAD, 1 << 28),  # and grown 256 MiB at a time
)
_done: bool | None = None


def keep_freed_memory() -> bool:
    """Set glibc's malloc to keep freed blocks for reuse (module docstring): mmap threshold
    1 GiB, trim threshold 16 GiB, top pad 256 MiB (``mallopt``). Returns whether the settings
    were applied: False where the C library is not glibc (macOS, Windows, musl) or
    ``MAISAC_MALLOC=default`` is set. Idempotent; changes nothing a computation returns."""
    global _done
    if _done is not None:
        return _done
    _done = False
    if os.environ.get("MAISAC_MALLOC", "").lower() == "default" or not sys.platform.startswith(
        "linux"
    ):
        return _done
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return _done
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    _done = all(mallopt(param, value) == 1 for param, value in _SETTINGS)
    return _done
