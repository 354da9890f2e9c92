"""Checkpoint IO of a training run: the atomic, checksummed checkpoint file, the global RNG
states it carries, and the comparison of a checkpoint's settings with a resumed run's.

`maisac.train` writes one at the end of an epoch (every ``checkpoint_every`` epochs and after the
last) and reads it on resume; every name here is also importable from `maisac.train`.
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
from maisac.runfolder import RunFolderError

__all__ = [
    "CHECKPOINT_NAME",
    "CHECKPOINT_FORMAT",
    "CheckpointError",
    "save_checkpoint",
    "load_checkpoint",
    "global_rng_state",
    "set_global_rng_state",
    "with_defaults",
    "compare_meta",
]

CHECKPOINT_NAME = "checkpoint.pt"
CHECKPOINT_FORMAT = 1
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


def load_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """Read a checkpoint written by `save_checkpoint`; `CheckpointError` if missing or damaged."""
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
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(
            f"{path}: unsupported checkpoint format {payload.get('format')!r} "
            f"(this maisac writes format {CHECKPOINT_FORMAT})"
        )
    return payload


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
    name -> (config class, agent class) table, `maisac.train.ALGORITHMS`."""
    meta = dict(meta)
    if meta.get("algorithm") in algorithms and isinstance(meta.get("hyperparameters"), dict):
        try:
            cls = algorithms[meta["algorithm"]][0]
            meta["hyperparameters"] = cls.from_dict(meta["hyperparameters"]).to_dict()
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
    saved = with_defaults(saved, algorithms)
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
