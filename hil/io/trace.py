"""Signal traces (CSV, one column per named signal) and frame logs (python-can writers)."""

from __future__ import annotations

import csv
import os
from collections.abc import Sequence
from pathlib import Path
from typing import IO

import can

from hil.errors import ConfigError

__all__ = ["TRACE_COLUMNS", "TraceWriter", "open_frame_log"]

#: Columns of the signal trace, in order.
TRACE_COLUMNS: tuple[str, ...] = (
    "time_s",
    "vehicle_speed_kmh",
    "target_speed_kmh",
    "engine_speed_rpm",
    "motor_speed_rpm",
    "gear",
    "gear_target",
    "shift_phase",
    "clutch_position_pct",
    "clutch_locked",
    "throttle_pct",
    "brake_pct",
    "engine_torque_nm",
    "motor_torque_cmd_nm",
    "motor_torque_nm",
    "output_shaft_torque_nm",
    "gearbox_output_torque_nm",
    "drive_shaft_torque_nm",
    "soc_pct",
    "battery_voltage_v",
    "battery_current_a",
    "fuel_g",
    "distance_m",
    "inverter_state",
    "mcu_mode",
    "mcu_fault_word",
)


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
