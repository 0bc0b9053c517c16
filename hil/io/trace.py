"""Signal traces (CSV, one column per named signal) and frame logs (python-can writers)."""

from __future__ import annotations

import csv
import os
from collections.abc import Sequence
from pathlib import Path
from typing import IO, NamedTuple

import can

from hil.errors import ConfigError

__all__ = [
    "TRACE_COLUMNS",
    "TRACE_DESCRIPTIONS",
    "TRACE_UNITS",
    "TraceRow",
    "TraceWriter",
    "open_frame_log",
]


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


#: Columns of the signal trace, in order: the fields of :class:`TraceRow`.
TRACE_COLUMNS: tuple[str, ...] = TraceRow._fields

#: Unit of each trace column ("-" for counts, enums and flags).
TRACE_UNITS: dict[str, str] = {
    "time_s": "s",
    "vehicle_speed_kmh": "km/h",
    "target_speed_kmh": "km/h",
    "engine_speed_rpm": "rpm",
    "motor_speed_rpm": "rpm",
    "gear": "-",
    "gear_target": "-",
    "shift_phase": "-",
    "clutch_position_pct": "%",
    "clutch_locked": "-",
    "throttle_pct": "%",
    "brake_pct": "%",
    "engine_torque_nm": "Nm",
    "motor_torque_cmd_nm": "Nm",
    "motor_torque_nm": "Nm",
    "output_shaft_torque_nm": "Nm",
    "gearbox_output_torque_nm": "Nm",
    "drive_shaft_torque_nm": "Nm",
    "soc_pct": "%",
    "battery_voltage_v": "V",
    "battery_current_a": "A",
    "fuel_g": "g",
    "distance_m": "m",
    "inverter_state": "-",
    "mcu_mode": "-",
    "mcu_fault_word": "-",
}

#: One line of description per trace column.
TRACE_DESCRIPTIONS: dict[str, str] = {
    "time_s": "simulated time",
    "vehicle_speed_kmh": "vehicle speed",
    "target_speed_kmh": "the cycle's target speed (0 off a cycle)",
    "engine_speed_rpm": "engine (flywheel) speed",
    "motor_speed_rpm": "motor speed",
    "gear": "gear engaged (0 neutral)",
    "gear_target": "gear the TCU is shifting to",
    "shift_phase": "TCU shift phase (dbc ShiftPhase)",
    "clutch_position_pct": "clutch actuator position (0 closed, 100 open)",
    "clutch_locked": "1 while the clutch sticks",
    "throttle_pct": "throttle (ICE load)",
    "brake_pct": "brake pedal",
    "engine_torque_nm": "engine torque",
    "motor_torque_cmd_nm": "motor torque command after the bench's watchdog",
    "motor_torque_nm": "motor torque delivered",
    "output_shaft_torque_nm": "output-shaft torque into the final drive",
    "gearbox_output_torque_nm": "gearbox output torque",
    "drive_shaft_torque_nm": "drive-shaft torque",
    "soc_pct": "battery state of charge",
    "battery_voltage_v": "battery terminal voltage",
    "battery_current_a": "battery current (discharge > 0)",
    "fuel_g": "fuel burnt since the start",
    "distance_m": "distance driven",
    "inverter_state": "inverter state (dbc InvState)",
    "mcu_mode": "motor-controller mode (dbc McuMode)",
    "mcu_fault_word": "motor-controller fault word (dbc McuFault bits)",
}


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


def open_frame_log(path: str | os.PathLike[str]) -> can.Listener:
    """A python-can writer chosen by suffix (``.asc``, ``.blf``, ``.log``, ``.csv``...)."""
    try:
        return can.Logger(str(path))
    except ValueError as err:
        raise ConfigError(f"frame log {path}: {err}") from err
    except OSError as err:
        raise ConfigError(f"frame log: cannot write {path}: {err.strerror}") from err
