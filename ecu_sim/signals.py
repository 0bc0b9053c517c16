"""Typed signals of the motor-controller core: enums, inputs and outputs.

Enum values are the DBC's value tables (``dbc/mhev.dbc``: ``MCU_Mode``, ``MCU_ActiveFault``,
``TCU_ShiftPhase``, ``TCU_GearSelected``, ``TCU_ClutchState``, ``INV_State``); keep them exact.
Inputs are in engineering units, as decoded; freshness arrives as data (ages, E2E results),
so the core never needs a clock.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from enum import IntEnum

__all__ = [
    "SOURCE_GROUPS",
    "ClutchState",
    "ControllerInputs",
    "ControllerOutputs",
    "Fault",
    "Gear",
    "InverterState",
    "LimitReason",
    "Mode",
    "ShiftPhase",
    "fault_bit",
]


class ShiftPhase(IntEnum):
    """TCU shift sequence (``TCU_ShiftPhase``)."""

    IDLE = 0
    CLUTCH_OPENING = 1
    GEAR_OUT = 2
    SYNCHRONISING = 3
    GEAR_IN = 4
    CLUTCH_CLOSING = 5


class ClutchState(IntEnum):
    """TCU clutch state (``TCU_ClutchState``)."""

    LOCKED = 0
    SLIPPING = 1
    OPEN = 2


class InverterState(IntEnum):
    """Inverter state (``INV_State``)."""

    OFF = 0
    READY = 1
    RUNNING = 2
    WATCHDOG_ZERO = 3
    FAULT = 4


class Gear(IntEnum):
    """Gear codes (``TCU_GearSelected`` / ``TCU_GearTarget``); 1..5 are the forward gears."""

    NEUTRAL = 0
    REVERSE = 6
    INVALID = 15


class Mode(IntEnum):
    """Controller mode (``MCU_Mode``)."""

    OFF = 0
    STANDBY = 1
    TORQUE_FILL = 2
    DAMPING = 3
    REGEN = 4
    BOOST = 5
    SAFE_RAMP = 6
    SAFE = 7


class Fault(IntEnum):
    """Fault codes (``MCU_ActiveFault``); ``fault_word`` bit ``i`` is ``Fault(i + 1)``."""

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


class LimitReason(IntEnum):
    """Which stage of the output chain last changed the torque demand (diagnostic)."""

    NONE = 0
    ENVELOPE = 1
    BATTERY_DISCHARGE = 2
    BATTERY_CHARGE = 3
    RATE = 4
    SAFE_RAMP = 5
    DISABLED = 6


#: Source groups of the inputs, one per sender, and the timeout fault of each.
SOURCE_GROUPS: Mapping[str, Fault] = {
    "engine": Fault.TIMEOUT_EMS,
    "transmission": Fault.TIMEOUT_TCU,
    "vehicle": Fault.TIMEOUT_VCU,
    "inverter": Fault.TIMEOUT_INV,
    "battery": Fault.TIMEOUT_BMS,
}


def fault_bit(fault: Fault) -> int:
    """Bit of ``fault`` in the fault word (bit ``i`` is ``Fault(i + 1)``; NONE has none)."""
    return 0 if fault == Fault.NONE else 1 << (int(fault) - 1)


@dataclass(frozen=True)
class ControllerInputs:
    """Everything the controller reads in one step, in engineering units.

    Attributes
    ----------
    clutch_position_pct, gear_selected, gear_target, shift_in_progress, shift_phase,
    clutch_state:
        ``TCU_ClutchGear``: release travel (0 % engaged, 100 % released), gear codes
        (0 N, 1..5, 6 R, 15 invalid), shift flag, phase (``ShiftPhase``), ``ClutchState``.
    engine_speed_rpm, ice_torque_nm, throttle_pct, idle_active:
        ``EMS_Engine``: speed, ICE load (estimated engine torque), throttle, idle flag.
    motor_speed_rpm, motor_torque_nm, inverter_state:
        ``INV_Motor``: speed (positive forward), actual torque, ``InverterState``.
    vehicle_speed_kmh, accel_pedal_pct, brake_pedal_pct, brake_switch, motor_enable:
        ``VCU_Vehicle``.
    battery_voltage_v, battery_current_a, soc_pct, discharge_limit_kw, charge_limit_kw:
        ``BMS_Status``; power limits are positive magnitudes.
    ages_s:
        Age in s of the last *valid* frame per source group (keys of ``SOURCE_GROUPS``); a
        missing group counts as never received.
    e2e_errors:
        Groups whose last frame failed E2E in this step (reported as ``Fault.E2E_CRC``).
    e2e_counter_errors:
        Groups whose alive counter was wrong in this step, where the node tells the two
        apart (``Fault.E2E_COUNTER``); default none.
    bad_frames:
        Groups whose frame could not be decoded in this step (wrong DLC, raw value out of
        range; ``Fault.BAD_FRAME``); default none.
    """

    clutch_position_pct: float
    gear_selected: int
    gear_target: int
    shift_in_progress: bool
    shift_phase: ShiftPhase
    clutch_state: ClutchState
    engine_speed_rpm: float
    ice_torque_nm: float
    throttle_pct: float
    idle_active: bool
    motor_speed_rpm: float
    motor_torque_nm: float
    inverter_state: InverterState
    vehicle_speed_kmh: float
    accel_pedal_pct: float
    brake_pedal_pct: float
    brake_switch: bool
    motor_enable: bool
    battery_voltage_v: float
    battery_current_a: float
    soc_pct: float
    discharge_limit_kw: float
    charge_limit_kw: float
    ages_s: Mapping[str, float]
    e2e_errors: frozenset[str] = frozenset()
    e2e_counter_errors: frozenset[str] = frozenset()
    bad_frames: frozenset[str] = frozenset()


@dataclass(frozen=True)
class ControllerOutputs:
    """What the controller commands and reports after one step.

    Attributes
    ----------
    torque_cmd_nm:
        Motor torque command (positive drives forward), after every limit (``MCU_TorqueCmd``).
    enable:
        Inverter enable (false in SAFE, and in OFF once the torque has ramped out).
    mode:
        ``Mode`` after this step.
    fault_word:
        Bit ``i`` = ``Fault(i + 1)`` detected in this step or latched since the safe state was
        entered (cleared on recovery).
    active_fault:
        Lowest-numbered fault detected in this step, else the root cause of the current safe
        state, else ``Fault.NONE``.
    torque_avail_nm:
        Positive torque the motor could deliver now (envelope and discharge limit), 0 in a
        safe state or when disabled.
    fill_active, antijerk_active, safe_state:
        Status flags (``MCU_Status``); ``safe_state`` in SAFE_RAMP and SAFE.
    fill_target_nm:
        Torque-fill target before the output limits (diagnostic).
    damping_nm:
        Anti-jerk damping torque added to the demand (diagnostic; 0 when inactive).
    demand_nm:
        Total demand before the output limits (diagnostic).
    limit_reason:
        Last output-chain stage that changed the demand (``LimitReason``).
    detected_fault_word:
        Faults detected in this step only (``fault_word`` without the latched ones); the
        DTC tests of the fault memory (``ecu_sim.dtc``) run on it.
    """

    torque_cmd_nm: float
    enable: bool
    mode: Mode
    fault_word: int
    active_fault: Fault
    torque_avail_nm: float
    fill_active: bool
    antijerk_active: bool
    safe_state: bool
    fill_target_nm: float = 0.0
    damping_nm: float = 0.0
    demand_nm: float = 0.0
    limit_reason: LimitReason = LimitReason.NONE
    detected_fault_word: int = 0
