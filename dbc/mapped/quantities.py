"""The bench's quantities: what a mapping file can bind, with units and physical ranges.

One entry per field of the contract's plant-side records (:mod:`dbc.records`) and of the
torque command the bench receives; units and physical ranges come from the shipped contract
``mhev.dbc``, so the catalogue follows the contract. :func:`record_from_values` builds a
contract record from decoded quantity values (defaults for what a mapping leaves out).
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum, IntEnum

from ..codec import raw_limits
from ..contract import load_contract
from ..records import (
    BmsStatus,
    ClutchState,
    EmsEngine,
    FieldKind,
    Gear,
    InvMotor,
    InvState,
    McuMode,
    Record,
    ShiftPhase,
    TcuClutchGear,
    TorqueCmd,
    VcuVehicle,
    bindings,
)

__all__ = ["Direction", "QuantitySpec", "quantity_catalogue", "record_from_values"]


class Direction(Enum):
    """Who sends a quantity."""

    TX = "tx"
    """The bench (plant side) sends it."""
    RX = "rx"
    """The bench receives it from the controller under test."""


@dataclass(frozen=True)
class QuantitySpec:
    """One bench quantity: what it is in the contract and what the bench needs of it."""

    name: str
    record: type[Record]
    field: str
    kind: FieldKind
    enum: type[IntEnum] | None
    direction: Direction
    unit: str
    """Unit in the contract ("rpm", "Nm", "%", ...); "" for flags, enums, counts."""
    minimum: float
    maximum: float
    """Physical range the bench produces (TX) or accepts (RX), from ``mhev.dbc``."""
    required: bool
    """A mapping must bind it or list it in ``[bench] not_mapped``."""
    emitted: frozenset[int]
    """Enum members the bench sends (TX enums): each must have a raw value."""
    default: object
    """Value a decoder uses when the mapping does not bind the quantity."""
    default_from: str | None = None
    """Unbound: take the value of this quantity instead of :attr:`default`."""

    def describe(self) -> str:
        unit = f", {self.unit}" if self.unit else ""
        return f"{self.record.MESSAGE}.{self.field}{unit}"


# name, record, field, required, default, emitted enum members (None: all)
_ROWS: tuple[tuple[str, type[Record], str, bool, object, tuple[IntEnum, ...] | None], ...] = (
    ("engine_speed_rpm", EmsEngine, "engine_speed_rpm", True, 0.0, None),
    ("ice_torque_nm", EmsEngine, "ice_torque_nm", True, 0.0, None),
    ("throttle_pct", EmsEngine, "throttle_pct", True, 0.0, None),
    ("idle_active", EmsEngine, "idle_active", False, False, None),
    ("fuel_cut", EmsEngine, "fuel_cut", False, False, None),
    ("clutch_position_pct", TcuClutchGear, "clutch_position_pct", True, 0.0, None),
    (
        "gear_selected",
        TcuClutchGear,
        "gear_selected",
        True,
        Gear.NEUTRAL,
        (Gear.NEUTRAL, Gear.GEAR_1, Gear.GEAR_2, Gear.GEAR_3, Gear.GEAR_4, Gear.GEAR_5),
    ),
    (
        "gear_target",
        TcuClutchGear,
        "gear_target",
        False,
        None,
        (Gear.NEUTRAL, Gear.GEAR_1, Gear.GEAR_2, Gear.GEAR_3, Gear.GEAR_4, Gear.GEAR_5),
    ),
    ("shift_in_progress", TcuClutchGear, "shift_in_progress", True, False, None),
    ("shift_phase", TcuClutchGear, "shift_phase", True, ShiftPhase.IDLE, None),
    ("clutch_state", TcuClutchGear, "clutch_state", False, ClutchState.LOCKED, None),
    ("vehicle_speed_kmh", VcuVehicle, "vehicle_speed_kmh", True, 0.0, None),
    ("accel_pedal_pct", VcuVehicle, "accel_pedal_pct", False, 0.0, None),
    ("brake_pedal_pct", VcuVehicle, "brake_pedal_pct", True, 0.0, None),
    ("brake_switch", VcuVehicle, "brake_switch", False, False, None),
    ("motor_enable", VcuVehicle, "motor_enable", False, True, None),
    ("motor_speed_rpm", InvMotor, "motor_speed_rpm", True, 0.0, None),
    ("motor_torque_nm", InvMotor, "motor_torque_nm", True, 0.0, None),
    (
        "inverter_state",
        InvMotor,
        "state",
        False,
        InvState.READY,
        (InvState.READY, InvState.RUNNING, InvState.WATCHDOG_ZERO),
    ),
    ("inverter_cmd_rejects", InvMotor, "cmd_rejects", False, 0, None),
    ("battery_voltage_v", BmsStatus, "voltage_v", True, 0.0, None),
    ("battery_current_a", BmsStatus, "current_a", True, 0.0, None),
    ("soc_pct", BmsStatus, "soc_pct", True, 0.0, None),
    ("discharge_limit_kw", BmsStatus, "discharge_limit_kw", True, 0.0, None),
    ("charge_limit_kw", BmsStatus, "charge_limit_kw", True, 0.0, None),
    ("torque_cmd_nm", TorqueCmd, "torque_nm", True, 0.0, None),
    ("torque_enable", TorqueCmd, "enable", False, True, None),
    ("mcu_mode", TorqueCmd, "mode", False, McuMode.OFF, None),
)
_RX_RECORDS = (TorqueCmd,)


@functools.cache
def quantity_catalogue() -> dict[str, QuantitySpec]:
    """Every quantity a mapping can bind, by name (units and ranges from ``mhev.dbc``)."""
    contract = load_contract()
    out: dict[str, QuantitySpec] = {}
    for name, record, fname, required, default, emitted in _ROWS:
        binding = next(b for b in bindings(record) if b.field == fname)
        sig = contract.message(record.MESSAGE).get_signal_by_name(binding.signal)
        if binding.kind is FieldKind.BOOL:
            lo, hi = 0.0, 1.0
        elif binding.kind is FieldKind.ENUM:
            assert binding.enum is not None
            lo, hi = float(min(binding.enum)), float(max(binding.enum))
        else:
            lo, hi, _, _ = raw_limits(sig, contract.source, record.MESSAGE)
        members = frozenset(
            int(m) for m in (emitted if emitted is not None else binding.enum or ())
        )
        out[name] = QuantitySpec(
            name=name,
            record=record,
            field=fname,
            kind=binding.kind,
            enum=binding.enum,
            direction=Direction.RX if record in _RX_RECORDS else Direction.TX,
            unit=(sig.unit or "") if binding.kind in (FieldKind.FLOAT, FieldKind.INT) else "",
            minimum=lo,
            maximum=hi,
            required=required,
            emitted=members,
            default=default,
            default_from="gear_selected" if name == "gear_target" else None,
        )
    return out


def record_from_values(record: type[Record], values: Mapping[str, object]) -> Record:
    """A contract record from quantity values; quantities not in `values` take their default.

    Parameters
    ----------
    record : type
        Record class, e.g. :class:`dbc.TorqueCmd`.
    values : Mapping[str, object]
        Quantity name -> value (numbers, bools, enum members or their integer values).

    Returns
    -------
    Record
        The record; enum fields are converted to their IntEnum.
    """
    fields: dict[str, object] = {}
    for q in quantity_catalogue().values():
        if q.record is not record:
            continue
        if q.name in values:
            v = values[q.name]
        elif q.default_from is not None and q.default_from in values:
            v = values[q.default_from]
        else:
            v = q.default
        if q.kind is FieldKind.ENUM and q.enum is not None:
            v = q.enum(int(v))  # type: ignore[call-overload]
        elif q.kind is FieldKind.BOOL:
            v = bool(v)
        elif q.kind is FieldKind.INT:
            v = int(v)  # type: ignore[call-overload]
        else:
            v = float(v)  # type: ignore[arg-type]
        fields[q.field] = v
    return record(**fields)  # type: ignore[arg-type]
