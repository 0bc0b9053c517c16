"""Typed records: one frozen dataclass per message, fields in engineering units.

Each field is bound to one DBC signal through its dataclass metadata (``signal``);
the E2E CRC and counter signals are not fields (the packer fills them in, the parser
checks them). The enums mirror the DBC value tables (``VAL_``) member for member; a
test and :func:`dbc.check.check_contract` compare them with the file.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Iterable
from dataclasses import dataclass
from enum import Enum, IntEnum
from typing import Any, ClassVar, TypeAlias

__all__ = [
    "RECORD_TYPES",
    "BmsStatus",
    "ClutchState",
    "EmsEngine",
    "FieldBinding",
    "FieldKind",
    "Gear",
    "InvMotor",
    "InvState",
    "McuFault",
    "McuMode",
    "McuStatus",
    "Record",
    "ShiftPhase",
    "SignalCodec",
    "TcuClutchGear",
    "TorqueCmd",
    "VcuVehicle",
    "bindings",
    "fault_word",
    "faults_in_word",
    "record_type",
]


# -- value tables ---------------------------------------------------------------------
class Gear(IntEnum):
    """``TCU_GearSelected`` / ``TCU_GearTarget``."""

    NEUTRAL = 0
    GEAR_1 = 1
    GEAR_2 = 2
    GEAR_3 = 3
    GEAR_4 = 4
    GEAR_5 = 5
    REVERSE = 6
    INVALID = 15


class McuMode(IntEnum):
    """``MCU_Mode``."""

    OFF = 0
    STANDBY = 1
    TORQUE_FILL = 2
    DAMPING = 3
    REGEN = 4
    BOOST = 5
    SAFE_RAMP = 6
    SAFE = 7


class ShiftPhase(IntEnum):
    """``TCU_ShiftPhase``."""

    IDLE = 0
    CLUTCH_OPENING = 1
    GEAR_OUT = 2
    SYNCHRONISING = 3
    GEAR_IN = 4
    CLUTCH_CLOSING = 5


class ClutchState(IntEnum):
    """``TCU_ClutchState``."""

    LOCKED = 0
    SLIPPING = 1
    OPEN = 2


class InvState(IntEnum):
    """``INV_State``."""

    OFF = 0
    READY = 1
    RUNNING = 2
    WATCHDOG_ZERO = 3
    FAULT = 4


class McuFault(IntEnum):
    """``MCU_ActiveFault``; fault code ``c >= 1`` is bit ``c - 1`` of ``MCU_FaultWord``."""

    NONE = 0
    TIMEOUT_EMS = 1
    TIMEOUT_TCU = 2
    TIMEOUT_VCU = 3
    TIMEOUT_INV = 4
    TIMEOUT_BMS = 5
    E2E_CRC = 6
    E2E_COUNTER = 7
    IMPLAUSIBLE_INPUT = 8
    BAD_FRAME = 9
    OVERTEMP_RESERVED = 10


def fault_word(faults: Iterable[McuFault]) -> int:
    """Pack active faults into ``MCU_FaultWord`` (bit ``c - 1`` for code ``c``).

    Parameters
    ----------
    faults : iterable of McuFault
        Active faults; ``McuFault.NONE`` contributes no bit.

    Returns
    -------
    int
        The fault word, 0..1023.
    """
    word = 0
    for fault in faults:
        code = McuFault(fault)
        if code is not McuFault.NONE:
            word |= 1 << (code - 1)
    return word


def faults_in_word(word: int) -> frozenset[McuFault]:
    """Active faults in a ``MCU_FaultWord`` (reserved bits 10..15 are ignored)."""
    return frozenset(f for f in McuFault if f is not McuFault.NONE and word >> (f - 1) & 1)


def _sig(signal: str) -> Any:
    """Bind a record field to a DBC signal (spelled as in the file)."""
    return dataclasses.field(metadata={"signal": signal})


# -- records --------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class TorqueCmd:
    """``MCU_TorqueCmd``: MCU -> INV torque command."""

    MESSAGE: ClassVar[str] = "MCU_TorqueCmd"
    torque_nm: float = _sig("MCU_TorqueCmd_Nm")
    """Requested motor torque, Nm; positive = motoring (forward), negative = regen."""
    enable: bool = _sig("MCU_TorqueEnable")
    """True: the inverter may apply the torque; False: zero torque."""
    mode: McuMode = _sig("MCU_Mode")
    """MCU operating mode."""


@dataclass(frozen=True, slots=True)
class McuStatus:
    """``MCU_Status``: MCU health and availability."""

    MESSAGE: ClassVar[str] = "MCU_Status"
    fault_word: int = _sig("MCU_FaultWord")
    """Active fault bits, see :func:`fault_word` / :attr:`faults`."""
    active_fault: McuFault = _sig("MCU_ActiveFault")
    """Highest-priority active fault."""
    torque_avail_nm: float = _sig("MCU_TorqueAvail_Nm")
    """Torque magnitude the MCU can deliver now, Nm, >= 0."""
    fill_active: bool = _sig("MCU_FillActive")
    """Torque fill during a shift is active."""
    anti_jerk_active: bool = _sig("MCU_AntiJerkActive")
    """Driveline damping is active."""
    safe_state: bool = _sig("MCU_SafeState")
    """MCU in SAFE_RAMP or SAFE."""

    @property
    def faults(self) -> frozenset[McuFault]:
        """Active faults decoded from :attr:`fault_word`."""
        return faults_in_word(self.fault_word)


@dataclass(frozen=True, slots=True)
class EmsEngine:
    """``EMS_Engine``: engine state."""

    MESSAGE: ClassVar[str] = "EMS_Engine"
    engine_speed_rpm: float = _sig("EMS_EngineSpeed_rpm")
    """Crankshaft speed, rpm, >= 0."""
    ice_torque_nm: float = _sig("EMS_IceTorque_Nm")
    """ICE load: estimated engine brake torque, Nm; negative = drag."""
    throttle_pct: float = _sig("EMS_Throttle_pct")
    """Throttle, %, 0 = closed."""
    idle_active: bool = _sig("EMS_IdleActive")
    """Idle speed control active."""
    fuel_cut: bool = _sig("EMS_FuelCut")
    """Fuel injection cut."""


@dataclass(frozen=True, slots=True)
class TcuClutchGear:
    """``TCU_ClutchGear``: clutch and gearbox state."""

    MESSAGE: ClassVar[str] = "TCU_ClutchGear"
    shift_phase: ShiftPhase = _sig("TCU_ShiftPhase")
    """Phase of the current shift."""
    clutch_position_pct: float = _sig("TCU_ClutchPosition_pct")
    """Clutch release travel, %, 0 = engaged, 100 = fully released."""
    gear_selected: Gear = _sig("TCU_GearSelected")
    """Gear engaged now."""
    gear_target: Gear = _sig("TCU_GearTarget")
    """Gear the shift is heading for."""
    shift_in_progress: bool = _sig("TCU_ShiftInProgress")
    """A shift is in progress."""
    clutch_state: ClutchState = _sig("TCU_ClutchState")
    """Locked, slipping or open."""


@dataclass(frozen=True, slots=True)
class VcuVehicle:
    """``VCU_Vehicle``: vehicle state and driver inputs."""

    MESSAGE: ClassVar[str] = "VCU_Vehicle"
    vehicle_speed_kmh: float = _sig("VCU_VehicleSpeed_kmh")
    """Vehicle speed magnitude, km/h."""
    accel_pedal_pct: float = _sig("VCU_AccelPedal_pct")
    """Accelerator pedal, %."""
    brake_pedal_pct: float = _sig("VCU_BrakePedal_pct")
    """Brake pedal, %."""
    brake_switch: bool = _sig("VCU_BrakeSwitch")
    """Brake light switch closed."""
    motor_enable: bool = _sig("VCU_MotorEnable")
    """Vehicle allows motor torque."""


@dataclass(frozen=True, slots=True)
class InvMotor:
    """``INV_Motor``: electric machine state."""

    MESSAGE: ClassVar[str] = "INV_Motor"
    motor_speed_rpm: float = _sig("INV_MotorSpeed_rpm")
    """Motor shaft speed, rpm; positive = forward."""
    motor_torque_nm: float = _sig("INV_MotorTorque_Nm")
    """Actual motor torque, Nm; positive = motoring."""
    state: InvState = _sig("INV_State")
    """Inverter state."""
    cmd_rejects: int = _sig("INV_CmdRejects")
    """Rejected torque commands, wrapping 255 -> 0."""


@dataclass(frozen=True, slots=True)
class BmsStatus:
    """``BMS_Status``: battery state and power limits."""

    MESSAGE: ClassVar[str] = "BMS_Status"
    voltage_v: float = _sig("BMS_Voltage_V")
    """Terminal voltage, V."""
    current_a: float = _sig("BMS_Current_A")
    """Terminal current, A; positive = discharge."""
    soc_pct: float = _sig("BMS_SOC_pct")
    """State of charge, %."""
    discharge_limit_kw: float = _sig("BMS_DischargeLimit_kW")
    """Discharge power limit, kW, >= 0."""
    charge_limit_kw: float = _sig("BMS_ChargeLimit_kW")
    """Charge power limit (magnitude), kW, >= 0."""


Record: TypeAlias = (
    TorqueCmd | McuStatus | EmsEngine | TcuClutchGear | VcuVehicle | InvMotor | BmsStatus
)
"""Any typed record."""

RECORD_TYPES: dict[str, type[Record]] = {
    cls.MESSAGE: cls
    for cls in (TorqueCmd, McuStatus, EmsEngine, TcuClutchGear, VcuVehicle, InvMotor, BmsStatus)
}
"""Message name (as in the DBC) -> record class."""


# -- field <-> signal binding ---------------------------------------------------------
class FieldKind(Enum):
    """How a field's value maps to the signal's raw integer."""

    FLOAT = "float"
    """Physical value, raw = round((value - offset) / factor)."""
    BOOL = "bool"
    """One-bit flag."""
    INT = "int"
    """Plain integer (count, bit field), factor 1."""
    ENUM = "enum"
    """IntEnum mirroring a value table."""


@dataclass(frozen=True, slots=True)
class FieldBinding:
    """One record field bound to one DBC signal."""

    field: str
    signal: str
    kind: FieldKind
    enum: type[IntEnum] | None = None


def _bind(record_cls: type[Record]) -> tuple[FieldBinding, ...]:
    hints = typing.get_type_hints(record_cls)
    result = []
    for f in dataclasses.fields(record_cls):
        hint = hints[f.name]
        if hint is bool:
            kind, enum = FieldKind.BOOL, None
        elif hint is float:
            kind, enum = FieldKind.FLOAT, None
        elif hint is int:
            kind, enum = FieldKind.INT, None
        elif isinstance(hint, type) and issubclass(hint, IntEnum):
            kind, enum = FieldKind.ENUM, hint
        else:  # pragma: no cover - programming error in this module
            raise TypeError(f"{record_cls.__name__}.{f.name}: unsupported type {hint!r}")
        result.append(FieldBinding(f.name, f.metadata["signal"], kind, enum))
    return tuple(result)


_BINDINGS: dict[type[Record], tuple[FieldBinding, ...]] = {
    cls: _bind(cls) for cls in RECORD_TYPES.values()
}


def bindings(record_cls: type[Record]) -> tuple[FieldBinding, ...]:
    """Field-to-signal bindings of a record class, in field order."""
    return _BINDINGS[record_cls]


def record_type(message_name: str) -> type[Record]:
    """The record class of `message_name`.

    Raises
    ------
    KeyError
        If the codec has no record for that message.
    """
    return RECORD_TYPES[message_name]


@dataclass(frozen=True, slots=True)
class SignalCodec:
    """One bound signal with its scaling and exact raw limits."""

    binding: FieldBinding
    factor: float
    offset: float
    minimum: float
    maximum: float
    raw_min: int
    raw_max: int
    allowed: frozenset[int] | None
    """For enum fields: values both in the IntEnum and in the DBC value table."""

    @property
    def name(self) -> str:
        """Signal name as in the DBC."""
        return self.binding.signal
