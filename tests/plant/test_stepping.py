"""The plant's fixed step: energy and momentum balances, closed forms, events, purity.

Closed-form references are written out here from docs/model.md (inertias, eq. 17) and the vehicle
file's numbers; nothing is taken from the plant's matrices. The tolerances are stated where
they are used; the ZOH step is exact for the linear driveline, so most balances hold to
round-off and are asserted far tighter than the issue asks.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest

from plant import road
from plant.driveline import NODE_NAMES
from plant.model import WHEEL_STICTION_RAD_S, Plant, PlantInputs, PlantState, TopologyKey
from plant.readings import readings
from plant.state import plant_inputs
from plant.vehicle import load_vehicle

#: the paper's eight nodes (the event probes below are placed on this car's instants); the
#: tyre slip element of the reference car is stepped in test_tyre.py
_REF = load_vehicle("reference")
VEHICLE = replace(_REF, driveline=replace(_REF.driveline, tyre_slip_stiffness_n=0.0))
DP = VEHICLE.driveline
DT_S = 1e-3
RPM = math.pi / 30.0
I_F = DP.final_drive_ratio
R_W = DP.wheel_radius_m

InputsAt = Callable[[float], PlantInputs]


# ---------------------------------------------------------------------------- helpers


def node_inertias_kg_m2(pair: int) -> dict[str, float]:
    """docs/model.md's node inertias: the engaged (or selected) pair's output gear reflected onto
    the gearbox input node, the differential onto the output shaft, the car onto the wheel;
    with the tyre slip element the driven wheels ``t`` are split off the car ``w``."""
    tyre = DP.driven_wheel_inertia_kg_m2 if DP.tyre_element else 0.0
    return {
        "e": DP.engine_inertia_kg_m2,
        "F": DP.flywheel_inertia_kg_m2,
        "c1": DP.clutch_drum_inertia_kg_m2,
        "c2": DP.clutch_plate_inertia_kg_m2,
        "g": DP.gearbox_input_inertia_kg_m2
        + DP.gearbox_output_gear_inertia_kg_m2 / DP.ratio(pair) ** 2,
        "d": DP.output_shaft_inertia_kg_m2 + DP.differential_inertia_kg_m2 / I_F**2,
        "w": DP.wheel_inertia_kg_m2 + DP.vehicle_mass_kg * R_W**2 - tyre,
        "m": DP.motor_inertia_kg_m2,
        "t": tyre,
    }


def run(
    plant: Plant, state: PlantState, inputs_at: InputsAt, t_end_s: float, dt_s: float | None = None
) -> list[PlantState]:
    """Step to ``t_end_s``, inputs sampled at mid-step; returns all states (``[0]`` = start)."""
    dt = plant.dt_s if dt_s is None else dt_s
    out = [state]
    for k in range(int(round(t_end_s / dt))):
        state = plant.step(state, inputs_at((k + 0.5) * dt), dt)
        out.append(state)
    return out


def ramp(t: float, t0: float, t1: float, v0: float, v1: float) -> float:
    if t <= t0:
        return v0
    if t >= t1:
        return v1
    return v0 + (v1 - v0) * (t - t0) / (t1 - t0)


#: Launch with clutch engagement, then a 1 -> 2 shift through neutral and the synchroniser,
#: with a motor torque fill while the clutch is open.
SHIFT_OPEN_S, SHIFT_OUT_S, SHIFT_SELECT_S, SHIFT_CLOSE_S = 2.5, 2.65, 2.8, 3.1
SHIFT_END_S = 4.5
FILL_NM = 30.0


def launch_and_shift(t: float) -> PlantInputs:
    throttle = 50.0 if t < SHIFT_OPEN_S or t >= SHIFT_CLOSE_S else 0.0
    if t < SHIFT_OPEN_S:
        pos = ramp(t, 0.0, 1.0, 100.0, 0.0)
    else:
        pos = ramp(t, SHIFT_CLOSE_S, SHIFT_CLOSE_S + 0.5, 100.0, 0.0)
    gear = 1 if t < SHIFT_OUT_S else (0 if t < SHIFT_SELECT_S else 2)
    fill = FILL_NM if SHIFT_OPEN_S <= t < SHIFT_CLOSE_S + 0.5 else 0.0
    return PlantInputs(
        throttle_pct=throttle, clutch_position_pct=pos, gear_request=gear, motor_torque_cmd_nm=fill
    )


def launch_start(plant: Plant) -> PlantState:
    return plant.initial_state(
        vehicle_speed_kmh=0.0, gear=1, engine_speed_rpm=2000.0, clutch_locked=False
    )


@pytest.fixture(scope="module")
def shift_run() -> tuple[Plant, list[PlantState]]:
    plant = Plant(VEHICLE, dt_s=DT_S, energy=True)
    return plant, run(plant, launch_start(plant), launch_and_shift, SHIFT_END_S)


def kinetic_and_spring_j(plant: Plant, s: PlantState) -> tuple[float, float]:
    """Kinetic energy from the named speeds and docs/model.md inertias; spring energy from the
    deflections in the state (``x = [speeds, deflections, theta_w]``)."""
    j = node_inertias_kg_m2(s.key.pair)
    sp = plant.speeds_rad_s(s)
    # locked, c1 and c2 report the merged node's speed: 1/2 (I_c1 + I_c2) w_c^2, as it should
    kinetic = sum(0.5 * j[n] * sp[n] ** 2 for n in sp)
    topo = plant.topology(s.key)
    n = topo.n_nodes
    spring = sum(
        0.5 * sp_.stiffness_nm_rad * float(s.x[n + k]) ** 2 for k, sp_ in enumerate(topo.springs)
    )
    return kinetic, spring


# ---------------------------------------------------------------------------- energy


def test_shift_run_exercises_slip_lock_and_synchroniser(shift_run) -> None:
    """Precondition of the balance tests: the run slips, locks, shifts 1 -> N -> 2."""
    _, states = shift_run
    keys = [s.key for s in states]
    assert keys[0] == TopologyKey(False, 1, 1) and keys[-1] == TopologyKey(True, 2, 2)
    assert TopologyKey(False, 0, 2) in keys and TopologyKey(True, 1, 1) in keys
    e = states[-1].energy
    assert e.clutch_dissipated_j > 1e3 and e.sync_dissipated_j > 10.0
    assert e.event_energy_j != 0.0
    assert not any(s.motor_limited or s.battery_limited for s in states)


def test_energy_balance_over_launch_and_shift(shift_run) -> None:
    """``stored(final) - stored(initial) = net_input`` and, the issue's way round,
    input work = kinetic + spring change + dissipated - event energy.

    Tolerance: the issue asks for 0.1 % of the input work; the held torques' work and the
    damper dissipation are integrated exactly, so it holds to round-off (asserted: 1e-10).
    """
    plant, states = shift_run
    s0, s1 = states[0], states[-1]
    e = s1.energy
    stored = plant.stored_energy_j(s1) - plant.stored_energy_j(s0)
    input_j = e.engine_work_j + e.motor_work_j
    assert abs(stored - e.net_input_j) <= 1e-10 * input_j
    k0, p0 = kinetic_and_spring_j(plant, s0)
    k1, p1 = kinetic_and_spring_j(plant, s1)
    dissipated = (
        e.clutch_dissipated_j + e.sync_dissipated_j + e.damper_dissipated_j - e.road_work_j
    )  # road/brake work is negative: what they took out
    balance = (k1 - k0) + (p1 - p0) + dissipated - e.event_energy_j
    assert abs(input_j - balance) <= 1e-3 * input_j  # the tolerance
    assert abs(input_j - balance) <= 1e-10 * input_j  # what the exact step achieves


def test_kinetic_and_spring_energy_by_hand_equal_stored(shift_run) -> None:
    plant, states = shift_run
    for s in states[::97]:
        k, p = kinetic_and_spring_j(plant, s)
        assert k + p == pytest.approx(plant.stored_energy_j(s), rel=1e-12)


def test_ledger_work_matches_sampled_power(shift_run) -> None:
    """The ledger against the sampled power (trapezoid over each step, held torques):
    engine work, motor work and road work within 0.2 %, clutch heat within 0.5 %
    (trapezoid error on 135-474 Hz ripple within a step; the lock steps slip part-time)."""
    plant, states = shift_run
    e = states[-1].energy
    engine = motor = road_j = clutch = 0.0
    tau = VEHICLE.motor.time_constant_s
    for k in range(len(states) - 1):
        a, b = states[k], states[k + 1]
        wa, wb = plant.speeds_rad_s(a), plant.speeds_rad_s(b)
        u = launch_and_shift((k + 0.5) * DT_S)
        engine += b.engine_torque_nm * 0.5 * (wa["e"] + wb["e"]) * DT_S
        cmd = u.motor_torque_cmd_nm
        t_m = cmd + (a.motor_torque_nm - cmd) * tau / DT_S * (1.0 - math.exp(-DT_S / tau))
        motor += t_m * 0.5 * (wa["m"] + wb["m"]) * DT_S
        grade_t, resist = road.road_load_components(VEHICLE.road, wa["w"], 0.0)
        t_w = -grade_t - resist * max(-1.0, min(1.0, wa["w"] / WHEEL_STICTION_RAD_S))
        road_j += t_w * 0.5 * (wa["w"] + wb["w"]) * DT_S
        if not a.key.clutch_locked:
            slip_a = wa["c1"] - wa["c2"]
            slip_b = 0.0 if b.key.clutch_locked else wb["c1"] - wb["c2"]
            clutch += b.clutch_torque_nm * 0.5 * (slip_a + slip_b) * DT_S
    assert engine == pytest.approx(e.engine_work_j, rel=2e-3)
    assert motor == pytest.approx(e.motor_work_j, rel=2e-3)
    assert road_j == pytest.approx(e.road_work_j, rel=2e-3)
    assert clutch == pytest.approx(e.clutch_dissipated_j, rel=5e-3)


# ---------------------------------------------------------------------------- momentum


def _momenta(plant: Plant, s: PlantState, pair: int | None = None) -> tuple[float, float]:
    """Angular momentum of the input group (e, F, c1, c2, g: all at ratio 1) and, referred to
    the wheel, of the output group (d and m at i_f, the wheel); the inertias of gear pair
    ``pair`` on ``g`` (default: the state's own)."""
    j = node_inertias_kg_m2(s.key.pair if pair is None else pair)
    sp = plant.speeds_rad_s(s)
    l_in = sum(j[n] * sp[n] for n in ("e", "F", "c1", "c2", "g"))
    l_out = I_F * (j["d"] * sp["d"] + j["m"] * sp["m"]) + j["w"] * sp["w"]
    l_out += j["t"] * sp.get("t", 0.0)
    return l_in, l_out


def test_generalised_momentum_balance_every_step(shift_run) -> None:
    """Across every step, including clutch lock/unlock, gear out, pair selection and
    synchroniser lock-up, angular momentum changes only by the external torques' impulse.

    In gear the whole driveline referred to the wheel, ``L = i_t i_f L_in + L_out``, changes
    by ``(i_t i_f T_e + i_f T_m + T_road) dt`` (clutch, springs and gear reactions are
    internal); in neutral the two groups separately, ``L_in`` by ``(T_e + T_syn,g) dt`` and
    ``L_out`` by ``(i_f (T_m + T_syn,d) + T_road) dt``. A pair selection in neutral keeps the
    speeds (the gearbox's inertia does not change, only the model's reflection of the
    selected pair on ``g``: docs/model.md section 6), so across it ``L_in`` is taken with the
    new pair's inertia on both sides. Held torques from the states (engine,
    synchroniser), the motor's exact step mean and eq. 17 at the step-start wheel speed.
    Tolerance 1e-9 relative (the issue's figure); it holds to ~1e-15.
    """
    plant, states = shift_run
    tau = VEHICLE.motor.time_constant_s
    worst = 0.0
    for k in range(len(states) - 1):
        a, b = states[k], states[k + 1]
        u = launch_and_shift((k + 0.5) * DT_S)
        cmd = u.motor_torque_cmd_nm
        t_m = cmd + (a.motor_torque_nm - cmd) * tau / DT_S * (1.0 - math.exp(-DT_S / tau))
        w_w = plant.speeds_rad_s(a)["w"]
        grade_t, resist = road.road_load_components(VEHICLE.road, w_w, u.grade_rad)
        t_road = -grade_t - resist * max(-1.0, min(1.0, w_w / WHEEL_STICTION_RAD_S))
        (a_in, a_out), (b_in, b_out) = _momenta(plant, a, b.key.pair), _momenta(plant, b)
        if b.key.gear:
            assert a.key.pair == b.key.pair
            n = DP.ratio(b.key.gear) * I_F
            impulse = (n * b.engine_torque_nm + I_F * t_m + t_road) * DT_S
            err = abs((n * b_in + b_out) - (n * a_in + a_out) - impulse) / (
                abs(n * a_in) + abs(a_out) + abs(impulse)
            )
        else:
            t_syn_d = b.sync_torque_nm
            t_syn_g = -t_syn_d / DP.ratio(b.key.pair)
            err = max(
                abs(b_in - a_in - (b.engine_torque_nm + t_syn_g) * DT_S) / abs(a_in),
                abs(b_out - a_out - (I_F * (t_m + t_syn_d) + t_road) * DT_S) / (abs(a_out) + 1.0),
            )
        worst = max(worst, err)
    assert worst < 1e-9


@pytest.mark.parametrize(
    "case", ["clutch_lock", "gear_in", "gear_out", "pair_select", "pair_select_locked"]
)
def test_topology_switch_conserves_momentum_of_each_node_group(case: str) -> None:
    """The switch itself (``Plant.switch_topology``) with deliberately unequal speeds: merging nodes
    keep their joint momentum ``sum J omega`` (docs/model.md inertias), other nodes keep theirs,
    to 1e-12; a pair selection in neutral keeps every node's speed instead (the gearbox's loose
    gears all stay in mesh; only the model's reflection of the selected pair on ``g`` changes,
    docs/model.md section 6); the energy it books for a clutch merge is the plastic-impact loss
    ``-J1 J2 / (J1 + J2) (w1 - w2)^2 / 2``, and for any switch the stored-energy change."""
    plant = Plant(VEHICLE, dt_s=DT_S, energy=True)
    old, new = {
        "clutch_lock": (TopologyKey(False, 2, 2), TopologyKey(True, 2, 2)),
        "gear_in": (TopologyKey(False, 0, 3), TopologyKey(False, 3, 3)),
        "gear_out": (TopologyKey(True, 3, 3), TopologyKey(True, 0, 3)),
        "pair_select": (TopologyKey(False, 0, 1), TopologyKey(False, 0, 2)),
        "pair_select_locked": (TopologyKey(True, 0, 5), TopologyKey(True, 0, 2)),
    }[case]
    topo = plant.topology(old)
    rng = np.random.default_rng(7)
    x = np.concatenate(
        [rng.uniform(50.0, 300.0, topo.n_nodes), rng.uniform(-1e-3, 1e-3, topo.n_springs), [12.0]]
    )
    before = PlantState(
        time_s=0.0,
        key=old,
        x=x,
        motor_torque_nm=0.0,
        battery=plant.initial_state().battery,
        idle=plant.initial_state().idle,
    )
    x_new, d_e = plant.switch_topology(x, old, new)
    after = before._replace(key=new, x=x_new)
    sp0, sp1 = plant.speeds_rad_s(before), plant.speeds_rad_s(after)
    j0, j1 = node_inertias_kg_m2(old.pair), node_inertias_kg_m2(new.pair)
    groups = [("e",), ("F",), ("c1", "c2"), ("g",), ("d",), ("w",), ("m",)]
    if case.startswith("pair_select"):
        assert j1["g"] != pytest.approx(j0["g"], rel=1e-3)  # the reflected inertia changes
        for name in sp0:
            assert sp1[name] == pytest.approx(sp0[name], rel=1e-12, abs=1e-12), name
        # the energy booked: the reflected inertia's change at the kept speed
        assert d_e == pytest.approx(0.5 * (j1["g"] - j0["g"]) * sp0["g"] ** 2, rel=1e-9)
        groups = [("e",), ("F",), ("c1", "c2"), ("d",), ("w",), ("m",)]
    for group in groups:
        l0 = sum(j0[n] * sp0[n] for n in group)
        l1 = sum(j1[n] * sp1[n] for n in group)
        assert l1 == pytest.approx(l0, rel=1e-12), group
    if case == "clutch_lock":
        ja, jb = j0["c1"], j0["c2"]
        loss = -0.5 * ja * jb / (ja + jb) * (sp0["c1"] - sp0["c2"]) ** 2
        assert d_e == pytest.approx(loss, rel=1e-9)
    assert d_e == pytest.approx(
        plant.stored_energy_j(after) - plant.stored_energy_j(before), rel=1e-12, abs=1e-12
    )


# ---------------------------------------------------------------------------- closed forms


def road_force_n(v_m_s: float) -> float:
    """Eq. 17 on the level, as a force: ``mu_rr M g + 1/2 rho C_d A v^2``."""
    r = VEHICLE.road
    return (
        r.rolling_resistance_coefficient * r.vehicle_mass_kg * r.gravity_m_s2
        + 0.5 * r.air_density_kg_m3 * r.drag_coefficient * r.frontal_area_m2 * v_m_s**2
    )


def coast_mass_kg() -> float:
    """Effective mass in neutral: the wheel node (wheels + car), and the output shaft, the
    differential and the motor rotor, which turn with the wheels through the final drive."""
    wheel_side = (
        DP.wheel_inertia_kg_m2
        + DP.vehicle_mass_kg * R_W**2
        + (DP.output_shaft_inertia_kg_m2 + DP.motor_inertia_kg_m2) * I_F**2
        + DP.differential_inertia_kg_m2
    )
    return wheel_side / R_W**2


def test_coast_down_in_neutral_follows_eq17() -> None:
    """From 100 km/h, neutral, clutch released: deceleration ``F(v) / M_eff`` within 0.5 %
    (central differences over +-0.25 s, where the 7 Hz wheel-side mode averages out to
    ~1e-4), and the speed against the closed-form solution of ``M_eff v' = -(a + b v^2)``
    within 0.05 % over 30 s."""
    plant = Plant(VEHICLE, dt_s=DT_S)
    s0 = plant.initial_state(vehicle_speed_kmh=100.0, gear=0, clutch_locked=False)
    idle = PlantInputs(throttle_pct=0.0, clutch_position_pct=100.0, gear_request=0)
    states = run(plant, s0, lambda t: idle, 30.0)
    v = np.array([plant.speeds_rad_s(s)["w"] * R_W for s in states])
    m_eff = coast_mass_kg()
    h = int(0.25 / DT_S)
    for t_s in (1.0, 5.0, 10.0, 20.0, 29.0):
        k = int(round(t_s / DT_S))
        decel = -(v[k + h] - v[k - h]) / (2 * h * DT_S)
        assert decel == pytest.approx(road_force_n(v[k]) / m_eff, rel=5e-3), t_s
    r = VEHICLE.road
    a = r.rolling_resistance_coefficient * r.vehicle_mass_kg * r.gravity_m_s2
    b = 0.5 * r.air_density_kg_m3 * r.drag_coefficient * r.frontal_area_m2
    t = np.arange(len(states)) * DT_S
    v_exact = math.sqrt(a / b) * np.tan(
        np.arctan(v[0] * math.sqrt(b / a)) - math.sqrt(a * b) / m_eff * t
    )
    assert np.max(np.abs(v - v_exact) / v_exact) < 5e-4
    assert v[-1] < 0.75 * v[0]  # it did coast down


def balancing_grade_rad(wheel_speed_rad_s: float, drive_at_wheel_nm: float) -> float:
    """Grade at which ``drive_at_wheel`` + gravity balance eq. 17's resistance exactly."""
    r = VEHICLE.road
    mg_r = r.vehicle_mass_kg * r.gravity_m_s2 * R_W
    v = wheel_speed_rad_s * R_W
    drag_nm = 0.5 * r.air_density_kg_m3 * r.drag_coefficient * r.frontal_area_m2 * v * v * R_W
    x = (drive_at_wheel_nm - drag_nm) / mg_r  # sin th + mu cos th = x
    mu = r.rolling_resistance_coefficient
    return math.asin(x / math.hypot(1.0, mu)) - math.atan(mu)


@pytest.mark.parametrize("motor_nm", [0.0, 30.0])
def test_steady_speed_with_wheel_torque_equal_to_road_load(motor_nm: float) -> None:
    """A constant wheel-side torque equal to eq. 17's road load at 80 km/h holds 80 km/h
    within 0.05 km/h over 20 s: downhill gravity alone, or the motor (30 Nm through the final
    drive; it cannot give all 170 Nm at 80 km/h) plus gravity for the rest. Neutral, clutch
    released."""
    plant = Plant(VEHICLE, dt_s=DT_S)
    s0 = plant.initial_state(vehicle_speed_kmh=80.0, gear=0, clutch_locked=False)
    s0 = s0._replace(motor_torque_nm=motor_nm)  # the inverter is already delivering it
    grade = balancing_grade_rad(plant.speeds_rad_s(s0)["w"], motor_nm * I_F)
    u = PlantInputs(
        clutch_position_pct=100.0, gear_request=0, motor_torque_cmd_nm=motor_nm, grade_rad=grade
    )
    states = run(plant, s0, lambda t: u, 20.0)
    v = np.array([readings(plant, s).vehicle_speed_kmh for s in states])
    assert np.max(np.abs(v - 80.0)) < 0.05


@pytest.mark.parametrize("gear", [1, 2, 3, 4, 5])
def test_kinematics_engine_to_vehicle_speed(gear: int) -> None:
    """Locked clutch, gear in: ``omega_e / v = i_gear i_f / r_w``, to 1e-12 from
    ``initial_state`` and within 1e-9 after 1 s of cruising with zero net torque (engine
    torque zero at its speed, road load balanced by the grade), also through the readings'
    units (rpm per km/h)."""
    plant = Plant(VEHICLE, dt_s=DT_S)
    ratio = DP.ratio(gear) * I_F / R_W  # rad/s of engine per m/s
    v_kmh = 2000.0 * RPM / ratio * 3.6  # engine at 2000 rpm
    s = plant.initial_state(vehicle_speed_kmh=v_kmh, gear=gear, clutch_locked=True)
    sp = plant.speeds_rad_s(s)
    assert sp["e"] / (sp["w"] * R_W) == pytest.approx(ratio, rel=1e-12)
    e = VEHICLE.engine
    from plant import engine as eng

    t_full, t_fric = eng.full_load_torque_nm(e, sp["e"]), eng.friction_torque_nm(e, sp["e"])
    throttle = 100.0 * t_fric / (t_full + t_fric)  # net engine torque zero
    assert eng.engine_torque_nm(e, sp["e"], throttle) == pytest.approx(0.0, abs=1e-9)
    u = PlantInputs(
        throttle_pct=throttle,
        clutch_position_pct=0.0,
        gear_request=gear,
        grade_rad=balancing_grade_rad(sp["w"], 0.0),
    )
    s1 = run(plant, s, lambda t: u, 1.0)[-1]
    sp1 = plant.speeds_rad_s(s1)
    assert sp1["e"] / (sp1["w"] * R_W) == pytest.approx(ratio, rel=1e-9)
    assert sp1["w"] == pytest.approx(sp["w"], rel=1e-9)
    rd = readings(plant, s1)
    rpm_per_kmh = ratio * 30.0 / math.pi / 3.6
    assert rd.engine_speed_rpm / rd.vehicle_speed_kmh == pytest.approx(rpm_per_kmh, rel=1e-9)


def test_readings_agree_with_the_topology_springs_and_speeds(shift_run) -> None:
    """The readings (indices looked up once per topology, zero incidences left out) against
    the topology's own springs and the named speeds, in every topology of the run."""
    plant, states = shift_run
    seen = set()
    dp = VEHICLE.driveline
    for s in states[::7]:
        seen.add(s.key)
        rd = readings(plant, s)
        sp = plant.speeds_rad_s(s)
        drive = plant.spring_torque_nm(s, "drive_shaft")
        out = plant.spring_torque_nm(s, "output_shaft")
        scale = 1.0 + abs(drive)
        assert rd.drive_shaft_torque_nm == pytest.approx(drive, rel=1e-12, abs=1e-12 * scale)
        assert rd.gearbox_output_torque_nm == pytest.approx(out, rel=1e-12, abs=1e-9)
        assert rd.output_shaft_torque_nm * dp.final_drive_ratio == pytest.approx(drive, rel=1e-12)
        assert rd.vehicle_speed_kmh == pytest.approx(sp["w"] * R_W * 3.6, rel=1e-15, abs=1e-15)
        assert rd.engine_speed_rpm == pytest.approx(sp["e"] * 30.0 / math.pi, rel=1e-12)
        slip = (sp["c1"] - sp["c2"]) * 30.0 / math.pi
        assert rd.clutch_slip_rpm == pytest.approx(slip, abs=1e-9)
        assert rd.distance_m == pytest.approx(plant.distance_m(s), rel=1e-15)
        assert (rd.gear_engaged, rd.clutch_locked) == (s.key.gear, s.key.clutch_locked)
        assert rd.soc_pct == pytest.approx(100.0 * s.battery.soc, rel=1e-15)
    assert len(seen) >= 4  # slipping, locked, neutral, the new gear


# ---------------------------------------------------------------------------- events


def ledger_event_time_s(plant: Plant, states: list[PlantState], kind: str) -> float:
    """Where inside its step the plant put the first clutch lock / synchroniser lock-up.

    From the energy ledger: over the event step the friction torque ``T`` (held) dissipates
    ``T int_0^{alpha dt} |slip| dt = T |slip_0| alpha dt / 2`` for a slip falling linearly
    to zero, so ``alpha = 2 dE / (T |slip_0| dt)``.
    """
    if kind == "clutch":
        k = next(k for k, s in enumerate(states) if s.key.clutch_locked)
        a, b = states[k - 1], states[k]
        sp = plant.speeds_rad_s(a)
        slip0, torque = abs(sp["c1"] - sp["c2"]), abs(b.clutch_torque_nm)
        d_e = b.energy.clutch_dissipated_j - a.energy.clutch_dissipated_j
    else:
        k = next(k for k, s in enumerate(states) if k and s.key.gear == 2)
        a, b = states[k - 1], states[k]
        sp = plant.speeds_rad_s(a)
        i_t = DP.ratio(2)
        slip0 = abs(sp["g"] / i_t - sp["d"])
        torque = VEHICLE.gearbox.synchroniser_capacity_nm * i_t  # on the output side
        d_e = b.energy.sync_dissipated_j - a.energy.sync_dissipated_j
    dt = b.time_s - a.time_s
    alpha = 2.0 * d_e / (torque * slip0 * dt)
    assert 0.0 < alpha <= 1.0 + 1e-9
    return a.time_s + alpha * dt


def test_clutch_lock_located_inside_the_step() -> None:
    """Launch at dt, dt/2, dt/4: the clutch lock instant moves by far less than 1 ms (the
    issue's bound) -- less than 0.05 ms. Were the lock taken at the step boundary, the
    instant would sit on each run's step grid and differ by up to a whole step; here it lies
    inside the step (0 < alpha < 1) and converges (first order, the ZOH of the engine and
    clutch torques)."""
    times = {}
    for div in (1, 2, 4):
        plant = Plant(VEHICLE, dt_s=DT_S / div, energy=True)
        states = run(plant, launch_start(plant), launch_and_shift, 1.6)
        times[div] = ledger_event_time_s(plant, states, "clutch")
    assert abs(times[1] - times[2]) < 5e-5
    assert abs(times[1] - times[4]) < 5e-5
    assert abs(times[2] - times[4]) < abs(times[1] - times[4])
    grid_offset = times[1] / DT_S - math.floor(times[1] / DT_S)
    assert 0.02 < grid_offset < 0.98  # not on the grid (else the check above is vacuous)


#: The 1 -> 2 shift at dt = 1 ms with the 409 Hz plate/input-shaft mode (clutch open,
#: neutral: I_c2 against I_g on K_is, 0.1 % damped) ringing: the synchroniser slip at 2.865 s
#: is 34 rad/s and falling at ~50 rad/s per ms with the ringing superposed, so it dips through
#: zero inside the next step and is back above zero at its end. The step ends alone do not
#: show the crossing (the plant missed it until it sampled the slip inside the step, a696f0d).
#: The ringing is set up as the pair selection did before it kept the speeds (docs/model.md
#: section 6): ``g`` scaled by ``I_g(1st) / I_g(2nd)`` at the selection, the plate left behind.
SYNC_PROBE_S = 2.865


@pytest.fixture(scope="module")
def sync_probe() -> tuple[Plant, PlantState, PlantInputs]:
    plant = Plant(VEHICLE, dt_s=DT_S)
    s = run(plant, launch_start(plant), launch_and_shift, SHIFT_SELECT_S)[-1]
    assert s.key == TopologyKey(False, 0, 1)
    new = TopologyKey(False, 0, 2)
    x, _ = plant.switch_topology(s.x, s.key, new)
    x = x.copy()
    j1, j2 = node_inertias_kg_m2(1)["g"], node_inertias_kg_m2(2)["g"]
    x[plant.table(new).node_of[NODE_NAMES.index("g")]] *= j1 / j2
    s = s._replace(key=new, x=x)
    k0 = int(round(SHIFT_SELECT_S / DT_S))
    for k in range(k0, int(round(SYNC_PROBE_S / DT_S))):
        s = plant.step(s, launch_and_shift((k + 0.5) * DT_S))
    assert s.key == new
    return plant, s, launch_and_shift(SYNC_PROBE_S + 0.5 * DT_S)


def _sync_slip(plant: Plant, s: PlantState) -> float:
    sp = plant.speeds_rad_s(s)
    return sp["g"] / DP.ratio(2) - sp["d"]


def test_synchroniser_slip_crosses_zero_inside_the_probe_step(sync_probe) -> None:
    """The case is what it claims: the same inputs in 16 sub-steps of dt/16 engage 2nd
    inside the step (the slip reaches zero at ~2.86569 s), from a slip far from zero."""
    plant, s, u = sync_probe
    assert _sync_slip(plant, s) > 30.0
    sub = s
    for _ in range(16):
        sub = plant.step(sub, u, DT_S / 16)
        if sub.key.gear:
            break
    assert sub.key.gear == 2 and sub.time_s < s.time_s + DT_S - 1e-9


def test_synchroniser_lock_found_inside_the_step(sync_probe) -> None:
    """A crossing and return of the synchroniser slip inside one 1 ms step engages the gear
    in that step."""
    plant, s, u = sync_probe
    assert plant.step(s, u).key.gear == 2


def test_synchroniser_lock_time_converges_with_the_step() -> None:
    """Gear-in instant (end of the lock-up step) at dt and dt/8 within half a step (it was
    2.25 ms late at dt = 1 ms while the crossing was searched at the step ends only)."""
    times = {}
    for div in (1, 8):
        plant = Plant(VEHICLE, dt_s=DT_S / div)
        states = run(plant, launch_start(plant), launch_and_shift, 2.9)
        times[div] = next(s.time_s for s in states if s.key.gear == 2)
    assert abs(times[1] - times[8]) < 0.5 * DT_S


def _unlock_case(t: float) -> PlantInputs:
    """3rd gear, clutch held at 45 % release travel (static capacity 125 Nm), throttle
    ramping 50 -> 100 % over 1 s: the torque the lock carries passes the capacity at
    ~0.8121 s, in the middle of a 1 ms step."""
    return PlantInputs(
        throttle_pct=ramp(t, 0.0, 1.0, 50.0, 100.0), clutch_position_pct=45.0, gear_request=3
    )


def _unlock_instant_s(div: int) -> float:
    """Start of the step in which the plant at ``dt / div`` unlocked the clutch."""
    plant = Plant(VEHICLE, dt_s=DT_S / div)
    s0 = plant.initial_state(vehicle_speed_kmh=50.0, gear=3, clutch_locked=True)
    states = run(plant, plant.settle(s0, _unlock_case(0.0)), _unlock_case, 1.0)
    assert states[0].key.clutch_locked
    return next(a.time_s for a, b in zip(states, states[1:]) if not b.key.clutch_locked)


def test_clutch_unlock_converges_with_the_step() -> None:
    """The unlock instant converges as dt shrinks (dt/8 and dt/16 agree to one dt/8 step):
    the precondition of the test below."""
    assert abs(_unlock_instant_s(8) - _unlock_instant_s(16)) <= DT_S / 8 + 1e-9


def test_clutch_unlock_located_inside_the_step() -> None:
    """At dt = 1 ms the unlock falls in the same step as at dt/16 (it was taken at the start
    of the next step, 0.81 ms late, before the unlock was located inside the step)."""
    assert abs(_unlock_instant_s(1) - _unlock_instant_s(16)) < 0.25 * DT_S


# ---------------------------------------------------------------------------- purity


def _fields_equal(a: PlantState, b: PlantState) -> bool:
    for name in PlantState._fields:
        va, vb = getattr(a, name), getattr(b, name)
        if isinstance(va, np.ndarray):
            if va.tobytes() != vb.tobytes() or va.shape != vb.shape:
                return False
        elif va != vb:
            return False
    return True


def test_step_is_pure(shift_run) -> None:
    """``step`` does not touch its input state, in every kind of step (slipping, lock,
    unlock, gear out, pair selection, synchroniser, locked); states are read-only."""
    plant, states = shift_run
    for k in range(0, len(states) - 1, 7):
        s = states[k]
        snapshot = s._replace(x=s.x.copy())
        s_next = plant.step(s, launch_and_shift((k + 0.5) * DT_S))
        assert _fields_equal(s, snapshot)
        assert not s.x.flags.writeable and not s_next.x.flags.writeable
        assert s_next.x is not s.x
    with pytest.raises(ValueError):
        states[-1].x[0] = 0.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        PlantInputs().throttle_pct = 1.0  # type: ignore[misc]


def test_identical_runs_are_bit_identical(shift_run) -> None:
    """Two plants, same inputs: every state equal bit for bit (speeds, deflections, ledger,
    battery, idle controller). Without the energy ledger the plant builds its event sub-step
    flows as powers of the 1/64-step flow instead of by ``expm``: the same trajectory and
    the same topology sequence to round-off (1e-10 rad/s, 1e-10 rad)."""
    _, states = shift_run
    again = Plant(VEHICLE, dt_s=DT_S, energy=True)
    states2 = run(again, launch_start(again), launch_and_shift, SHIFT_END_S)
    assert len(states2) == len(states)
    assert all(_fields_equal(a, b) for a, b in zip(states, states2))
    lean = Plant(VEHICLE, dt_s=DT_S, energy=False)
    states3 = run(lean, launch_start(lean), launch_and_shift, SHIFT_END_S)
    assert [s.key for s in states3] == [s.key for s in states]
    assert max(float(np.max(np.abs(a.x - b.x))) for a, b in zip(states, states3)) < 1e-10


def test_plant_inputs_helper_is_an_ordinary_plant_inputs() -> None:
    """``plant_inputs`` (the closed loop's per-step constructor) gives the same object as the
    dataclass: equal, same hash and repr, every field in place, still frozen."""
    values = (12.5, 40.0, 3, -20.0, 7.5, 0.01, False, 60.0)
    fast, ref = plant_inputs(*values), PlantInputs(*values)
    assert fast == ref and hash(fast) == hash(ref) and repr(fast) == repr(ref)
    assert dataclasses.astuple(fast) == values
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.throttle_pct = 0.0  # type: ignore[misc]


def test_downshift_synchroniser_brings_the_input_side_to_speed() -> None:
    """A 5 -> 2 at 50 km/h, coasting with the clutch open: from the pair selection the
    synchroniser's cone accelerates the whole input side (clutch plate and gearbox input) to
    2nd's speed, which takes ``t = (J_c2 + J_g) |w_g - i_2 w_d| / T_sync`` (150 ms here;
    within -50 % / +10 %: the output shaft rings on the cone's reaction and may meet the
    input side early). The selection keeps the speeds (docs/model.md section 6): when it
    conserved the model's momentum, ``g`` jumped by ``J_g(5th) / J_g(2nd)`` (x2.6) and the
    gear went in within the selection's own step, the plate 100-140 rad/s off (the braking
    down-shift jolts of Artemis)."""
    plant = Plant(VEHICLE, dt_s=DT_S)
    start = plant.initial_state(vehicle_speed_kmh=50.0, gear=5, clutch_locked=False)

    def coast(t: float) -> PlantInputs:
        return PlantInputs(
            throttle_pct=0.0, clutch_position_pct=100.0, gear_request=0 if t < 0.05 else 2
        )

    states = run(plant, start, coast, 0.4)
    k_sel = next(k for k, s in enumerate(states) if s.key == TopologyKey(False, 0, 2))
    k_in = next(k for k, s in enumerate(states) if s.key.gear == 2)
    before = plant.speeds_rad_s(states[k_sel - 1])
    j = node_inertias_kg_m2(2)
    slip = abs(before["g"] - DP.ratio(2) * before["d"])
    full_s = (j["c2"] + j["g"]) * slip / VEHICLE.gearbox.synchroniser_capacity_nm
    measured_s = (k_in - (k_sel - 1)) * DT_S
    assert full_s > 0.1  # a real synchronisation, not a few steps
    assert 0.5 * full_s <= measured_s <= 1.1 * full_s
