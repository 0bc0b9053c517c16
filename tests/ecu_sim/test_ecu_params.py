"""ControllerParams: defaults from the car, validation naming the field and range."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from ecu_sim import ControllerParams


def test_defaults_are_the_car():
    p = ControllerParams()
    assert p.gear_ratios == (3.45, 2.05, 1.45, 1.08, 0.853)
    assert p.final_drive_ratio == 3.14 and p.wheel_radius_m == 0.312
    assert p.motor_peak_torque_nm == 54.0 and p.motor_max_power_w == 10_000.0
    # base speed 10 kW / 54 Nm = 185 rad/s = 1768 rpm
    assert p.base_speed_rad_s == pytest.approx(185.19, abs=0.01)
    assert p.base_speed_rad_s * 30 / math.pi == pytest.approx(1768.4, abs=0.1)
    # the safe ramp takes any admissible torque to zero within the bound
    assert p.motor_peak_torque_nm / p.safe_ramp_rate_nm_s == pytest.approx(p.safe_ramp_time_s)
    assert p.ratio(2) == 2.05 and p.ratio(0) == 0.0 and p.ratio(6) == 0.0
    assert p.motor_speed_from_vehicle_rad_s(60.0) == pytest.approx(167.735, abs=0.001)


@pytest.mark.parametrize(
    "name, bad",
    [
        ("motor_peak_torque_nm", 0.0),
        ("motor_peak_torque_nm", math.nan),
        ("motor_max_power_w", -1.0),
        ("safe_ramp_time_s", 0.0),
        ("safe_ramp_time_s", math.inf),
        ("torque_ramp_rate_nm_s", 0.0),
        ("recovery_valid_steps", 0),
        ("recovery_valid_steps", 2.5),
        ("timeout_engine_s", 0.0),
        ("motor_efficiency", 1.2),
        ("clutch_open_pct", 120.0),
        ("regen_max_soc_pct", 101.0),
        ("antijerk_lowpass_tau_s", -0.1),
        ("wheel_radius_m", "0.3"),
    ],
)
def test_out_of_range_names_field_and_range(name, bad):
    with pytest.raises(ValueError, match=rf"ControllerParams\.{name} = .*(range|must be)"):
        replace(ControllerParams(), **{name: bad})


@pytest.mark.parametrize(
    "overrides, names",
    [
        ({"clutch_touch_pct": 10.0, "shift_detect_clutch_pct": 5.0}, "clutch_touch_pct"),
        ({"shift_detect_clutch_pct": 70.0}, "shift_detect_clutch_pct"),
        ({"regen_min_speed_kmh": 20.0}, "regen_min_speed_kmh"),
        ({"motor_max_speed_rpm": 9000.0}, "motor_max_speed_rpm"),
    ],
)
def test_cross_field_rules(overrides, names):
    with pytest.raises(ValueError, match=names):
        replace(ControllerParams(), **overrides)


@pytest.mark.parametrize(
    "overrides, names",
    [
        ({"gear_ratios": (3.45, 2.05)}, "gear_ratios"),
        ({"gear_ratios": (3.45, 2.05, 0.0, 1.08, 0.853)}, r"gear_ratios\[2\]"),
        ({"antijerk_gain_nms_rad": (1.0,) * 4}, "antijerk_gain_nms_rad"),
        ({"antijerk_gain_nms_rad": (1.0, 1.0, -1.0, 1.0, 1.0)}, r"antijerk_gain_nms_rad\[2\]"),
        ({"regen_enabled": 1}, "regen_enabled"),
    ],
)
def test_tables_and_switches(overrides, names):
    with pytest.raises(ValueError, match=names):
        replace(ControllerParams(), **overrides)
