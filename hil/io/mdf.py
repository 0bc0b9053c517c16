"""MDF4 (ASAM MDF 4.10) frame logs and signal traces, through asammdf (the ``mdf`` extra).

Frame logs are python-can's :class:`can.io.MF4Writer` (bus-logging channel groups
``CAN_DataFrame`` ..., which asammdf's GUI, CANape and MATLAB decode with a DBC) with two
additions: the contract DBC is attached to the file, and a run on the virtual clock (frame
times in seconds since the start of the run) keeps those times as the channel times, so the
frame log and the trace of one run share one time axis. Traces are one channel per trace
column, the trace's time as the master channel, units and descriptions from the column
definitions (:data:`hil.io.trace.TRACE_SPEC`). Both carry the run's metadata (vehicle,
scenario, seed, versions, DBC hash) as ``<common_properties>`` of the file header comment.

MDF4 files are written when the writer is closed (asammdf keeps the samples in a temporary
file until then): a run that ends in any ordinary way (end, SIGINT/SIGTERM, an error) closes
them; a process killed with SIGKILL loses them. Use ``.blf`` for a crash-proof frame log.
"""

from __future__ import annotations

import hashlib
import os
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from datetime import UTC, datetime
from importlib import resources
from pathlib import Path
from types import ModuleType
from typing import Any, Protocol

import can
import numpy as np
from can.util import channel2int, len2dlc

from hil.errors import ConfigError, OutputError

__all__ = [
    "MDF_SUFFIXES",
    "MdfFrameLog",
    "MdfTraceWriter",
    "changed_fields",
    "check_mdf_output",
    "check_outputs",
    "contract_sha256",
    "header_properties",
    "is_mdf_path",
    "require_asammdf",
    "run_metadata",
]

MDF_SUFFIXES = frozenset({".mf4"})

#: frame times below this (s) are times since the start of a run (virtual clock), not
#: Unix times (which are above 1.6e9 since 2020)
_RUN_TIME_LIMIT_S = 1e9

#: data frames handed to asammdf at a time
_FRAME_CHUNK = 250

#: the record of one data frame in python-can's MF4 bus logging (can.io.mf4.STD_DTYPE)
_STD_DTYPE = np.dtype(
    [
        ("CAN_DataFrame.BusChannel", "<u1"),
        ("CAN_DataFrame.ID", "<u4"),
        ("CAN_DataFrame.IDE", "<u1"),
        ("CAN_DataFrame.DLC", "<u1"),
        ("CAN_DataFrame.DataLength", "<u1"),
        ("CAN_DataFrame.DataBytes", "(64,)u1"),
        ("CAN_DataFrame.Dir", "<u1"),
        ("CAN_DataFrame.EDL", "<u1"),
        ("CAN_DataFrame.BRS", "<u1"),
        ("CAN_DataFrame.ESI", "<u1"),
    ]
)

_EXTRA_HINT = "install the mdf extra: pip install 'mhev-hil[mdf]'"


class ColumnLike(Protocol):
    """A trace column definition (:class:`hil.io.trace.TraceColumn`)."""

    @property
    def name(self) -> str: ...

    @property
    def unit(self) -> str: ...

    @property
    def comment(self) -> str: ...


def is_mdf_path(path: str | os.PathLike[str]) -> bool:
    """True if the suffix asks for MDF4 (``.mf4``)."""
    return Path(path).suffix.lower() in MDF_SUFFIXES


def require_asammdf(what: str) -> ModuleType:
    """asammdf, or a one-line :class:`ConfigError` naming ``what`` needs it and the extra."""
    try:
        import asammdf
    except ImportError as err:
        raise ConfigError(f"{what}: MDF4 needs asammdf ({_EXTRA_HINT})") from err
    return asammdf


def check_mdf_output(path: str | os.PathLike[str] | None, option: str) -> None:
    """Before anything runs: an ``.mf4`` output needs asammdf (one-line ConfigError)."""
    if path is not None and is_mdf_path(path):
        require_asammdf(f"{option} {path}")


def check_outputs(trace: str | None, can_log: str | None) -> None:
    """``--trace`` and ``--can-log``: asammdf for ``.mf4``, and two different files."""
    check_mdf_output(can_log, "--can-log")
    check_mdf_output(trace, "--trace")
    if trace and can_log and os.path.abspath(trace) == os.path.abspath(can_log):
        raise ConfigError(f"--trace and --can-log are the same file {trace}: give two names")


def contract_sha256() -> str:
    """SHA-256 (hex) of the shipped contract ``dbc/mhev.dbc`` as it is on disk."""
    data = resources.files("dbc").joinpath("mhev.dbc").read_bytes()
    return hashlib.sha256(data).hexdigest()


def run_metadata(**fields: object) -> dict[str, str]:
    """The header properties of a run: the given fields plus versions, DBC hash and date.

    None values are left out; everything else is written as text.
    """
    from hil import __version__

    meta = {k: str(v) for k, v in fields.items() if v is not None}
    meta.setdefault("mhev_hil_version", __version__)
    meta.setdefault("python_can_version", can.__version__)
    meta.setdefault("dbc", "mhev.dbc")
    meta.setdefault("dbc_sha256", contract_sha256())
    meta.setdefault("recorded_utc", datetime.now(UTC).isoformat(timespec="seconds"))
    return meta


def changed_fields(value: Any, default: Any) -> str:
    """The fields of dataclass ``value`` that differ from ``default`` (``name=value, ...``),
    or ``"default"``: a calibration as one header property."""
    import dataclasses

    if value is None:
        return "default"
    changed = [
        f"{f.name}={getattr(value, f.name)!r}"
        for f in dataclasses.fields(default)
        if getattr(value, f.name) != getattr(default, f.name)
    ]
    return ", ".join(changed) or "default"


def _header_comment(description: str, metadata: dict[str, str]) -> str:
    root = ET.Element("HDcomment")
    ET.SubElement(root, "TX").text = description
    common = ET.SubElement(root, "common_properties")
    for name, value in metadata.items():
        ET.SubElement(common, "e", name=name).text = value
    return ET.tostring(root, encoding="unicode")


def header_properties(mdf: Any) -> dict[str, str]:
    """The ``<common_properties>`` of an open MDF's header comment (name -> text)."""
    try:
        root = ET.fromstring(mdf.header.comment)
    except ET.ParseError:
        return {}
    return {e.attrib["name"]: e.text or "" for e in root.iter("e") if "name" in e.attrib}


def _set_header(mdf: Any, description: str, metadata: dict[str, str] | None) -> None:
    meta = dict(metadata or run_metadata())
    mdf.header.comment = _header_comment(description, meta)
    mdf.header.author = "mhev-hil"
    mdf.header.project = "mhev-hil"
    if "scenario" in meta:
        mdf.header.subject = meta["scenario"]


def _check_writable(path: Path, what: str) -> None:
    try:
        with open(path, "wb"):
            pass
    except OSError as err:
        raise ConfigError(f"{what}: cannot write {path}: {err.strerror}") from err


class MdfFrameLog(can.io.MF4Writer):
    """python-can's MF4 writer with the contract DBC attached and the run's header.

    Times: if the first frame's timestamp is a time since the start of a run (virtual
    clock, below 1e9 s), the file's start time is the Unix epoch, so the channel times are
    the run's times and :class:`can.io.MF4Reader` gives the timestamps back unchanged;
    Unix timestamps (wall clock) keep python-can's behaviour (start time = file creation).
    """

    def __init__(
        self, path: str | os.PathLike[str], *, metadata: dict[str, str] | None = None
    ) -> None:
        require_asammdf(f"frame log {path}")
        _check_writable(Path(path), "frame log")
        dbc_file = resources.files("dbc").joinpath("mhev.dbc")
        try:
            super().__init__(str(path), database=str(dbc_file))
        except OSError as err:  # pragma: no cover - checked above
            raise ConfigError(f"frame log: cannot write {path}: {err.strerror}") from err
        _set_header(self._mdf, "mhev-hil CAN frame log (bus logging, DBC attached)", metadata)
        self._origin_set = False
        self._pending: list[can.Message] = []
        self.frames = 0
        self.path = Path(path)

    def on_message_received(self, msg: can.Message) -> None:
        if not self._origin_set:
            self._origin_set = True
            if msg.timestamp is not None and 0.0 <= msg.timestamp < _RUN_TIME_LIMIT_S:
                self._start_time = 0.0
                self.last_timestamp = 0.0
                self._mdf.header.start_time = datetime.fromtimestamp(0.0, UTC)
        self.frames += 1
        if msg.is_remote_frame or msg.is_error_frame:  # rare: python-can's own path
            super().on_message_received(msg)
            return
        self._pending.append(msg)
        if len(self._pending) >= _FRAME_CHUNK:
            self._flush_frames()

    def _flush_frames(self) -> None:
        """The data frames buffered so far, as one block (python-can's per-frame path costs
        about 0.3 ms a frame in asammdf, too much inline in a 1 ms tick)."""
        frames, self._pending = self._pending, []
        if not frames:
            return
        n = len(frames)
        rec = np.zeros(n, dtype=_STD_DTYPE)
        ts = np.empty(n, dtype="<f8")
        for i, m in enumerate(frames):  # python-can's rule for times (MF4Writer)
            if m.timestamp is None:
                ts[i] = self.last_timestamp
            else:
                ts[i] = m.timestamp
                self.last_timestamp = max(self.last_timestamp, m.timestamp)
        channels = [channel2int(m.channel) for m in frames]
        rec["CAN_DataFrame.BusChannel"] = [0 if c is None else c for c in channels]
        rec["CAN_DataFrame.ID"] = [m.arbitration_id for m in frames]
        rec["CAN_DataFrame.IDE"] = [int(m.is_extended_id) for m in frames]
        rec["CAN_DataFrame.Dir"] = [0 if m.is_rx else 1 for m in frames]
        rec["CAN_DataFrame.DataLength"] = [len(m.data) for m in frames]
        rec["CAN_DataFrame.DLC"] = [len2dlc(m.dlc) if m.is_fd else m.dlc for m in frames]
        rec["CAN_DataFrame.EDL"] = [int(m.is_fd) for m in frames]
        rec["CAN_DataFrame.BRS"] = [int(m.is_fd and m.bitrate_switch) for m in frames]
        rec["CAN_DataFrame.ESI"] = [int(m.is_fd and m.error_state_indicator) for m in frames]
        data = b"".join(bytes(m.data).ljust(64, b"\0") for m in frames)
        rec["CAN_DataFrame.DataBytes"] = np.frombuffer(data, dtype=np.uint8).reshape(n, 64)
        self._mdf.extend(0, [(ts - self._start_time, None), (rec, None)])

    #: the safe-output contract of :class:`hil.io.trace.SafeFrameLog` (an MF4 file is
    #: written when the run ends, so there is no partial file to keep or leave)
    failed: OutputError | None = None

    def stop(self, *, commit: bool = True) -> None:
        self._flush_frames()
        super().stop()

    def discard(self) -> None:
        """Stop and remove the file (the run was refused before its first frame)."""
        super().stop()
        self.path.unlink(missing_ok=True)


class MdfTraceWriter:
    """The signal trace as MDF4: one channel per column (unit, comment), time as master.

    Rows are buffered and handed to asammdf every ``flush_rows`` (its temporary file); the
    ``.mf4`` is written on :meth:`close`. Integer columns (gear, states, flags) are stored
    as integers, the rest as float64, so the values read back are the values written; a
    column with a value table (``value_texts``) gets a value-to-text conversion.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        columns: Sequence[ColumnLike],
        *,
        metadata: dict[str, str] | None = None,
        value_texts: dict[str, dict[int, str]] | None = None,
        flush_rows: int = 2000,
    ) -> None:
        asammdf = require_asammdf(f"trace {path}")
        self.path = Path(path)
        _check_writable(self.path, "trace")
        self.spec = tuple(columns)
        self.columns = tuple(c.name for c in self.spec)
        if not self.columns or self.spec[0].unit != "s":
            raise ConfigError(f"trace {path}: the first column must be the time in s")
        self._mdf = asammdf.MDF(version="4.10")
        _set_header(self._mdf, "mhev-hil signal trace", metadata)
        self._signal = asammdf.Signal
        # states as value-to-text conversions: MDF4 tools show the names, raw reads the ints
        self._conversions = {
            name: {
                **{f"val_{i}": v for i, v in enumerate(table)},
                **{f"text_{i}": t for i, t in enumerate(table.values())},
            }
            for name, table in (value_texts or {}).items()
        }
        self._rows: list[Sequence[float | int | str]] = []
        self._flush_rows = flush_rows
        self._group: int | None = None
        self._dtypes: list[str] = []
        self._closed = False
        self.rows = 0

    def write(self, row: Sequence[float | int | str]) -> None:
        self._rows.append(row)
        self.rows += 1
        if len(self._rows) >= self._flush_rows:
            self._flush()

    def _flush(self) -> None:
        if not self._rows:
            return
        if not self._dtypes:
            first = self._rows[0]
            self._dtypes = [
                "<i8" if isinstance(v, int | np.integer) and not isinstance(v, bool) else "<f8"
                for v in first
            ]
        table = list(zip(*self._rows))
        self._rows = []
        t = np.asarray(table[0], dtype="<f8")
        cols = [np.asarray(v, dtype=d) for v, d in zip(table[1:], self._dtypes[1:])]
        if self._group is None:
            signals = [
                self._signal(
                    samples=a,
                    timestamps=t,
                    name=c.name,
                    unit=c.unit,
                    comment=c.comment,
                    conversion=dict(self._conversions[c.name])
                    if c.name in self._conversions
                    else None,
                )
                for a, c in zip(cols, self.spec[1:])
            ]
            self._mdf.append(signals, comment="mhev-hil trace", common_timebase=True)
            self._group = len(self._mdf.groups) - 1
        else:
            self._mdf.extend(self._group, [(t, None)] + [(a, None) for a in cols])

    def discard(self) -> None:
        """Drop the trace (the run was refused before its first row): nothing is written."""
        self._closed = True
        self._mdf.close()

    def close(self, *, commit: bool = True) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._flush()
            self._mdf.save(self.path, overwrite=True, compression=2)
        except OSError as err:
            raise ConfigError(f"trace: cannot write {self.path}: {err.strerror}") from err
        finally:
            self._mdf.close()
