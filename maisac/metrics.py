"""Metrics of a training run: one epoch's interaction statistics (`EpochStats`), metrics.csv
(`MetricsWriter`, with its checks on resume) and the progress line on stderr (`Progress`).

Every name here is also importable from `maisac.train`.
"""

from __future__ import annotations

import csv
import io
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from maisac.runfolder import RunFolderError, write_text_atomic
from maisac.sensing import sensing_ok_fraction

__all__ = ["EpochStats", "MetricsWriter", "Progress", "csv_number", "return_per_episode"]


@dataclass
class EpochStats:
    """What one epoch of interaction produced (rewards summed, rates and sensing averaged)."""

    steps: int = 0
    episodes: int = 0
    reward_sum: float = 0.0
    sum_rate_sum: float = 0.0
    sum_rate_count: int = 0
    sensing_ok_sum: float = 0.0
    sensing_ok_count: int = 0
    sensing_all_ok_sum: float = 0.0
    sensing_steps: int = 0
    episode_returns: list[float] = field(default_factory=list)
    episode_ends: list[int] = field(default_factory=list)
    """Steps t (0-based, within the epoch) at which an episode ended (terminated or truncated)."""

    def add_info(self, info: dict[str, Any], copies: int | None = None) -> None:
        """Count one slot's info; with ``copies``, the info of a vector environment's step
        (sum_rate_mbps [copies], sensing_ok [copies, K_s]): that many slots at once."""
        rate = info.get("sum_rate_mbps")
        if rate is not None:
            rate = np.asarray(rate, dtype=float).reshape(-1)
            self.sum_rate_sum += float(rate.sum())
            self.sum_rate_count += rate.size
        ok = info.get("sensing_ok")
        if ok is not None:
            ok = np.asarray(ok, dtype=bool).reshape(copies or 1, -1)
            self.sensing_ok_sum += float(ok.sum())
            self.sensing_ok_count += ok.size
            self.sensing_all_ok_sum += float(ok.all(-1).sum())  # no targets: trivially met
            self.sensing_steps += ok.shape[0]

    def summary(self) -> dict[str, float]:
        """cumulative_reward (NaN where the epoch played no step); mean_sum_rate_mbps (mean over
        slots); sensing_ok_frac (fraction of (slot, target) pairs with Gamma >= Gamma_thr,
        `maisac.sensing.sensing_ok_fraction`: 1 without targets); sensing_all_ok_frac (fraction
        of slots in which every target meets it).
        NaN where the environment does not report them."""
        nan = float("nan")
        rate = self.sum_rate_sum / self.sum_rate_count if self.sum_rate_count else nan
        if self.sensing_steps:
            ok_frac = sensing_ok_fraction(self.sensing_ok_sum, self.sensing_ok_count)
        else:
            ok_frac = nan
        all_ok = self.sensing_all_ok_sum / self.sensing_steps if self.sensing_steps else nan
        return {  # an epoch that played nothing (`epochs_per_wave`) has no reward to report
            "cumulative_reward": self.reward_sum if self.steps else nan,
            "mean_sum_rate_mbps": rate,
            "sensing_ok_frac": ok_frac,
            "sensing_all_ok_frac": all_ok,
        }


def csv_number(value: Any) -> float:
    """A metrics.csv cell as a float: the empty cell (how `MetricsWriter` writes NaN) is NaN."""
    return float("nan") if value is None or value == "" else float(value)


def return_per_episode(row: dict[str, Any]) -> float:
    """An epoch's cumulative reward per episode, from its metrics.csv row: ``cumulative_reward``
    over ``episodes`` (SAC and DDPG play four an epoch on maisac; a row without the column, or
    an epoch that ended no episode, counts one)."""
    return csv_number(row["cumulative_reward"]) / max(1, int(float(row.get("episodes") or 1)))


class MetricsWriter:
    """metrics.csv, one row per epoch, flushed as it is written (columns from the first row)."""

    REQUIRED = ("epoch", "env_steps", "updates", "cumulative_reward", "wall_time_s")
    """Columns every run's metrics.csv has (a header without them is not one of ours)."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.columns: list[str] | None = None
        if self.path.exists():
            with open(self.path, newline="", encoding="utf-8") as fh:
                header = next(csv.reader(fh), None)
            self.columns = header or None

    @classmethod
    def check_for_resume(
        cls, path: str | os.PathLike, epoch: int, last_row: list[str] | None = None
    ) -> list[list[str]]:
        """The rows of epochs 1 .. ``epoch`` (the checkpoint's) of ``path``, header first, after
        checking them; rows after them (written after the checkpoint) are not returned.
        `RunFolderError` naming the file and the line if the file is missing, its header is not
        a metrics header, or one of those rows is damaged or out of order.

        ``last_row``: epoch ``epoch``'s row as the checkpoint saved it (`format_row`). A file cut
        inside that row (a kill or a crash in mid-write: the row lost its line ending, and maybe
        its last characters) gets it back from the checkpoint; without the checkpoint's copy (a
        checkpoint from before it kept one) such a row is refused, naming the line."""
        path = Path(path)
        fix = "restore it from a copy of the run, or start afresh with --force"
        if not path.is_file():
            raise RunFolderError(
                f"{path} is missing (the checkpoint is at epoch {epoch}, so its rows of epochs "
                f"1-{epoch} are gone); {fix}"
            )
        try:
            text = path.read_bytes().decode("utf-8")  # no newline translation: "\r" is a cut
            lines = list(csv.reader(io.StringIO(text, newline="")))
        except (OSError, UnicodeDecodeError, csv.Error) as exc:
            raise RunFolderError(f"{path} cannot be read ({exc}); {fix}") from exc
        if len(lines) == epoch + 1 and not text.endswith("\n"):  # the checkpoint's row was cut
            if last_row is None:
                raise RunFolderError(
                    f"{path}, line {epoch + 1}: the row of epoch {epoch} was cut in mid-write "
                    f"(no line ending) and the checkpoint keeps no copy of it; {fix}"
                )
            lines[-1] = list(last_row)
        header = lines[0] if lines else []
        missing = [c for c in cls.REQUIRED if c not in header]
        if missing or len(set(header)) != len(header) or "" in header:
            raise RunFolderError(
                f"{path}, line 1: not a metrics header (missing {', '.join(missing) or 'none'}"
                f"{', duplicate or empty names' if not missing else ''}); {fix}"
            )
        rows = lines[1 : epoch + 1]
        if len(rows) < epoch:
            raise RunFolderError(
                f"{path} holds {len(rows)} epoch rows, but the checkpoint is at epoch {epoch}; "
                f"{fix}"
            )
        ints = {"epoch", "env_steps", "updates"}
        for i, row in enumerate(rows, 1):
            where = f"{path}, line {i + 1}"
            if len(row) != len(header):
                raise RunFolderError(
                    f"{where}: {len(row)} fields, the header has {len(header)}; {fix}"
                )
            for name, value in zip(header, row, strict=True):
                try:
                    if name in ints:
                        int(value)
                    elif value != "":
                        float(value)
                except ValueError:
                    raise RunFolderError(
                        f"{where}: {name} is {value!r}, not a number; {fix}"
                    ) from None
            if int(row[header.index("epoch")]) != i:
                raise RunFolderError(
                    f"{where}: epoch {row[header.index('epoch')]} where epoch {i} belongs (rows "
                    f"out of order or written twice); {fix}"
                )
        if last_row is not None and rows and rows[-1] != list(last_row):
            raise RunFolderError(
                f"{path}, line {epoch + 1}: the row of epoch {epoch} differs from the one the "
                f"checkpoint saved with it; {fix}"
            )
        return [header, *rows]

    def keep_rows(self, lines: list[list[str]]) -> None:
        """Rewrite the file (atomically) as ``lines`` (header first, from `check_for_resume`),
        dropping rows written after the checkpoint and mending a cut last row; untouched when
        it already holds exactly those lines."""
        text = io.StringIO()
        csv.writer(text).writerows(lines)
        if self.path.read_bytes() != text.getvalue().encode("utf-8"):
            write_text_atomic(self.path, text.getvalue(), fsync=True)
        self.columns = lines[0]

    def format_row(self, row: dict[str, Any]) -> list[str]:
        """``row`` as the file's fields, in its columns (what `write` appends; a checkpoint
        keeps its epoch's, `check_for_resume`'s ``last_row``)."""
        columns = self.columns if self.columns is not None else list(row)
        return ["" if (v := _fmt(row.get(k))) is None else str(v) for k in columns]

    def sync(self) -> None:
        """Make the rows written so far durable (``os.fsync``): a checkpoint, which is synced,
        must not reach the disk ahead of the rows of its epochs (`maisac.train`'s checkpoint
        calls this first)."""
        if self.path.exists():
            with open(self.path, "rb") as fh:
                os.fsync(fh.fileno())

    def write(self, row: dict[str, Any]) -> None:
        new = self.columns is None
        if new:
            self.columns = list(row)
        with open(self.path, "a", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh)
            if new:
                writer.writerow(self.columns)
            writer.writerow(self.format_row(row))
            fh.flush()


def _fmt(v: Any) -> Any:
    if isinstance(v, float):
        return "" if math.isnan(v) else repr(v)
    return v


class Progress:
    """A plain-text progress line on stderr: rewritten in place on a terminal, else one line every
    ``every_s`` seconds (and at the end). No dependency."""

    def __init__(self, total: int, start: int = 0, enabled: bool = True, every_s: float = 10.0):
        self.total, self.start, self.enabled, self.every_s = total, start, enabled, every_s
        self.t0 = time.perf_counter()
        self.last = -math.inf
        self.tty = sys.stderr.isatty()

    def update(self, epoch: int, row: dict[str, Any]) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        done = epoch - self.start
        if not (self.tty or now - self.last >= self.every_s or epoch == self.total):
            return
        self.last = now
        rate = (now - self.t0) / max(done, 1)
        eta = rate * (self.total - epoch)
        frac = epoch / self.total
        bar = "#" * int(20 * frac) + "." * (20 - int(20 * frac))
        parts = [f"epoch {epoch}/{self.total} [{bar}] {100 * frac:5.1f}%"]
        shown = (
            ("cumulative_reward", lambda v: f"reward {v:.4g}"),
            ("mean_sum_rate_mbps", lambda v: f"rate {v:.4g} Mbit/s"),
            ("sensing_ok_frac", lambda v: f"sensing {100 * v:.0f}%"),
            ("eval_return", lambda v: f"eval {v:.4g}"),
            ("alpha", lambda v: f"alpha {v:.3g}"),
        )  # each where the row has a measured value
        for key, fmt in shown:
            v = row.get(key)
            if isinstance(v, float) and not math.isnan(v):
                parts.append(fmt(v))
        parts.append(f"{rate:.1f} s/epoch ETA {_hms(eta)}")
        line = "  ".join(parts)
        if self.tty:
            end = "\n" if epoch == self.total else ""
            sys.stderr.write("\r" + line + "\x1b[K" + end)
        else:
            sys.stderr.write(line + "\n")
        sys.stderr.flush()


def _hms(seconds: float) -> str:
    s = int(seconds)
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"
