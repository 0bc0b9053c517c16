"""Property: for any input sequence (NaN, inf, out-of-range, odd codes included) ``step``
never raises, the command stays within the motor envelope at that speed (computed here from
the stated 54 Nm / 10 kW / 6000 rpm) and the battery limits, and it never grows or reverses
faster than the rate limit. Reductions may be faster only where a hard limit forces them."""

from __future__ import annotations

import math
from dataclasses import replace

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ecu_sim import (
    ClutchState,
    ControllerInputs,
    ControllerParams,
    ControllerState,
    InverterState,
    Mode,
    ShiftPhase,
    initial_state,
    step,
)

P = ControllerParams()
GROUPS = ("engine", "transmission", "vehicle", "inverter", "battery")
RPM = math.pi / 30.0


def envelope_nm(motor_rpm: float) -> float:
    """54 Nm to base speed, 10 kW above, nothing from 6000 rpm (stated numbers)."""
    w = abs(motor_rpm) * RPM
    if w >= 6000.0 * RPM:
        return 0.0
    return 54.0 if w == 0.0 else min(54.0, 10_000.0 / w)


def value(draw: st.DrawFn, garbage: bool, lo: float, hi: float) -> float:
    """A plausible value, or (in a garbage step, sometimes) anything a float can be."""
    if garbage and draw(st.integers(0, 3)) == 0:
        return draw(st.floats(allow_nan=True, allow_infinity=True))
    return draw(st.floats(lo, hi))


@st.composite
def inputs(draw: st.DrawFn, garbage_one_in: int) -> ControllerInputs:
    """One step's inputs: messy one step in ``garbage_one_in`` (never for 0), else plausible
    (so that every mode is reached)."""
    garbage = garbage_one_in > 0 and draw(st.integers(1, garbage_one_in)) == 1
    speed = value(draw, garbage, 0.0, 200.0)
    expected_rpm = speed / 3.6 / 0.312 * 3.14 * 30.0 / math.pi if math.isfinite(speed) else 0.0
    if garbage and draw(st.booleans()):
        motor_rpm = value(draw, garbage, -9000.0, 9000.0)
    else:
        motor_rpm = expected_rpm + draw(st.floats(-250.0, 250.0))
    codes = st.sampled_from([0, 1, 2, 3, 4, 5, 6, 15]) | st.integers(-3, 20)
    gear = draw(codes if garbage else st.integers(0, 5))
    phase = draw(st.integers(-1, 7) if garbage else st.just(0) | st.integers(0, 5))
    ages: dict[str, float] = {}
    for g in GROUPS:
        age = draw(
            st.floats(0.0, 0.2) | st.none() | st.floats(allow_nan=True)
            if garbage
            else st.floats(0.0, 0.04)
        )
        if age is not None:
            ages[g] = age
    groups = st.frozensets(st.sampled_from(GROUPS), max_size=2) if garbage else st.just(frozenset())
    pct = (0.0, 100.0)
    return ControllerInputs(
        clutch_position_pct=draw(st.just(0.0))
        if draw(st.booleans())
        else value(draw, garbage, *pct),
        gear_selected=gear,
        gear_target=draw(st.just(gear) | (codes if garbage else st.integers(0, 6))),
        shift_in_progress=draw(st.just(False) | st.booleans()),
        shift_phase=phase,  # type: ignore[arg-type]
        clutch_state=draw(st.integers(-1, 3) if garbage else st.integers(0, 2)),
        engine_speed_rpm=value(draw, garbage, 0.0, 7000.0),
        ice_torque_nm=value(draw, garbage, -50.0, 200.0),
        throttle_pct=value(draw, garbage, *pct),
        idle_active=draw(st.booleans()),
        motor_speed_rpm=motor_rpm,
        motor_torque_nm=value(draw, garbage, -60.0, 60.0),
        inverter_state=draw(st.integers(-1, 5) if garbage else st.just(2) | st.integers(0, 4)),
        vehicle_speed_kmh=speed,
        accel_pedal_pct=value(draw, garbage, *pct),
        brake_pedal_pct=draw(st.just(0.0)) if draw(st.booleans()) else value(draw, garbage, *pct),
        brake_switch=draw(st.booleans()),
        motor_enable=draw(st.integers(0, 9)) > 0,
        battery_voltage_v=value(draw, garbage, 0.0, 150.0),
        battery_current_a=value(draw, garbage, -300.0, 300.0),
        soc_pct=value(draw, garbage, *pct),
        discharge_limit_kw=value(draw, garbage, 0.0, 25.0),
        charge_limit_kw=value(draw, garbage, 0.0, 25.0),
        ages_s=ages,
        e2e_errors=draw(groups),
        e2e_counter_errors=draw(groups),
        bad_frames=draw(groups),
    )


@st.composite
def sequences(draw: st.DrawFn) -> list[ControllerInputs]:
    """Input sequences, clean or with messy steps now and then or often."""
    rate = draw(st.sampled_from([0, 0, 30, 8, 2]))
    return draw(st.lists(inputs(rate), min_size=10, max_size=30))


def battery_bounds_nm(u: ControllerInputs) -> tuple[float, float]:
    """T w <= P_dis eta (motoring), -T w <= P_chg / eta (generating); NaN limit: no bound."""
    w = u.motor_speed_rpm * RPM
    wf = max(abs(w), P.power_limit_speed_floor_rad_s)
    dis = math.inf if not math.isfinite(u.discharge_limit_kw) else max(0.0, u.discharge_limit_kw)
    chg = math.inf if not math.isfinite(u.charge_limit_kw) else max(0.0, u.charge_limit_kw)
    motoring, generating = dis * 1e3 * 0.9 / wf, chg * 1e3 / (0.9 * wf)
    return (-generating, motoring) if w >= 0.0 else (-motoring, generating)


def _warmed_up(**overrides: object) -> ControllerState:
    """State after 0.2 s of steady driving in 3rd at 60 km/h with the given inputs."""
    u = ControllerInputs(
        clutch_position_pct=0.0,
        gear_selected=3,
        gear_target=3,
        shift_in_progress=False,
        shift_phase=ShiftPhase.IDLE,
        clutch_state=ClutchState.LOCKED,
        engine_speed_rpm=2322.0,
        ice_torque_nm=140.0,
        throttle_pct=95.0,
        idle_active=False,
        motor_speed_rpm=1601.75,
        motor_torque_nm=0.0,
        inverter_state=InverterState.RUNNING,
        vehicle_speed_kmh=60.0,
        accel_pedal_pct=95.0,
        brake_pedal_pct=0.0,
        brake_switch=False,
        motor_enable=True,
        battery_voltage_v=96.0,
        battery_current_a=0.0,
        soc_pct=60.0,
        discharge_limit_kw=20.0,
        charge_limit_kw=20.0,
        ages_s={g: 0.0 for g in GROUPS},
    )
    u = replace(u, **overrides)  # type: ignore[arg-type]
    state = initial_state()
    for _ in range(20):
        state, _ = step(state, u, 0.01, P)
    return state


#: Start states: power-up, boosting at +54 Nm, regenerating at -54 Nm (blended regen: the
#: 60 % pedal asks 3300 Nm at the wheels, the motor envelope gives 54 Nm of it).
STARTS = (
    initial_state(),
    _warmed_up(),
    _warmed_up(throttle_pct=0.0, brake_switch=True, brake_pedal_pct=60.0),
)


def test_start_states():
    assert [s.mode for s in STARTS] == [Mode.OFF, Mode.BOOST, Mode.REGEN]
    assert [s.torque_cmd_nm for s in STARTS] == [0.0, 54.0, -54.0]


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    start=st.sampled_from(STARTS),
    seq=sequences(),
    dt_s=st.one_of(st.just(0.01), st.floats(0.001, 0.05)),
)
def test_step_never_raises_and_honours_limits(start, seq, dt_s):
    state = start
    prev = state.torque_cmd_nm
    tol = 1e-9
    for u in seq:
        state, out = step(state, u, dt_s, P)
        cmd = out.torque_cmd_nm
        assert math.isfinite(cmd)
        assert isinstance(out.mode, Mode) and out.fault_word >= 0
        if math.isfinite(u.motor_speed_rpm):
            assert abs(cmd) <= envelope_nm(u.motor_speed_rpm) + tol
            lo, hi = battery_bounds_nm(u)
            assert lo - tol <= cmd <= hi + tol
        else:
            assert abs(cmd) <= abs(prev) + tol  # unknown speed: only ever ramped down
        grows_or_reverses = abs(cmd) > abs(prev) or cmd * prev < 0.0
        if grows_or_reverses:
            assert abs(cmd - prev) <= P.max_rate_nm_s * dt_s + tol
        if out.mode == Mode.SAFE:
            assert cmd == 0.0 and not out.enable
        if out.fault_word:
            assert out.mode in (Mode.SAFE_RAMP, Mode.SAFE)
        prev = cmd
        assert state.torque_cmd_nm == cmd
