"""Energy management of the motor controller (ecu_sim.energy): blended regeneration and the
SOC window, each switchable."""

from __future__ import annotations

import math

import pytest

from ecu_sim import ControllerParams, Mode, initial_state, step
from ecu_sim.energy import blended_regen_nm, regen_budget, soc_target_pct, soc_traction_nm

DT_S = 0.01
RPM = math.pi / 30.0
P = ControllerParams()
BRAKE = {"brake_switch": True, "throttle_pct": 0.0, "accel_pedal_pct": 0.0, "ice_torque_nm": -15.0}


def settle(make_inputs, p=P, n=20, **overrides):
    state, out = initial_state(), None
    for _ in range(n):
        state, out = step(state, make_inputs(**overrides), DT_S, p)
    return out


@pytest.mark.parametrize("pedal", [2.5, 5.0, 8.0])
def test_blended_regen_takes_the_brake_request_up_to_the_envelope(make_inputs, pedal):
    """Light braking (the cycle driver's 2-10 %): the motor takes the whole request,
    ``pedal * 55 Nm / 3.14``, until the 54 Nm envelope binds (at 3.08 %)."""
    out = settle(make_inputs, brake_pedal_pct=pedal, **BRAKE)
    want = min(54.0, pedal * 55.0 / 3.14)
    assert out.mode == Mode.REGEN
    assert out.torque_cmd_nm == pytest.approx(-want, rel=1e-9)


def test_blended_regen_in_neutral_too(make_inputs):
    """P3: the motor is on the output shaft, so it regenerates with the gearbox in neutral."""
    out = settle(make_inputs, gear=0, gear_selected=0, brake_pedal_pct=2.0, **BRAKE)
    assert out.mode == Mode.REGEN and out.torque_cmd_nm == pytest.approx(-2.0 * 55.0 / 3.14)


def test_regen_budget_fades_near_the_top_of_the_soc_window():
    assert regen_budget(60.0, P) == 1.0
    assert regen_budget(85.0, P) == 1.0
    assert regen_budget(87.5, P) == pytest.approx(0.5)
    assert regen_budget(90.0, P) == 0.0
    off = ControllerParams(soc_window_enabled=False)
    assert regen_budget(89.0, off) == 1.0 and regen_budget(90.0, off) == 0.0


def test_blended_regen_request_fades_with_speed_and_soc(make_inputs):
    u = make_inputs(speed_kmh=7.5, brake_pedal_pct=2.0, soc_pct=87.5, **BRAKE)
    assert blended_regen_nm(u, P) == pytest.approx(-2.0 * 55.0 / 3.14 * 0.5 * 0.5)


#: SOC window of the defaults: target 60 %, dead band 0.5, full torque at 3 points off
W, B = P.soc_window_pct, P.soc_deadband_pct


@pytest.mark.parametrize(
    "soc, want",
    [
        (60.0, 0.0),
        (60.0 + B, 0.0),
        (60.0 + B + (W - B) / 2, P.assist_max_torque_nm / 2),
        (60.0 + W, P.assist_max_torque_nm),
        (75.0, P.assist_max_torque_nm),
        (60.0 - B - (W - B) / 4, -P.charge_max_torque_nm / 4),
        (60.0 - W, -P.charge_max_torque_nm),
        (40.0, -P.charge_max_torque_nm),
    ],
)
def test_soc_window_assists_above_and_charges_below_the_target(soc, want):
    from tests.ecu_sim.conftest import nominal_inputs

    # at standstill the target is soc_target_pct itself
    u = nominal_inputs(speed_kmh=0.0, soc_pct=soc)
    assert soc_traction_nm(u, P) == pytest.approx(want)


@pytest.mark.parametrize(
    "speed_kmh, drop_pct",
    [(0.0, 0.0), (60.0, 0.75), (-60.0, 0.75), (120.0, 3.0), (170.0, 3.0 * (170 / 120) ** 2)],
)
def test_soc_target_falls_with_the_kinetic_energy(speed_kmh, drop_pct):
    """``SOC_t(v) = 60 - 3 (v / 120 km/h)^2``: room for what the next stop regenerates."""
    assert soc_target_pct(speed_kmh, P) == pytest.approx(60.0 - drop_pct, abs=1e-12)
    off = ControllerParams(soc_target_drop_pct=0.0)
    assert soc_target_pct(speed_kmh, off) == 60.0


def test_soc_window_acts_around_the_speed_dependent_target():
    from tests.ecu_sim.conftest import nominal_inputs

    # SOC 60 % at 120 km/h is W above the 57 % target there: full assist, where at
    # standstill the same SOC is on target
    assert soc_traction_nm(nominal_inputs(speed_kmh=120.0, soc_pct=57.0 + W), P) == (
        pytest.approx(P.assist_max_torque_nm)
    )
    assert soc_traction_nm(nominal_inputs(speed_kmh=120.0, soc_pct=57.0), P) == 0.0
    off = ControllerParams(soc_target_drop_pct=0.0)
    assert soc_traction_nm(nominal_inputs(speed_kmh=120.0, soc_pct=60.0), off) == 0.0
    # a NaN speed (no vehicle frame) falls back to the standstill target, never NaN torque
    assert soc_traction_nm(nominal_inputs(speed_kmh=math.nan, soc_pct=60.0), P) == 0.0


def test_soc_window_in_traction_sets_boost_or_regen_mode(make_inputs):
    out = settle(make_inputs, soc_pct=65.0)
    assert out.mode == Mode.BOOST and out.torque_cmd_nm == pytest.approx(P.assist_max_torque_nm)
    out = settle(make_inputs, soc_pct=55.0)
    assert out.mode == Mode.REGEN and out.torque_cmd_nm == pytest.approx(-P.charge_max_torque_nm)
    # coasting (no accelerator) and within the dead band: no SOC torque
    assert settle(make_inputs, soc_pct=55.0, throttle_pct=0.0).torque_cmd_nm == pytest.approx(
        0.0, abs=1e-9
    )
    at_target = soc_target_pct(60.0, P)  # make_inputs drives at 60 km/h
    assert settle(make_inputs, soc_pct=at_target + B / 2).mode == Mode.DAMPING


def test_each_function_switches_off(make_inputs):
    off = ControllerParams(soc_window_enabled=False)
    assert settle(make_inputs, off, soc_pct=65.0).mode == Mode.DAMPING
    legacy = ControllerParams(regen_blended=False, soc_window_enabled=False)
    out = settle(make_inputs, legacy, brake_pedal_pct=3.0, **BRAKE)
    assert out.torque_cmd_nm == pytest.approx(-40.0 * 3.0 / 30.0)
