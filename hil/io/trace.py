"""Signal traces (CSV, one column per named signal) and frame logs (python-can writers)."""

from __future__ import annotations

import csv
import errno
import io
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, NamedTuple, Protocol

import can

from hil.errors import ConfigError, OutputError
from hil.io.outputs import SafeOutput, io_error_text

__all__ = [
    "TRACE_COLUMNS",
    "TRACE_SPEC",
    "TRACE_UNITS",
    "SafeFrameLog",
    "TraceColumn",
    "TraceRow",
    "TraceSink",
    "TraceWriter",
    "check_frame_log",
    "open_frame_log",
    "open_trace",
    "value_texts",
]


@dataclass(frozen=True)
class TraceColumn:
    """One column of the signal trace: its name (unit suffix), unit text and meaning; for a
    state, the DBC signal whose value table names its values (texts in MDF4 traces)."""

    name: str
    unit: str
    comment: str
    value_table: str = ""


#: The signal trace, column by column, in order (CSV header, MDF4 channels).
TRACE_SPEC: tuple[TraceColumn, ...] = (
    TraceColumn("time_s", "s", "simulated time"),
    TraceColumn("vehicle_speed_kmh", "km/h", "vehicle speed"),
    TraceColumn("target_speed_kmh", "km/h", "speed the driving cycle asks for (0 without a cycle)"),
    TraceColumn("engine_speed_rpm", "rpm", "engine (crankshaft) speed"),
    TraceColumn("motor_speed_rpm", "rpm", "electric motor speed"),
    TraceColumn("gear", "", "gear engaged (0 neutral)", "TCU_GearSelected"),
    TraceColumn("gear_target", "", "gear the TCU shifts to", "TCU_GearTarget"),
    TraceColumn("shift_phase", "", "TCU shift phase", "TCU_ShiftPhase"),
    TraceColumn("clutch_position_pct", "%", "clutch actuator position (100 open)"),
    TraceColumn("clutch_locked", "", "1 while the clutch is locked"),
    TraceColumn("throttle_pct", "%", "throttle"),
    TraceColumn("brake_pct", "%", "brake pedal"),
    TraceColumn("engine_torque_nm", "Nm", "engine torque"),
    TraceColumn("motor_torque_cmd_nm", "Nm", "motor torque command after the inverter watchdog"),
    TraceColumn("motor_torque_nm", "Nm", "motor torque"),
    TraceColumn("output_shaft_torque_nm", "Nm", "gearbox output shaft torque"),
    TraceColumn("gearbox_output_torque_nm", "Nm", "gearbox output torque"),
    TraceColumn("drive_shaft_torque_nm", "Nm", "drive shaft torque"),
    TraceColumn("soc_pct", "%", "battery state of charge"),
    TraceColumn("battery_voltage_v", "V", "battery terminal voltage"),
    TraceColumn("battery_current_a", "A", "battery current (positive discharging)"),
    TraceColumn("fuel_g", "g", "fuel used since the start"),
    TraceColumn("distance_m", "m", "distance driven since the start"),
    TraceColumn("inverter_state", "", "inverter state", "INV_State"),
    TraceColumn("mcu_mode", "", "motor-controller mode reported by the ECU (McuMode)", "MCU_Mode"),
    TraceColumn("mcu_fault_word", "", "motor-controller fault bits reported by the ECU"),
)


class TraceRow(NamedTuple):
    """One row of the signal trace: the field order is the column order (:data:`TRACE_COLUMNS`)."""

    time_s: float  #: [s] simulated time
    vehicle_speed_kmh: float  #: [km/h] vehicle speed
    target_speed_kmh: float  #: [km/h] the cycle's target speed (0 off a cycle)
    engine_speed_rpm: float  #: [rpm] engine (flywheel) speed
    motor_speed_rpm: float  #: [rpm] motor speed
    gear: int  #: [-] gear engaged (0 neutral)
    gear_target: int  #: [-] gear the TCU is shifting to
    shift_phase: int  #: [-] TCU shift phase (dbc ShiftPhase)
    clutch_position_pct: float  #: [%] clutch actuator position (0 closed, 100 open)
    clutch_locked: int  #: [-] 1 while the clutch sticks
    throttle_pct: float  #: [%] throttle (ICE load)
    brake_pct: float  #: [%] brake pedal
    engine_torque_nm: float  #: [Nm] engine torque
    motor_torque_cmd_nm: float  #: [Nm] motor torque command after the bench's watchdog
    motor_torque_nm: float  #: [Nm] motor torque delivered
    output_shaft_torque_nm: float  #: [Nm] output-shaft torque into the final drive
    gearbox_output_torque_nm: float  #: [Nm] gearbox output torque
    drive_shaft_torque_nm: float  #: [Nm] drive-shaft torque
    soc_pct: float  #: [%] battery state of charge
    battery_voltage_v: float  #: [V] battery terminal voltage
    battery_current_a: float  #: [A] battery current (discharge > 0)
    fuel_g: float  #: [g] fuel burnt since the start
    distance_m: float  #: [m] distance driven
    inverter_state: int  #: [-] inverter state (dbc InvState)
    mcu_mode: int  #: [-] motor-controller mode (dbc McuMode)
    mcu_fault_word: int  #: [-] motor-controller fault word (dbc McuFault bits)


#: Columns of the signal trace, in order: the fields of :class:`TraceRow`, which
#: ``tests/hil/test_mdf.py`` checks are the names of :data:`TRACE_SPEC`.
TRACE_COLUMNS: tuple[str, ...] = TraceRow._fields

#: Unit of each trace column ("" for counts, states and flags).
TRACE_UNITS: dict[str, str] = {c.name: c.unit for c in TRACE_SPEC}


class TraceSink(Protocol):
    """What the plant node writes trace rows to (CSV :class:`TraceWriter` or MDF4)."""

    rows: int

    def write(self, row: Sequence[float | int | str]) -> None: ...

    def close(self, *, commit: bool = True) -> None: ...

    def discard(self) -> None: ...


class TraceWriter:
    """CSV trace with a header row, written safely (:class:`hil.io.outputs.SafeOutput`).

    Rows are written to disk in whole rows every ``flush_rows`` rows and on close, so the
    file on disk always ends with a complete row. A write error (disk full) cuts the file
    back to the last whole row and raises :class:`hil.errors.OutputError` naming the rows
    kept; :meth:`close` renames ``NAME.partial`` to ``NAME`` (``commit=True``, a clean or
    interrupted end) or leaves it (``commit=False``, the run failed).

    Floats are written with 6 significant digits; subnormal values (below 2.2e-308, noise
    of the integrator around zero) and -0.0 are written as 0.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        columns: Sequence[str] = TRACE_COLUMNS,
        *,
        flush_rows: int = 500,
    ) -> None:
        self.path = Path(path)
        self.columns = tuple(columns)
        self._out = SafeOutput(self.path, "trace")
        try:
            self._fh: IO[bytes] = open(self._out.write_path, "wb", buffering=0)
        except OSError as err:
            self._out.discard()
            raise ConfigError(f"trace: cannot write {self.path}: {io_error_text(err)}") from err
        self._buf = io.StringIO()
        self._w = csv.writer(self._buf)
        self._w.writerow(self.columns)
        self._pending = 0
        self._flush_rows = flush_rows
        self._good_bytes = 0
        self.rows = 0
        self.rows_on_disk = 0
        self.failed: OutputError | None = None

    def write(self, row: Sequence[float | int | str]) -> None:
        if self.failed is not None:
            raise self.failed
        self._w.writerow([_fmt(v) if isinstance(v, float) else v for v in row])
        self.rows += 1
        self._pending += 1
        if self._pending >= self._flush_rows:
            self.flush()

    def flush(self) -> None:
        """Write the buffered rows (whole rows only) to the file."""
        if self.failed is not None:
            raise self.failed
        data = self._buf.getvalue().encode("utf-8")
        self._buf.seek(0)
        self._buf.truncate()
        try:
            view = memoryview(data)
            while view:
                n = self._fh.write(view)
                if n is None or n <= 0:  # pragma: no cover - blocking file
                    raise OSError(errno.EIO, os.strerror(errno.EIO))
                view = view[n:]
        except OSError as err:
            self._cut_back()
            self.failed = self._out.failure(
                err,
                f"the header and {self.rows_on_disk} whole rows" if self._good_bytes else "nothing",
            )
            self._close_fh()
            self._out.abandon()
            raise self.failed from err
        self._good_bytes += len(data)
        self.rows_on_disk = self.rows
        self._pending = 0

    def _cut_back(self) -> None:
        """After a failed write: the file ends with the last whole row again."""
        if self._out.direct:
            return
        try:
            os.ftruncate(self._fh.fileno(), self._good_bytes)
        except OSError:
            pass  # the prefix before _good_bytes is intact; a torn tail stays behind it

    def _close_fh(self) -> None:
        try:
            self._fh.close()
        except OSError:
            pass

    def discard(self) -> None:
        """Close and remove the file (the run was refused before its first row)."""
        self._close_fh()
        self._out.discard()

    def close(self, *, commit: bool = True) -> None:
        """Write what is buffered, close, and rename to the final name (``commit``)."""
        if self._out.finished:
            return
        if commit and self.failed is None:
            try:
                self.flush()
            finally:
                if self.failed is None:
                    self._close_fh()
                    self._out.commit()
            return
        self._close_fh()
        self._out.abandon()


def _fmt(v: float) -> str:
    if v == 0.0 or abs(v) < sys.float_info.min:  # -0.0 and subnormals: 0
        return "0"
    return f"{v:.6g}"


#: frame-log writers by suffix (python-can's own classes; .mf4 needs asammdf)
def _writer_class(suffix: str) -> Any:
    classes = {
        ".asc": "ASCWriter",
        ".blf": "BLFWriter",
        ".log": "CanutilsLogWriter",
        ".csv": "CSVWriter",
        ".trc": "TRCWriter",
        ".mf4": "MF4Writer",
        ".txt": "Printer",
        ".db": "SqliteWriter",
    }
    name = classes.get(suffix)
    return None if name is None else getattr(can, name, None)


class SafeFrameLog(can.Listener):
    """A python-can frame-log writer on ``NAME.partial``, renamed to ``NAME`` on a clean stop.

    A write error (disk full) stops the logging, keeps the partial file as the writer left it
    and raises :class:`hil.errors.OutputError` from :meth:`on_message_received` (the run
    stops and reports it) or from :meth:`stop`.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        suffix = self.path.suffix.lower()
        cls = _writer_class(suffix)
        if cls is None:
            raise ConfigError(
                f"frame log {path}: unknown log format {suffix!r} (use .asc, .blf or .log)"
            )
        self._out = SafeOutput(self.path, "frame log")
        try:
            self._writer = cls(str(self._out.write_path))
        except ImportError as err:
            self._out.discard()
            raise ConfigError(f"frame log {path}: format {suffix} needs {err.name or err}") from err
        except (OSError, ValueError) as err:
            self._out.discard()
            why = io_error_text(err) if isinstance(err, OSError) else str(err)
            raise ConfigError(f"frame log: cannot write {path}: {why}") from err
        self.frames = 0
        self.failed: OutputError | None = None

    def on_message_received(self, msg: can.Message) -> None:
        if self.failed is not None:
            raise self.failed
        try:
            self._writer.on_message_received(msg)
        except OSError as err:
            self._fail(err)
        self.frames += 1

    def _fail(self, err: OSError) -> None:
        try:
            self._writer.stop()
        except (OSError, ValueError):
            pass
        self.failed = self._out.failure(err, f"the first frames (up to {self.frames}) as written")
        self._out.abandon()
        raise self.failed from err

    def discard(self) -> None:
        """Stop the writer and remove the file (the run was refused before its first frame)."""
        try:
            self._writer.stop()
        except (OSError, ValueError):
            pass
        self._out.discard()

    def stop(self, *, commit: bool = True) -> None:
        if self._out.finished:
            return
        try:
            self._writer.stop()
        except OSError as err:
            self._fail(err)
        if commit:
            self._out.commit()
        else:
            self._out.abandon()


def check_frame_log(path: str | os.PathLike[str], option: str = "--can-log") -> None:
    """Refuse, before anything is opened, a frame log whose format is unknown or whose
    writer's library is missing (``.mf4`` needs asammdf).

    Raises
    ------
    ConfigError
        One line naming the option, the file and what is missing.
    """

    p = Path(path)
    if _is_device(p):
        return  # /dev/null etc.: any writer, the suffix says nothing
    suffix = p.suffix.lower()
    if _writer_class(suffix) is None:
        raise ConfigError(
            f"{option} {path}: unknown log format {suffix!r} (use .asc, .blf or .log)"
        )
    if suffix == ".mf4":
        from hil.io.mdf import check_mdf_output

        check_mdf_output(path, option)


def _is_device(p: Path) -> bool:
    import stat

    try:
        return not stat.S_ISREG(p.stat().st_mode) and not stat.S_ISDIR(p.stat().st_mode)
    except OSError:
        return False


def open_frame_log(path: str | os.PathLike[str], *, metadata: dict[str, str] | None = None) -> Any:
    """A python-can writer chosen by suffix (``.asc``, ``.blf``, ``.log``, ``.csv``...),
    written safely (:class:`SafeFrameLog`). ``.mf4`` is python-can's MF4 writer (the ``mdf``
    extra, asammdf) with the run's ``metadata`` in the file header and the contract DBC
    attached (:mod:`hil.io.mdf`); it is written when the run ends."""
    from hil.io import mdf

    if mdf.is_mdf_path(path):
        return mdf.MdfFrameLog(path, metadata=metadata)
    return SafeFrameLog(path)


def open_trace(path: str | os.PathLike[str], *, metadata: dict[str, str] | None = None) -> Any:
    """The trace writer the suffix asks for: ``.mf4`` MDF4 channels with units, else CSV."""
    from hil.io import mdf

    if mdf.is_mdf_path(path):
        return mdf.MdfTraceWriter(path, TRACE_SPEC, metadata=metadata, value_texts=value_texts())
    return TraceWriter(path)


def value_texts(spec: Sequence[TraceColumn] = TRACE_SPEC) -> dict[str, dict[int, str]]:
    """Column -> {value: name} from the contract's value tables (columns with one)."""
    import dbc

    signals = {s.name: s for m in dbc.load_contract().database.messages for s in m.signals}
    out: dict[str, dict[int, str]] = {}
    for c in spec:
        sig = signals.get(c.value_table) if c.value_table else None
        if sig is not None and sig.choices:
            out[c.name] = {int(k): str(v) for k, v in sig.choices.items()}
    return out
