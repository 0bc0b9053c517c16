"""Signal traces (CSV, one column per named signal) and frame logs (python-can writers)."""

from __future__ import annotations

import csv
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, NamedTuple, Protocol

import can

from hil.errors import ConfigError

__all__ = [
    "TRACE_COLUMNS",
    "TRACE_SPEC",
    "TRACE_UNITS",
    "TraceColumn",
    "TraceRow",
    "TraceSink",
    "TraceWriter",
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

    def close(self) -> None: ...


class TraceWriter:
    """CSV trace with a header row; rows are flushed every ``flush_rows`` and on close."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        columns: Sequence[str] = TRACE_COLUMNS,
        *,
        flush_rows: int = 500,
    ) -> None:
        self.path = Path(path)
        self.columns = tuple(columns)
        try:
            self._fh: IO[str] = open(self.path, "w", newline="", encoding="utf-8")
        except OSError as err:
            raise ConfigError(f"trace: cannot write {self.path}: {err.strerror}") from err
        self._w = csv.writer(self._fh)
        self._w.writerow(self.columns)
        self._pending = 0
        self._flush_rows = flush_rows
        self.rows = 0

    def write(self, row: Sequence[float | int | str]) -> None:
        self._w.writerow([f"{v:.6g}" if isinstance(v, float) else v for v in row])
        self.rows += 1
        self._pending += 1
        if self._pending >= self._flush_rows:
            self._fh.flush()
            self._pending = 0

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.flush()
            self._fh.close()


def open_frame_log(path: str | os.PathLike[str], *, metadata: dict[str, str] | None = None) -> Any:
    """A python-can writer chosen by suffix (``.asc``, ``.blf``, ``.log``, ``.mf4``...).

    ``.mf4`` is python-can's MF4 writer (needs the ``mdf`` extra, asammdf) with the run's
    ``metadata`` in the file header and the contract DBC attached (:mod:`hil.io.mdf`).
    """
    from hil.io import mdf

    if mdf.is_mdf_path(path):
        return mdf.MdfFrameLog(path, metadata=metadata)
    try:
        return can.Logger(str(path))
    except ValueError as err:
        raise ConfigError(f"frame log {path}: {err}") from err
    except OSError as err:
        raise ConfigError(f"frame log: cannot write {path}: {err.strerror}") from err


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
