"""Rev-matched down-shifts: TCU sequence, EMS speed control, and the jolt they remove."""

from __future__ import annotations

import dataclasses
from dataclasses import replace

import numpy as np
import pytest

import hil.restbus.tcu as tcu_module
from hil.env.scenarios import read_scenario_document, scenario_from_document
from hil.restbus.ems import speed_control_throttle_pct
from hil.restbus.plantnode import PlantNodeConfig
from hil.restbus.tcu import (
    ShiftPhase,
    ShiftTiming,
    TcuOutputs,
    TcuState,
    idle_outputs,
    tcu_quiet,
    tcu_step,
)
from hil.run.closed_loop import RunConfig, run_closed_loop
from plant.model import Plant, PlantInputs
from plant.vehicle import load_vehicle

VEHICLE = load_vehicle("reference")
TIMING = ShiftTiming()


def _run_tcu(engine_rpm_at, target_rpm: float, timing: ShiftTiming = TIMING):
    """A 3 -> 2 down-shift requested at t = 0, gear 2 engaged once synchronising starts."""
    s, t, dt = TcuState(gear_request=3, clutch_pct=0.0), 0.0, 1e-3
    log = []
    while t < 2.0:
        engaged = 2 if s.phase in (ShiftPhase.GEAR_IN, ShiftPhase.CLUTCH_CLOSING) else 0
        if s.phase is ShiftPhase.SYNCHRONISING:
            engaged = 2
        s, out = tcu_step(
            s,
            timing,
            gear_demand=2,
            clutch_demand_pct=0.0,
            gear_engaged=engaged if s.phase is not ShiftPhase.IDLE else 2,
            t_s=t,
            engine_speed_rpm=engine_rpm_at(t),
            target_input_speed_rpm=target_rpm,
        )
        log.append((t, s.phase, out.clutch_position_pct, out.engine_speed_target_rpm))
        t += dt
    return s, log


def test_downshift_waits_with_the_clutch_open_until_the_engine_is_matched():
    """Engine reaches the target 0.5 s after the request: the clutch starts closing only once
    it is within 100 rpm for 20 ms, and the EMS is asked for the target speed from gear-out
    to gear-in, then for zero net torque while the clutch closes."""
    s, log = _run_tcu(lambda t: 1500.0 + 2000.0 * min(1.0, t / 0.5), 3500.0 - 50.0)
    closing = next(t for t, ph, _, _ in log if ph is ShiftPhase.CLUTCH_CLOSING)
    # within 100 rpm at 0.4625 s, held for rev_match_hold_s
    assert closing == pytest.approx(0.5 - 0.5 * 150.0 / 2000.0 + TIMING.rev_match_hold_s, abs=0.005)
    asked = [t for t, ph, _, tgt in log if tgt is not None]
    assert asked and min(asked) >= TIMING.clutch_open_s - 1e-9 and max(asked) < closing
    assert all(
        c >= TIMING.clutch_released_pct for t, ph, c, _ in log if TIMING.clutch_open_s < t < closing
    )
    assert s.rev_match_timeouts == 0 and s.phase is ShiftPhase.IDLE


def test_downshift_rev_match_times_out_and_closes_anyway():
    s, log = _run_tcu(lambda t: 1500.0, 3500.0)
    closing = next(t for t, ph, _, _ in log if ph is ShiftPhase.CLUTCH_CLOSING)
    # clutch open 0.15 + gear out 0.05 + sync (1 step) + gear in 0.03 + timeout 0.8
    assert closing == pytest.approx(0.15 + 0.05 + 0.03 + 0.8, abs=0.01)
    assert s.rev_match_timeouts == 1


def test_without_rev_match_the_sequence_is_the_old_one():
    s, log = _run_tcu(lambda t: 1500.0, 3500.0, replace(TIMING, rev_match=False))
    closing = next(t for t, ph, _, _ in log if ph is ShiftPhase.CLUTCH_CLOSING)
    assert closing == pytest.approx(0.15 + 0.05 + 0.03, abs=0.01)
    assert all(tgt is None for *_, tgt in log)


def test_ems_speed_control_brings_the_declutched_engine_to_the_target():
    """Plant alone, clutch released, neutral: 1500 -> 3000 rpm at full load (~2300 rpm/s),
    within 100 rpm after 0.7 s and held there, no overshoot beyond 30 rpm."""
    plant = Plant(VEHICLE)
    s = plant.initial_state(
        vehicle_speed_kmh=40.0, gear=0, engine_speed_rpm=1500.0, clutch_locked=False
    )
    rpm = []
    for _ in range(800):
        w = plant.speeds_rad_s(s)["e"] * 30 / np.pi
        thr = speed_control_throttle_pct(VEHICLE.engine, w, 3000.0)
        s = plant.step(s, PlantInputs(throttle_pct=thr, clutch_position_pct=100.0))
        rpm.append(w)
    rpm = np.array(rpm)
    assert np.all(np.abs(rpm[700:] - 3000.0) < 100.0)
    assert np.abs(rpm[-1] - 3000.0) < 20.0
    assert rpm.max() < 3030.0


DOWNSHIFT = """
[scenario]
name = "downshift-3-2"
duration_s = 5.0
initial_speed_kmh = 35.0
initial_gear = 3
[profile]
time_s = [0.0, 5.0]
throttle_pct = [5.0, 5.0]
gear_time_s = [0.0, 1.0]
gear = [3, 2]
"""


def _peak_decel(rev_match: bool) -> float:
    sc = scenario_from_document(read_scenario_document(DOWNSHIFT), "downshift")
    rec: list[tuple[float, float]] = []

    def tick(t: float, pn, ecu) -> None:
        rec.append((t, pn.readings.vehicle_speed_kmh / 3.6))

    cfg = PlantNodeConfig(shift=replace(TIMING, rev_match=rev_match))
    run_closed_loop(RunConfig(vehicle=VEHICLE, scenario=sc, motor=False, plant=cfg, on_tick=tick))
    a = np.array(rec)
    acc = np.gradient(a[:, 1], a[:, 0])
    n = 50  # 50 ms moving mean: the comfort band
    acc = np.convolve(acc, np.ones(n) / n, mode="same")
    window = (a[:, 0] > 1.0) & (a[:, 0] < 4.0)
    return float(-acc[window].min())


def test_rev_matched_downshift_does_not_jolt():
    """3 -> 2 at 35 km/h, part throttle: without rev matching the clutch spins the engine up
    from ~1400 to ~2100 rpm through the car (a deceleration jolt); with it the car barely
    slows beyond its coast-down."""
    with_match, without = _peak_decel(True), _peak_decel(False)
    assert with_match < 1.0
    assert without > 1.5 * with_match + 0.3


@pytest.mark.parametrize("clutch_pct", [0.0, -0.0, 0, 37.5, 100.0, 100])
@pytest.mark.parametrize("gear", [0, 1, 4])
def test_quiet_tcu_step_gives_the_full_idle_outputs(
    gear: int, clutch_pct: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Idle and nothing asked for: the shared idle outputs equal, field for field, type and
    sign included, those of the full step (its quick path switched off), whatever other
    clutch values were cached before; a new gear or clutch demand is not quiet."""
    s = TcuState(gear_request=gear, gear_from=2, gear_target=3, clutch_pct=clutch_pct)
    kw = dict(gear_demand=gear, clutch_demand_pct=clutch_pct)
    step_kw = dict(gear_engaged=gear, t_s=1.0, engine_speed_rpm=2e3, target_input_speed_rpm=1e3)
    for other in (0, 0.0, -0.0, 100, 100.0):  # equal keys of other types and signs cached
        idle_outputs(replace(s, clutch_pct=other), gear)
    assert tcu_quiet(s, **kw)
    s1, out = tcu_step(s, TIMING, **kw, **step_kw)
    assert s1 is s and out is idle_outputs(s, gear)
    with monkeypatch.context() as m:
        m.setattr(tcu_module, "tcu_quiet", lambda *a, **k: False)
        s2, full = tcu_step(s, TIMING, **kw, **step_kw)
    assert s2 == s
    for f in dataclasses.fields(TcuOutputs):
        a, b = getattr(out, f.name), getattr(full, f.name)
        assert (a, type(a), repr(a)) == (b, type(b), repr(b)), f.name
    assert not tcu_quiet(s, gear_demand=gear + 1, clutch_demand_pct=clutch_pct)
    assert not tcu_quiet(s, gear_demand=gear, clutch_demand_pct=clutch_pct + 1.0)
    assert not tcu_quiet(replace(s, phase=ShiftPhase.GEAR_IN), **kw)
