"""Regeneration under braking and boost at high load: signs, limits, switches.

These pin the pedal-map regeneration and the fixed boost with the energy management off
(``regen_blended=False, soc_window_enabled=False``); the blended regeneration and the SOC
window are tested in test_ecu_energy.py.
"""

from __future__ import annotations

import math

import pytest

from ecu_sim import ControllerParams, Mode, initial_state, step

DT_S = 0.01
RPM = math.pi / 30.0


#: the functions without the energy management (ecu_sim.energy)
LEGACY = {"regen_blended": False, "soc_window_enabled": False}


def settle(make_inputs, p=None, n=20, **overrides):
    p = p or ControllerParams(**LEGACY)
    state, out = initial_state(), None
    for _ in range(n):
        state, out = step(state, make_inputs(**overrides), DT_S, p)
    return out


BRAKE = {"brake_switch": True, "throttle_pct": 0.0, "accel_pedal_pct": 0.0, "ice_torque_nm": -15.0}


@pytest.mark.parametrize("pedal, expected", [(10.0, -40.0 / 3), (30.0, -40.0), (80.0, -40.0)])
def test_regen_is_negative_and_follows_pedal(make_inputs, pedal, expected):
    out = settle(make_inputs, brake_pedal_pct=pedal, **BRAKE)
    assert out.mode == Mode.REGEN
    assert out.torque_cmd_nm == pytest.approx(expected)


def test_regen_within_envelope_above_base_speed(make_inputs):
    # 150 km/h in 5th: motor 4004 rpm, envelope 10 kW / 419 rad/s = 23.8 Nm < 40 Nm regen
    out = settle(make_inputs, gear=5, speed_kmh=150.0, brake_pedal_pct=50.0, **BRAKE)
    envelope = 10_000.0 / (4004.4 * RPM)
    assert out.mode == Mode.REGEN
    assert out.torque_cmd_nm == pytest.approx(-envelope, rel=1e-3)


def test_regen_within_charge_limit(make_inputs):
    out = settle(make_inputs, brake_pedal_pct=50.0, charge_limit_kw=2.0, **BRAKE)
    bound = 2000.0 / (0.9 * 1601.75 * RPM)  # P_el = |T w| eta <= 2 kW: 13.2 Nm
    assert out.torque_cmd_nm == pytest.approx(-bound, rel=1e-3)


def test_no_regen_at_full_battery_or_low_speed_or_disabled(make_inputs):
    assert settle(make_inputs, brake_pedal_pct=50.0, soc_pct=95.0, **BRAKE).torque_cmd_nm == 0
    assert settle(
        make_inputs, speed_kmh=4.0, brake_pedal_pct=50.0, **BRAKE
    ).torque_cmd_nm == pytest.approx(0.0, abs=1e-9)
    p = ControllerParams(regen_enabled=False, **LEGACY)
    out = settle(make_inputs, p, brake_pedal_pct=50.0, **BRAKE)
    assert out.mode == Mode.DAMPING and out.torque_cmd_nm == pytest.approx(0.0, abs=1e-9)


def test_regen_fades_out_towards_standstill(make_inputs):
    # fade: 0 at 5 km/h, full from 10 km/h
    out = settle(make_inputs, gear=1, speed_kmh=7.5, brake_pedal_pct=50.0, **BRAKE)
    assert out.torque_cmd_nm == pytest.approx(-20.0)


HIGH_LOAD = {"throttle_pct": 95.0, "accel_pedal_pct": 95.0, "ice_torque_nm": 140.0}


def test_boost_at_high_throttle(make_inputs):
    out = settle(make_inputs, **HIGH_LOAD)
    assert out.mode == Mode.BOOST and out.torque_cmd_nm == pytest.approx(54.0)
    out = settle(make_inputs, gear=4, speed_kmh=120.0, **HIGH_LOAD)  # 3204 rpm: power-limited
    assert out.torque_cmd_nm == pytest.approx(10_000.0 / (3204.0 * RPM), rel=1e-3)


def test_boost_needs_charge_and_can_be_disabled(make_inputs):
    assert settle(make_inputs, soc_pct=30.0, **HIGH_LOAD).mode == Mode.DAMPING
    out = settle(make_inputs, ControllerParams(boost_enabled=False, **LEGACY), **HIGH_LOAD)
    assert out.mode == Mode.DAMPING and out.torque_cmd_nm == pytest.approx(0.0, abs=1e-9)
    assert settle(make_inputs, throttle_pct=85.0).mode == Mode.DAMPING


def test_boost_within_discharge_limit(make_inputs):
    out = settle(make_inputs, discharge_limit_kw=3.0, **HIGH_LOAD)
    assert out.torque_cmd_nm == pytest.approx(3000.0 * 0.9 / (1601.75 * RPM), rel=1e-3)
    assert out.torque_avail_nm == pytest.approx(out.torque_cmd_nm)
