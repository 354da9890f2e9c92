"""The replay buffer's files beside a checkpoint (`maisac.checkpoint.BufferFiles`, format 2):
what is read back is what the buffer held, a checkpoint rewrites only the chunks whose rows
changed, a damaged or missing chunk is refused by name, the previous checkpoint survives a crash
between the two writes, and a format-1 checkpoint (rows inside) still resumes.

The checkpoint file itself (atomic write, checksum, mismatched settings) is tested in
tests/test_train.py."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from helpers import SMALL, CrashAt
from hypothesis import given, settings
from hypothesis import strategies as st

import maisac.checkpoint as ckpt
from maisac.buffers import ReplayBuffer, RolloutBuffer
from maisac.checkpoint import (
    BufferFiles,
    CheckpointError,
    buffer_dir,
    load_checkpoint,
    save_checkpoint,
)
from maisac.sac import SACConfig
from maisac.train import RunConfig, train

SMALL = {**SMALL, "epochs": 4}
O, A = 3, 2  # a buffer row is 2 O + A + 2 = 10 floats, 40 bytes


@pytest.fixture
def small_chunks(monkeypatch):
    """Chunks of 4 rows (160 bytes), so that a few transitions span several chunks."""
    monkeypatch.setattr(ckpt, "CHUNK_BYTES", 160)
    return 4


def fill(buf: ReplayBuffer, n: int, start: float) -> None:
    """Add n transitions whose every entry is start + their index (distinct rows)."""
    if n:
        v = start + np.arange(n, dtype=np.float32)[:, None]
        buf.add(v * np.ones(O), v * np.ones(A), v[:, 0], v * np.ones(O), np.zeros(n))


def write_and_save(files: BufferFiles, buf: ReplayBuffer, path) -> dict:
    state = files.write(buf)
    save_checkpoint(path, {"format": ckpt.CHECKPOINT_FORMAT, "buffer": state})
    files.prune()
    return state


def held(buf: ReplayBuffer) -> torch.Tensor:
    return buf.rows[: buf.size]


def test_a_training_run_keeps_its_buffer_beside_the_checkpoint(tmp_path):
    run = RunConfig(seed=0, out_dir=str(tmp_path))
    res = train(gym.make("Pendulum-v1"), SACConfig(**SMALL), run)
    path = tmp_path / "checkpoint.pt"
    inside = load_checkpoint(path, buffer_rows=False)
    assert inside["format"] == 2 and "rows" not in inside["buffer"]
    assert buffer_dir(path) == tmp_path / "checkpoint.buffer" and buffer_dir(path).is_dir()
    names = {c["file"] for c in inside["buffer"]["chunks"]}
    assert names == {p.name for p in buffer_dir(path).iterdir()}  # nothing else left there
    rows = load_checkpoint(path)["buffer"]["rows"]
    assert rows.shape == (32, res.buffer.width) and torch.equal(rows, held(res.buffer))


def test_only_the_chunks_with_new_rows_are_rewritten(tmp_path, small_chunks):
    path = tmp_path / "checkpoint.pt"
    buf, files = ReplayBuffer(O, A, capacity=20), BufferFiles(path)
    fill(buf, 10, 0.0)  # rows 0-9: chunks 0, 1 full, chunk 2 half
    first = write_and_save(files, buf, path)
    assert [c["rows"] for c in first["chunks"]] == [4, 4, 2]
    stamps = {p.name: p.stat().st_mtime_ns for p in buffer_dir(path).iterdir()}
    fill(buf, 3, 100.0)  # rows 10-12: chunk 2 completes, chunk 3 begins
    second = write_and_save(files, buf, path)
    assert second["chunks"][:2] == first["chunks"][:2]  # the same files, not rewritten
    for c in second["chunks"][:2]:
        assert (buffer_dir(path) / c["file"]).stat().st_mtime_ns == stamps[c["file"]]
    assert second["chunks"][2] != first["chunks"][2] and len(second["chunks"]) == 4
    assert not (buffer_dir(path) / first["chunks"][2]["file"]).exists()  # pruned
    assert torch.equal(load_checkpoint(path)["buffer"]["rows"], held(buf))


def test_a_wrapped_ring_rewrites_the_chunks_it_overwrote(tmp_path, small_chunks):
    path = tmp_path / "checkpoint.pt"
    buf, files = ReplayBuffer(O, A, capacity=12), BufferFiles(path)
    fill(buf, 12, 0.0)
    first = write_and_save(files, buf, path)
    fill(buf, 5, 50.0)  # ring positions 0-4 overwritten: chunks 0 and 1
    second = write_and_save(files, buf, path)
    assert second["chunks"][2] == first["chunks"][2]
    assert all(second["chunks"][i] != first["chunks"][i] for i in (0, 1))
    assert torch.equal(load_checkpoint(path)["buffer"]["rows"], held(buf))
    fill(buf, 40, 200.0)  # more than the ring between two checkpoints: every chunk
    third = write_and_save(files, buf, path)
    assert all(t != s for t, s in zip(third["chunks"], second["chunks"], strict=True))
    assert torch.equal(load_checkpoint(path)["buffer"]["rows"], held(buf))


@settings(max_examples=40, deadline=None)
@given(
    capacity=st.integers(1, 23),
    steps=st.lists(st.tuples(st.integers(0, 30), st.booleans(), st.booleans()), max_size=8),
)
def test_what_is_read_back_is_what_the_buffer_held(tmp_path_factory, capacity, steps):
    """Any sequence of adds (a rollout buffer also clears), each followed by a checkpoint or
    not: the latest checkpoint's rows are the buffer's, and its state restores the buffer."""
    ckpt.CHUNK_BYTES, saved = 160, ckpt.CHUNK_BYTES
    try:
        path = tmp_path_factory.mktemp("ring") / "checkpoint.pt"
        buf, files = RolloutBuffer(O, A, capacity), BufferFiles(path)
        k = 0.0
        for n, clear, write in steps:
            if clear:
                buf.clear()
            fill(buf, n, k)
            k += 1000.0
            if write:
                write_and_save(files, buf, path)
        write_and_save(files, buf, path)
        state = load_checkpoint(path)["buffer"]
        assert torch.equal(state["rows"], held(buf))
        again = RolloutBuffer(O, A, capacity)
        again.load_state_dict(state)
        assert (again.pos, again.size, again.added) == (buf.pos, buf.size, buf.added)
    finally:
        ckpt.CHUNK_BYTES = saved


def test_a_resumed_run_keeps_the_unchanged_chunks(tmp_path, small_chunks):
    """After a resume the loop adopts the checkpoint's chunk list: the next checkpoint keeps
    the files of the rows that did not change, and the run is the uninterrupted one."""
    run = RunConfig(seed=0, out_dir=str(tmp_path), checkpoint_every=1)
    train(gym.make("Pendulum-v1"), SACConfig(**{**SMALL, "epochs": 2}), run)
    before = load_checkpoint(tmp_path / "checkpoint.pt", buffer_rows=False)["buffer"]["chunks"]
    longer = train(gym.make("Pendulum-v1"), SACConfig(**SMALL), run, resume=True)
    after = load_checkpoint(tmp_path / "checkpoint.pt", buffer_rows=False)["buffer"]["chunks"]
    assert after[: len(before)] == before  # 16 rows in 4 whole chunks, none rewritten
    assert len(after) == 8
    full = train(gym.make("Pendulum-v1"), SACConfig(**SMALL), RunConfig(seed=0))
    assert torch.equal(held(longer.buffer), held(full.buffer))


def test_a_damaged_or_missing_chunk_is_refused_by_name(tmp_path, small_chunks):
    path = tmp_path / "checkpoint.pt"
    buf = ReplayBuffer(O, A, capacity=20)
    fill(buf, 10, 0.0)
    state = write_and_save(BufferFiles(path), buf, path)
    chunk = buffer_dir(path) / state["chunks"][1]["file"]
    data = bytearray(chunk.read_bytes())
    data[5] ^= 0xFF
    chunk.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match=f"{chunk.name} is damaged"):
        load_checkpoint(path)
    chunk.write_bytes(bytes(data[:-4]))  # truncated
    with pytest.raises(CheckpointError, match="damaged"):
        load_checkpoint(path)
    chunk.unlink()
    with pytest.raises(CheckpointError, match=f"{chunk.name} is missing.*checkpoint.buffer/"):
        load_checkpoint(path)
    assert load_checkpoint(path, buffer_rows=False)["format"] == 2  # the agent alone still loads


def test_a_crash_between_the_chunks_and_the_checkpoint_keeps_the_previous_one(
    tmp_path, small_chunks
):
    """New chunks are written under new names and the old ones deleted only after the new
    checkpoint replaced the old: stopped in between, the old checkpoint still reads whole."""
    path = tmp_path / "checkpoint.pt"
    buf, files = ReplayBuffer(O, A, capacity=12), BufferFiles(path)
    fill(buf, 6, 0.0)
    write_and_save(files, buf, path)
    kept = held(buf).clone()
    fill(buf, 8, 100.0)  # wraps: every chunk changes
    files.write(buf)  # ... and the run stops before save_checkpoint
    assert torch.equal(load_checkpoint(path)["buffer"]["rows"], kept)


def test_a_format_1_checkpoint_still_resumes_and_becomes_format_2(tmp_path):
    run = RunConfig(seed=0, out_dir=str(tmp_path))
    train(gym.make("Pendulum-v1"), SACConfig(**{**SMALL, "epochs": 2}), run)
    path = tmp_path / "checkpoint.pt"
    state = load_checkpoint(path)  # rows read back into the buffer's state
    for key in ("chunks", "chunk_rows", "width", "added"):
        del state["buffer"][key]
    save_checkpoint(path, {**state, "format": 1})
    BufferFiles(path).prune()  # no chunk is named any more: as a format-1 folder
    assert not any(buffer_dir(path).iterdir())
    longer = train(gym.make("Pendulum-v1"), SACConfig(**SMALL), run, resume=True)
    full = train(gym.make("Pendulum-v1"), SACConfig(**SMALL), RunConfig(seed=0))
    assert torch.equal(held(longer.buffer), held(full.buffer))
    assert load_checkpoint(path, buffer_rows=False)["format"] == 2


def test_a_forced_fresh_run_removes_the_old_buffer_files(tmp_path):
    """--force removes the old run's buffer files when it starts, not only at its first
    checkpoint (which prunes them too): a fresh run stopped before that leaves none behind."""
    run = RunConfig(seed=0, out_dir=str(tmp_path))
    train(gym.make("Pendulum-v1"), SACConfig(**{**SMALL, "epochs": 2}), run)
    assert any(buffer_dir(tmp_path / "checkpoint.pt").iterdir())
    with pytest.raises(KeyboardInterrupt):  # stopped in its first epoch, before a checkpoint
        train(CrashAt(gym.make("Pendulum-v1"), 3), SACConfig(**SMALL), run, overwrite=True)
    assert not (tmp_path / "checkpoint.pt").exists()
    assert not buffer_dir(tmp_path / "checkpoint.pt").exists()
    train(gym.make("Pendulum-v1"), SACConfig(**{**SMALL, "epochs": 1}), run, overwrite=True)
    assert load_checkpoint(tmp_path / "checkpoint.pt")["buffer"]["rows"].shape[0] == 8


def test_a_run_that_fails_writing_its_checkpoint_leaves_the_previous_one_whole(
    tmp_path, small_chunks, monkeypatch
):
    """The loop writes the new chunks, then the checkpoint, and only then deletes the old
    chunks: a failing checkpoint write leaves the previous checkpoint readable, rows and all."""
    import maisac.train

    real, calls = maisac.train.save_checkpoint, []

    def fails_the_third(path, payload):
        calls.append(payload["epoch"])
        if len(calls) == 3:
            raise OSError("disk full")
        real(path, payload)

    monkeypatch.setattr(maisac.train, "save_checkpoint", fails_the_third)
    hp = {**SMALL, "steps_per_epoch": 5}  # epoch 3 rewrites chunk 2 (rows 8-11)
    run = RunConfig(seed=0, out_dir=str(tmp_path), checkpoint_every=1)
    with pytest.raises(OSError, match="disk full"):
        train(gym.make("Pendulum-v1"), SACConfig(**hp), run)
    state = load_checkpoint(tmp_path / "checkpoint.pt")
    two = train(gym.make("Pendulum-v1"), SACConfig(**{**hp, "epochs": 2}), RunConfig(seed=0))
    assert state["epoch"] == 2 and torch.equal(state["buffer"]["rows"], held(two.buffer))
