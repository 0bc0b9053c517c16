"""Torque-hole fill during a scripted 2nd -> 3rd up-shift (paper section 3, Fig. 6).

The shift is scripted as a real TCU/EMS would send it: ICE 120 Nm in 2nd at 60 km/h, the
clutch ramps open while the EMS cuts the engine torque, neutral, synchronisation, 3rd in, the
clutch closes while the torque returns. The motor envelope is computed here from the stated
numbers (54 Nm to base speed, 10 kW above), independently of the controller's own code.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import pytest

from ecu_sim import (
    ControllerInputs,
    ControllerParams,
    Mode,
    ShiftPhase,
    initial_state,
    step,
)
from ecu_sim.fill import FillState, clutch_fraction, fill_step

DT_S = 0.01
PEAK_NM, POWER_W, ETA = 54.0, 10_000.0, 0.90


def envelope_nm(motor_rpm: float, discharge_kw: float) -> float:
    """Motor envelope at a speed from the stated numbers, and the battery discharge bound."""
    w = abs(motor_rpm) * math.pi / 30.0
    return min(PEAK_NM, POWER_W / w, discharge_kw * 1000.0 * ETA / w)


@dataclass(frozen=True)
class Sample:
    t_s: float
    phase: ShiftPhase
    clutch_pct: float
    torque_nm: float
    mode: Mode
    fill_active: bool
    envelope_nm: float


def scripted_shift(
    make_inputs: Callable[..., ControllerInputs],
    *,
    tcu_sends_phase: bool,
    speed_kmh: float = 60.0,
    old_gear: int = 2,
    new_gear: int = 3,
    ice_nm: float = 120.0,
    params: ControllerParams | None = None,
    **overrides: object,
) -> tuple[list[Sample], list[float]]:
    """Run the controller through a scripted up-shift; return samples and latched targets."""
    p = params or ControllerParams()
    steady = make_inputs(old_gear, speed_kmh, ice_torque_nm=ice_nm, throttle_pct=60.0, **overrides)
    new = make_inputs(new_gear, speed_kmh, **overrides)
    # (phase, duration s, clutch from->to %, gear, ICE torque from->to Nm)
    script = [
        (ShiftPhase.IDLE, 1.0, (0, 0), old_gear, (ice_nm, ice_nm)),
        (ShiftPhase.CLUTCH_OPENING, 0.15, (0, 100), old_gear, (ice_nm, 10.0)),
        (ShiftPhase.GEAR_OUT, 0.05, (100, 100), 0, (10.0, 0.0)),
        (ShiftPhase.SYNCHRONISING, 0.15, (100, 100), 0, (0.0, 0.0)),
        (ShiftPhase.GEAR_IN, 0.05, (100, 100), new_gear, (0.0, 10.0)),
        (ShiftPhase.CLUTCH_CLOSING, 0.25, (100, 0), new_gear, (10.0, ice_nm)),
        (ShiftPhase.IDLE, 1.0, (0, 0), new_gear, (ice_nm, ice_nm)),
    ]
    state, t = initial_state(), 0.0
    samples: list[Sample] = []
    latched: list[float] = []
    for phase, duration, (c0, c1), gear, (q0, q1) in script:
        n = round(duration / DT_S)
        for k in range(n):
            x = (k + 1) / n
            base = steady if gear == old_gear else new
            u = replace(
                base,
                clutch_position_pct=c0 + (c1 - c0) * x,
                gear_selected=gear,
                gear_target=new_gear if phase != ShiftPhase.IDLE else gear,
                shift_phase=phase if tcu_sends_phase else ShiftPhase.IDLE,
                shift_in_progress=tcu_sends_phase and phase != ShiftPhase.IDLE,
                ice_torque_nm=q0 + (q1 - q0) * x,
                engine_speed_rpm=steady.engine_speed_rpm
                if gear == old_gear
                else new.engine_speed_rpm,
            )
            state, out = step(state, u, DT_S, p)
            t += DT_S
            samples.append(
                Sample(
                    t,
                    phase,
                    u.clutch_position_pct,
                    out.torque_cmd_nm,
                    out.mode,
                    out.fill_active,
                    envelope_nm(u.motor_speed_rpm, u.discharge_limit_kw),
                )
            )
            latched.append(state.fill.latched_nm)
    return samples, latched


def open_samples(samples: list[Sample], p: ControllerParams) -> list[Sample]:
    """Samples while the clutch transmits nothing (travel at or beyond its open point)."""
    return [s for s in samples if s.clutch_pct >= p.clutch_open_pct]


@pytest.mark.parametrize("tcu_sends_phase", [True, False], ids=["tcu-phase", "clutch-only"])
def test_fill_reaches_80pct_of_envelope_while_clutch_open(make_inputs, tcu_sends_phase):
    p = ControllerParams()
    samples, _ = scripted_shift(make_inputs, tcu_sends_phase=tcu_sends_phase)
    opened = open_samples(samples, p)
    assert len(opened) >= 25  # 0.25 s or more of open clutch
    ratios = [s.torque_nm / s.envelope_nm for s in opened]
    # Latched 120 Nm x 2.05 = 246 Nm >> 54 Nm: the envelope is what limits the fill.
    assert min(ratios) >= 0.80, f"fill ratio min {min(ratios):.3f}"
    assert sum(ratios) / len(ratios) >= 0.95
    assert all(s.torque_nm <= s.envelope_nm + 1e-9 for s in samples)
    assert all(s.mode == Mode.TORQUE_FILL and s.fill_active for s in opened)


def test_latched_target_is_the_steady_pre_shift_torque(make_inputs):
    samples, latched = scripted_shift(make_inputs, tcu_sends_phase=False)
    first_shift = next(k for k, s in enumerate(samples) if s.phase != ShiftPhase.IDLE)
    # The ICE torque already falls during the first opening step: the latch must not see it.
    assert latched[first_shift] == pytest.approx(120.0 * 2.05, rel=1e-3)


def test_handback_is_smooth_and_complete(make_inputs):
    p = ControllerParams()
    samples, _ = scripted_shift(make_inputs, tcu_sends_phase=True)
    steps = [abs(b.torque_nm - a.torque_nm) for a, b in zip(samples, samples[1:])]
    assert max(steps) <= p.torque_ramp_rate_nm_s * DT_S + 1e-9
    closed_at = max(k for k, s in enumerate(samples) if s.phase == ShiftPhase.CLUTCH_CLOSING)
    after = samples[closed_at + 1 :]
    # Hand-back at 200 Nm/s: from 54 Nm to zero within 0.3 s, then no fill at all.
    settled = [s for s in after if s.t_s >= samples[closed_at].t_s + 0.3]
    assert settled and all(abs(s.torque_nm) < 1e-9 and not s.fill_active for s in settled)
    # Before the shift (steady, constant speed): no torque.
    before = [s for s in samples if s.t_s < 1.0]
    assert all(abs(s.torque_nm) < 1e-9 for s in before)


def test_fill_above_base_speed_is_power_limited(make_inputs):
    # 100 km/h: motor 2669 rpm > base speed 1768 rpm, so the envelope is 10 kW / omega.
    p = ControllerParams()
    samples, _ = scripted_shift(
        make_inputs, tcu_sends_phase=True, speed_kmh=100.0, old_gear=3, new_gear=4
    )
    opened = open_samples(samples, p)
    expected = POWER_W / (2669.0 * math.pi / 30.0)
    assert opened[0].envelope_nm == pytest.approx(expected, rel=2e-3)
    assert min(s.torque_nm / s.envelope_nm for s in opened) >= 0.80


def test_fill_respects_battery_discharge_limit(make_inputs):
    p = ControllerParams()
    samples, _ = scripted_shift(make_inputs, tcu_sends_phase=True, discharge_limit_kw=5.0)
    opened = open_samples(samples, p)
    bound = 5000.0 * ETA / (1601.6 * math.pi / 30.0)  # 26.8 Nm at 60 km/h
    assert max(s.torque_nm for s in samples) <= bound + 1e-6
    assert min(s.torque_nm for s in opened) >= 0.80 * bound


def test_no_fill_when_motor_disabled(make_inputs):
    samples, _ = scripted_shift(make_inputs, tcu_sends_phase=True, motor_enable=False)
    assert all(s.torque_nm == 0.0 and not s.fill_active for s in samples)
    assert all(s.mode == Mode.OFF for s in samples)


def test_no_fill_when_function_disabled(make_inputs):
    p = ControllerParams(fill_enabled=False)
    samples, _ = scripted_shift(make_inputs, tcu_sends_phase=True, params=p)
    assert all(abs(s.torque_nm) < 1e-9 and not s.fill_active for s in samples)


def test_no_torque_at_standstill(make_inputs):
    # Clutch opening in 1st at 0.5 km/h (creeping to a stop): not a shift to fill.
    samples, _ = scripted_shift(
        make_inputs, tcu_sends_phase=True, speed_kmh=0.5, old_gear=1, new_gear=2
    )
    assert all(s.torque_nm == 0.0 for s in samples)


def test_no_torque_in_neutral_without_shift(make_inputs):
    state = initial_state()
    for _ in range(100):
        state, out = step(
            state,
            make_inputs(
                3, 60.0, gear_selected=0, gear_target=0, ice_torque_nm=0.0, throttle_pct=0.0
            ),
            DT_S,
            ControllerParams(),
        )
        assert out.torque_cmd_nm == 0.0
        assert out.mode == Mode.STANDBY
    # Clutch opened in neutral: still nothing (no gear was engaged before).
    for k in range(30):
        state, out = step(
            state,
            make_inputs(
                3, 60.0, gear_selected=0, gear_target=0, clutch_position_pct=min(100.0, 5.0 * k)
            ),
            DT_S,
            ControllerParams(),
        )
        assert out.torque_cmd_nm == 0.0


def test_braking_ends_the_fill(make_inputs):
    p = ControllerParams(regen_enabled=False)
    state = initial_state()
    for _ in range(100):
        state, out = step(state, make_inputs(2, 60.0, ice_torque_nm=120.0), DT_S, p)
    state, out = step(
        state, make_inputs(2, 60.0, ice_torque_nm=120.0, clutch_position_pct=30.0), DT_S, p
    )
    assert out.mode == Mode.TORQUE_FILL and out.torque_cmd_nm > 0.0
    state, out = step(
        state,
        make_inputs(2, 60.0, clutch_position_pct=60.0, brake_switch=True, brake_pedal_pct=20.0),
        DT_S,
        p,
    )
    assert out.mode != Mode.TORQUE_FILL and not out.fill_active
    assert out.fill_target_nm == 0.0


@pytest.mark.parametrize(
    "travel_pct, fraction",
    [
        (0.0, 1.0),
        (3.0, 1.0),
        (31.5, 0.5),
        (60.0, 0.0),
        (100.0, 0.0),
    ],
)
def test_clutch_characteristic(travel_pct, fraction):
    assert clutch_fraction(travel_pct, ControllerParams()) == pytest.approx(fraction)


def _latched_after_steady(make_inputs, p: ControllerParams, ice_nm: float, motor_nm: float):
    """Latched fill target of fill_step after 3 s steady in 2nd (ICE ``ice_nm``, the motor
    commanded ``motor_nm``; the 0.1 s low-pass settled to 4e-13), then one clutch-opening
    step."""
    state = FillState()
    steady = make_inputs(2, 30.0, ice_torque_nm=ice_nm, throttle_pct=30.0)
    for _ in range(300):
        state, _ = fill_step(state, steady, DT_S, p, motor_nm)
    state, result = fill_step(state, replace(steady, clutch_position_pct=30.0), DT_S, p, motor_nm)
    return state, result


@pytest.mark.parametrize(
    "ice_nm, motor_nm, holds_motor, expected_nm",
    [
        # WLTC 197 s: the engine on its idle governor, the motor regenerating against it
        (32.0, -54.0, True, 32.0 * 2.05 - 54.0),
        (32.0, -54.0, False, 32.0 * 2.05),
        # assisting: the assist is part of what the fill holds
        (60.0, 20.0, True, 60.0 * 2.05 + 20.0),
        (60.0, 20.0, False, 60.0 * 2.05),
        # engine drag and regeneration: nothing to fill (the fill never regenerates)
        (-13.0, -30.0, True, 0.0),
    ],
)
def test_latch_is_the_whole_output_shaft_torque(
    make_inputs, ice_nm, motor_nm, holds_motor, expected_nm
):
    p = ControllerParams(fill_holds_motor_torque=holds_motor)
    state, result = _latched_after_steady(make_inputs, p, ice_nm, motor_nm)
    assert state.shift_active
    assert state.latched_nm == pytest.approx(expected_nm, abs=1e-6)
    # clutch at 30 %: it still transmits f(30) = 30/57 of the engine's torque
    transmitted = ice_nm * 2.05 * (60.0 - 30.0) / 57.0
    assert result.transmitted_nm == pytest.approx(transmitted, rel=1e-9)
    assert result.target_nm == pytest.approx(max(0.0, expected_nm - transmitted), abs=1e-6)


def test_controller_latches_its_own_regeneration(make_inputs):
    """Through the controller: regenerating on the brake with the engine pushing, then the
    brake released as the clutch opens; the fill holds the net torque, not the engine's."""
    p = ControllerParams()
    state = initial_state()
    braking = make_inputs(2, 30.0, ice_torque_nm=32.0, brake_switch=True, brake_pedal_pct=10.0)
    for _ in range(300):
        state, out = step(state, braking, DT_S, p)
    regen_nm = out.torque_cmd_nm
    assert out.mode == Mode.REGEN and regen_nm < -20.0
    state, out = step(
        state,
        replace(braking, brake_switch=False, brake_pedal_pct=0.0, clutch_position_pct=30.0),
        DT_S,
        p,
    )
    assert state.fill.shift_active
    # the low-pass (tau 0.1 s) has settled on 32 x 2.05 + the steady regeneration
    assert state.fill.latched_nm == pytest.approx(max(0.0, 32.0 * 2.05 + regen_nm), abs=1e-6)


def test_latch_leaves_the_anti_jerk_torque_out(make_inputs):
    """Steady in 2nd with the engine speed (the anti-jerk's sensor) rippling at 5 Hz: the
    anti-jerk commands a damping torque of tens of Nm, which is no part of the torque the
    fill is to hold. The fill's pre-shift estimate with the anti-jerk on equals the one
    with it off within 1 Nm (with the damping in the latch they differed by its
    low-passed ripple)."""
    base = make_inputs(2, 30.0, ice_torque_nm=60.0, throttle_pct=30.0)
    n0 = base.engine_speed_rpm

    def run(antijerk: bool) -> tuple[list[float], list[float]]:
        p = ControllerParams(antijerk_enabled=antijerk)
        state, lp, damping = initial_state(), [], []
        for k in range(300):
            u = replace(base, engine_speed_rpm=n0 + 60.0 * math.sin(2 * math.pi * 5.0 * k * DT_S))
            state, out = step(state, u, DT_S, p)
            lp.append(state.fill.shaft_torque_lp_nm)
            damping.append(out.damping_nm)
        return lp[100:], damping[100:]

    lp_on, damping_on = run(True)
    lp_off, damping_off = run(False)
    assert max(abs(d) for d in damping_on) > 10.0 and max(abs(d) for d in damping_off) == 0.0
    assert max(abs(a - b) for a, b in zip(lp_on, lp_off)) < 1.0
