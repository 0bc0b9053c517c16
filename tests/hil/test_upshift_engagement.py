"""Torque-controlled up-shift engagement: the clutch carries the driver's torque, the EMS pulls
the engine's torque down so the engine side sheds its slip itself (hil/restbus/tcu.py)."""

from __future__ import annotations

from dataclasses import replace
from functools import cache

import pytest

from hil.env.scenarios import get_scenario
from hil.restbus.ems import throttle_for_torque_pct
from hil.restbus.plantnode import PlantNodeConfig
from hil.restbus.tcu import ClutchTorqueModel, ShiftPhase, ShiftTiming, TcuState, tcu_step
from hil.run.closed_loop import RunConfig, run_closed_loop
from plant import clutch as clu
from plant import engine as eng
from plant.units import RAD_S_PER_RPM
from plant.vehicle import load_vehicle

VEHICLE = load_vehicle("reference")
MODEL = ClutchTorqueModel.from_vehicle(VEHICLE)
TIMING = ShiftTiming()


def test_model_is_the_cars_clutch_and_engine_side():
    dp = VEHICLE.driveline
    j = dp.engine_inertia_kg_m2 + dp.flywheel_inertia_kg_m2 + dp.clutch_drum_inertia_kg_m2
    assert MODEL.engine_side_inertia_kg_m2 == pytest.approx(j, rel=1e-12)
    assert MODEL.capacity_nm[0] == pytest.approx(
        clu.slip_torque_capacity_nm(VEHICLE.clutch, 0.0), rel=1e-12
    )


@pytest.mark.parametrize("torque_nm", [1.0, 27.0, 50.0, 82.0, 150.0, 220.0])
def test_travel_for_torque_inverts_the_clutch_curve(torque_nm):
    x = MODEL.travel_for_torque_pct(torque_nm)
    assert clu.slip_torque_capacity_nm(VEHICLE.clutch, x) == pytest.approx(torque_nm, rel=1e-9)


def test_travel_for_torque_at_the_curve_ends():
    assert MODEL.travel_for_torque_pct(1e6) == 0.0
    # zero torque: the first travel at which the clutch carries nothing (65 % on this car)
    x0 = MODEL.travel_for_torque_pct(0.0)
    assert clu.slip_torque_capacity_nm(VEHICLE.clutch, x0) == 0.0
    assert clu.slip_torque_capacity_nm(VEHICLE.clutch, x0 - 0.5) > 0.0


def test_bad_model_is_refused():
    with pytest.raises(ValueError, match="increase"):
        ClutchTorqueModel((0.0, 0.0), (10.0, 0.0), 0.5)
    with pytest.raises(ValueError, match="not increase"):
        ClutchTorqueModel((0.0, 50.0), (10.0, 20.0), 0.5)
    with pytest.raises(ValueError, match="inertia"):
        ClutchTorqueModel((0.0, 50.0), (10.0, 0.0), 0.0)


def test_throttle_for_torque_inverts_the_engine_model():
    p = VEHICLE.engine
    for rpm, torque in ((1500.0, 40.0), (2500.0, -5.0), (3500.0, 100.0)):
        f = throttle_for_torque_pct(p, rpm, torque)
        assert eng.engine_torque_nm(p, rpm * RAD_S_PER_RPM, f) == pytest.approx(torque, abs=1e-9)


def _gear_reported(phase: ShiftPhase, t_s: float, from_gear: int, to_gear: int) -> int:
    """The gear the toy gearbox reports during a shift started at t = 0: ``from_gear`` at
    the start, ``to_gear`` from synchronising on (and once the shift is over), else
    neutral."""
    if t_s == 0.0:
        return from_gear
    done = phase is ShiftPhase.IDLE
    moving_in = phase in (ShiftPhase.SYNCHRONISING, ShiftPhase.GEAR_IN, ShiftPhase.CLUTCH_CLOSING)
    return to_gear if moving_in or done else 0


def _upshift(
    demand_nm: float,
    drag_nm: float,
    model: ClutchTorqueModel | None,
    timing=TIMING,
    pedal_after_start_nm: float | None = None,
    full_load_nm: float = 150.0,
    braking: bool = False,
):
    """A 2 -> 3 up-shift at t = 0 against a car too heavy to notice (input speed fixed at
    1400 rpm, the engine at 1800 rpm when the clutch starts closing): the engine side
    integrated in the test, ``J dw/dt = T_e - T_c`` while the clutch slips, ``T_e`` the
    driver's torque cut by the TCU's factor and limit (raised to its floor), ``T_c`` the
    clutch's sliding capacity.
    ``pedal_after_start_nm``: the driver's torque after the shift's first step (a driver who
    lifts off the pedal for the shift), else ``demand_nm`` throughout."""
    j = MODEL.engine_side_inertia_kg_m2
    s, t, dt = TcuState(gear_request=2, clutch_pct=0.0), 0.0, 1e-4
    w_e, w_in = 1800.0 * RAD_S_PER_RPM, 1400.0 * RAD_S_PER_RPM
    log = []
    while t < 3.0 and not (s.phase is ShiftPhase.IDLE and t > 0.0):
        pedal_nm = demand_nm if pedal_after_start_nm is None or t == 0.0 else pedal_after_start_nm
        s, out = tcu_step(
            s,
            timing,
            gear_demand=3,
            clutch_demand_pct=0.0,
            gear_engaged=_gear_reported(s.phase, t, 2, 3),
            t_s=t,
            engine_speed_rpm=w_e / RAD_S_PER_RPM,
            target_input_speed_rpm=w_in / RAD_S_PER_RPM,
            driver_torque_nm=pedal_nm,
            engine_drag_torque_nm=drag_nm,
            model=model,
            engine_full_load_nm=full_load_nm,
            braking=braking and t > 0.0,
        )
        closing = s.phase is ShiftPhase.CLUTCH_CLOSING
        t_e = pedal_nm * out.engine_torque_factor + drag_nm * (1.0 - out.engine_torque_factor)
        if out.engine_torque_limit_nm is not None:
            t_e = min(t_e, max(out.engine_torque_limit_nm, drag_nm))
        if out.engine_torque_floor_nm is not None:
            t_e = max(t_e, out.engine_torque_floor_nm)
        slipping = w_e > w_in
        t_c = clu.slip_torque_capacity_nm(VEHICLE.clutch, out.clutch_position_pct)
        if not closing:  # before gear-in the engine side is held where it is (the test's case)
            t_c, t_e = 0.0, 0.0
        if slipping:
            w_e += (t_e - t_c) * dt / j
            w_e = max(w_e, w_in) if w_e - w_in < 1e-3 else w_e
        else:
            t_c = t_e  # locked: the clutch carries what the engine gives
        log.append((t, s.phase, out, t_c, t_e, w_e - w_in))
        t += dt
    return s, log


def _impulse_nms(log, t0: float, t1: float) -> float:
    return sum(tc for t, _, _, tc, _, _ in log if t0 <= t < t1) * 1e-4


def _slip_phase(log):
    return [r for r in log if r[2].engine_torque_limit_nm is not None]


def test_upshift_clutch_carries_the_drivers_torque_and_the_engine_sheds_its_slip():
    """Demand 80 Nm, drag -15 Nm, ~390 rpm of slip at the kiss point: the clutch's torque
    rises from the kiss point's to the demand in upshift_torque_rise_s, then carries the
    demand (1 %) while the engine is held below it; the plan is the time at full cut plus
    half the rise (0.31 s here; the slip phase ends within 30 ms of it); the car receives no
    more than the driver's torque over the slip phase."""
    demand, drag = 80.0, -15.0
    j = MODEL.engine_side_inertia_kg_m2
    s, log = _upshift(demand, drag, MODEL)
    slip_phase = _slip_phase(log)
    assert slip_phase, "no torque-controlled slip phase"
    t_start, t_end, s0 = slip_phase[0][0], slip_phase[-1][0], slip_phase[0][5]
    rise = TIMING.upshift_torque_rise_s
    kiss_nm = clu.slip_torque_capacity_nm(VEHICLE.clutch, TIMING.clutch_kiss_pct)
    plan_s = j * s0 / (demand - drag) + 0.5 * rise
    assert 0.28 < plan_s < 0.34
    lock_share = TIMING.lock_slip_rpm * RAD_S_PER_RPM / s0
    assert plan_s * (1.0 - lock_share) - 0.03 <= t_end - t_start <= plan_s + 0.03
    for t, _, out, t_c, t_e, _ in slip_phase:
        frac = min(1.0, (t - t_start) / rise)
        assert t_c == pytest.approx(kiss_nm + (demand - kiss_nm) * frac, rel=0.01)
        assert t_e <= t_c - 1.0
    # the car receives no more than the driver's torque over the slip phase
    assert _impulse_nms(log, t_start, t_end + 1e-4) <= demand * (t_end - t_start + 1e-4)
    closed = next(t for t, ph, *_ in log if ph is ShiftPhase.IDLE and t > t_start)
    assert closed - t_end == pytest.approx(TIMING.lock_close_s, abs=0.002)
    assert s.sync_end_s is None and s.lock_from_s is None


def test_a_driver_lifting_for_the_shift_gets_the_torque_of_its_start():
    """The cycle driver lifts off the pedal during a shift (drag torque from then on): the
    clutch hands back the 80 Nm the driver asked for when the shift began, and while it
    locks the EMS holds the engine at them (the car's torque does not flip to the engine's
    drag at the lock)."""
    _, log = _upshift(80.0, -15.0, MODEL, pedal_after_start_nm=-15.0)
    slip_phase = _slip_phase(log)
    t_start = slip_phase[0][0]
    after_rise = [r for r in slip_phase if r[0] >= t_start + TIMING.upshift_torque_rise_s]
    assert after_rise
    assert all(t_c == pytest.approx(80.0, rel=0.01) for *_, t_c, _, _ in after_rise)
    locking = [r for r in log if r[2].engine_torque_floor_nm is not None]
    assert len(locking) >= int(0.9 * TIMING.lock_close_s / 1e-4)
    assert all(r[2].engine_torque_floor_nm == pytest.approx(80.0) for r in locking)
    assert all(r[4] >= 80.0 - 1e-9 for r in locking if r[1] is ShiftPhase.CLUTCH_CLOSING)


def test_braking_drops_the_start_torque_and_closes_quickly():
    """Brake pedal on after the shift began (pedal torque at drag): the clutch hands back no
    positive torque the driver does not ask for now; a power-off up-shift gets the shortest
    plan and no engine-torque floor."""
    _, log = _upshift(80.0, -15.0, MODEL, pedal_after_start_nm=-15.0, braking=True)
    slip_phase = _slip_phase(log)
    assert slip_phase[-1][0] - slip_phase[0][0] <= TIMING.upshift_sync_s + 0.03
    assert all(r[2].engine_torque_floor_nm is None for r in log)


def test_lock_ramp_is_chosen_once():
    """The lock ramp's length is fixed when the lock begins: an estimated slip that crosses
    -lock_slip_rpm meanwhile (tyre slip in the estimate) does not reopen the clutch."""
    s, t, dt = TcuState(gear_request=2, clutch_pct=0.0), 0.0, 1e-3
    travel = []
    while t < 2.0 and not (s.phase is ShiftPhase.IDLE and t > 0.0):
        lock = s.lock_from_s
        slip = 300.0 if s.sync_end_s is None else 20.0  # within lock_slip_rpm: lock at once
        if lock is not None and t - lock > 0.03:
            slip = -200.0  # the estimate swings below -lock_slip_rpm during the lock
        engaged = 3 if s.phase in (ShiftPhase.SYNCHRONISING, ShiftPhase.GEAR_IN) else 0
        s, out = tcu_step(
            s,
            TIMING,
            gear_demand=3,
            clutch_demand_pct=0.0,
            gear_engaged=3 if s.phase is ShiftPhase.CLUTCH_CLOSING else engaged,
            t_s=t,
            engine_speed_rpm=1400.0 + slip,
            target_input_speed_rpm=1400.0,
            driver_torque_nm=60.0,
            engine_drag_torque_nm=-15.0,
            model=MODEL,
        )
        if s.lock_from_s is not None or (s.phase is ShiftPhase.IDLE and t > 0.0):
            travel.append(out.clutch_position_pct)
        t += dt
    assert len(travel) > 50
    assert all(b <= a + 1e-9 for a, b in zip(travel, travel[1:], strict=False))
    assert travel[-1] == 0.0


def test_fixed_ramp_pushes_the_engines_momentum_into_the_car():
    """The same shift without the model (the clutch closes on its fixed ramp, the engine's
    torque ramps back with it): over the closing the clutch gives the car more than the
    engine does by half the engine side's momentum J s0 at least."""
    demand, drag = 80.0, -15.0
    _, log = _upshift(demand, drag, None)
    t_close = next(t for t, ph, *_ in log if ph is ShiftPhase.CLUTCH_CLOSING)
    t_lock = next(t for t, *_, slip in log if t > t_close and slip <= 0.0)
    engine = sum(te for t, _, _, _, te, _ in log if t_close <= t < t_lock) * 1e-4
    j_s0 = MODEL.engine_side_inertia_kg_m2 * 400.0 * RAD_S_PER_RPM
    assert _impulse_nms(log, t_close, t_lock) > engine + 0.5 * j_s0
    assert all(r[2].engine_torque_limit_nm is None for r in log)


def test_low_demand_stretches_the_plan_and_the_clutch_carries_more():
    """Demand 10 Nm, drag -15 Nm: at full cut the engine sheds its ~390 rpm in ~1.0 s (the
    plan, inside upshift_sync_max_s); the engine is at full cut, the clutch carries the
    demand after its rise, the slip reaches lock_slip_rpm that share of the plan early."""
    demand, drag = 10.0, -15.0
    _, log = _upshift(demand, drag, MODEL)
    slip_phase = _slip_phase(log)
    t_start, s0 = slip_phase[0][0], slip_phase[0][5]
    rise = TIMING.upshift_torque_rise_s
    plan_s = MODEL.engine_side_inertia_kg_m2 * s0 / (demand - drag) + 0.5 * rise
    assert 0.9 < plan_s < TIMING.upshift_sync_max_s
    lock_share = TIMING.lock_slip_rpm * RAD_S_PER_RPM / s0
    assert slip_phase[-1][0] - t_start == pytest.approx(plan_s * (1.0 - lock_share), abs=0.06)
    after_rise = [r for r in slip_phase if r[0] >= t_start + rise]
    assert all(t_c == pytest.approx(demand, rel=0.01) for *_, t_c, _, _ in after_rise)
    assert all(drag - 1e-9 <= t_e <= drag + 3.0 for *_, t_e, _ in slip_phase)  # ~full cut


def test_full_load_share_gives_the_shortest_plan():
    """With ``upshift_full_load_share`` set (a sport calibration), a driver at 95 % of the full
    load gets the 0.3 s plan instead of the ~1 s the engine would need at full cut, and the
    clutch carries the engine's momentum on top of the demand; unset (the default), the
    same shift keeps its long plan."""
    demand, drag = 10.0, -15.0
    sport = replace(TIMING, upshift_full_load_share=0.9)
    _, quick = _upshift(demand, drag, MODEL, sport, full_load_nm=demand / 0.95)
    _, slow = _upshift(demand, drag, MODEL, TIMING, full_load_nm=demand / 0.95)
    dur = [(p := _slip_phase(x))[-1][0] - p[0][0] for x in (quick, slow)]
    assert dur[0] <= TIMING.upshift_sync_s + 0.03 < 0.9 < dur[1]
    assert max(r[3] for r in _slip_phase(quick)) > 3.0 * demand
    with pytest.raises(ValueError, match="upshift_full_load_share"):
        ShiftTiming(upshift_full_load_share=1.5)


def test_plan_is_bounded_by_upshift_sync_max_s():
    demand, drag = 0.0, -5.0  # at full cut 400 rpm would take ~5 s
    timing = TIMING
    _, log = _upshift(demand, drag, MODEL, timing)
    slip_phase = [r for r in log if r[2].engine_torque_limit_nm is not None]
    assert slip_phase[-1][0] - slip_phase[0][0] <= timing.upshift_sync_max_s + 0.01
    assert max(r[3] for r in slip_phase) > demand + 5.0  # the clutch takes the rest


def test_torque_control_off_or_a_downshift_is_the_fixed_ramp():
    off = replace(TIMING, upshift_torque_control=False)
    _, a = _upshift(80.0, -15.0, MODEL, off)
    _, b = _upshift(80.0, -15.0, None)
    assert [(t, ph, o) for t, ph, o, *_ in a] == [(t, ph, o) for t, ph, o, *_ in b]
    # a 3 -> 2 down-shift steps the same with the model as without
    runs = []
    for model in (MODEL, None):
        s, t, log = TcuState(gear_request=3, clutch_pct=0.0), 0.0, []
        while t < 2.0:
            s, out = tcu_step(
                s,
                TIMING,
                gear_demand=2,
                clutch_demand_pct=0.0,
                gear_engaged=_gear_reported(s.phase, t, 3, 2),
                t_s=t,
                engine_speed_rpm=1500.0 + 1500.0 * min(1.0, t / 0.6),
                target_input_speed_rpm=2900.0,
                driver_torque_nm=40.0,
                engine_drag_torque_nm=-15.0,
                model=model,
            )
            log.append(out)
            t += 1e-3
        runs.append(log)
    assert runs[0] == runs[1]
    assert any(o.shift_phase is ShiftPhase.CLUTCH_CLOSING for o in runs[0])


def test_timing_checks():
    with pytest.raises(ValueError, match="upshift_sync_s <= upshift_sync_max_s"):
        ShiftTiming(upshift_sync_s=1.0, upshift_sync_max_s=0.5)
    with pytest.raises(ValueError, match="lock_slip_rpm"):
        ShiftTiming(lock_slip_rpm=0.0)


@cache
def _upshift_run(torque_control: bool, motor: bool = True) -> tuple[tuple, ...]:
    """``upshifts-2-5`` (60 % throttle, 2 -> 3 -> 4 -> 5) with the ECU and motor (or the
    conventional car): per tick the TCU's torque limit, the clutch's friction torque, the
    driver's engine torque at its pedal, the drive-shaft torque, the shift phase, the
    plant's clutch lock flag and the TCU's shift-in-progress flag (one run per case for the
    module: the tests only read it)."""
    rec = []

    def tick(t: float, pn, ecu) -> None:
        r, out = pn.readings, pn.tcu_out
        w = r.engine_speed_rpm * RAD_S_PER_RPM
        demand = eng.engine_torque_nm(VEHICLE.engine, w, pn.command.throttle_pct)
        rec.append(
            (
                t,
                out.engine_torque_limit_nm,
                clu.slip_torque_capacity_nm(VEHICLE.clutch, out.clutch_position_pct),
                demand,
                out.shift_phase,
                r.drive_shaft_torque_nm,
                r.clutch_locked,
                out.shift_in_progress,
            )
        )

    cfg = PlantNodeConfig(shift=replace(TIMING, upshift_torque_control=torque_control))
    sc = get_scenario("upshifts-2-5")
    run_closed_loop(RunConfig(vehicle=VEHICLE, scenario=sc, motor=motor, plant=cfg, on_tick=tick))
    return tuple(rec)


def test_closed_loop_upshift_clutch_carries_the_drivers_torque():
    """On the plant, in each up-shift's slip phase after the torque's rise (and 20 ms more) the
    clutch is set to carry the driver's engine torque (its sliding capacity within 10 %: the
    TCU's speeds are a tick old). The plant's clutch carries that whenever it slips; it
    can stick for a moment while the light plate and input shaft ring against the mesh
    (46-78 Hz in gears 2-5, damped at ~0.3 % with the paper's dampings; 0-3 moments per
    shift, the test below). The peak
    drive-shaft torque while the clutch closes falls by more than 20 % against the fixed
    ramp (the engine side's momentum no longer goes into the car)."""
    on, off = _upshift_run(True, True), _upshift_run(False, True)
    slip = [r for r in on if r[1] is not None]
    assert len(slip) > 3 * 0.25 / 1e-3  # three up-shifts of >= 0.25 s each
    starts = [a for a, b in zip(slip, [None, *slip[:-1]]) if b is None or a[0] - b[0] > 0.01]
    assert len(starts) == 3
    skip_s = TIMING.upshift_torque_rise_s + 0.02
    settled = [r for r in slip if all(r[0] - s0[0] > skip_s or r[0] < s0[0] for s0 in starts)]
    for t, _, t_c, demand, *_ in settled:
        assert abs(t_c - demand) <= 0.1 * demand, (t, t_c, demand)

    def peak(rec):
        return max(r[5] for r in rec if r[4] is ShiftPhase.CLUTCH_CLOSING)

    assert peak(on) < 0.8 * peak(off)


@pytest.mark.parametrize("motor", [True, False], ids=["mild-hybrid", "conventional"])
def test_the_closing_clutch_hardly_sticks_in_the_upshifts(motor):
    """At 1 ms, each up-shift's clutch unlocks when it opens and locks when it has closed; a
    further lock is a moment in which the slipping clutch stuck (the gearbox input ringing
    against the mesh). Measured (``python benchmarks/clutch_sticks.py [--no-motor]``): 0-3
    such moments per shift, 1 and 3 in all for the two cars; before the pair selection kept
    the node speeds (6e3d6ac), the gear went in with the plate far off and the input rang:
    9-14 per shift (6-12 conventional). Bound: 4 per shift, 5 per run."""
    rec = _upshift_run(True, motor)
    shifts, cur, last = [], None, None
    for row in rec:
        locked, in_shift = row[6], row[7]
        if in_shift and cur is None:
            cur = {"unlocks": 0, "locks": 0}
        if cur is not None and last is not None and locked != last:
            cur["locks" if locked else "unlocks"] += 1
        if cur is not None and not in_shift:
            shifts.append(cur)
            cur = None
        last = locked
    assert len(shifts) == 3
    for s in shifts:  # opened once, closed at the end: every shift ends with the clutch locked
        assert s["unlocks"] == s["locks"] >= 1, shifts
    sticks = [s["locks"] - 1 for s in shifts]
    assert max(sticks) <= 4 and sum(sticks) <= 5, sticks
