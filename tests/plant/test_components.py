"""Component models against closed-form values: maps, clutch, engine, motor, battery, road."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from plant import battery as bat
from plant import clutch as clu
from plant import engine as eng
from plant import motor as mot
from plant import road
from plant.maps import Table1D, Table2D, builtin_map, list_builtin_maps, parse_map_csv, read_map_csv
from plant.vehicle import RPM, load_vehicle

REF = load_vehicle("reference")
E, M, B, C, R = REF.engine, REF.motor, REF.battery, REF.clutch, REF.road


# ------------------------------------------------------------------------------------ maps


def test_table1d_exact_at_grid_points_and_midpoints():
    t = Table1D([0.0, 1.0, 3.0, 4.0], [2.0, -1.0, 5.0, 5.5])
    for x, y in zip(t.x, t.y):
        assert t(x) == y
    assert t(0.5) == pytest.approx(0.5)
    assert t(2.0) == pytest.approx(2.0)
    assert t(3.5) == pytest.approx(5.25)
    assert t(-10.0) == 2.0 and t(10.0) == 5.5  # clamped


def test_table2d_exact_at_grid_points_and_cell_centres():
    x, y = (0.0, 1.0, 3.0), (10.0, 20.0, 40.0, 50.0)
    z = [[1.0, 2.0, 4.0, 8.0], [3.0, 5.0, 7.0, 11.0], [13.0, 17.0, 19.0, 23.0]]
    t = Table2D(x, y, z)
    for i, xi in enumerate(x):
        for j, yj in enumerate(y):
            assert t(xi, yj) == z[i][j]
    for i in range(len(x) - 1):
        for j in range(len(y) - 1):
            centre = (z[i][j] + z[i + 1][j] + z[i][j + 1] + z[i + 1][j + 1]) / 4
            assert t((x[i] + x[i + 1]) / 2, (y[j] + y[j + 1]) / 2) == pytest.approx(centre)
    assert t(-5.0, 0.0) == 1.0 and t(9.0, 99.0) == 23.0 and t(9.0, 0.0) == 13.0


@settings(max_examples=200, deadline=None)
@given(st.floats(-1.0, 5.0), st.floats(5.0, 60.0))
def test_table2d_reproduces_a_bilinear_function_everywhere(x, y):
    def f(a: float, b: float) -> float:
        return 1.5 - 2.0 * a + 0.25 * b + 0.125 * a * b

    xs, ys = (0.0, 1.0, 3.0, 4.0), (10.0, 20.0, 40.0, 50.0)
    t = Table2D(xs, ys, [[f(a, b) for b in ys] for a in xs])
    xc, yc = min(max(x, 0.0), 4.0), min(max(y, 10.0), 50.0)
    assert t(x, y) == pytest.approx(f(xc, yc), abs=1e-12)


def test_tables_reject_bad_axes():
    with pytest.raises(ValueError, match="strictly increasing"):
        Table1D([0.0, 0.0, 1.0], [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="rows"):
        Table2D([0.0, 1.0], [0.0, 1.0], [[1.0, 2.0]])
    with pytest.raises(ValueError, match="non-finite"):
        Table1D([0.0, 1.0], [1.0, math.nan])


def test_map_csv_parser_reads_axes_and_rejects_bad_headers():
    m = read_map_csv(builtin_map("saturn_fc_si63_fuel_g_s.csv"))
    assert (m.row_label, m.quantity, m.column_unit) == ("speed_rpm", "fuel_g_s", "nm")
    assert m.columns[-1] == 135.81 and m.rows[0] == 701.0 and m.values[1][7] == 1.088
    one = read_map_csv(builtin_map("uqm_mc_pm8_max_torque.csv"))
    assert not one.is_2d and one.table1d()(250.0) == pytest.approx(18.36)
    with pytest.raises(ValueError, match="column header"):
        parse_map_csv("speed_rpm,a_at_1_nm,b\n0,1,2\n1,2,3\n", "bad.csv")
    with pytest.raises(ValueError, match="line 3"):
        parse_map_csv("speed_rpm,a_at_1_nm,a_at_2_nm\n0,1,2\n1,2\n", "ragged.csv")
    assert set(list_builtin_maps()) >= {"uqm_mc_pm8_efficiency.csv", "saturn_fc_si63_fuel_g_s.csv"}


def test_plant_modules_import_no_io_or_time():
    forbidden = {"can", "cantools", "time", "threading", "hil", "ecu_sim", "dbc"}
    root = Path(__file__).resolve().parents[2] / "plant"
    for name in (
        "maps",
        "clutch",
        "engine",
        "motor",
        "battery",
        "road",
        "gearbox",
        "errors",
        "vehicle",
    ):
        tree = ast.parse((root / f"{name}.py").read_text())
        for node in ast.walk(tree):
            mods = []
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                mods = [node.module]
            for mod in mods:
                assert mod.split(".")[0] not in forbidden, f"plant/{name}.py imports {mod}"


# ------------------------------------------------------------------------------------ clutch


def test_clutch_active_radius_eq16_by_hand():
    # r_o = 105 mm, r_i = 72.5 mm: 2/3 (0.001157625 - 0.000381078125) / (0.011025 - 0.00525625)
    assert clu.active_radius_m(C) == pytest.approx(2 / 3 * 0.000776546875 / 0.00576875, rel=1e-12)
    assert clu.active_radius_m(C) == pytest.approx(0.0897418, abs=1e-7)


def test_clutch_capacity_is_1p5_engine_peak_engaged_and_zero_released():
    peak = max(eng.full_load_torque_nm(E, n * RPM) for n in range(1000, 7000, 10))
    engaged = clu.slip_torque_capacity_nm(C, 0.0)
    assert engaged == pytest.approx(2 * 0.28 * 4550.0 * 0.0897418, rel=1e-6)
    assert engaged / peak == pytest.approx(1.5, abs=0.02)
    assert clu.static_torque_capacity_nm(C, 0.0) / engaged == pytest.approx(0.32 / 0.28)
    assert clu.slip_torque_capacity_nm(C, 100.0) == 0.0
    assert clu.static_torque_capacity_nm(C, 100.0) == 0.0
    assert clu.slip_torque_capacity_nm(C, 70.0) == 0.0  # open by 65 %
    caps = [clu.slip_torque_capacity_nm(C, x) for x in range(0, 101)]
    assert all(b <= a for a, b in zip(caps, caps[1:]))
    assert clu.clamp_force_n(C, 45.0) == pytest.approx(4550.0 * 0.48)  # (0.60 + 0.36) / 2


# ------------------------------------------------------------------------------------ engine


def test_generic_engine_peak_power_70kw_at_5500rpm():
    w0 = 5500 * RPM
    assert eng.full_load_torque_nm(E, w0) * w0 == pytest.approx(70e3, rel=1e-3)
    powers = [(eng.full_load_torque_nm(E, n * RPM) * n * RPM, n) for n in range(1000, 7001, 10)]
    assert max(powers)[1] == 5500


def test_generic_engine_peak_torque_152nm_at_2750rpm():
    t_peak, n_peak = max((eng.full_load_torque_nm(E, n * RPM), n) for n in range(500, 7001, 10))
    assert n_peak == 2750
    assert t_peak == pytest.approx(1.25 * 70e3 / (5500 * RPM), rel=1e-9)  # 151.92 Nm
    assert t_peak == pytest.approx(152.0, abs=0.5)


def test_generic_engine_safe_at_zero_and_zero_above_max_speed():
    assert eng.full_load_torque_nm(E, 0.0) == pytest.approx(70e3 / (5500 * RPM))  # P_max/w0
    assert eng.full_load_torque_nm(E, 7001 * RPM) == 0.0
    assert eng.full_load_torque_nm(E, -1.0) == 0.0
    assert eng.engine_torque_nm(E, 7100 * RPM, 100.0) == -eng.friction_torque_nm(E, 7100 * RPM)


def test_engine_throttle_interpolates_between_friction_and_full_load():
    w = 3000 * RPM
    tf = 11.1408 * (0.97 + 0.15 * 3 + 0.05 * 9)  # Heywood tfmep [bar] x 1.4 L / (4 pi)
    assert eng.friction_torque_nm(E, w) == pytest.approx(tf, rel=1e-4)
    assert 10.0 < eng.friction_torque_nm(E, 1000 * RPM) < eng.friction_torque_nm(E, 4000 * RPM) < 27
    assert eng.engine_torque_nm(E, w, 100.0) == pytest.approx(eng.full_load_torque_nm(E, w))
    half = eng.engine_torque_nm(E, w, 50.0)
    assert half == pytest.approx(0.5 * eng.full_load_torque_nm(E, w) - 0.5 * tf, rel=1e-4)
    # closed throttle: engine braking (fuel cut or not)
    assert eng.engine_torque_nm(E, w, 0.0) == pytest.approx(-tf, rel=1e-4)
    assert eng.engine_torque_nm(E, 1000 * RPM, 0.0) < 0.0
    assert eng.friction_torque_nm(E, 0.0) == 0.0
    assert eng.friction_torque_nm(E, -50.0) == -eng.friction_torque_nm(E, 50.0)


def test_engine_fuel_cut_stall_and_idle_flow():
    assert eng.fuel_rate_g_s(E, 3000 * RPM, -20.0, 0.0) == 0.0  # overrun fuel cut
    assert not eng.combustion_on(E, 3000 * RPM, 0.0)
    assert eng.combustion_on(E, 1000 * RPM, 0.0)  # below the cut-off speed: fuel stays on
    assert eng.engine_torque_nm(E, 250 * RPM, 100.0) == pytest.approx(
        -eng.friction_torque_nm(E, 250 * RPM)
    )  # stalled: no combustion torque
    assert eng.fuel_rate_g_s(E, 250 * RPM, 0.0, 20.0) == 0.0
    idle = eng.idle_feedforward_pct(E)
    assert eng.engine_torque_nm(E, E.idle_speed_rad_s, idle) == pytest.approx(0.0, abs=1e-9)
    # idle flow: the Saturn map's zero-torque column 0.1935 g/s resized by 70/63
    assert eng.fuel_rate_g_s(E, E.idle_speed_rad_s, 0.0, idle) == pytest.approx(0.1935 * 70 / 63)


def test_fuel_map_resized_by_70_over_63_with_bsfc_preserved():
    raw = read_map_csv(builtin_map("saturn_fc_si63_fuel_g_s.csv")).table2d(RPM)
    # a grid point of the file, at its resized torque
    assert E.fuel_map(2000 * RPM, 58.47 * 70 / 63) == pytest.approx(1.004 * 70 / 63)

    def best_bsfc(t: Table2D) -> float:
        return min(t(w, q) / (w * q) * 3.6e6 for w in t.x for q in t.y[1:])

    assert best_bsfc(E.fuel_map) == pytest.approx(best_bsfc(raw), rel=1e-9)
    assert best_bsfc(raw) == pytest.approx(248.0, abs=1.0)


def test_tabulated_torque_map_reproduces_the_formula_at_its_grid():
    speeds = [n * RPM for n in range(500, 7001, 500)]
    throttles = [0.0, 10.0, 25.0, 50.0, 75.0, 100.0]
    tab = eng.generic_engine_torque_map(E, speeds, throttles)
    e_tab = _replace(E, torque_map=tab)
    for w in speeds[1:-1]:
        for th in throttles[1:]:
            assert eng.engine_torque_nm(e_tab, w, th) == pytest.approx(
                eng.engine_torque_nm(E, w, th), abs=1e-9
            )
    assert eng.estimated_torque_nm(E, 2000 * RPM, 40.0) == eng.engine_torque_nm(E, 2000 * RPM, 40.0)


def _replace(obj, **kw):
    import dataclasses

    return dataclasses.replace(obj, **kw)


def _run_idle(load_nm: float, t_end_s: float, speed0_rad_s: float, request_pct: float = 0.0):
    """Declutched engine (I_e + I_F + I_c1) under the idle controller, explicit Euler at 1 ms."""
    d = REF.driveline
    inertia = d.engine_inertia_kg_m2 + d.flywheel_inertia_kg_m2 + d.clutch_drum_inertia_kg_m2
    state, w, dt = eng.IdleState(), speed0_rad_s, 1e-3
    throttles, speeds = [], []
    for _ in range(round(t_end_s / dt)):
        state, th = eng.idle_control(E, state, w, request_pct, dt)
        w += (eng.engine_torque_nm(E, w, th) - load_nm) / inertia * dt
        throttles.append(th)
        speeds.append(w)
    return state, speeds, throttles


def test_idle_controller_holds_idle_speed_under_load():
    state, speeds, throttles = _run_idle(load_nm=10.0, t_end_s=4.0, speed0_rad_s=600 * RPM)
    assert speeds[-1] == pytest.approx(E.idle_speed_rad_s, rel=0.005)
    assert min(speeds) > E.stall_speed_rad_s
    assert all(0.0 <= th <= E.idle_throttle_max_pct for th in throttles)
    assert state.integrator_pct > 0.0  # the integrator carries the 10 Nm load


def test_idle_controller_does_not_act_above_idle_or_against_the_driver():
    st0 = eng.IdleState(integrator_pct=5.0)
    _, th = eng.idle_control(E, st0, 2500 * RPM, 0.0, 1e-3)
    assert th == 0.0 and not eng.combustion_on(E, 2500 * RPM, th)  # overrun fuel cut intact
    _, th = eng.idle_control(E, st0, 3000 * RPM, 42.0, 1e-3)
    assert th == 42.0


def test_idle_controller_anti_windup_bounds_integrator():
    # a load the idle controller cannot carry: output saturates, integrator must not wind up
    state, speeds, throttles = _run_idle(load_nm=80.0, t_end_s=0.3, speed0_rad_s=800 * RPM)
    assert max(throttles) == E.idle_throttle_max_pct
    assert abs(state.integrator_pct) <= E.idle_throttle_max_pct


# ------------------------------------------------------------------------------------ motor


def test_motor_envelope_54nm_to_the_10kw_corner():
    base = 10e3 / 54.0
    assert mot.base_speed_rad_s(M) == pytest.approx(base)
    for w in (0.0, 50.0, base * 0.999):
        assert mot.torque_limit_nm(M, w) == 54.0 and mot.torque_limit_nm(M, -w) == 54.0
    for n in (2000, 3000, 4500, 6000):
        w = n * RPM
        assert mot.torque_limit_nm(M, w) * w == pytest.approx(10e3)
        assert mot.torque_limit_nm(M, -w) == mot.torque_limit_nm(M, w)
    assert mot.torque_limit_nm(M, 6001 * RPM) == 0.0


def test_motor_efficiency_map_scaled_to_54nm_and_10kw_corner():
    ts, ss = 54.0 / 20.335, (10e3 / 54.0) / (5000 * RPM)
    assert M.efficiency_map.y[-1] == pytest.approx(54.0)
    assert M.efficiency_map.x[-1] * M.efficiency_map.y[-1] == pytest.approx(10e3)
    # file grid points at their resized coordinates
    assert mot.efficiency(M, 3000 * RPM * ss, 9.038 * ts) == pytest.approx(0.89)
    assert mot.efficiency(M, 5000 * RPM * ss, 20.335 * ts) == pytest.approx(0.91)
    assert mot.efficiency(M, 4000 * RPM * ss, 6.778 * ts) == pytest.approx(0.91)
    # midpoint of a cell: the mean of its corners
    mid = (0.885 + 0.89 + 0.9 + 0.905) / 4
    assert mot.efficiency(M, 3250 * RPM * ss, (6.778 + 9.038) / 2 * ts) == pytest.approx(mid)
    # placeholder 0.1 at zero torque replaced by the lowest-torque column
    assert mot.efficiency(M, 3000 * RPM * ss, 0.0) == pytest.approx(0.8)
    # floor: the 500 rpm row's 0.18 at top torque
    assert mot.efficiency(M, 500 * RPM * ss, 20.335 * ts) == 0.5
    # held at the top-speed row in the constant-power range
    assert mot.efficiency(M, 4000 * RPM, 20.0) == mot.efficiency(M, 5000 * RPM * ss, 20.0)


@pytest.mark.parametrize("speed_rad_s", [100.0, -150.0, 400.0])
def test_motor_electrical_power_sign_and_symmetric_losses(speed_rad_s):
    t = 30.0 if abs(speed_rad_s) < 200 else 20.0
    eta = mot.efficiency(M, speed_rad_s, t * math.copysign(1.0, speed_rad_s))
    p_mech = t * abs(speed_rad_s)
    motoring = mot.electrical_power_w(M, speed_rad_s, math.copysign(t, speed_rad_s))
    generating = mot.electrical_power_w(M, speed_rad_s, -math.copysign(t, speed_rad_s))
    assert motoring == pytest.approx(p_mech / eta)
    assert motoring > p_mech > 0.0
    assert -p_mech < generating < 0.0
    loss = motoring - p_mech
    assert generating - (-p_mech) == pytest.approx(loss)  # same losses both quadrants
    assert generating == pytest.approx(-p_mech * (2 - 1 / eta))
    assert mot.efficiency(M, speed_rad_s, -math.copysign(t, speed_rad_s)) == pytest.approx(
        2 - 1 / eta
    )
    assert mot.electrical_power_w(M, 0.0, 54.0) == 0.0


def test_motor_first_order_response_is_exact():
    dt, t, n = 1e-3, 0.0, 20
    for _ in range(n):
        t = mot.torque_response(M, t, 40.0, dt)
    assert t == pytest.approx(40.0 * (1 - math.exp(-n * dt / M.time_constant_s)), rel=1e-12)
    assert M.time_constant_s == 0.005


# ------------------------------------------------------------------------------------ battery


def test_battery_power_equals_voc_i_minus_r_i2():
    st0 = bat.BatteryState(0.6)
    v_oc = bat.open_circuit_voltage_v(B, 0.6)
    for p in (8000.0, 100.0, -6000.0):
        _, r = bat.battery_step(B, st0, p, 1e-3)
        assert not r.limited
        assert r.voltage_v * r.current_a == pytest.approx(p, rel=1e-12)
        assert v_oc * r.current_a - B.internal_resistance_ohm * r.current_a**2 == pytest.approx(p)
        assert r.voltage_v == pytest.approx(v_oc - B.internal_resistance_ohm * r.current_a)
        assert math.copysign(1.0, r.current_a) == math.copysign(1.0, p)


def test_battery_constant_power_discharge_matches_coulomb_count():
    power, t_end, dt = 6000.0, 200.0, 0.01  # 0.85 -> ~0.36
    state = bat.BatteryState(0.85)
    for _ in range(round(t_end / dt)):
        state, r = bat.battery_step(B, state, power, dt)
        assert not r.limited

    def dsoc(_t, y):
        v = bat.open_circuit_voltage_v(B, y[0])
        i = (v - math.sqrt(v * v - 4 * B.internal_resistance_ohm * power)) / (
            2 * B.internal_resistance_ohm
        )
        return [-i / (3600.0 * B.capacity_ah)]

    ref = solve_ivp(dsoc, (0.0, t_end), [0.85], rtol=1e-10, atol=1e-12).y[0, -1]
    assert (0.85 - state.soc) == pytest.approx(0.85 - ref, rel=0.005)
    # and by hand: energy / (mean voltage * capacity)
    assert 0.85 - state.soc == pytest.approx(power * t_end / (97.0 * 3600 * 7.0), rel=0.05)


def test_battery_limits_clamp_and_flag():
    dis, chg = bat.power_limits_w(B, 0.6)
    assert dis == B.discharge_power_max_w and chg == B.charge_power_max_w
    st0 = bat.BatteryState(0.6)
    _, r = bat.battery_step(B, st0, 50e3, 1e-3)
    assert r.limited and r.power_w == dis
    _, r = bat.battery_step(B, st0, -50e3, 1e-3)
    assert r.limited and r.power_w == -chg
    # taper: halfway through the band, half the power; none below soc_min
    half = B.soc_min + B.soc_taper_band / 2
    d_half, _ = bat.power_limits_w(B, half)
    assert d_half == pytest.approx(0.5 * min(B.discharge_power_max_w, _i_limit_power(half)))
    _, r = bat.battery_step(B, bat.BatteryState(B.soc_min - 0.01), 1000.0, 1e-3)
    assert r.limited and r.power_w == 0.0 and r.current_a == 0.0
    assert bat.power_limits_w(B, B.soc_max)[1] == 0.0
    # physical limit V^2 / 4R when the BMS limits are lifted
    free = _replace(B, discharge_current_max_a=1e4, discharge_power_max_w=1e6)
    v_oc = bat.open_circuit_voltage_v(B, 0.6)
    p_max = v_oc**2 / (4 * B.internal_resistance_ohm)
    assert bat.power_limits_w(free, 0.6)[0] == pytest.approx(p_max)


def _i_limit_power(soc: float) -> float:
    v, i = bat.open_circuit_voltage_v(B, soc), B.discharge_current_max_a
    return v * i - B.internal_resistance_ohm * i * i


# ------------------------------------------------------------------------------------ road


def test_road_load_eq17_by_hand_at_100kmh():
    v = 100 / 3.6
    by_hand = (0.012 * 1600 * 9.81 + 0.5 * 0.4 * 1.2 * 3.0 * v * v) * 0.312  # 232.10 Nm
    w = v / 0.312
    assert road.road_load_torque_nm(R, w, 0.0) == pytest.approx(by_hand, rel=1e-12)
    assert road.road_load_torque_nm(R, w, 0.0) == pytest.approx(232.10, abs=0.01)
    assert road.road_load_torque_nm(R, -w, 0.0) == pytest.approx(-by_hand)  # opposes motion
    grade = math.atan(0.05)
    g_t, res = road.road_load_components(R, w, grade)
    assert g_t == pytest.approx(1600 * 9.81 * math.sin(grade) * 0.312)
    assert res == pytest.approx(
        (0.012 * 1600 * 9.81 * math.cos(grade) + 0.5 * 0.4 * 1.2 * 3.0 * v * v) * 0.312
    )


def test_road_grade_always_downhill_and_no_motion_at_standstill():
    up, down = math.radians(3.0), math.radians(-3.0)
    assert road.road_load_torque_nm(R, 0.0, 0.0) == 0.0  # rolling resistance cannot push
    assert road.road_load_torque_nm(R, 0.0, up) > 0.0
    assert road.road_load_torque_nm(R, -5.0, up) == pytest.approx(
        road.road_load_components(R, -5.0, up)[0] - road.road_load_components(R, -5.0, up)[1]
    )
    assert road.road_load_components(R, 10.0, down)[0] < 0.0
    assert road.road_load_components(R, -10.0, down)[0] < 0.0
    assert road.road_load_components(R, 0.0, 0.0)[1] == pytest.approx(0.012 * 1600 * 9.81 * 0.312)


def test_brake_capacity_linear_and_about_1g():
    assert road.brake_torque_capacity_nm(R, 0.0) == 0.0
    assert road.brake_torque_capacity_nm(R, 50.0) == pytest.approx(0.5 * R.brake_torque_max_nm)
    assert road.brake_torque_capacity_nm(R, 150.0) == R.brake_torque_max_nm
    assert road.brake_torque_capacity_nm(R, -5.0) == 0.0
    d = REF.driveline
    decel_g = R.brake_torque_max_nm / (d.wheel_vehicle_inertia_kg_m2 / 0.312) / 9.81
    assert 0.95 < decel_g < 1.2
