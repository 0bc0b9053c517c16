"""The bench's vocabulary: one name per quantity, shared with ``--trace`` and mapping files.

Four families, one namespace:

* **inputs** a test sets (:meth:`Bench.set <hil.bench.Bench.set>`, ``ramp``): the driver's
  pedals and gear request, the road grade, the battery's state of charge;
* **trace columns** (:data:`hil.io.trace.TRACE_COLUMNS`): the plant's state, read only;
* **wire quantities**: the contract's quantities (:func:`dbc.mapped.quantities
  .quantity_catalogue`, the names of a mapping file). Those the bench sends can be
  overridden on the wire (``override``/``release``); those it receives are read only;
* ``MESSAGE.SIGNAL``: a signal of the last decoded frame of a message, read only.

A name may be in several families (``accel_pedal_pct`` is an input and a wire quantity of
``VCU_Vehicle``; ``set`` moves the pedal, ``override`` changes only what the frame says).
Unknown names get the closest known ones (:func:`difflib.get_close_matches`).
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

from dbc.mapped.quantities import Direction, QuantitySpec, quantity_catalogue
from dbc.records import FieldKind, McuStatus
from hil.errors import ConfigError
from hil.io.trace import TRACE_COLUMNS, TRACE_UNITS

__all__ = [
    "BENCH_COLUMNS",
    "INPUTS",
    "RECEIVED",
    "RECORDED_COLUMNS",
    "RECORDED_UNITS",
    "Input",
    "InputKind",
    "QuantityError",
    "Received",
    "did_you_mean",
    "known_names",
]


class QuantityError(ConfigError):
    """A stimulus or a read names an unknown quantity, or a value it cannot take.

    Raised before anything is sent; the message is one line naming the quantity and why.
    """


class InputKind(StrEnum):
    """What an input acts on."""

    DRIVER = "driver"  # the driver's command (pedals, gear request)
    ROAD = "road"  # the road (grade)
    PLANT = "plant"  # the plant's state (battery state of charge)


@dataclass(frozen=True)
class Input:
    """One input a test can set or ramp: unit and the range it accepts."""

    name: str
    kind: InputKind
    unit: str
    minimum: float
    maximum: float
    integer: bool
    description: str


#: The inputs a test sets (the names are also bench trace columns).
INPUTS: dict[str, Input] = {
    i.name: i
    for i in (
        Input("accel_pedal_pct", InputKind.DRIVER, "%", 0.0, 100.0, False, "accelerator pedal"),
        Input("brake_pedal_pct", InputKind.DRIVER, "%", 0.0, 100.0, False, "brake pedal"),
        Input("gear_request", InputKind.DRIVER, "-", 0.0, 5.0, True, "gear the driver asks for"),
        Input("road_grade_pct", InputKind.ROAD, "%", -30.0, 30.0, False, "road grade, uphill > 0"),
        Input("soc_pct", InputKind.PLANT, "%", 0.0, 100.0, False, "battery state of charge"),
    )
}


@dataclass(frozen=True)
class Received:
    """A quantity the bench receives from the controller under test (read only)."""

    name: str
    message: str
    field: str
    unit: str


def _received() -> dict[str, Received]:
    out = {
        q.name: Received(q.name, q.record.MESSAGE, q.field, q.unit)
        for q in quantity_catalogue().values()
        if q.direction is Direction.RX
    }
    status = McuStatus.MESSAGE
    for name, field, unit in (
        ("mcu_safe_state", "safe_state", "-"),
        ("mcu_active_fault", "active_fault", "-"),
        ("mcu_torque_avail_nm", "torque_avail_nm", "Nm"),
        ("mcu_fill_active", "fill_active", "-"),
        ("mcu_antijerk_active", "anti_jerk_active", "-"),
    ):
        out[name] = Received(name, status, field, unit)
    return out


#: Quantities received from the controller: the torque command and its status message.
RECEIVED: dict[str, Received] = _received()

#: Columns the bench records per tick after :data:`~hil.io.trace.TRACE_COLUMNS`.
BENCH_COLUMNS: tuple[str, ...] = (
    "accel_pedal_pct",
    "brake_pedal_pct",
    "gear_request",
    "road_grade_pct",
    "torque_cmd_nm",
    "mcu_safe_state",
)

#: Every column of the bench's trace and :meth:`Bench.history` (numbers, one row per tick).
RECORDED_COLUMNS: tuple[str, ...] = TRACE_COLUMNS + BENCH_COLUMNS

#: Units of the recorded columns.
RECORDED_UNITS: dict[str, str] = TRACE_UNITS | {
    "accel_pedal_pct": "%",
    "brake_pedal_pct": "%",
    "gear_request": "-",
    "road_grade_pct": "%",
    "torque_cmd_nm": "Nm",
    "mcu_safe_state": "-",
}


def wire_quantities(direction: Direction) -> dict[str, QuantitySpec]:
    """The contract's quantities of one direction, by name."""
    return {n: q for n, q in quantity_catalogue().items() if q.direction is direction}


def known_names(extra: Iterable[str] = ()) -> tuple[str, ...]:
    """Every name the bench knows (inputs, columns, wire quantities, ``extra``)."""
    names = set(INPUTS) | set(RECORDED_COLUMNS) | set(quantity_catalogue()) | set(RECEIVED)
    return tuple(sorted(names | set(extra)))


def did_you_mean(name: str, candidates: Iterable[str]) -> str:
    """``"; did you mean a, b?"`` for the closest candidates, or ``""``."""
    close = difflib.get_close_matches(name, list(candidates), n=3, cutoff=0.6)
    return f"; did you mean {', '.join(close)}?" if close else ""


def unknown(name: str, action: str, candidates: Iterable[str]) -> QuantityError:
    return QuantityError(
        f"{action}: unknown quantity {name!r}{did_you_mean(name, candidates)} "
        "(names: hil.bench.known_names(), the --trace columns and the contract's quantities)"
    )


def check_number(
    action: str, name: str, value: Any, lo: float, hi: float, unit: str, integer: bool
) -> float:
    """``value`` as a float in ``[lo, hi]`` (an integer if ``integer``), or a QuantityError."""
    if isinstance(value, bool):
        value = int(value)
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise QuantityError(f"{action}: {name} = {value!r} is not a number") from None
    u = f" {unit}" if unit and unit != "-" else ""
    if not math.isfinite(v) or not lo <= v <= hi:
        raise QuantityError(f"{action}: {name} = {value!r}{u} outside its range {lo:g}..{hi:g}{u}")
    if integer and v != int(v):
        raise QuantityError(f"{action}: {name} = {value!r} must be an integer ({lo:g}..{hi:g})")
    return v


def wire_value(action: str, q: QuantitySpec, value: Any, lo: float, hi: float) -> Any:
    """``value`` checked against the quantity's range and typed as its record field."""
    if q.kind is FieldKind.BOOL:
        if value not in (0, 1, True, False):
            raise QuantityError(f"{action}: {q.name} = {value!r} is a flag: give 0/1 or a bool")
        return bool(value)
    if q.kind is FieldKind.ENUM and q.enum is not None:
        try:
            member = q.enum(int(value))
        except (TypeError, ValueError):
            members = ", ".join(f"{m.name}={int(m)}" for m in q.enum)
            raise QuantityError(
                f"{action}: {q.name} = {value!r} is not a {q.enum.__name__} ({members})"
            ) from None
        return member
    v = check_number(action, q.name, value, lo, hi, q.unit, q.kind is FieldKind.INT)
    return int(v) if q.kind is FieldKind.INT else v
