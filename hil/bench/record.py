"""What a bench run keeps in memory: the stimuli, one row per tick, the frames on the wire."""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np

from hil.errors import ConfigError

__all__ = ["Frame", "FrameStore", "Rows", "Stimulus", "TraceFile"]


@dataclass(eq=False)
class Stimulus:
    """One stimulus a test gave: what, and (once applied) the tick that used it first.

    Mutable on purpose: the bench returns it when the test asks, and fills ``tick`` and
    ``t_s`` when the next tick applies it. ``t_s`` is the time stamped on that tick's trace
    row and frames (the end of the tick, ``(tick + 1) * dt``).
    """

    kind: str  #: set, ramp, override, release, inject
    name: str  #: the quantity, or the fault spec for inject
    value: Any = None
    detail: str = ""
    tick: int | None = None
    t_s: float | None = None
    payload: Any = field(default=None, repr=False)

    @property
    def applied(self) -> bool:
        return self.tick is not None

    def text(self) -> str:
        """One line, as in the trace's ``event`` column."""
        if self.kind == "inject":
            return f"inject {self.name}"
        if self.kind == "release":
            return f"release {self.name}"
        return f"{self.kind} {self.name}={_fmt(self.value)}" + (
            f" {self.detail}" if self.detail else ""
        )

    def as_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "name": self.name,
            "value": _plain(self.value),
            "detail": self.detail,
            "tick": self.tick,
            "t_s": None if self.t_s is None else round(self.t_s, 6),
        }


def _plain(v: Any) -> Any:
    if isinstance(v, bool | int | float | str) or v is None:
        return v
    try:
        return float(v)
    except (TypeError, ValueError):
        return str(v)


def _fmt(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(_plain(v))


class Rows:
    """One row of numbers per tick (the bench's trace), as numpy columns on demand."""

    def __init__(self, columns: Sequence[str]) -> None:
        self.columns = tuple(columns)
        self.index = {c: i for i, c in enumerate(self.columns)}
        self._rows: list[tuple[float, ...]] = []
        self._array: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self._rows)

    def add(self, row: tuple[float, ...]) -> None:
        self._rows.append(row)
        self._array = None

    def last(self) -> tuple[float, ...] | None:
        return self._rows[-1] if self._rows else None

    def column(self, name: str) -> np.ndarray:
        if self._array is None:
            self._array = (
                np.asarray(self._rows, dtype=float)
                if self._rows
                else np.empty((0, len(self.columns)))
            )
        return self._array[:, self.index[name]].copy()


class TraceFile:
    """The bench's CSV trace: the numeric columns (6 significant digits, as ``--trace``) and
    a text column ``event``; one row per tick, flushed every ``flush_rows`` and on close.

    One format string per row, not one format call per value: on the wall clock every tick
    pays for it.
    """

    def __init__(
        self, path: str | os.PathLike[str], columns: Sequence[str], *, flush_rows: int = 500
    ) -> None:
        self.path = Path(path)
        try:
            self._fh = open(self.path, "w", newline="", encoding="utf-8")
        except OSError as err:
            raise ConfigError(f"trace: cannot write {self.path}: {err.strerror}") from err
        self._fh.write(",".join((*columns, "event")) + "\n")
        self._fmt = ",".join(["%.6g"] * len(columns)) + ",%s\n"
        self._flush_rows = flush_rows
        self._pending = 0

    def write(self, row: tuple[float, ...], event: str) -> None:
        self._fh.write(self._fmt % (*row, _csv_text(event) if event else ""))
        self._pending += 1
        if self._pending >= self._flush_rows:
            self._fh.flush()
            self._pending = 0

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.flush()
            self._fh.close()


def _csv_text(text: str) -> str:
    buf = io.StringIO()
    csv.writer(buf).writerow([text])
    return buf.getvalue().rstrip("\r\n")


@dataclass(frozen=True)
class Frame:
    """One frame on the wire, decoded with the matrix in use (contract or mapping DBC).

    ``t_s`` is the bench time of the tick that saw it; ``direction`` is the bench's: "sent"
    (a message the bench owns) or "received". ``signals`` are physical values by DBC signal
    name (empty and ``error`` set if the frame does not decode, e.g. a DLC fault).
    """

    t_s: float
    message: str
    direction: str
    signals: dict[str, float]
    raw: can.Message = field(repr=False)
    error: str | None = None

    def __getitem__(self, signal: str) -> float:
        return self.signals[signal]


class FrameStore:
    """Every frame seen on the wire, decoded per message when asked."""

    def __init__(self, database: Any, owned_ids: frozenset[int]) -> None:
        self.db = database
        self.owned = owned_ids
        self._raw: dict[int, list[tuple[float, can.Message]]] = {}
        self._decoded: dict[int, list[Frame]] = {}
        self.count = 0

    def add(self, t_s: float, msg: can.Message) -> None:
        if msg.is_error_frame:
            return
        self._raw.setdefault(msg.arbitration_id, []).append((t_s, msg))
        self.count += 1

    def names(self) -> list[str]:
        return [m.name for m in self.db.messages]

    def decoded(self, frame_id: int, name: str) -> list[Frame]:
        raw = self._raw.get(frame_id, [])
        done = self._decoded.setdefault(frame_id, [])
        direction = "sent" if frame_id in self.owned else "received"
        for t, msg in raw[len(done) :]:
            try:
                sig = self.db.decode_message(
                    frame_id, bytes(msg.data), decode_choices=False, allow_truncated=False
                )
                done.append(Frame(t, name, direction, {k: float(v) for k, v in sig.items()}, msg))
            except Exception as err:  # cantools raises several types; the frame is kept
                done.append(Frame(t, name, direction, {}, msg, f"{type(err).__name__}: {err}"))
        return done
