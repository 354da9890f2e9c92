"""`maisac.allocator`: malloc set to keep freed memory, where the C library is glibc's."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

CODE = "from maisac.allocator import keep_freed_memory as k; print(k(), k())"


def _run(**env: str) -> str:
    full = {k: v for k, v in os.environ.items() if k != "MAISAC_MALLOC"} | env
    out = subprocess.run([sys.executable, "-c", CODE], env=full, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="mallopt is glibc's")
def test_keep_freed_memory_applies_glibcs_settings_once_and_can_be_declined():
    import platform

    if platform.libc_ver()[0] != "glibc":
        pytest.skip("not glibc")
    assert _run() == "True True"  # every mallopt accepted; the second call changes nothing
    assert _run(MAISAC_MALLOC="default") == "False False"


def test_the_maisac_command_and_the_workers_set_the_allocator():
    """`maisac.cli.main` and the worker initialisers call it (read from their source: a change
    that drops a call fails here)."""
    import inspect

    from maisac import cli, pool, ray_backend

    assert "keep_freed_memory()" in inspect.getsource(cli.main)
    assert "keep_freed_memory()" in inspect.getsource(pool._exit_with_parent)
    assert "keep_freed_memory()" in inspect.getsource(ray_backend._run_task)
