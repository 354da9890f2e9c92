"""Run folders: one writer at a time, files written whole, and what is read back checked.

- `run_folder_lock`: an exclusive ``fcntl.flock`` on ``FOLDER/.maisac.lock`` held while a process
  trains (or evaluates, for ``maisac reproduce`` and ``maisac demo``) in the folder. A second
  writer is refused with `RunFolderBusy`, naming the holder. The operating system releases the
  lock when its process ends, however it ends (SIGKILL included), so a killed run never leaves
  its folder locked; the lock file itself stays and means nothing on its own. Re-entrant within
  a process. Without ``fcntl`` (Windows) there is no lock.
- `read_run_json`: a run's ``run.json``, refused with `RunFolderError` naming the file and the
  field when it is missing, not JSON or lacks a setting the resume needs.
- `write_text_atomic`: write a file whole or not at all (temporary file, then ``os.replace``).
- `to_json`: JSON text that is standard (never a bare NaN or Infinity): NaN where a metric is
  not measured becomes ``null``, any other non-finite number is refused, naming its key.
"""

from __future__ import annotations

import json
import math
import os
import socket
import sys
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: no lock
    fcntl = None  # type: ignore[assignment]

__all__ = [
    "LOCK_NAME",
    "RunFolderError",
    "RunFolderBusy",
    "run_folder_lock",
    "read_json_file",
    "read_run_json",
    "write_text_atomic",
    "fsync_folder",
    "make_folder",
    "to_json",
]

LOCK_NAME = ".maisac.lock"

_HELD: dict[str, list[Any]] = {}  # real path of a folder -> [fd, depth], this process's locks


class RunFolderError(RuntimeError):
    """A run folder is damaged (a file missing or unreadable), or in use by another process."""


class RunFolderBusy(RunFolderError):
    """Another process holds the folder's lock."""


def _holder(path: Path) -> str:
    try:
        info = json.loads(path.read_text(encoding="utf-8"))
        return f"pid {info['pid']} on {info['host']}, since {info['since']}: {info['command']}"
    except (OSError, ValueError, KeyError, TypeError):
        return "pid unknown"


@contextmanager
def run_folder_lock(folder: str | os.PathLike) -> Iterator[None]:
    """Hold ``folder``'s lock for the ``with`` block; `RunFolderBusy` if another process has it.

    The folder must exist. Re-entrant: a process that holds the lock may take it again (the
    training loop inside ``maisac reproduce``'s run does)."""
    folder = Path(folder)
    key = os.path.realpath(folder)
    if key in _HELD:
        _HELD[key][1] += 1
        try:
            yield
        finally:
            _HELD[key][1] -= 1
        return
    if fcntl is None:  # pragma: no cover
        yield
        return
    path = folder / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise RunFolderError(f"{folder}: cannot create its lock file: {exc.strerror}") from exc
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise RunFolderBusy(
            f"{folder} is in use by another maisac process ({_holder(path)}); wait for it to "
            "end or use another folder (the lock goes when that process ends, even if killed)"
        ) from None
    except OSError as exc:
        os.close(fd)
        raise RunFolderError(f"{folder}: cannot lock {path.name}: {exc.strerror}") from exc
    info = {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "since": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "command": " ".join(sys.argv),
    }
    os.ftruncate(fd, 0)
    os.write(fd, (json.dumps(info) + "\n").encode())
    _HELD[key] = [fd, 1]
    try:
        yield
    finally:
        _HELD[key][1] -= 1
        if _HELD[key][1] == 0:
            del _HELD[key]
            os.close(fd)  # releases the lock


def make_folder(path: str | os.PathLike, what: str) -> Path:
    """Create the folder ``path`` (and its parents) or raise ValueError naming ``what`` and why:
    a part of the path that is a file, a folder that cannot be written, a system folder."""
    path = Path(path)
    if path.is_dir():
        return path
    if path.exists():
        raise ValueError(f"{what}: {path} exists and is not a folder")
    for parent in path.parents:
        if parent.exists() and not parent.is_dir():
            raise ValueError(f"{what}: cannot create the folder {path}: {parent} is a file")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"{what}: cannot create the folder {path}: {exc.strerror}") from exc
    return path


def fsync_folder(folder: str | os.PathLike) -> None:
    """``os.fsync`` a folder, so that a rename into it is durable (where the system allows it:
    some file systems cannot sync a folder, which is then left as it is)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_text_atomic(path: str | os.PathLike, text: str, fsync: bool = False) -> None:
    """Write ``text`` to ``path`` whole or not at all: a temporary file beside it (the same
    folder, so the rename cannot cross file systems), then ``os.replace``. A crash or an error
    in mid-write leaves the previous file (or none), never half of the new one, and no temporary
    file. ``fsync``: the temporary file is synced before the rename and the folder after it, so
    that the new file also survives a power cut whole."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            if fsync:
                fh.flush()
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    if fsync:
        fsync_folder(path.parent)


def _clean(obj: Any, missing: bool | Iterable[str], where: str, key: str | None) -> Any:
    if isinstance(obj, dict):
        return {
            k: _clean(v, missing, f"{where}.{k}" if where else str(k), str(k))
            for k, v in obj.items()
        }
    if isinstance(obj, (list, tuple)):
        return [_clean(v, missing, f"{where}[{i}]", key) for i, v in enumerate(obj)]
    if isinstance(obj, float) and not math.isfinite(obj):
        allowed = missing is True or (missing and key in set(missing))  # type: ignore[arg-type]
        if math.isnan(obj) and allowed:
            return None
        raise ValueError(
            f"{where or 'value'} is {obj}: refusing to write it as JSON (not a number JSON has)"
        )
    return obj


def to_json(obj: Any, missing: bool | Iterable[str] = (), **kwargs: Any) -> str:
    """``json.dumps(obj, allow_nan=False, **kwargs)`` after NaN at the keys ``missing`` names (a
    metric the environment does not report, a loss not computed yet; ``True``: every key) became
    ``None``. Any other NaN or infinity raises ``ValueError`` naming its place in ``obj``."""
    return json.dumps(_clean(obj, missing, "", None), allow_nan=False, **kwargs)


REQUIRED_RUN_FIELDS = {
    "algorithm": str,
    "hyperparameters": dict,
    "env": dict,
    "seed": int,
}


def read_json_file(path: str | os.PathLike, missing: str, fix: str) -> Any:
    """The JSON in ``path``, or `RunFolderError` naming the file and ``fix``: ``missing`` says
    what a missing file means; an unreadable or non-JSON one is reported as damaged."""
    path = Path(path)
    if not path.is_file():
        raise RunFolderError(f"{path} is missing{missing}; {fix}")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise RunFolderError(f"{path} cannot be read ({exc}); {fix}") from exc
    except ValueError as exc:
        raise RunFolderError(f"{path} is damaged (not JSON: {exc}); {fix}") from exc


def read_run_json(folder: str | os.PathLike) -> dict[str, Any]:
    """The ``run.json`` of a run folder, checked: `RunFolderError` naming the file when it is
    missing, unreadable, not a JSON object, or lacks one of the settings a resume takes from it
    (``algorithm``, ``hyperparameters``, ``env.id``, ``seed``; ``run`` must be an object if
    present)."""
    path = Path(folder) / "run.json"
    restore = "restore it from a copy of the run, or start afresh with --force"
    data = read_json_file(path, ": the run's settings are gone", restore)
    if not isinstance(data, dict):
        raise RunFolderError(f"{path} is damaged (not a JSON object); {restore}")
    for name, kind in REQUIRED_RUN_FIELDS.items():
        value = data.get(name)
        if value is None:
            raise RunFolderError(f"{path} is damaged: it has no '{name}'; {restore}")
        if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
            raise RunFolderError(
                f"{path} is damaged: '{name}' is {value!r}, not a {kind.__name__}; {restore}"
            )
    if not isinstance(data["env"].get("id"), str):
        raise RunFolderError(f"{path} is damaged: 'env' has no 'id'; {restore}")
    if "run" in data and not isinstance(data["run"], dict):
        raise RunFolderError(f"{path} is damaged: 'run' is not an object; {restore}")
    return data
