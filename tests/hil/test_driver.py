"""Driver and shift strategy against a simple point-mass car with a slipping clutch.

The car (written here, independent of ``plant``): wheel force = clutch torque x ratio x final
drive x efficiency / r_w, road load (eq. 17) and brakes; the engine is the Generic Engine full
load with a constant drag and an idle governor; the clutch transmits up to a capacity that
falls linearly from full clamp (0 % travel) to nothing at the 60 % kiss point; the TCU is a
0.6 s shift (no drive while it runs) after which the new gear is engaged with the clutch
locked at the synchronous speed.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pytest

from hil.env.cycles import DriveCycle, load_cycle
from hil.env.driver import (
    ClutchMode,
    DemandAhead,
    Driver,
    DriverCommand,
    DriverObservation,
    DriverParams,
    DriverState,
    DriverTuning,
    LaunchParams,
    ShiftState,
    ShiftStrategy,
    launch_clutch_pct,
    start_state,
)
from plant.units import RAD_S_PER_RPM as RPM
from plant.vehicle import load_vehicle

P = DriverParams()


@dataclass
class PointMassCar:
    """Explicit-Euler point-mass car; mutable, test-only."""

    v_m_s: float = 0.0
    w_e_rad_s: float = 800.0 * RPM
    gear: int = 0
    locked: bool = False
    shift_end_s: float = -1.0
    shift_to: int = 0
    t_s: float = 0.0
    clutch_capacity_nm: float = 228.0
    kiss_pct: float = 60.0
    shift_s: float = 0.6
    engine_inertia_kg_m2: float = 0.62
    friction_nm: float = 12.0

    def sync_rad_s(self) -> float:
        return self.v_m_s / P.wheel_radius_m * P.overall_ratio(self.gear) if self.gear else 0.0

    def obs(self) -> DriverObservation:
        return DriverObservation(
            self.v_m_s * 3.6,
            self.w_e_rad_s / RPM,
            self.gear,
            self.t_s < self.shift_end_s,
            self.locked,
        )

    def engine_torque_nm(self, throttle_pct: float) -> float:
        idle_err = P.engine_idle_speed_rpm * RPM - self.w_e_rad_s
        f = (
            max(throttle_pct / 100.0, min(0.3, 0.02 * idle_err))
            if not self.locked
            else throttle_pct / 100.0
        )
        n = self.w_e_rad_s / RPM
        return f * P.full_load_torque_nm(n) - (1.0 - f) * self.friction_nm

    def step(self, cmd: DriverCommand, dt: float) -> None:
        shifting = self.t_s < self.shift_end_s
        cap = (
            0.0
            if shifting
            else self.clutch_capacity_nm
            * min(1.0, max(0.0, (self.kiss_pct - cmd.clutch_demand_pct) / self.kiss_pct))
        )
        t_e = self.engine_torque_nm(cmd.throttle_pct)
        road = P.road_load_n(self.v_m_s * 3.6) if self.v_m_s > 0.01 else 0.0
        brake = cmd.brake_pct / 100.0 * P.brake_torque_max_nm / P.wheel_radius_m
        i = P.overall_ratio(self.gear) * P.driveline_efficiency if self.gear else 0.0
        if self.locked:
            m = P.effective_mass_kg(self.gear)
            f = t_e * i / P.wheel_radius_m - road - (brake if self.v_m_s > 0.01 else 0.0)
            # torque the lock carries: engine torque minus what accelerates the engine
            t_c = t_e - self.engine_inertia_kg_m2 * f / m / P.wheel_radius_m * P.overall_ratio(
                self.gear
            )
            if abs(t_c) > cap:
                self.locked = False
            else:
                self.v_m_s = max(0.0, self.v_m_s + f / m * dt)
                self.w_e_rad_s = self.sync_rad_s()
        if not self.locked:
            slip = self.w_e_rad_s - self.sync_rad_s()
            t_c = cap * math.copysign(1.0, slip) if self.gear else 0.0
            m = P.effective_mass_kg(0)
            a = (t_c * i / P.wheel_radius_m - road) / m
            if self.v_m_s > 0.01 or a > brake / m:
                self.v_m_s = max(0.0, self.v_m_s + (a - brake / m) * dt)
            else:
                self.v_m_s = 0.0  # held by the brakes
            self.w_e_rad_s = max(0.0, self.w_e_rad_s + (t_e - t_c) / self.engine_inertia_kg_m2 * dt)
            slip2 = self.w_e_rad_s - self.sync_rad_s()
            if self.gear and cap > 0.0 and slip2 * slip <= 0.0:
                self.locked = True
                self.w_e_rad_s = self.sync_rad_s()
        self.t_s += dt
        self._tcu(cmd)

    def _tcu(self, cmd: DriverCommand) -> None:
        """Shift sequencing: gear out at once, gear in (clutch locked) after ``shift_s``."""
        if self.shift_end_s > 0.0 and self.t_s >= self.shift_end_s and self.gear != self.shift_to:
            self.gear = self.shift_to
            self.locked = self.gear != 0 and cmd.clutch_demand_pct <= 1.0
            if self.locked:
                self.w_e_rad_s = self.sync_rad_s()
        if self.t_s >= self.shift_end_s and cmd.gear_demand != self.shift_to:
            self.shift_to = cmd.gear_demand
            self.shift_end_s = self.t_s + self.shift_s
            self.gear, self.locked = 0, False


def run(
    driver: Driver,
    duration_s: float,
    dt_s: float = 0.02,
    car: PointMassCar | None = None,
    state: DriverState | None = None,
) -> dict[str, np.ndarray]:
    car = car or PointMassCar()
    st = state or driver.initial_state()
    rows = []
    for k in range(int(round(duration_s / dt_s))):
        t = k * dt_s
        obs = car.obs()
        st, cmd = driver.step(st, obs, t, dt_s)
        rows.append(
            (
                t,
                obs.vehicle_speed_kmh,
                driver.cycle.speed_at(t),
                obs.engine_speed_rpm,
                obs.gear_engaged,
                obs.shift_in_progress,
                obs.clutch_locked,
                cmd.throttle_pct,
                cmd.brake_pct,
                cmd.gear_demand,
                cmd.clutch_demand_pct,
                int(st.mode),
            )
        )
        car.step(cmd, dt_s)
    a = np.array(rows, dtype=float)
    names = (
        "t",
        "v",
        "v_ref",
        "n",
        "gear",
        "shifting",
        "locked",
        "thr",
        "brk",
        "gdem",
        "clutch",
        "mode",
    )
    return {n: a[:, i] for i, n in enumerate(names)}


def _settled(r: dict[str, np.ndarray], dt_s: float, settle_s: float = 1.5) -> np.ndarray:
    """Samples outside shifts and launches and ``settle_s`` after either ends."""
    busy = (r["shifting"] > 0) | (r["mode"] == int(ClutchMode.LAUNCH))
    mask = busy.copy()
    n = int(round(settle_s / dt_s))
    for i in np.flatnonzero(busy) if n else ():
        mask[i : i + n] = True
    return ~mask


def _gear_sequence(g: np.ndarray) -> list[int]:
    g = g[g > 0]
    return [int(x) for i, x in enumerate(g) if i == 0 or x != g[i - 1]]


@pytest.fixture(scope="module")
def nedc_400() -> dict[str, np.ndarray]:
    return run(Driver(load_cycle("nedc"), use_cycle_gears=True), 400.0)


def test_nedc_tracking_within_2_kmh_outside_shifts_and_launch(nedc_400):
    r = nedc_400
    ok = _settled(r, 0.02, settle_s=0.0)
    err = r["v"] - r["v_ref"]
    assert ok.mean() > 0.85  # most of the run is checked
    assert np.max(np.abs(err[ok])) <= 2.0
    assert np.max(np.abs(err)) <= 3.0  # even through shifts and launches


def test_nedc_follows_prescribed_gears(nedc_400):
    r = nedc_400
    c = load_cycle("nedc")
    steady = (r["shifting"] == 0) & (r["locked"] > 0)
    sched = np.array([c.gear_at(t) for t in r["t"]])
    sel = steady & (sched > 0)
    # the engaged gear is the scheduled one except within a shift's reach of a change
    assert np.mean(r["gear"][sel] == sched[sel]) > 0.97
    assert _gear_sequence(r["gear"][(r["t"] > 117) & (r["t"] < 195)]) == [1, 2, 3, 2]


def test_neutral_clutch_released_and_brake_held_while_the_cycle_idles(nedc_400):
    r = nedc_400
    idle = (r["t"] > 30.0) & (r["t"] < 45.0)  # ECE-15 row 6, 16 s N
    assert np.all(r["gdem"][idle] == 0)
    assert np.all(r["clutch"][idle] == 100.0)
    assert np.all(r["brk"][idle] >= 20.0) and np.all(r["thr"][idle] == 0.0)
    assert np.all(r["v"][idle] == 0.0)


def test_launch_in_first_with_slip_engagement(nedc_400):
    r = nedc_400
    w = (r["t"] >= 40.0) & (r["t"] < 60.0)  # second ECE-15 launch at 49 s
    launch = w & (r["mode"] == int(ClutchMode.LAUNCH))
    assert launch.any() and np.all(r["gear"][launch] == 1)
    first = np.flatnonzero(launch)[0]
    assert r["v"][first] < 0.5 and r["gear"][first - 1] == 1  # 1st preselected at standstill
    cl = r["clutch"][launch]
    assert r["clutch"][first - 1] == 100.0 and cl.max() < 100.0  # from released ...
    assert np.all(np.diff(cl[:5]) < 0.0) and cl[4] == 60.0  # ... quickly to the kiss point
    assert cl.min() < 50.0  # ... then clamping as the engine pulls away
    assert r["locked"][np.flatnonzero(launch)[-1] + 1] == 1  # launch ends when it locks
    assert np.all(r["clutch"][launch.nonzero()[0][-1] + 30 : np.flatnonzero(w)[-1]] <= 1e-9)


def test_stopping_releases_the_clutch_below_10_kmh(nedc_400):
    r = nedc_400
    c = load_cycle("nedc")
    ahead = c.speeds_at(r["t"] + 1.0)
    stopping = (r["v"] < 9.0) & (ahead < r["v"] - 1.0) & (r["t"] > 20.0)
    assert stopping.sum() > 100
    assert np.all(r["clutch"][stopping] == 100.0)


def test_no_gear_demand_change_while_a_shift_runs(nedc_400):
    r = nedc_400
    changes = np.flatnonzero(np.diff(r["gdem"]) != 0) + 1
    assert not np.any(r["shifting"][changes] > 0)


@pytest.fixture(scope="module")
def artemis() -> dict[str, np.ndarray]:
    return run(Driver(load_cycle("artemis-rural")), 1081.0)


def test_strategy_never_lugs_below_1000_rpm_above_first(artemis):
    r = artemis
    engaged = (r["gear"] > 1) & (r["locked"] > 0) & (r["shifting"] == 0) & (r["v"] > 1.0)
    # (the step the brake comes off is the one that asks for the down-shift: demand != gear)
    driving = engaged & (r["brk"] == 0.0) & (r["gdem"] == r["gear"])
    assert driving.sum() > 10000
    assert r["n"][driving].min() >= 1000.0
    assert r["n"].max() <= 6200.0
    # braking to a stop in 2nd (no shift into 1st under the brake): the clutch opens at the
    # stop declutch (900 rpm) or, at the latest, at the stall guard, never below it
    braking_in_2nd = engaged & (r["brk"] > 0.0) & (r["gear"] == 2)
    assert braking_in_2nd.sum() > 100
    assert r["n"][braking_in_2nd].min() >= 700.0 - 60.0  # one 10 ms step of deceleration


def test_strategy_respects_min_time_in_gear_except_forced(artemis):
    r = artemis
    i = np.flatnonzero(np.diff(r["gdem"]) != 0) + 1
    quick = np.flatnonzero(np.diff(r["t"][i]) < 2.0) + 1
    # within the minimum time only forced down-shifts (lug limit, kickdown) happen
    assert np.all(r["gdem"][i[quick]] < r["gdem"][i[quick] - 1])
    assert len(quick) < 0.15 * len(i) and len(i) < 200


def test_strategy_tracks_artemis_where_the_car_can(artemis):
    r = artemis
    ok = _settled(r, 0.02) & (r["thr"] < 99.0)
    err = r["v"] - r["v_ref"]
    assert np.percentile(np.abs(err[ok]), 99) <= 2.0
    assert r["v"][-1] == pytest.approx(0.0, abs=0.1)


@pytest.mark.parametrize("accel_m_s2", [0.3, 0.6])
def test_strategy_upshifts_monotonically_in_an_acceleration(accel_m_s2):
    t_ramp = 110.0 / 3.6 / accel_m_s2
    c = DriveCycle(
        "ramp",
        np.array([0.0, 3.0, 3.0 + t_ramp, 13.0 + t_ramp]),
        np.array([0.0, 0.0, 110.0, 110.0]),
    )
    r = run(Driver(c), 13.0 + t_ramp)
    seq = _gear_sequence(r["gear"][r["t"] < 3.0 + t_ramp])
    assert seq == sorted(seq) and len(set(seq)) == len(seq)
    assert seq[0] == 1 and seq[-1] >= 3


def test_shift_strategy_rules():
    s, p = ShiftStrategy(), P
    v_2000_in_3 = 2000.0 * RPM * P.wheel_radius_m / P.overall_ratio(3) * 3.6
    calm = ShiftState(last_change_s=0.0, throttle_filtered_pct=20.0)
    # up-shift at light throttle to the highest gear still inside the band (3 -> 5 skip)
    assert s.step(calm, p, speed_kmh=v_2000_in_3 * 1.3, gear=3, t_s=10.0) == 5
    assert s.step(calm, p, speed_kmh=v_2000_in_3 * 1.1, gear=3, t_s=10.0) == 4
    # ... but not within the minimum time in gear
    assert s.step(calm, p, speed_kmh=v_2000_in_3 * 1.3, gear=3, t_s=1.0) == 3
    # below the hard lug limit (960 rpm < 1000) a down-shift even inside the minimum time
    assert s.step(calm, p, speed_kmh=v_2000_in_3 * 0.48, gear=3, t_s=1.0) == 2
    # between it and the lug limit (1040 rpm, under 1100) only once the minimum time is over
    assert s.step(calm, p, speed_kmh=v_2000_in_3 * 0.52, gear=3, t_s=1.0) == 3
    assert s.step(calm, p, speed_kmh=v_2000_in_3 * 0.52, gear=3, t_s=2.0) == 2
    # kickdown: full throttle at 2000 rpm in 3rd -> the gear that reaches 3000 rpm, once the
    # minimum time in gear has passed (against hunting; issue 15)
    kick = s.filter_throttle(ShiftState(0.0, 100.0), 100.0, 0.01)
    assert kick.kickdown
    assert s.step(kick, p, speed_kmh=v_2000_in_3, gear=3, t_s=1.0) == 3
    assert s.step(kick, p, speed_kmh=v_2000_in_3, gear=3, t_s=2.5) == 2
    # over-speed up-shift
    v_6300_in_1 = 6300.0 * RPM * P.wheel_radius_m / P.overall_ratio(1) * 3.6
    assert s.step(kick, p, speed_kmh=v_6300_in_1, gear=1, t_s=0.5) == 2
    # hysteresis: every up-shift lands above the down-shift line of its gear
    for thr in (0.0, 20.0, 40.0, 60.0, 80.0, 100.0):
        for g in range(1, 5):
            n_up = s.up_rpm(thr)
            thr_next = min(100.0, thr * P.gear_ratios[g - 1] / P.gear_ratios[g])
            if s._in_band(p, n_up / P.engine_speed_rpm(1.0, g), g, g + 1, thr):
                assert n_up * P.gear_ratios[g] / P.gear_ratios[g - 1] > s.down_rpm(thr_next)


def test_no_shift_into_first_while_braking():
    """Braking to a stop in 2nd: the lug limit would ask for 1st; the strategy holds 2nd
    (the driver declutches for the stop), and only with the brake off goes to 1st."""
    s, p = ShiftStrategy(), P
    calm = ShiftState(last_change_s=0.0, throttle_filtered_pct=0.0)
    v_900_in_2 = 900.0 * RPM * P.wheel_radius_m / P.overall_ratio(2) * 3.6
    assert s.step(calm, p, speed_kmh=v_900_in_2, gear=2, t_s=10.0) == 1
    assert s.step(calm, p, speed_kmh=v_900_in_2, gear=2, t_s=10.0, braking=True) == 2
    # a braking down-shift that stays above 1st is unchanged: 4th lugging -> 2nd or 3rd
    v_900_in_4 = 900.0 * RPM * P.wheel_radius_m / P.overall_ratio(4) * 3.6
    free = s.step(calm, p, speed_kmh=v_900_in_4, gear=4, t_s=10.0)
    assert (
        free >= 2 and s.step(calm, p, speed_kmh=v_900_in_4, gear=4, t_s=10.0, braking=True) == free
    )
    # from 3rd, a lug-limit shift that would skip to 1st stops at 2nd
    v_600_in_3 = 600.0 * RPM * P.wheel_radius_m / P.overall_ratio(3) * 3.6
    assert s.step(calm, p, speed_kmh=v_600_in_3, gear=3, t_s=10.0) == 1
    assert s.step(calm, p, speed_kmh=v_600_in_3, gear=3, t_s=10.0, braking=True) == 2


def test_downshift_while_slowing_looks_ahead():
    """Lugging in 4th while the car slows at 1.5 m/s^2: the gear for the speed 2.5 s ahead
    (2nd), not the next one down (3rd, lugging again 1.5 s later); never one that revs the
    engine past kickdown_rpm at the speed now (1st would be 3350 rpm)."""
    s, p = ShiftStrategy(), P
    calm = ShiftState(last_change_s=0.0, throttle_filtered_pct=0.0)
    v = 1050.0 * RPM * P.wheel_radius_m / P.overall_ratio(4) * 3.6
    assert s.step(calm, p, speed_kmh=v, gear=4, t_s=10.0) == 3
    assert s.step(calm, p, speed_kmh=v, gear=4, t_s=10.0, accel_m_s2=-1.5) == 2
    assert P.engine_speed_rpm(v, 1) > s.kickdown_rpm >= P.engine_speed_rpm(v, 2)
    # accelerating: no look-ahead
    assert s.step(calm, p, speed_kmh=v, gear=4, t_s=10.0, accel_m_s2=1.5) == 3


def _highest_with_force(s: ShiftStrategy, v: float, a: float) -> int | None:
    """The rule of gear_for_demand for one sample, written out: the highest gear between
    the lug limit and the full-throttle up-shift speed whose full-load force covers it."""
    for g in range(P.n_gears, 0, -1):
        n = P.engine_speed_rpm(v, g)
        if not s.lug_limit_rpm <= n <= s.upshift_rpm[-1]:
            continue
        f_avail = P.full_load_torque_nm(n) * P.overall_ratio(g) * P.driveline_efficiency
        if P.effective_mass_kg(g) * a + P.road_load_n(v) <= s.full_load_share * (
            f_avail / P.wheel_radius_m
        ):
            return g
    return None


def test_gear_for_demand_is_the_lowest_of_the_per_moment_gears():
    """Over a grid of two-sample demands: the cap is the lower of the samples' highest gears
    with the force (a sample no gear serves does not count); nothing to pull -> top gear;
    launch samples and slopes below half the onset value are ignored."""
    s, p = ShiftStrategy(), P
    seen = set()
    for v in (20.0, 40.0, 60.0, 90.0, 120.0):
        for a in (0.2, 0.4, 0.8, 1.2, 2.5):
            demand = ((v, a), (v + 3.6 * a, a))
            gs = [g for g in (_highest_with_force(s, vv, aa) for vv, aa in demand) if g]
            assert s.gear_for_demand(p, demand) == min(gs, default=p.n_gears)
            seen.add(min(gs, default=0))
    assert {0, 1, 2, 3, 4, 5} <= seen  # the grid reaches every case
    assert s.gear_for_demand(p, ((50.0, 0.0), (50.0, -0.5), (50.0, 0.09))) == p.n_gears
    assert s.gear_for_demand(p, ((5.0, 2.0), (10.0, 2.0))) == p.n_gears  # launch
    # at 60 km/h (by hand: force needed m_eff a + 388 N against 0.95 of the full-load force
    # 1117 / 1449 / 1991 N in 5th / 4th / 3rd): 0.5 m/s^2 -> 4th, 1 m/s^2 -> 2nd
    assert s.gear_for_demand(p, ((60.0, 0.5),)) == 4
    assert s.gear_for_demand(p, ((60.0, 1.0),)) == 2
    # a phase from 20 to 70 km/h no single gear spans: 1st-2nd at its start, 3rd later;
    # the cap is what its start needs, not the gear engaged
    ramp = tuple((20.0 + 2.0 * k, 0.6) for k in range(26))
    assert s.gear_for_demand(p, ramp) == min(
        g for g in (_highest_with_force(s, v, a) for v, a in ramp) if g
    )


def test_demand_window_covers_the_whole_phase_ahead():
    s = ShiftStrategy(onset_s=3.0, onset_accel_m_s2=0.2)
    cruise = tuple((50.0, 0.0) for _ in range(40))
    assert s.demand_window(cruise) == DemandAhead(cruise[:6], False)  # no phase: next 3 s
    # a phase starting 2 s ahead and lasting 8 s: through its end, still ahead
    ahead = cruise[:4] + tuple((50.0 + k, 0.8) for k in range(16)) + cruise[:20]
    assert s.demand_window(ahead) == DemandAhead(ahead[:20], True)
    # a phase 5 s ahead is not seen yet
    late = cruise[:10] + tuple((50.0, 0.8) for _ in range(10)) + cruise[:20]
    assert s.demand_window(late) == DemandAhead(late[:6], False)
    # one 4 s ahead (past onset_s, within upshift_onset_s 5 s) caps up-shifts through its
    # end, but is no phase ahead (no down-shift for it yet); upshift_onset_s 3 s: not seen
    soon = cruise[:8] + tuple((50.0 + k, 0.8) for k in range(10)) + cruise[:20]
    assert s.demand_window(soon) == DemandAhead(soon[:18], False)
    s3 = ShiftStrategy(onset_s=3.0, onset_accel_m_s2=0.2, upshift_onset_s=3.0)
    assert s3.demand_window(soon) == DemandAhead(soon[:6], False)
    # under way: from now to its end, not ahead; a dip to 0.15 m/s^2 is still the phase
    now = tuple((50.0, 0.5) for _ in range(8)) + cruise[:32]
    assert s.demand_window(now) == DemandAhead(now[:8], False)
    dip = ((50.0, 0.15),) + now
    assert s.demand_window(dip) == DemandAhead(dip[:9], False)
    # past its end the trace is ignored; a phase running past the samples ends with them
    assert s.demand_window(now[:5]) == DemandAhead(now[:5], False)
    assert ShiftStrategy(onset_s=0.0).demand_window(ahead) == DemandAhead((), False)


def test_down_shift_line_waits_while_the_gear_has_the_force_ahead():
    """WLTC 281 s: 2nd at 21 km/h, just under the down-shift line of a 10 % filtered
    throttle, a 0.75-1 m/s^2 phase under way that 2nd pulls: no 2 -> 1 (the line reads
    a pedal pressed for an acceleration the gear makes); with
    ``demand_holds_down_line`` off, or no look-ahead, the line shifts down; the lug limit
    still does either way."""
    p = P
    v = 21.2
    st = ShiftState(last_change_s=0.0, throttle_filtered_pct=10.0)
    s = ShiftStrategy()
    assert p.engine_speed_rpm(v, 2) < s.down_rpm(10.0)
    phase = s.demand_window(tuple((v + 1.5 * k, 0.8) for k in range(12)) + ((39.0, 0.0),) * 30)
    assert s.gear_for_demand(p, phase.samples) >= 2
    assert s.step(st, p, speed_kmh=v, gear=2, t_s=10.0, demand=phase) == 2
    off = ShiftStrategy(demand_holds_down_line=False)
    assert off.step(st, p, speed_kmh=v, gear=2, t_s=10.0, demand=phase) == 1
    assert s.step(st, p, speed_kmh=v, gear=2, t_s=10.0) == 1
    # a phase no gear pulls (5 m/s^2: the look-ahead's cap leaves it to the kickdown and
    # stays at 2nd), so nothing confirms 2nd: the line acts (found in review)
    steep = s.demand_window(tuple((v + 4.5 * k, 5.0) for k in range(6)) + ((48.0, 0.0),) * 30)
    assert s.gear_for_demand(p, steep.samples) == P.n_gears  # the cap: no gear limits
    assert not s.gear_has_force(p, 2, steep.samples)
    assert s.step(st, p, speed_kmh=v, gear=2, t_s=10.0, demand=steep) == 1
    # no accelerating sample (a level trace): nothing confirms the gear, the line acts
    level = s.demand_window(((v, 0.0),) * 40)
    assert s.step(st, p, speed_kmh=v, gear=2, t_s=10.0, demand=level) == 1
    # lugging (under 1000 rpm): down whatever the look-ahead says
    v_lug = 17.0
    lug = s.demand_window(tuple((v_lug + 1.5 * k, 0.8) for k in range(12)) + ((35.0, 0.0),) * 30)
    assert s.step(st, p, speed_kmh=v_lug, gear=2, t_s=10.0, demand=lug) == 1


def test_shifts_down_before_an_acceleration_not_in_it():
    """Cruising in 5th at 60 km/h with a 0.5 m/s^2 phase 2 s ahead: down to the gear the
    phase needs (4th) now, while the trace still asks nothing; not inside the minimum time
    in gear; the same demand with the phase already under way leaves it to the kickdown;
    with no phase ahead, a slight rise of the trace does not shift down; an up-shift the map
    wants goes no higher than what the phase needs."""
    s, p = ShiftStrategy(), P
    calm = ShiftState(last_change_s=0.0, throttle_filtered_pct=20.0)
    phase = tuple((60.0 + 0.9 * k, 0.5) for k in range(10))
    before = s.demand_window(((60.0, 0.0),) * 4 + phase + ((69.0, 0.0),) * 26)
    assert before.phase_ahead and s.gear_for_demand(p, before.samples) == 4
    assert s.step(calm, p, speed_kmh=60.0, gear=5, t_s=10.0) == 5
    assert s.step(calm, p, speed_kmh=60.0, gear=5, t_s=10.0, demand=before) == 4
    assert s.step(calm, p, speed_kmh=60.0, gear=5, t_s=1.0, demand=before) == 5
    inside = s.demand_window(phase + ((69.0, 0.0),) * 30)
    assert not inside.phase_ahead
    assert s.step(calm, p, speed_kmh=60.0, gear=5, t_s=10.0, demand=inside) == 5
    # slowing (no phase within 3 s) to a speed 3rd would lug at, the trace rising 0.15
    # m/s^2 at the end: no down-shift from the look-ahead
    slowing = s.demand_window(((30.0, -1.5),) * 5 + ((22.0, 0.15),) * 35)
    assert not slowing.phase_ahead
    v3 = 1300.0 / p.engine_speed_rpm(1.0, 3)
    assert s.step(calm, p, speed_kmh=v3, gear=3, t_s=10.0, demand=slowing) == 3
    # the map would go 2 -> 5 at light throttle at 3800 rpm; 0.7 m/s^2 ahead caps it at 3
    v_up = 3800.0 / p.engine_speed_rpm(1.0, 2)
    assert s.step(calm, p, speed_kmh=v_up, gear=2, t_s=10.0) == 5
    ahead = s.demand_window(((v_up, 0.7),) * 12)
    assert s.gear_for_demand(p, ahead.samples) == 3
    assert s.step(calm, p, speed_kmh=v_up, gear=2, t_s=10.0, demand=ahead) == 3


def test_launch_clutch_schedule():
    lp = LaunchParams()
    assert launch_clutch_pct(lp, 800.0, 100.0, 0.05) == pytest.approx(80.0)  # approach rate
    assert launch_clutch_pct(lp, 800.0, 61.0, 0.05) == pytest.approx(60.0)  # to the kiss point
    assert launch_clutch_pct(lp, 1400.0, 30.0, 0.01) == pytest.approx(30.0)  # on the schedule
    assert launch_clutch_pct(lp, 1400.0, 40.0, 0.01) == pytest.approx(39.0)  # engage rate
    assert launch_clutch_pct(lp, 900.0, 20.0, 0.01) == pytest.approx(22.0)  # release if bogged
    assert launch_clutch_pct(lp, 3000.0, 0.5, 0.01) == 0.0


def test_integrator_is_bounded_when_the_car_cannot_follow():
    c = DriveCycle("steep", np.array([0.0, 2.0, 12.0, 40.0]), np.array([0.0, 0.0, 110.0, 110.0]))
    d = Driver(c)
    car, st = PointMassCar(), d.initial_state()
    peak = 0.0
    for k in range(int(40.0 / 0.02)):
        st, cmd = d.step(st, car.obs(), k * 0.02, 0.02)
        car.step(cmd, 0.02)
        peak = max(peak, abs(st.integrator_m_s2))
    assert peak <= d.tuning.integrator_max_m_s2 + 1e-12
    assert car.v_m_s * 3.6 == pytest.approx(110.0, abs=2.0)  # no wind-up overshoot at the end


def test_driver_params_defaults_are_the_paper_car():
    assert P.engine_peak_torque_nm == pytest.approx(151.9, abs=0.1)
    assert P.full_load_torque_nm(2750.0) == pytest.approx(151.9, abs=0.1)
    assert P.full_load_torque_nm(5500.0) * 5500.0 * RPM == pytest.approx(70e3, rel=1e-3)
    assert P.engine_speed_rpm(10.86, 1) == pytest.approx(1000.0, rel=1e-3)
    # coast-down closed form: F = mu_rr M g + 1/2 Cd rho A v^2 at 100 km/h
    v = 100.0 / 3.6
    assert P.road_load_n(100.0) == pytest.approx(0.012 * 1600 * 9.81 + 0.5 * 0.4 * 1.2 * 3 * v * v)


def test_driver_params_from_vehicle():
    veh = load_vehicle("reference")
    p = DriverParams.from_vehicle(veh)
    assert p.mass_kg == pytest.approx(1600.0)
    assert p.gear_ratios == pytest.approx((3.45, 2.05, 1.45, 1.08, 0.853))
    assert p.engine_peak_torque_nm == pytest.approx(151.9, abs=1.0)


def test_initial_state_moving_in_gear_is_engaged():
    d = Driver(load_cycle("wltc"))
    assert d.initial_state(30.0, 2).mode is ClutchMode.ENGAGED
    assert d.initial_state(0.0, 1).mode is ClutchMode.RELEASED
    assert d.initial_state(30.0, 0).mode is ClutchMode.RELEASED  # neutral


def test_one_standstill_rule_for_cycles_and_profiles():
    """Driver.initial_state and the scenarios' initial_state are the same rule."""
    from hil.env.scenarios import get_scenario, initial_state

    for name in ("nedc", "upshifts-2-5", "accel-0-100"):
        sc = get_scenario(name)
        for v_kmh, gear in ((0.0, 1), (0.4, 2), (0.6, 2), (50.0, 3), (50.0, 0)):
            sc2 = dataclasses.replace(sc, initial_speed_kmh=v_kmh, initial_gear=gear)
            want = start_state(v_kmh, gear, sc2.tuning.standstill_kmh)
            assert initial_state(sc2) == want
            if sc2.cycle is not None:
                assert sc2.driver().initial_state(v_kmh, gear) == want
    with pytest.raises(ValueError, match="no gear schedule"):
        Driver(load_cycle("wltc"), use_cycle_gears=True)


def _run_scenario(name: str, dt_s: float = 0.01) -> dict[str, np.ndarray]:
    from hil.env.scenarios import get_scenario, scenario_command, scenario_done

    sc = get_scenario(name)
    car = PointMassCar(
        v_m_s=sc.initial_speed_kmh / 3.6,
        gear=sc.initial_gear,
        shift_to=sc.initial_gear,
        locked=sc.initial_speed_kmh > 0.0,
    )
    if car.locked:
        car.w_e_rad_s = car.sync_rad_s()
    st, t, rows = None, 0.0, []
    while not (st is not None and scenario_done(sc, st, t)):
        obs = car.obs()
        st, cmd = scenario_command(sc, st, obs, t, dt_s)
        rows.append(
            (
                t,
                obs.vehicle_speed_kmh,
                obs.engine_speed_rpm,
                obs.gear_engaged,
                obs.shift_in_progress,
                obs.clutch_locked,
                cmd.throttle_pct,
                cmd.gear_demand,
                cmd.clutch_demand_pct,
            )
        )
        car.step(cmd, dt_s)
        t += dt_s
    a = np.array(rows, dtype=float)
    names = ("t", "v", "n", "gear", "shifting", "locked", "thr", "gdem", "clutch")
    return {n: a[:, i] for i, n in enumerate(names)}


def test_accel_0_100_closed_loop_on_the_point_mass_car():
    r = _run_scenario("accel-0-100")
    reached = np.flatnonzero(r["v"] >= 100.0)
    assert reached.size and r["t"][-1] == pytest.approx(r["t"][reached[0]] + 2.0, abs=0.02)
    assert 10.0 < r["t"][reached[0]] < 23.0
    assert _gear_sequence(r["gear"]) in ([1, 2], [1, 2, 3])
    ups = np.flatnonzero(np.diff(r["gdem"]) > 0) + 1
    assert np.all(r["n"][ups] >= 5500.0) and np.all(r["n"][ups] < 6000.0)
    assert np.all(r["thr"][(r["t"] > 1.0) & (r["shifting"] == 0)] == 100.0)
    assert r["clutch"][0] == 100.0 and r["locked"][-1] == 1  # slip launch, then locked


def test_upshifts_2_5_closed_loop_on_the_point_mass_car():
    r = _run_scenario("upshifts-2-5")
    assert r["t"][-1] == pytest.approx(15.0, abs=0.02)
    assert _gear_sequence(r["gear"]) == [2, 3, 4, 5]
    starts = r["t"][np.flatnonzero(np.diff(r["gdem"]) > 0) + 1]
    assert starts == pytest.approx([3.0, 7.0, 11.0], abs=0.011)
    assert np.all(r["thr"][r["shifting"] == 0] == 60.0) and r["locked"][0] == 1
    calm = (r["shifting"][:-1] == 0) & (r["shifting"][1:] == 0)
    assert np.all(np.diff(r["v"])[calm] > 0.0)  # accelerating in every gear


def _hard_stop(brake_lead_s: float | None) -> dict[str, np.ndarray]:
    """60 km/h held, then a stop whose deceleration grows 0.5 -> 3.5 m/s^2 over 4 s (1 Hz
    points, Artemis-like), on the point-mass car from 60 km/h in 3rd."""
    t = np.arange(0.0, 31.0)
    v = np.full(t.shape, 60.0)
    decel = [0.5, 1.0, 1.5, 2.5, 3.5]
    for k, a in enumerate(decel):
        v[11 + k :] = v[10 + k] - 3.6 * a
    v = np.maximum(v, 0.0)
    d = Driver(DriveCycle("stop", t, v))
    if brake_lead_s is not None:
        d = dataclasses.replace(d, tuning=dataclasses.replace(d.tuning, brake_lead_s=brake_lead_s))
    car = PointMassCar(v_m_s=60.0 / 3.6, gear=3, locked=True)
    car.w_e_rad_s = car.sync_rad_s()
    return run(d, 20.0, car=car, state=d.initial_state(60.0, 3))


def test_brake_lead_is_the_powertrains_by_default_and_moves_the_brake_onset():
    """``brake_lead_s`` defaults to None (the braking feed-forward is the powertrain's, set to
    ``lead_s`` it is the same run); a smaller one starts braking later on a stop whose
    deceleration grows (measured on Artemis and not taken, README)."""
    assert DriverTuning().brake_lead_s is None
    base, same, late = _hard_stop(None), _hard_stop(DriverTuning().lead_s), _hard_stop(-0.3)
    assert np.array_equal(base["brk"], same["brk"]) and np.array_equal(base["v"], same["v"])
    onset = [float(r["t"][np.argmax(r["brk"] > 1.0)]) for r in (base, late)]
    assert onset[1] > onset[0] + 0.3, onset


def _ramp_error_seen(filter_reference: bool) -> tuple[float, float]:
    """A car exactly on a steady 2 m/s^2 deceleration from 80 km/h (in 4th, clutch locked):
    the integrator after 4 s, and the brake pedal at the end with the trace's own
    feed-forward."""
    t = np.arange(0.0, 11.0)
    v = np.maximum(80.0 - 3.6 * 2.0 * np.maximum(t - 1.0, 0.0), 0.0)
    tu = dataclasses.replace(DriverTuning(), filter_reference=filter_reference)
    d = Driver(DriveCycle("decel", t, v), tuning=tu)
    st = d.initial_state(80.0, 4)
    dt = 0.01
    cmd = None
    for k in range(500):
        tk = k * dt
        v_now = d.cycle.speed_at(tk)
        n = P.engine_speed_rpm(v_now, 4)
        st, cmd = d.step(st, DriverObservation(v_now, n, 4, False, True), tk, dt)
    assert cmd is not None
    return st.integrator_m_s2, cmd.brake_pct


def test_pi_sees_no_error_when_the_car_is_on_a_ramp():
    """The PI compares the filtered speed with the target through the same filter: a car
    exactly on a steady ramp has no error (the integrator stays at 0). Filtering the speed
    alone (``filter_reference=False``, before) makes the filter's lag look like an error
    of ``a tau`` = 2 m/s^2 x 0.3 s = 0.6 m/s, and the driver brakes the car below the
    trace (the integrator after the 4 s ramp: ``-k_i a tau (t - tau)`` = -0.15 x 0.6 x 3.7
    = -0.33 m/s^2, the filter settling over its first ``tau``)."""
    integ, brake = _ramp_error_seen(True)
    assert integ == pytest.approx(0.0, abs=1e-12)
    integ_old, brake_old = _ramp_error_seen(False)
    assert integ_old == pytest.approx(-0.15 * 0.6 * 3.7, rel=0.05)
    assert brake_old > brake + 1.0  # more brake for the same car on the same trace


def test_predictive_downshift_may_rev_past_kickdown_rpm_up_to_its_limit():
    """Cruising in 5th at 60 km/h with a 1 m/s^2 phase 2 s ahead (it needs 2nd, by hand in
    test_gear_for_demand_is_the_lowest_of_the_per_moment_gears): 2nd is 3290 rpm now, above
    kickdown_rpm (3000) and below predictive_down_max_rpm (3500): 5 -> 2 at once; with the
    limit at kickdown_rpm (before) it stopped at 3rd and the phase's kickdown came later,
    mid-acceleration; a limit below 2nd's speed keeps 3rd."""
    s, p = ShiftStrategy(), P
    calm = ShiftState(last_change_s=0.0, throttle_filtered_pct=20.0)
    phase = tuple((60.0 + 1.8 * k, 1.0) for k in range(10))
    ahead = s.demand_window(((60.0, 0.0),) * 4 + phase + ((78.0, 0.0),) * 26)
    assert ahead.phase_ahead and s.gear_for_demand(p, ahead.samples) == 2
    n2 = p.engine_speed_rpm(60.0, 2)
    assert s.kickdown_rpm < n2 < s.predictive_down_max_rpm, n2
    assert s.step(calm, p, speed_kmh=60.0, gear=5, t_s=10.0, demand=ahead) == 2
    old = dataclasses.replace(s, predictive_down_max_rpm=s.kickdown_rpm)
    assert old.step(calm, p, speed_kmh=60.0, gear=5, t_s=10.0, demand=ahead) == 3
    # the slowing look-ahead keeps its own limit: lugging in 4th at 1.5 m/s^2 -> 2nd, never
    # 1st (3350 rpm now), whatever the predictive limit
    v = 1050.0 * RPM * P.wheel_radius_m / P.overall_ratio(4) * 3.6
    wide = dataclasses.replace(s, predictive_down_max_rpm=6000.0)
    assert wide.step(calm, p, speed_kmh=v, gear=4, t_s=10.0, accel_m_s2=-1.5) == 2


def _brake_in_shift(
    slope_kmh_s: float, car_kmh: float, from_to: tuple[int, int] = (2, 1), **tuning: object
) -> float:
    """The brake pedal of one driver step at t = 2 s while the TCU shifts ``from_to`` (the
    car in neutral), the trace ``14 + slope t`` km/h, the car at ``car_kmh``."""
    t = np.arange(0.0, 11.0)
    d = Driver(
        DriveCycle("ramp", t, 14.0 + slope_kmh_s * t),
        tuning=dataclasses.replace(DriverTuning(), **tuning),
    )
    st = dataclasses.replace(
        d.initial_state(car_kmh, from_to[0]),
        gear_demand=from_to[1],
        shift=ShiftState(last_change_s=1.5, from_gear=from_to[0]),
    )
    _, cmd = d.step(st, DriverObservation(car_kmh, 1500.0, 0, True, False), 2.0, 0.01)
    return cmd.brake_pct


def test_no_pi_braking_through_a_downshift():
    """5 km/h ahead of a trace that accelerates at 0.42 m/s^2, during a 2 -> 1 shift: the PI
    would brake (``brake_pi_in_shifts=True``, before); the driver now leaves the brake off
    through the torque hole. In a 1 -> 2 up-shift the PI still brakes (the ECU's fill
    drives the car ahead there). On a trace that slows at 1.4 m/s^2 it brakes as the trace
    slows when on it or ahead of it, and less (the PI's brake) when behind it."""
    assert _brake_in_shift(1.5, 22.0) == 0.0
    assert _brake_in_shift(1.5, 22.0, brake_pi_in_shifts=True) > 1.0
    assert (
        _brake_in_shift(1.5, 22.0, (1, 2))
        == _brake_in_shift(1.5, 22.0, (1, 2), brake_pi_in_shifts=True)
        > 1.0
    )
    m = P.effective_mass_kg(0)
    t = np.arange(0.0, 11.0)
    slow = DriveCycle("slow", t, np.maximum(30.0 - 5.0 * t, 0.0))  # 20 km/h at 2 s
    st = dataclasses.replace(
        Driver(slow).initial_state(20.0, 2), gear_demand=1, shift=ShiftState(1.5, from_gear=2)
    )

    def brake(car: float, pi: bool) -> float:
        d = Driver(slow, tuning=DriverTuning(brake_pi_in_shifts=pi))
        _, cmd = d.step(st, DriverObservation(car, 1500.0, 0, True, False), 2.0, 0.01)
        return cmd.brake_pct

    for car in (17.0, 20.0, 23.0):
        f_ff = m * (-5.0 / 3.6) + P.road_load_n(car)  # the trace's own deceleration
        ff = 100.0 * -f_ff * P.wheel_radius_m / P.brake_torque_max_nm
        if car < 20.0:  # behind: the PI's smaller brake
            assert brake(car, False) == brake(car, True) < ff - 1.0, car
        else:  # on the trace or ahead: the feed-forward's
            assert brake(car, False) == pytest.approx(ff, rel=1e-9), car
            assert brake(car, True) >= ff - 1e-9
    assert brake(23.0, True) > ff + 1.0  # ahead, the PI would brake harder


def test_downshift_integrator_does_not_wind_up_on_the_ignored_error():
    """Ahead of the trace through a 2 -> 1 the PI's brake is not applied, so its integrator
    holds (it used to integrate the lead and brake it off as a step after the shift); in an
    up-shift it integrates as before."""
    t = np.arange(0.0, 11.0)
    d = Driver(DriveCycle("ramp", t, 14.0 + 1.5 * t))
    st = dataclasses.replace(
        d.initial_state(22.0, 2), gear_demand=1, shift=ShiftState(1.5, from_gear=2)
    )
    obs = DriverObservation(22.0, 1500.0, 0, True, False)
    for k in range(50):
        st, _ = d.step(st, obs, 2.0 + 0.01 * k, 0.01)
    assert st.integrator_m_s2 == 0.0
    up = dataclasses.replace(
        d.initial_state(22.0, 1), gear_demand=2, shift=ShiftState(1.5, from_gear=1)
    )
    for k in range(50):
        up, _ = d.step(up, obs, 2.0 + 0.01 * k, 0.01)
    assert up.integrator_m_s2 < -0.05  # 5 km/h ahead for 0.5 s: about -0.15 x 1.4 x 0.5


def _stop_from_50(stop_declutch_rpm: float | None) -> dict[str, np.ndarray]:
    """50 km/h held, then a 3 m/s^2 stop (a hard stop of Artemis), on the point-mass car
    from 50 km/h in 3rd, 10 ms steps."""
    t = np.array([0.0, 10.0, 10.0 + 50.0 / 10.8, 40.0])
    tu = dataclasses.replace(DriverTuning(), stop_declutch_rpm=stop_declutch_rpm)
    d = Driver(DriveCycle("stop", t, np.array([50.0, 50.0, 0.0, 0.0])), tuning=tu)
    car = PointMassCar(v_m_s=50.0 / 3.6, gear=3, locked=True)
    car.w_e_rad_s = car.sync_rad_s()
    return run(d, 20.0, dt_s=0.01, car=car, state=d.initial_state(50.0, 3))


def test_braking_to_a_stop_declutches_above_idle_and_keeps_the_gear():
    """With ``stop_declutch_rpm`` 900 the driver declutches as the engine falls through
    900 rpm (above the 700 rpm stall guard) and keeps 2nd until the car stands; without it
    (None, before) the stall guard released the clutch and the released-clutch gear choice
    shifted 2 -> 1 at ~13 km/h, a gear held for under a second before the stop."""
    r = _stop_from_50(900.0)
    braking = r["t"] > 10.0
    k = int(np.argmax(braking & (r["mode"] == int(ClutchMode.RELEASED))))
    assert 700.0 < r["n"][k] < 900.0 and r["n"][k - 1] >= 900.0 - 15.0, r["n"][k - 1 : k + 1]
    assert r["v"][k] > DriverTuning().release_kmh  # before the stop release would act
    moving = np.arange(len(r["t"])) >= k
    moving &= r["v"] > DriverTuning().standstill_kmh
    assert set(r["gdem"][moving]) == {2.0} and 1.0 not in set(r["gear"][moving])
    old = _stop_from_50(None)
    assert 1.0 in set(old["gdem"][(old["t"] > 10.0) & (old["v"] > 0.5)])


def test_stop_within_reads_the_trace_ahead():
    """The rule behind ``brake_stop_horizon_s`` and ``stop_declutch_horizon_s``: a stop at
    10 s is within 4 s of 7 s, not of 5 s; a slow-down to a 12 km/h crawl is no stop; no
    horizon (None) means always."""
    t = np.array([0.0, 5.0, 10.0, 30.0])
    stop = Driver(DriveCycle("stop", t, np.array([30.0, 30.0, 0.0, 0.0])))
    crawl = Driver(DriveCycle("crawl", t, np.array([30.0, 30.0, 12.0, 12.0])))
    assert stop._stop_within(7.0, 4.0) and not stop._stop_within(5.0, 4.0)
    assert not crawl._stop_within(7.0, 4.0) and not crawl._stop_within(12.0, 10.0)
    assert crawl._stop_within(7.0, None)


def test_gear_change_records_the_gear_it_left():
    """Lugging in 3rd (1000 rpm) on a level trace: the strategy asks for 2nd, and the shift
    state remembers 3rd (what tells a down-shift from an up-shift while the TCU runs it)."""
    v = 1000.0 / P.engine_speed_rpm(1.0, 3)
    t = np.arange(0.0, 11.0)
    d = Driver(DriveCycle("level", t, np.full(t.shape, v)))
    st, cmd = d.step(d.initial_state(v, 3), DriverObservation(v, 1000.0, 3, False, True), 5.0, 0.01)
    assert cmd.gear_demand == 2 and st.shift.from_gear == 3 and st.shift.last_change_s == 5.0


def test_slowing_to_a_crawl_does_not_declutch():
    """40 -> 15 km/h at 3 m/s^2, then 15 km/h held, in 2nd (15 km/h is 820 rpm there, under
    the 900 rpm declutch speed, over the stall guard): no stop ahead, so the clutch stays
    engaged."""
    t = np.array([0.0, 2.0, 2.0 + 25.0 / 10.8, 30.0])
    d = Driver(DriveCycle("crawl", t, np.array([40.0, 40.0, 15.0, 15.0])))
    assert P.engine_speed_rpm(15.0, 2) < DriverTuning().stop_declutch_rpm
    car = PointMassCar(v_m_s=40.0 / 3.6, gear=2, locked=True)
    car.w_e_rad_s = car.sync_rad_s()
    r = run(d, 10.0, dt_s=0.01, car=car, state=d.initial_state(40.0, 2))
    slow = r["n"] < DriverTuning().stop_declutch_rpm
    assert slow.any() and not (r["mode"][slow] == int(ClutchMode.RELEASED)).any()


def test_a_stop_the_car_does_not_reach_relaunches_in_first():
    """40 -> 0 km/h at 3 m/s^2, 1 s at zero, then 1.5 m/s^2 up: the car, declutched in 2nd
    for the stop, has not quite stopped when the trace rises; it launches in 1st, not in
    the gear it held through the stop (found in review: 2nd and 6 s of slip)."""
    t = np.array([0.0, 2.0, 2.0 + 40.0 / 10.8, 3.0 + 40.0 / 10.8, 13.0 + 40.0 / 10.8])
    d = Driver(DriveCycle("dip", t, np.array([40.0, 40.0, 0.0, 0.0, 54.0])))
    car = PointMassCar(v_m_s=40.0 / 3.6, gear=2, locked=True)
    car.w_e_rad_s = car.sync_rad_s()
    r = run(d, 15.0, dt_s=0.01, car=car, state=d.initial_state(40.0, 2))
    launch = r["mode"] == int(ClutchMode.LAUNCH)
    assert launch.any() and set(r["gdem"][launch]) == {1.0}
    assert r["v"][-1] > 30.0  # and it got going


def test_brake_stop_horizon_lets_a_crawl_go_to_first():
    """Braking lightly in 2nd at 14 km/h (770 rpm, under the lug limit) towards a 12 km/h
    crawl: ``brake_min_gear`` holds 2nd (the default, None); with ``brake_stop_horizon_s``
    4 s there is no stop ahead, so the lug limit's 2 -> 1 goes ahead; towards a stop it
    holds 2nd either way (the crawl rule, ``brake_crawl_rpm``, off here: tested below)."""
    t = np.arange(0.0, 11.0)
    crawl = DriveCycle("crawl", t, np.full(t.shape, 12.0))
    stop = DriveCycle("stop", t, np.maximum(12.0 - 4.0 * t, 0.0))
    obs = DriverObservation(14.0, P.engine_speed_rpm(14.0, 2), 2, False, True)
    st = dataclasses.replace(
        Driver(crawl).initial_state(14.0, 2), shift=ShiftState(last_change_s=0.0)
    )

    def gear(cycle: DriveCycle, horizon: float | None) -> tuple[int, float]:
        d = Driver(
            cycle, strategy=ShiftStrategy(brake_stop_horizon_s=horizon, brake_crawl_rpm=None)
        )
        _, cmd = d.step(st, obs, 2.5, 0.01)
        return cmd.gear_demand, cmd.brake_pct

    assert gear(crawl, None)[1] > 0.0  # braking
    assert gear(crawl, None)[0] == 2 and gear(crawl, 4.0)[0] == 1
    assert gear(stop, 4.0)[0] == 2


@pytest.mark.parametrize(
    "trace_kmh, car_kmh, crawl_rpm, want",
    [
        # 12 km/h: 2nd would turn 657 rpm (< 900): 1st under the brake
        (12.0, 14.0, 900.0, 1),
        (12.0, 14.0, None, 2),  # the rule off: brake_min_gear holds 2nd
        # 17 km/h: 2nd turns 930 rpm (>= 900, though under the 1100 rpm lug limit): held
        (17.0, 19.5, 900.0, 2),
        (17.0, 19.5, 1000.0, 1),  # the threshold is what decides
    ],
)
def test_brake_crawl_rule_lets_a_crawl_below_idle_go_to_first(trace_kmh, car_kmh, crawl_rpm, want):
    """Braking lightly in 2nd, under the lug limit, towards a level crawl that 2nd can
    only drive on the idle governor (WLTC's 12 km/h plateaus): 1st under the brake
    (``brake_crawl_rpm``, default 900 rpm); a crawl 2nd drives above it keeps 2nd."""
    t = np.arange(0.0, 11.0)
    crawl = DriveCycle("crawl", t, np.full(t.shape, trace_kmh))
    obs = DriverObservation(car_kmh, P.engine_speed_rpm(car_kmh, 2), 2, False, True)
    st = dataclasses.replace(
        Driver(crawl).initial_state(car_kmh, 2), shift=ShiftState(last_change_s=0.0)
    )
    d = Driver(crawl, strategy=ShiftStrategy(brake_crawl_rpm=crawl_rpm))
    _, cmd = d.step(st, obs, 2.5, 0.01)
    assert cmd.brake_pct > 0.0  # braking: the car is ahead of the trace
    assert P.engine_speed_rpm(car_kmh, 2) < ShiftStrategy().lug_limit_rpm
    assert cmd.gear_demand == want


def test_brake_crawl_rule_holds_second_towards_a_stop():
    """The same crawl, but the trace stops within the 4 s stop horizon plus the 2 s minimum
    time in gear: 2nd is held (the driver declutches for the stop instead; a 1st taken 4-6 s
    before the stop would have had to stay in to the declutch); further ahead, 1st."""
    t = np.array([0.0, 5.0, 7.0, 20.0])
    cycle = DriveCycle("crawl-stop", t, np.array([12.0, 12.0, 0.0, 0.0]))
    stop_s = 7.0 - 2.0 * Driver(cycle).tuning.standstill_kmh / 12.0  # the trace's standstill
    obs = DriverObservation(14.0, P.engine_speed_rpm(14.0, 2), 2, False, True)
    st = dataclasses.replace(
        Driver(cycle).initial_state(14.0, 2), shift=ShiftState(last_change_s=-5.0)
    )
    horizon_s = Driver(cycle).tuning.stop_declutch_horizon_s + ShiftStrategy().min_time_in_gear_s
    for t_s, want in ((4.0, 2), (stop_s - horizon_s + 0.3, 2), (stop_s - horizon_s - 0.3, 1)):
        _, cmd = Driver(cycle).step(st, obs, t_s, 0.01)
        assert cmd.brake_pct > 0.0
        assert cmd.gear_demand == want, (t_s, stop_s - t_s)


def test_in_second_near_idle_the_driver_declutches_for_a_stop_the_crawl_rule_keeps_it_in():
    """A stop 4-6 s ahead keeps 2nd (the crawl rule above) but was beyond the 4 s stop
    declutch horizon: braking in 2nd, the engine was dragged below idle (Artemis 1072 s)
    until the 700 rpm stall guard opened the clutch, and the released clutch's gear choice
    went 2 -> 1. The stop declutch now covers the crawl horizon in ``brake_min_gear``: the
    clutch opens below ``stop_declutch_rpm`` and 2nd stays demanded; further ahead the
    crawl rule's 1st, engaged; with the schedule's gears (``use_cycle_gears``), with the
    crawl rule off, and in 3rd, the 4 s horizon as before."""
    t = np.array([0.0, 5.0, 9.0, 30.0])
    cycle = DriveCycle("crawl-stop", t, np.array([12.0, 12.0, 0.0, 0.0]))
    d = Driver(cycle)
    stop_s = 9.0 - 4.0 * d.tuning.standstill_kmh / 12.0  # the trace's standstill
    n_rpm = P.engine_speed_rpm(14.0, 2)
    assert d.strategy.lug_hard_rpm > d.tuning.stop_declutch_rpm > n_rpm > d.tuning.stall_guard_rpm
    obs = DriverObservation(14.0, n_rpm, 2, False, True)
    st = dataclasses.replace(d.initial_state(14.0, 2), shift=ShiftState(last_change_s=-5.0))
    crawl_s = d.tuning.stop_declutch_horizon_s + d.strategy.min_time_in_gear_s
    for ahead_s, want_gear, want_clutch in (
        (5.0, 2, 100.0),
        (3.0, 2, 100.0),
        (crawl_s + 0.5, 1, 0.0),
    ):
        _, cmd = d.step(st, obs, stop_s - ahead_s, 0.01)
        assert (cmd.gear_demand, cmd.clutch_demand_pct) == (want_gear, want_clutch), ahead_s
    # the released clutch keeps 2nd demanded (no 2 -> 1 with the clutch open)
    released = dataclasses.replace(st, mode=ClutchMode.RELEASED, clutch_pct=100.0)
    _, cmd = d.step(released, obs, stop_s - 5.0, 0.01)
    assert (cmd.gear_demand, cmd.clutch_demand_pct) == (2, 100.0)
    assert d._stop_declutch_horizon_s(2) == pytest.approx(crawl_s)
    assert d._stop_declutch_horizon_s(3) == d.tuning.stop_declutch_horizon_s
    # the 4 s horizon: a stop 5 s ahead leaves the clutch closed in 2nd
    geared = DriveCycle("crawl-stop", t, cycle.speed_kmh, gear=np.array([2, 2, 0, 0]))
    scheduled = Driver(geared, use_cycle_gears=True)
    no_crawl = Driver(cycle, strategy=ShiftStrategy(brake_crawl_rpm=None))
    for other in (scheduled, no_crawl):
        assert other._stop_declutch_horizon_s(2) == d.tuning.stop_declutch_horizon_s
        _, cmd = other.step(st, obs, stop_s - 5.0, 0.01)
        assert (cmd.gear_demand, cmd.clutch_demand_pct) == (2, 0.0)
        _, cmd = other.step(st, obs, stop_s - 3.0, 0.01)
        assert cmd.clutch_demand_pct == 100.0


def test_standstill_preselects_first_only_for_a_trace_that_moves_off():
    """Stopped a moment before a trace that still creeps down to zero (0.6 km/h now, 0 in
    0.5 s): neutral, not 1st for an instant (Artemis' last stop, found in its summary's
    gears < 2 s); a trace that moves off within ``preselect_s`` gets 1st."""
    t = np.array([0.0, 5.0, 5.5, 20.0])
    creep = Driver(DriveCycle("creep", t, np.array([0.6, 0.6, 0.0, 0.0])))
    off = Driver(DriveCycle("off", np.array([0.0, 5.0, 7.0, 20.0]), np.array([0, 0, 10, 10.0])))
    obs = DriverObservation(0.0, 800.0, 0, False, False)
    for d, want in ((creep, 0), (off, 1)):
        _, cmd = d.step(d.initial_state(0.0, 0), obs, 5.0, 0.01)
        assert cmd.gear_demand == want, d.cycle.name
