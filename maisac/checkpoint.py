"""Checkpoint IO of a training run: the atomic, checksummed checkpoint file, the replay
buffer's files beside it, the global RNG states it carries, and the comparison of a checkpoint's
settings with a resumed run's.

`maisac.train` writes one at the end of an epoch (every ``checkpoint_every`` epochs and after the
last) and reads it on resume; every name here is also importable from `maisac.train`.

Since format 2 the buffer's rows are not in ``checkpoint.pt`` but in ``checkpoint.buffer/``
beside it, as chunk files of about 64 MiB named by their content's SHA-256 (`BufferFiles`); a
checkpoint rewrites only the chunks whose rows changed since the last one. A paper-length run's
buffer reaches about 4 GB, which format 1 serialised whole at every checkpoint (up to 20 s each
at 2 GB here); now a checkpoint writes the new rows' one or two chunks. ``checkpoint.pt`` holds
the list of chunks with their digests, so the pair is as atomic as the file alone was: new chunks
are written before the checkpoint that names them replaces the old one, and the old checkpoint's
chunks are deleted only after. Format 1 checkpoints (rows inside) still load.
"""

from __future__ import annotations

import hashlib
import io
import os
import random
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from maisac.env import ENV_ID
from maisac.runfolder import RunFolderError, fsync_folder

__all__ = [
    "CHECKPOINT_NAME",
    "CHECKPOINT_FORMAT",
    "CheckpointError",
    "save_checkpoint",
    "load_checkpoint",
    "BufferFiles",
    "buffer_dir",
    "global_rng_state",
    "set_global_rng_state",
    "with_defaults",
    "compare_meta",
]

CHECKPOINT_NAME = "checkpoint.pt"
CHECKPOINT_FORMAT = 2
READABLE_FORMATS = (1, 2)
"""Format 1: the buffer's rows inside the checkpoint; 2: beside it, in `buffer_dir`."""
CHUNK_BYTES = 64 * 2**20
"""About how many bytes of buffer rows one chunk file holds."""
_MAGIC = b"MAISAC-CHECKPOINT\n"


class CheckpointError(RunFolderError):
    """A checkpoint is missing, damaged, or belongs to another run configuration (a kind of
    `RunFolderError`, which also covers a damaged run.json, scenario.json or metrics.csv)."""


def save_checkpoint(path: str | os.PathLike, payload: dict[str, Any]) -> None:
    """Write ``payload`` atomically: serialise, checksum, write ``path.tmp``, fsync, os.replace.

    A crash at any moment leaves either the previous checkpoint or the new one, never half of
    one. The file is a short magic line, the SHA-256 of the payload, then torch.save's bytes.
    """
    path = Path(path)
    buf = io.BytesIO()
    torch.save(payload, buf)
    data = buf.getbuffer()
    digest = hashlib.sha256(data).hexdigest().encode()
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        fh.write(_MAGIC)
        fh.write(digest + b"\n")
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    fsync_folder(path.parent)


def load_checkpoint(path: str | os.PathLike, buffer_rows: bool = True) -> dict[str, Any]:
    """Read a checkpoint written by `save_checkpoint`; `CheckpointError` if missing or damaged.

    A format-2 buffer's rows are read back from `buffer_dir` into ``payload["buffer"]["rows"]``
    (each chunk checked against its digest) unless ``buffer_rows=False`` (an evaluation needs
    only the agent)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}")
    raw = path.read_bytes()
    if not raw.startswith(_MAGIC):
        raise CheckpointError(f"{path} is not a maisac checkpoint (bad header)")
    header_end = len(_MAGIC) + 65
    digest, data = raw[len(_MAGIC) : header_end - 1], memoryview(raw)[header_end:]
    if hashlib.sha256(data).hexdigest().encode() != digest:
        raise CheckpointError(
            f"{path} is damaged (checksum mismatch: truncated or corrupted); "
            "restore it from a copy or start a new run"
        )
    try:
        payload = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as exc:  # a valid checksum over an unreadable payload: wrong writer
        raise CheckpointError(f"{path} cannot be read: {exc}") from exc
    if not isinstance(payload, dict) or payload.get("format") not in READABLE_FORMATS:
        raise CheckpointError(
            f"{path}: unsupported checkpoint format {payload.get('format')!r} "
            f"(this maisac writes format {CHECKPOINT_FORMAT}, reads {READABLE_FORMATS})"
        )
    buffer = payload.get("buffer")
    if buffer_rows and isinstance(buffer, dict) and "chunks" in buffer and "rows" not in buffer:
        payload["buffer"] = {**buffer, "rows": BufferFiles(path).read(buffer)}
    return payload


def buffer_dir(checkpoint_path: str | os.PathLike) -> Path:
    """The folder of a checkpoint's buffer files: ``checkpoint.pt`` -> ``checkpoint.buffer``."""
    return Path(checkpoint_path).with_suffix(".buffer")


class BufferFiles:
    """A replay buffer's filled rows beside a checkpoint, in chunk files rewritten only where
    rows changed since the last `write` (or the `adopt`-ed checkpoint's).

    Chunk i holds the ring's rows [i C, min((i + 1) C, size)), C = ``chunk_rows`` (about
    `CHUNK_BYTES` of rows), in a file ``rows-<i>-<sha256 prefix>.f32`` of raw float32. The
    rows that changed are the buffer's last ``added - added_then`` ring positions before
    ``pos`` (`maisac.buffers.ReplayBuffer.added`); the other chunks keep their files.

    Use: ``state = files.write(buffer)`` (chunks on disk, the buffer's state without rows but
    with the chunk list), put ``state`` in the checkpoint, `save_checkpoint`, then `prune`.
    """

    def __init__(self, checkpoint_path: str | os.PathLike) -> None:
        self.checkpoint_path = Path(checkpoint_path)
        self.dir = buffer_dir(checkpoint_path)
        self._chunks: list[dict[str, Any]] | None = None  # of the last written or adopted state
        self._added: int | None = None
        self._chunk_rows: int | None = None

    @staticmethod
    def chunk_rows(width: int) -> int:
        return max(1, CHUNK_BYTES // (4 * int(width)))

    def adopt(self, state: dict[str, Any]) -> None:
        """Take a loaded checkpoint's buffer state as the last written one (after a resume), so
        that the next `write` keeps its unchanged chunks."""
        if "chunks" in state:
            self._chunks = list(state["chunks"])
            self._added = int(state["added"])
            self._chunk_rows = int(state["chunk_rows"])

    def _changed(self, buffer: Any, C: int) -> set[int] | None:
        """Chunk indices with rows added since the last write; None: all of them."""
        if self._chunks is None or self._chunk_rows != C or self._added is None:
            return None
        delta, cap = buffer.added - self._added, buffer.capacity
        if delta < 0 or delta >= cap:
            return None
        start = (buffer.pos - delta) % cap
        spans = [(start, min(start + delta, cap))]
        if start + delta > cap:
            spans.append((0, start + delta - cap))
        return {i for a, b in spans if b > a for i in range(a // C, (b - 1) // C + 1)}

    def write(self, buffer: Any) -> dict[str, Any]:
        """Write the chunks of ``buffer``'s filled rows that changed; return its state without
        rows, with ``chunks`` (file, rows, sha256 of each), ``chunk_rows`` and ``width``."""
        rows, size = buffer.rows, buffer.size
        C = self.chunk_rows(rows.shape[1])
        changed = self._changed(buffer, C)
        old = self._chunks or []
        self.dir.mkdir(parents=True, exist_ok=True)
        chunks = []
        for i in range(-(-size // C)):
            a, b = i * C, min((i + 1) * C, size)
            kept = changed is not None and i not in changed and i < len(old)
            if kept and old[i]["rows"] == b - a:
                chunks.append(old[i])
                continue
            data = rows[a:b].detach().to("cpu", torch.float32).contiguous().numpy()
            digest = hashlib.sha256(memoryview(data)).hexdigest()
            name = f"rows-{i:06d}-{digest[:16]}.f32"
            target = self.dir / name
            if not target.exists():
                tmp = target.with_name(name + ".tmp")
                with open(tmp, "wb") as fh:
                    fh.write(memoryview(data))
                    fh.flush()
                    os.fsync(fh.fileno())
                os.replace(tmp, target)
            chunks.append({"file": name, "rows": b - a, "sha256": digest})
        state = buffer.state_dict(rows=False)
        state.update(chunks=chunks, chunk_rows=C, width=int(rows.shape[1]))
        self._chunks, self._added, self._chunk_rows = chunks, int(buffer.added), C
        return state

    def prune(self) -> None:
        """Delete the files of the folder that the last written state does not name (the
        previous checkpoint's replaced chunks, a crashed write's leftovers)."""
        keep = {c["file"] for c in self._chunks or []}
        if self.dir.is_dir():
            for p in self.dir.iterdir():
                if p.name not in keep:
                    p.unlink()

    def read(self, state: dict[str, Any]) -> torch.Tensor:
        """The filled rows [size, width] of a format-2 buffer state, each chunk checked against
        its digest; `CheckpointError` names a missing, short or damaged chunk."""
        width, size = int(state["width"]), int(state["size"])
        out = torch.empty((size, width), dtype=torch.float32)
        at = 0
        for chunk in state["chunks"]:
            path, n = self.dir / chunk["file"], int(chunk["rows"])
            if not path.is_file():
                raise CheckpointError(
                    f"{self.checkpoint_path}: its buffer file {path} is missing (a checkpoint "
                    f"needs the folder {self.dir.name}/ beside it to resume)"
                )
            data = np.fromfile(path, dtype=np.uint8)
            if data.size != 4 * n * width or hashlib.sha256(data).hexdigest() != chunk["sha256"]:
                raise CheckpointError(
                    f"{path} is damaged (checksum or length mismatch: truncated or corrupted); "
                    "restore it from a copy or start a new run"
                )
            out[at : at + n] = torch.from_numpy(data.view(np.float32).reshape(n, width))
            at += n
        if at != size:
            raise CheckpointError(
                f"{self.checkpoint_path}: its buffer files hold {at} rows, the buffer {size}"
            )
        return out


def global_rng_state() -> dict[str, Any]:
    """The global torch, numpy and python RNG states. maisac draws from none of them, but code it
    calls might (a wrapper, a library); saving them keeps such a run resumable too."""
    np_state = np.random.get_state(legacy=False)  # noqa: NPY002 (saving, not drawing)
    np_state = {
        **np_state,
        "state": {k: np.asarray(v).tolist() for k, v in np_state["state"].items()},
    }
    return {"torch": torch.get_rng_state(), "numpy": np_state, "python": random.getstate()}


def set_global_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    np_state = dict(state["numpy"])
    np_state["state"] = {
        "key": np.asarray(np_state["state"]["key"], dtype=np.uint32),
        "pos": int(np_state["state"]["pos"]),
    }
    np.random.set_state(np_state)  # noqa: NPY002 (restoring the global state)
    random.setstate(_tuplify(state["python"]))


def _tuplify(x):
    return tuple(_tuplify(v) for v in x) if isinstance(x, (list, tuple)) else x


def with_defaults(
    meta: dict[str, Any], algorithms: Mapping[str, tuple[type, type]]
) -> dict[str, Any]:
    """A checkpoint's settings with every field the code knows now: a field added to
    `ScenarioConfig` or a learner's config after the checkpoint was written takes its default
    (a scenario field whose default changed what a run does: its old value, `from_saved`),
    so an older checkpoint of the same configuration still resumes. ``algorithms``: the learners'
    name -> (config class, agent class) table, `maisac.presets.ALGORITHMS`."""
    meta = dict(meta)
    if meta.get("algorithm") in algorithms and isinstance(meta.get("hyperparameters"), dict):
        try:
            cls = algorithms[meta["algorithm"]][0]
            batched = isinstance(meta.get("env"), dict) and meta["env"].get("id") == ENV_ID
            meta["hyperparameters"] = cls.from_saved(meta["hyperparameters"], batched).to_dict()
        except (ValueError, TypeError):
            pass  # compared as saved: the difference is then reported field by field
    env = meta.get("env")
    if isinstance(env, dict) and env.get("id") == ENV_ID and env.get("scenario"):
        from maisac.config import ScenarioConfig

        try:
            scenario = ScenarioConfig.from_saved(env["scenario"]).to_dict()
            meta["env"] = {**env, "scenario": scenario}
        except (ValueError, TypeError):
            pass
    return meta


def compare_meta(
    saved: dict[str, Any],
    current: dict[str, Any],
    path: Path,
    algorithms: Mapping[str, tuple[type, type]],
) -> None:
    """Raise `CheckpointError` listing every setting that differs (``epochs`` may grow); fields
    the checkpoint predates count at their defaults (`with_defaults`)."""
    # a checkpoint from before presets names none: its hyperparameters, compared below, hold
    # the settings the preset's name stands for
    saved = with_defaults({"preset": current.get("preset"), **saved}, algorithms)
    diffs: list[str] = []

    def compare(a: Any, b: Any, where: str) -> None:
        if isinstance(a, dict) and isinstance(b, dict):  # name the differing leaves only
            for sub in sorted(set(a) | set(b)):
                if where == "hyperparameters" and sub == "epochs":
                    continue
                compare(a.get(sub), b.get(sub), f"{where}.{sub}" if where else sub)
        elif a != b:
            diffs.append(f"{where}: checkpoint {a!r}, now {b!r}")

    compare(saved, current, "")
    if diffs:
        raise CheckpointError(
            f"{path} belongs to another configuration; refusing to resume:\n  " + "\n  ".join(diffs)
        )
