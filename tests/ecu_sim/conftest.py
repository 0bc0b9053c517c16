"""Shared builders for the motor-controller tests: consistent nominal inputs."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import pytest

from ecu_sim import ClutchState, ControllerInputs, InverterState, ShiftPhase

# The car, from the stated numbers (not from ControllerParams): r_w, i_f, i_t.
WHEEL_RADIUS_M = 0.312
FINAL_DRIVE = 3.14
GEAR_RATIOS = (3.45, 2.05, 1.45, 1.08, 0.853)
GROUPS = ("engine", "transmission", "vehicle", "inverter", "battery")
FRESH = {g: 0.0 for g in GROUPS}


def motor_rpm_at(speed_kmh: float) -> float:
    """Motor (output-shaft) speed in rpm at a vehicle speed: v / r_w * i_f."""
    return speed_kmh / 3.6 / WHEEL_RADIUS_M * FINAL_DRIVE * 30.0 / math.pi


def soc_on_target(speed_kmh: float) -> float:
    """The SOC window's target at a speed with the default calibration, 60 % less 3 points
    at 120 km/h in proportion to v^2: steady driving with the SOC on target asks no assist
    and no charge of the motor."""
    return 60.0 - 3.0 * (speed_kmh / 120.0) ** 2


def nominal_inputs(gear: int = 3, speed_kmh: float = 60.0, **overrides: Any) -> ControllerInputs:
    """Steady driving in ``gear`` at ``speed_kmh``, clutch locked, all frames fresh."""
    motor_rpm = motor_rpm_at(speed_kmh)
    ratio = GEAR_RATIOS[gear - 1] if 1 <= gear <= 5 else 1.0
    base = ControllerInputs(
        clutch_position_pct=0.0,
        gear_selected=gear,
        gear_target=gear,
        shift_in_progress=False,
        shift_phase=ShiftPhase.IDLE,
        clutch_state=ClutchState.LOCKED,
        engine_speed_rpm=max(800.0, motor_rpm * ratio),
        ice_torque_nm=40.0,
        throttle_pct=20.0,
        idle_active=False,
        motor_speed_rpm=motor_rpm,
        motor_torque_nm=0.0,
        inverter_state=InverterState.RUNNING,
        vehicle_speed_kmh=speed_kmh,
        accel_pedal_pct=20.0,
        brake_pedal_pct=0.0,
        brake_switch=False,
        motor_enable=True,
        battery_voltage_v=96.0,
        battery_current_a=0.0,
        soc_pct=soc_on_target(speed_kmh),
        discharge_limit_kw=20.0,
        charge_limit_kw=20.0,
        ages_s=FRESH,
    )
    return replace(base, **overrides)


@pytest.fixture
def make_inputs() -> Callable[..., ControllerInputs]:
    """Builder of consistent nominal inputs: ``make_inputs(gear, speed_kmh, **overrides)``."""
    return nominal_inputs
