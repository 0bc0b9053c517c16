"""Input diagnostics: timeouts, end-to-end protection, plausibility.

Freshness is data: each source group carries the age of its last valid frame, and the node
reports which groups failed E2E in this step. Every check is a plain comparison on the inputs,
so a test sets an age to 0.2 s instead of sleeping for it. NaN or infinite values never raise:
they fail the plausibility check.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Iterable
from dataclasses import dataclass

from ecu_sim.params import RPM_TO_RAD_S, ControllerParams
from ecu_sim.signals import SOURCE_GROUPS, ControllerInputs, Fault, fault_bit

__all__ = ["FaultReport", "as_code", "detect_faults", "lowest_fault"]

#: Float fields that must be finite.
_FLOAT_FIELDS: tuple[str, ...] = (
    "clutch_position_pct",
    "engine_speed_rpm",
    "ice_torque_nm",
    "throttle_pct",
    "motor_speed_rpm",
    "motor_torque_nm",
    "vehicle_speed_kmh",
    "accel_pedal_pct",
    "brake_pedal_pct",
    "battery_voltage_v",
    "battery_current_a",
    "soc_pct",
    "discharge_limit_kw",
    "charge_limit_kw",
)
_PERCENT_FIELDS: tuple[str, ...] = (
    "clutch_position_pct",
    "throttle_pct",
    "accel_pedal_pct",
    "brake_pedal_pct",
    "soc_pct",
)
#: Allowed codes of the enumerated inputs (DBC value tables; gear target 15 = no target).
_CODES: dict[str, frozenset[int]] = {
    "gear_selected": frozenset(range(7)),
    "gear_target": frozenset(range(7)) | {15},
    "shift_phase": frozenset(range(6)),
    "clutch_state": frozenset(range(3)),
    "inverter_state": frozenset(range(5)),
}


@dataclass(frozen=True)
class FaultReport:
    """Faults detected in one step.

    Attributes
    ----------
    word:
        Fault word, bit ``i`` = ``Fault(i + 1)``.
    implausible:
        Names of the failed plausibility checks (empty when none), for logs.
    """

    word: int
    implausible: tuple[str, ...] = ()

    @property
    def any(self) -> bool:
        """True when any fault was detected."""
        return self.word != 0


def as_code(value: object) -> int | None:
    """Integer code of an enumerated input, or None when it is not an integral number."""
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    if not math.isfinite(number) or not number.is_integer():
        return None
    return int(number)


def _finite(value: object) -> bool:
    try:
        return math.isfinite(value)  # type: ignore[arg-type]
    except (TypeError, OverflowError):  # not a number; an int beyond any float
        return False


def lowest_fault(word: int) -> Fault:
    """Lowest-numbered fault set in ``word`` (``Fault.NONE`` for 0)."""
    if not word:  # every step without a fault: no walk through the enum
        return Fault.NONE
    for fault in Fault:
        if fault != Fault.NONE and word & fault_bit(fault):
            return fault
    return Fault.NONE


_float_values = operator.attrgetter(*_FLOAT_FIELDS)
_code_values = operator.attrgetter(*_CODES)


def _all_finite(values: tuple[object, ...]) -> bool:
    """True only if every value is a finite number (a quick pass for the usual case: a sum
    with an inf or NaN in it is not finite; anything else goes to the per-field check)."""
    try:
        return math.isfinite(sum(values))  # type: ignore[arg-type]
    except (TypeError, OverflowError):
        return False


def _timeout_word(inputs: ControllerInputs, p: ControllerParams) -> int:
    word = 0
    for group, fault in SOURCE_GROUPS.items():
        limit_s: float = getattr(p, f"timeout_{group}_s")
        age = inputs.ages_s.get(group, math.inf)  # never received: timed out
        if not (_finite(age) and 0.0 <= age <= limit_s):
            word |= fault_bit(fault)
    return word


def _implausible(inputs: ControllerInputs, p: ControllerParams) -> tuple[str, ...]:
    floats = _float_values(inputs)
    failed = (
        []
        if _all_finite(floats)
        else [name for name, v in zip(_FLOAT_FIELDS, floats) if not _finite(v)]
    )
    failed += [
        name
        for (name, allowed), v in zip(_CODES.items(), _code_values(inputs))
        if (int(v) if isinstance(v, int) else as_code(v)) not in allowed  # enums: int
    ]
    if failed:
        # Range checks below need finite numbers and valid codes.
        return tuple(failed)
    u = inputs
    ranges: Iterable[tuple[str, float, float, float]] = (
        *((name, getattr(u, name), 0.0, 100.0) for name in _PERCENT_FIELDS),
        ("engine_speed_rpm", u.engine_speed_rpm, 0.0, p.max_engine_speed_rpm),
        ("ice_torque_nm", u.ice_torque_nm, p.ice_torque_min_nm, p.ice_torque_max_nm),
        (
            "motor_speed_rpm",
            u.motor_speed_rpm,
            -p.max_abs_motor_speed_rpm,
            p.max_abs_motor_speed_rpm,
        ),
        (
            "motor_torque_nm",
            u.motor_torque_nm,
            -p.max_abs_motor_torque_nm,
            p.max_abs_motor_torque_nm,
        ),
        ("vehicle_speed_kmh", u.vehicle_speed_kmh, 0.0, p.max_vehicle_speed_kmh),
        ("battery_voltage_v", u.battery_voltage_v, 0.0, p.max_battery_voltage_v),
        (
            "battery_current_a",
            u.battery_current_a,
            -p.max_abs_battery_current_a,
            p.max_abs_battery_current_a,
        ),
        ("discharge_limit_kw", u.discharge_limit_kw, 0.0, p.max_power_limit_kw),
        ("charge_limit_kw", u.charge_limit_kw, 0.0, p.max_power_limit_kw),
    )
    failed = [name for name, value, lo, hi in ranges if not lo <= value <= hi]
    # The motor is permanently geared to the wheels: its speed follows the vehicle speed.
    expected_rpm = p.motor_speed_from_vehicle_rad_s(u.vehicle_speed_kmh) / RPM_TO_RAD_S
    tolerance_rpm = max(p.speed_mismatch_tol_rpm, p.speed_mismatch_tol_frac * expected_rpm)
    if abs(abs(u.motor_speed_rpm) - expected_rpm) > tolerance_rpm:
        failed.append("motor_speed_vs_vehicle_speed")
    return tuple(failed)


def detect_faults(inputs: ControllerInputs, p: ControllerParams) -> FaultReport:
    """All faults of one step: timeouts per group, E2E, bad frames, implausible inputs.

    Parameters
    ----------
    inputs:
        This step's inputs (any values; nothing here raises on NaN, inf or odd codes).
    p:
        Calibration (timeouts, plausibility ranges, speed-mismatch tolerance).

    Returns
    -------
    FaultReport
        Fault word and the names of the failed plausibility checks.
    """
    word = _timeout_word(inputs, p)
    if inputs.e2e_errors:
        word |= fault_bit(Fault.E2E_CRC)
    if inputs.e2e_counter_errors:
        word |= fault_bit(Fault.E2E_COUNTER)
    if inputs.bad_frames:
        word |= fault_bit(Fault.BAD_FRAME)
    implausible = _implausible(inputs, p)
    if implausible:
        word |= fault_bit(Fault.IMPLAUSIBLE_INPUT)
    return FaultReport(word, implausible)
