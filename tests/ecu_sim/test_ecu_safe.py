"""Safe reaction: timeouts (ages as data, no sleeping), E2E errors, implausible inputs,
bounded ramp to zero, fault reporting, recovery after N valid steps and not before."""

from __future__ import annotations

import math
from dataclasses import fields, replace

import pytest

from ecu_sim import ControllerInputs, ControllerParams, Fault, Mode, fault_bit, initial_state, step
from ecu_sim.controller import ControllerState

DT_S = 0.01
P = ControllerParams()
TIMEOUTS = {
    "engine": (Fault.TIMEOUT_EMS, P.timeout_engine_s),
    "transmission": (Fault.TIMEOUT_TCU, P.timeout_transmission_s),
    "vehicle": (Fault.TIMEOUT_VCU, P.timeout_vehicle_s),
    "inverter": (Fault.TIMEOUT_INV, P.timeout_inverter_s),
    "battery": (Fault.TIMEOUT_BMS, P.timeout_battery_s),
}


def boosting(make_inputs) -> tuple[ControllerState, ControllerInputs]:
    """Run into BOOST at full torque (throttle 95 %, 3rd gear, 60 km/h)."""
    u = make_inputs(3, 60.0, throttle_pct=95.0, accel_pedal_pct=95.0, ice_torque_nm=140.0)
    state = initial_state()
    for _ in range(20):
        state, out = step(state, u, DT_S, P)
    assert out.mode == Mode.BOOST and out.torque_cmd_nm == pytest.approx(54.0)
    return state, u


def run(state, u, n):
    outs = []
    for _ in range(n):
        state, out = step(state, u, DT_S, P)
        outs.append(out)
    return state, outs


def assert_safe_ramp(outs, expected_fault: Fault) -> None:
    """Torque falls monotonically to zero within safe_ramp_time_s, then SAFE, disabled."""
    bound_steps = math.ceil(P.safe_ramp_time_s / DT_S - 1e-9)
    torques = [o.torque_cmd_nm for o in outs]
    assert all(b <= a + 1e-12 for a, b in zip([54.0] + torques, torques))
    zero_at = torques.index(0.0)
    # From 54 Nm the ramp takes the whole bound; a hard limit may only shorten it.
    assert zero_at <= bound_steps - 1
    assert all(o.mode == Mode.SAFE_RAMP and o.enable for o in outs[:zero_at])
    assert all(o.mode == Mode.SAFE and not o.enable and o.safe_state for o in outs[zero_at:])
    for o in outs:
        assert o.safe_state
        assert o.fault_word & fault_bit(expected_fault)
        assert o.active_fault == expected_fault
        assert o.torque_avail_nm == 0.0


@pytest.mark.parametrize("group", list(TIMEOUTS))
def test_timeout_ramps_to_zero_within_bound_and_reports(make_inputs, group):
    fault, timeout_s = TIMEOUTS[group]
    state, u = boosting(make_inputs)
    # Just within the timeout: nothing happens.
    state, outs = run(state, replace(u, ages_s={**u.ages_s, group: timeout_s}), 3)
    assert all(o.mode == Mode.BOOST and o.fault_word == 0 for o in outs)
    stale = replace(u, ages_s={**u.ages_s, group: timeout_s + 0.001})
    state, outs = run(state, stale, 20)
    assert_safe_ramp(outs, fault)
    assert [o.torque_cmd_nm for o in outs].index(0.0) == 9  # 54 Nm at 540 Nm/s: 10 steps
    assert outs[-1].fault_word == fault_bit(fault)


def test_recovery_after_n_valid_steps_and_not_before(make_inputs):
    n = P.recovery_valid_steps
    state, u = boosting(make_inputs)
    stale = replace(u, ages_s={**u.ages_s, "inverter": 1.0})
    state, outs = run(state, stale, 15)
    assert outs[-1].mode == Mode.SAFE
    # n - 1 valid steps, one more fault, n - 1 valid steps: still SAFE throughout.
    state, outs = run(state, u, n - 1)
    assert all(o.mode == Mode.SAFE and o.torque_cmd_nm == 0.0 for o in outs)
    # While recovering, the root cause stays reported although the timeout is gone.
    assert outs[-1].active_fault == Fault.TIMEOUT_INV
    assert outs[-1].fault_word == fault_bit(Fault.TIMEOUT_INV)
    state, outs = run(state, stale, 1)
    assert outs[0].mode == Mode.SAFE
    state, outs = run(state, u, n - 1)
    assert all(o.mode == Mode.SAFE for o in outs)
    # The n-th consecutive valid step recovers, to STANDBY, with the faults cleared.
    state, outs = run(state, u, 1)
    assert outs[0].mode == Mode.STANDBY and not outs[0].safe_state
    assert outs[0].fault_word == 0 and outs[0].active_fault == Fault.NONE
    assert outs[0].torque_cmd_nm == 0.0 and outs[0].enable
    # Then normal operation, ramping in at the normal rate.
    state, outs = run(state, u, 2)
    assert outs[-1].mode == Mode.BOOST
    assert outs[-1].torque_cmd_nm == pytest.approx(2 * P.torque_ramp_rate_nm_s * DT_S)


@pytest.mark.parametrize(
    "field_name, fault",
    [
        ("e2e_errors", Fault.E2E_CRC),
        ("e2e_counter_errors", Fault.E2E_COUNTER),
        ("bad_frames", Fault.BAD_FRAME),
    ],
)
def test_e2e_error_goes_safe(make_inputs, field_name, fault):
    state, u = boosting(make_inputs)
    state, outs = run(state, replace(u, **{field_name: frozenset({"transmission"})}), 1)
    state, more = run(state, u, 15)  # the error was a single frame: fault latched anyway
    assert outs[0].mode == Mode.SAFE_RAMP and outs[0].active_fault == fault
    assert more[8].mode == Mode.SAFE and more[8].fault_word == fault_bit(fault)
    assert more[8].active_fault == fault  # root cause while recovering


FLOAT_FIELDS = [f.name for f in fields(ControllerInputs) if f.type in ("float", float)]


@pytest.mark.parametrize("name", FLOAT_FIELDS)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_goes_safe_without_exception(make_inputs, name, bad):
    state, u = boosting(make_inputs)
    state, outs = run(state, replace(u, **{name: bad}), 15)
    assert_safe_ramp(outs, Fault.IMPLAUSIBLE_INPUT)


@pytest.mark.parametrize(
    "name, bad",
    [
        ("vehicle_speed_kmh", 10**400),  # an int no float holds
        ("soc_pct", 10**400),
        ("gear_selected", 10**400),
        ("engine_speed_rpm", "1500"),  # not a number
        ("shift_phase", 2.5),  # not a code
    ],
)
def test_odd_typed_input_goes_safe_without_exception(make_inputs, name, bad):
    state, u = boosting(make_inputs)
    state, outs = run(state, replace(u, **{name: bad}), 15)
    assert_safe_ramp(outs, Fault.IMPLAUSIBLE_INPUT)


@pytest.mark.parametrize(
    "overrides",
    [
        {"gear_selected": 15},
        {"gear_selected": 9},
        {"gear_target": 11},
        {"clutch_position_pct": 120.0},
        {"clutch_position_pct": -1.0},
        {"shift_phase": 7},
        {"clutch_state": 3},
        {"inverter_state": 9},
        {"soc_pct": 101.0},
        {"vehicle_speed_kmh": -5.0},
        {"engine_speed_rpm": 9000.0},
        {"discharge_limit_kw": -1.0},
    ],
    ids=lambda o: "-".join(f"{k}={v}" for k, v in o.items()),
)
def test_implausible_input_goes_safe(make_inputs, overrides):
    state, u = boosting(make_inputs)
    state, outs = run(state, replace(u, **overrides), 15)
    assert_safe_ramp(outs, Fault.IMPLAUSIBLE_INPUT)


@pytest.mark.parametrize(
    "overrides",
    [
        {"motor_speed_rpm": 2500.0},  # 60 km/h is 1602 rpm: 900 rpm off
        {"motor_speed_rpm": 0.0},  # stuck speed sensor at 60 km/h
        {"vehicle_speed_kmh": 20.0},  # 540 rpm expected, 1602 rpm seen
    ],
    ids=lambda o: "-".join(f"{k}={v}" for k, v in o.items()),
)
def test_speed_mismatch_debounced_then_safe(make_inputs, overrides):
    """The speed cross-check is debounced (driveline wind-up is not a fault); a sustained
    mismatch goes safe like any implausible input, debounce_steps later."""
    n = P.speed_mismatch_debounce_steps
    state, u = boosting(make_inputs)
    state, outs = run(state, replace(u, **overrides), n - 1)
    assert all(o.fault_word == 0 and o.mode == Mode.BOOST for o in outs)
    state, outs = run(state, replace(u, **overrides), 15)
    assert_safe_ramp(outs, Fault.IMPLAUSIBLE_INPUT)


def test_motor_speed_within_tolerance_is_plausible(make_inputs):
    state, u = boosting(make_inputs)
    state, outs = run(state, replace(u, motor_speed_rpm=1601.6 + 290.0), 3)
    assert all(o.fault_word == 0 and o.mode == Mode.BOOST for o in outs)


def test_startup_without_frames_is_safe_then_recovers(make_inputs):
    u = make_inputs(3, 60.0)
    never = replace(u, ages_s={})
    state, outs = run(initial_state(), never, 5)
    assert all(o.mode == Mode.SAFE and not o.enable for o in outs)  # torque already 0
    all_timeouts = sum(fault_bit(f) for f, _ in TIMEOUTS.values())
    assert outs[-1].fault_word == all_timeouts
    assert outs[-1].active_fault == Fault.TIMEOUT_EMS
    state, outs = run(state, u, P.recovery_valid_steps + 1)
    assert outs[P.recovery_valid_steps - 1].mode == Mode.STANDBY
    assert outs[-1].mode == Mode.DAMPING


def test_safe_ramp_from_negative_torque(make_inputs):
    u = make_inputs(
        3, 60.0, brake_switch=True, brake_pedal_pct=50.0, throttle_pct=0.0, ice_torque_nm=-10.0
    )
    state, outs = run(initial_state(), u, 10)
    # blended regeneration: 50 % pedal asks 2750 Nm at the wheels, the envelope gives 54 Nm
    assert outs[-1].mode == Mode.REGEN and outs[-1].torque_cmd_nm == pytest.approx(-54.0)
    state, outs = run(state, replace(u, e2e_errors=frozenset({"vehicle"})), 10)
    torques = [o.torque_cmd_nm for o in outs]
    assert all(-54.0 <= a <= b <= 0.0 for a, b in zip([-54.0] + torques, torques))
    assert torques[8] != 0.0 and torques[9] == 0.0  # 54 Nm at 540 Nm/s: 10 steps
    assert outs[9].mode == Mode.SAFE


def test_invalid_dt_is_a_programming_error(make_inputs):
    for dt in (0.0, -0.01, math.nan, math.inf):
        with pytest.raises(ValueError, match="dt_s"):
            step(initial_state(), make_inputs(), dt, P)
