"""Reading what runs wrote back: frame logs (any python-can format) and traces (CSV, MDF4).

Bad files are one-line :class:`ConfigError` that name the file and what is wrong with it
(missing, empty, corrupt, truncated), never a reader's traceback. Truncation is checked
where the format says how a complete file ends: a candump ``.log`` ends with a newline, an
``.asc`` with ``End TriggerBlock``, a ``.blf`` is as long as its header says; asammdf finds
a damaged ``.mf4`` itself.
"""

from __future__ import annotations

import contextlib
import csv
import gc
import io
import logging
import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np

from hil.errors import ConfigError
from hil.io.mdf import header_properties, is_mdf_path, require_asammdf
from hil.io.trace import TRACE_UNITS

__all__ = ["Trace", "is_frame_mdf", "read_frames", "read_trace"]

#: frame-log suffixes python-can reads (can.LogReader)
FRAME_LOG_READ_SUFFIXES = (".asc", ".blf", ".log", ".mf4", ".trc", ".csv", ".db")


@dataclass(frozen=True)
class Trace:
    """A signal trace read back: time (s), named columns, their units, the file's header."""

    path: str
    time_s: np.ndarray
    columns: dict[str, np.ndarray]
    units: dict[str, str] = field(default_factory=dict)
    metadata: dict[str, str] = field(default_factory=dict)


@contextlib.contextmanager
def quiet_asammdf() -> Iterator[io.StringIO]:
    """asammdf prints tracebacks and logs warnings on damaged files: catch them (yielded)."""
    out = io.StringIO()
    log = logging.getLogger("asammdf")
    level = log.level
    hook = sys.unraisablehook
    log.setLevel(logging.CRITICAL + 1)
    sys.unraisablehook = lambda _unraisable: None  # MDF4.__del__ after a failed open
    try:
        with contextlib.redirect_stdout(out):
            yield out
    finally:
        gc.collect()
        sys.unraisablehook = hook
        log.setLevel(level)


def _detached(err: Exception) -> Exception:
    """The error without its traceback, so the reader objects in its frames are freed now
    (inside :func:`quiet_asammdf`; asammdf's ``MDF4.__del__`` fails on a half-open file)."""
    err.__traceback__ = None
    err.__context__ = None
    return err


def _exists(path: Path, what: str) -> None:
    if not path.is_file():
        raise ConfigError(f"{what} {path}: no such file")
    if path.stat().st_size == 0:
        raise ConfigError(f"{what} {path}: empty file")


def _check_complete(path: Path) -> None:
    """The end-of-file markers of the text formats and the BLF header's file size."""
    suffix = path.suffix.lower()
    if suffix == ".log":
        with open(path, "rb") as fh:
            fh.seek(-1, os.SEEK_END)
            if fh.read(1) != b"\n":
                raise ConfigError(f"frame log {path}: truncated (the last line is incomplete)")
    elif suffix == ".asc":
        with open(path, "rb") as fh:
            fh.seek(max(0, path.stat().st_size - 200))
            tail = fh.read().decode("latin-1").lower()
        if "end triggerblock" not in tail:
            raise ConfigError(f"frame log {path}: truncated (no 'End TriggerBlock' at the end)")
    elif suffix == ".blf":
        reader = can.BLFReader(str(path))
        try:
            expected = int(reader.file_size)
        finally:
            reader.stop()
        actual = path.stat().st_size
        if 0 < actual < expected:
            raise ConfigError(
                f"frame log {path}: truncated ({actual} of the {expected} bytes its header gives)"
            )


def read_frames(path: str | os.PathLike[str]) -> list[can.Message]:
    """Every frame of a log (ASC, BLF, candump ``.log``, MF4, ...), in file order.

    Raises
    ------
    ConfigError
        Missing, empty, unknown format, corrupt, truncated, or no CAN frames in it.
    """
    p = Path(path)
    _exists(p, "frame log")
    suffix = p.suffix.lower()
    if suffix not in FRAME_LOG_READ_SUFFIXES:
        raise ConfigError(
            f"frame log {p}: unknown format {suffix!r} (use .asc, .blf, .log, .mf4, .trc)"
        )
    if is_mdf_path(p):
        require_asammdf(f"frame log {p}")
    frames: list[can.Message] = []
    failure: Exception | None = None
    with quiet_asammdf() as noise:
        try:
            _check_complete(p)
            with can.LogReader(str(p)) as reader:
                frames = list(reader)
        except ConfigError:
            raise
        # python-can's readers raise assorted types on bad bytes (ValueError, struct.error,
        # UnicodeDecodeError, BLFParseError, zlib.error, MdfException...): here, at the
        # boundary, they become one line naming the file
        except Exception as err:
            failure = _detached(err)
    if failure is not None:
        why = " ".join(str(failure).split())[:160] or type(failure).__name__
        raise ConfigError(f"frame log {p}: corrupt ({type(failure).__name__}: {why})") from failure
    if noise.getvalue().strip():
        raise ConfigError(f"frame log {p}: damaged MDF4 file (asammdf could not read it all)")
    if not frames:
        raise ConfigError(f"frame log {p}: no CAN frames in it")
    return frames


def is_frame_mdf(path: str | os.PathLike[str]) -> bool:
    """True if an ``.mf4`` holds CAN bus logging (a frame log), not signal channels."""
    mdf = _open_mdf(Path(path), "MDF4 file")
    try:
        return any(c.name == "CAN_DataFrame" for g in mdf.groups for c in g.channels)
    finally:
        mdf.close()


def _open_mdf(p: Path, what: str) -> Any:
    """asammdf's MDF of ``p`` or a one-line ConfigError (asammdf's noise swallowed)."""
    asammdf = require_asammdf(f"{what} {p}")
    failure: Exception | None = None
    with quiet_asammdf():
        try:
            return asammdf.MDF(str(p))
        except Exception as err:  # asammdf's own assortment, as in read_frames
            failure = _detached(err)
    why = " ".join(str(failure).split())[:160]
    raise ConfigError(f"{what} {p}: corrupt MDF4 ({type(failure).__name__}: {why})") from failure


def read_trace(path: str | os.PathLike[str]) -> Trace:
    """A trace written by ``--trace`` (CSV or MDF4) as arrays, with units and header."""
    p = Path(path)
    _exists(p, "trace")
    if is_mdf_path(p):
        return _read_mdf_trace(p)
    return _read_csv_trace(p)


def _read_csv_trace(p: Path) -> Trace:
    try:
        with open(p, newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"trace {p}: cannot read it ({err})") from err
    if len(rows) < 2:
        raise ConfigError(f"trace {p}: no data rows")
    header, body = rows[0], rows[1:]
    if not header or header[0] != "time_s":
        raise ConfigError(f"trace {p}: the first column must be time_s (got {header[:1]})")
    if body and len(body[-1]) != len(header):
        raise ConfigError(
            f"trace {p}: truncated (last row has {len(body[-1])} of {len(header)} columns)"
        )
    try:
        # an empty cell is a value the run did not have (target speed without a cycle)
        data = np.array([[v if v != "" else "nan" for v in r] for r in body], dtype=float)
    except ValueError as err:
        raise ConfigError(f"trace {p}: not numeric ({err})") from err
    cols = {name: data[:, i] for i, name in enumerate(header) if i}
    units = {n: TRACE_UNITS.get(n, "") for n in header}
    return Trace(str(p), data[:, 0], cols, units, {})


def _read_mdf_trace(p: Path) -> Trace:
    mdf = _open_mdf(p, "trace")
    with quiet_asammdf() as noise:
        try:
            return _mdf_channels(mdf, p, noise)
        finally:
            mdf.close()


def _mdf_channels(mdf: Any, p: Path, noise: io.StringIO) -> Trace:
    if any(c.name == "CAN_DataFrame" for g in mdf.groups for c in g.channels):
        raise ConfigError(f"trace {p}: this MDF4 is a CAN frame log, not a signal trace")
    cols: dict[str, np.ndarray] = {}
    units: dict[str, str] = {"time_s": "s"}
    time_s: np.ndarray | None = None
    try:
        for gi, group in enumerate(mdf.groups):
            for ci, ch in enumerate(group.channels):
                if ch.name == "time" or ch.name in cols:
                    continue
                sig = mdf.get(ch.name, group=gi, index=ci, raw=True)
                if time_s is None:
                    time_s = np.asarray(sig.timestamps, dtype=float)
                elif len(sig.timestamps) != len(time_s):
                    continue  # another time base: not a trace written by this bench
                cols[ch.name] = np.asarray(sig.samples)
                units[ch.name] = sig.unit or ""
    except Exception as err:  # asammdf's own assortment, as in read_frames
        failure = _detached(err)
        raise ConfigError(f"trace {p}: corrupt MDF4 ({type(err).__name__})") from failure
    if noise.getvalue().strip():
        raise ConfigError(f"trace {p}: damaged MDF4 file (asammdf could not read it all)")
    if time_s is None:
        raise ConfigError(f"trace {p}: no channels in it")
    return Trace(str(p), time_s, cols, units, header_properties(mdf))
