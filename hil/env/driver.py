"""Cycle driver: speed tracking, launch and stop, gear choice, as one pure step function.

``Driver.step(state, obs, t_s, dt_s) -> (state, command)``: the observation is what a driver
reads off the dashboard and the TCU (speed, engine speed, engaged gear, shift and clutch
flags); the command is pedals and a gear demand for the automated-shift TCU, which executes
gear changes itself (clutch ramps, synchronising). Time passes in as data; no clock.

Speed tracking (see :meth:`Driver.step`): a wheel-force demand

``F = m_eff(gear) (a_ff + k_p e + I) + F_road(v)``, ``e = LP(v_ref(t) - v)``, ``dI/dt = k_i e``,

``LP`` a first-order low-pass (``speed_filter_s``, against the driveline shuffle), ``a_ff``
the target's slope over a ``preview_s`` window centred ``lead_s`` ahead (the preview),
``F_road`` the level road load of eq. 17 and ``m_eff`` the vehicle mass plus the
rotating inertias, the engine's reflected through the engaged gear. ``F`` is split into
throttle (engine torque above the closed-throttle drag, inverting the part-load model
``T = f T_full - (1 - f) T_fric``) and brake (below it). Anti-windup: ``I`` is clipped and
does not integrate while the pedal that would act is saturated, while no drive is available
(shift, clutch released) for a positive error, or at standstill.

Clutch pedal (:class:`ClutchMode`): released at standstill, in neutral, when stopping below
``release_kmh`` or, braking towards a stop, below ``stop_declutch_rpm``, and as a stall
guard; launch = slip engagement scheduled on engine speed (:func:`launch_clutch_pct`) until
the clutch locks; engaged otherwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import IntEnum
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from hil.env.cycles import DriveCycle
from plant.units import RAD_S_PER_RPM

if TYPE_CHECKING:  # pragma: no cover - typing only
    from plant.vehicle import Vehicle

__all__ = [
    "ClutchMode",
    "DemandAhead",
    "Driver",
    "DriverCommand",
    "DriverObservation",
    "DriverParams",
    "DriverState",
    "DriverTuning",
    "LaunchParams",
    "ShiftState",
    "ShiftStrategy",
    "launch_clutch_pct",
]

#: rad/s per rpm
RPM = RAD_S_PER_RPM  # rad/s per rpm (plant.units)
#: sample spacing of the demand look-ahead (s): the trace's slope over each half second
DEMAND_STEP_S = 0.5


class DemandAhead(NamedTuple):
    """What the shift strategy reads of the trace ahead (:meth:`ShiftStrategy.demand_window`).

    ``samples``: ``(speed_kmh, accel_m_s2)`` every ``DEMAND_STEP_S``; ``phase_ahead``: an
    acceleration phase starts within ``onset_s`` and is not under way yet (the look-ahead's
    down-shift waits for that)."""

    samples: tuple[tuple[float, float], ...]
    phase_ahead: bool


@dataclass(frozen=True)
class DriverParams:
    """What the driver model knows of the car (feed-forward only; the PI trims the rest).

    Defaults are the paper's car as in ``plant/data/vehicles/reference.toml`` (Table 3,
    docs/model.md); :meth:`from_vehicle` takes them from any plant vehicle.
    """

    mass_kg: float = 1600.0
    wheel_radius_m: float = 0.312
    drag_coefficient: float = 0.4
    frontal_area_m2: float = 3.0
    rolling_resistance_coefficient: float = 0.012
    air_density_kg_m3: float = 1.2
    gravity_m_s2: float = 9.81
    #: Rotating inertia beyond ``M r_w^2`` at the wheels (wheels, differential, output shaft).
    wheel_inertia_kg_m2: float = 15.03
    #: Engine + flywheel + clutch inertia, reflected through the engaged gear.
    engine_inertia_kg_m2: float = 0.619
    engine_peak_torque_nm: float = 151.9
    engine_peak_torque_speed_rpm: float = 2750.0
    engine_idle_speed_rpm: float = 800.0
    engine_max_speed_rpm: float = 7000.0
    #: Closed-throttle drag torque assumed by the feed-forward (Nm).
    engine_friction_torque_nm: float = 15.0
    gear_ratios: tuple[float, ...] = (3.45, 2.05, 1.45, 1.08, 0.853)
    final_drive_ratio: float = 3.14
    driveline_efficiency: float = 0.95
    brake_torque_max_nm: float = 5500.0

    @property
    def n_gears(self) -> int:
        return len(self.gear_ratios)

    def overall_ratio(self, gear: int) -> float:
        """Engine-to-wheel reduction ``i_t i_f`` of forward gear ``gear`` (1-based)."""
        return self.gear_ratios[gear - 1] * self.final_drive_ratio

    def engine_speed_rpm(self, speed_kmh: float, gear: int) -> float:
        """Engine speed with the clutch locked in ``gear`` at vehicle speed ``speed_kmh``."""
        return speed_kmh / 3.6 / self.wheel_radius_m * self.overall_ratio(gear) / RPM

    def full_load_torque_nm(self, engine_speed_rpm: float) -> float:
        """Generic Engine full load (Nm), docs/model.md section 2.6.

        ``T_pk (1 + x - x^2) / 1.25`` with ``x = n / (2 n_pk)``; zero above the maximum speed.
        """
        if engine_speed_rpm > self.engine_max_speed_rpm:
            return 0.0
        x = max(engine_speed_rpm, 0.0) / (2.0 * self.engine_peak_torque_speed_rpm)
        return max(self.engine_peak_torque_nm * (1.0 + x - x * x) / 1.25, 0.0)

    def road_load_n(self, speed_kmh: float) -> float:
        """Eq. 17 on the level, as a force (N): rolling resistance + aerodynamic drag."""
        v = speed_kmh / 3.6
        return (
            self.rolling_resistance_coefficient * self.mass_kg * self.gravity_m_s2
            + 0.5 * self.drag_coefficient * self.air_density_kg_m3 * self.frontal_area_m2 * v * v
        )

    def effective_mass_kg(self, gear: int) -> float:
        """Translational equivalent of the moving masses; ``gear`` 0 = engine not coupled."""
        r = self.wheel_radius_m
        m = self.mass_kg + self.wheel_inertia_kg_m2 / (r * r)
        if gear >= 1:
            m += self.engine_inertia_kg_m2 * (self.overall_ratio(gear) / r) ** 2
        return m

    @classmethod
    def from_vehicle(cls, vehicle: Vehicle) -> DriverParams:
        """Take the parameters from a :class:`plant.vehicle.Vehicle` (drag at 2000 rpm)."""
        from plant.engine import friction_torque_nm  # plant is pure physics: safe to import

        road, dl, eng = vehicle.road, vehicle.driveline, vehicle.engine
        w0 = eng.speed_at_max_power_rad_s
        n_pk = 0.5 * w0 / RPM  # p1 = p2 = p3 = 1: the torque peaks at half the power speed
        t_pk = (
            eng.max_power_w
            / w0
            * (
                eng.power_coefficient_p1
                + 0.5 * eng.power_coefficient_p2
                - 0.25 * eng.power_coefficient_p3
            )
        )
        # differential on the wheel side; output shaft and motor rotor turn i_f times faster
        i_w = (
            dl.wheel_inertia_kg_m2
            + dl.differential_inertia_kg_m2
            + (dl.output_shaft_inertia_kg_m2 + dl.motor_inertia_kg_m2) * dl.final_drive_ratio**2
        )
        return cls(
            mass_kg=road.vehicle_mass_kg,
            wheel_radius_m=road.wheel_radius_m,
            drag_coefficient=road.drag_coefficient,
            frontal_area_m2=road.frontal_area_m2,
            rolling_resistance_coefficient=road.rolling_resistance_coefficient,
            air_density_kg_m3=road.air_density_kg_m3,
            gravity_m_s2=road.gravity_m_s2,
            wheel_inertia_kg_m2=i_w,
            engine_inertia_kg_m2=(
                dl.engine_inertia_kg_m2
                + dl.flywheel_inertia_kg_m2
                + dl.clutch_drum_inertia_kg_m2
                + dl.clutch_plate_inertia_kg_m2
            ),
            engine_peak_torque_nm=t_pk,
            engine_peak_torque_speed_rpm=n_pk,
            engine_idle_speed_rpm=eng.idle_speed_rad_s / RPM,
            engine_max_speed_rpm=eng.max_speed_rad_s / RPM,
            engine_friction_torque_nm=friction_torque_nm(eng, 2000.0 * RPM),
            gear_ratios=tuple(dl.gear_ratios),
            final_drive_ratio=dl.final_drive_ratio,
            brake_torque_max_nm=road.brake_torque_max_nm,
        )


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def _interp(x: float, xp: tuple[float, ...], fp: tuple[float, ...]) -> float:
    if x <= xp[0]:
        return fp[0]
    for k in range(1, len(xp)):
        if x <= xp[k]:
            f = (x - xp[k - 1]) / (xp[k] - xp[k - 1])
            return fp[k - 1] + f * (fp[k] - fp[k - 1])
    return fp[-1]


@dataclass(frozen=True)
class LaunchParams:
    """Slip engagement at launch, scheduled on engine speed (like a centrifugal clutch).

    The release travel goes quickly from 100 % to the kiss point, then follows
    ``kiss (1 - (n - bite) / (full - bite))`` clipped to ``[0, kiss]``: the faster the engine
    turns, the harder the clutch clamps, so the engine settles where clutch and engine torque
    balance and the car pulls away until the slip closes and the clutch locks. Rates limit
    the pedal speed (%/s).
    """

    kiss_pct: float = 60.0
    bite_rpm: float = 1000.0
    full_rpm: float = 1800.0
    min_throttle_pct: float = 10.0
    approach_rate_pct_s: float = 400.0
    engage_rate_pct_s: float = 100.0
    release_rate_pct_s: float = 200.0
    lock_rate_pct_s: float = 200.0


def launch_clutch_pct(
    lp: LaunchParams, engine_speed_rpm: float, previous_pct: float, dt_s: float
) -> float:
    """Clutch release travel (%) during a launch, rate-limited from ``previous_pct``."""
    f = _clip((engine_speed_rpm - lp.bite_rpm) / (lp.full_rpm - lp.bite_rpm), 0.0, 1.0)
    target = lp.kiss_pct * (1.0 - f)
    if target >= previous_pct:
        return min(target, previous_pct + lp.release_rate_pct_s * dt_s)
    rate = lp.approach_rate_pct_s if previous_pct > lp.kiss_pct else lp.engage_rate_pct_s
    return max(target, previous_pct - rate * dt_s)


@dataclass(frozen=True)
class ShiftState:
    """Shift strategy memory: time of the last gear demand change, filtered throttle, the
    gear demanded before that change."""

    last_change_s: float = -math.inf
    throttle_filtered_pct: float = 0.0
    kickdown: bool = False
    from_gear: int = 0


@dataclass(frozen=True)
class ShiftStrategy:
    """Engine-speed shift map with throttle-dependent thresholds, hysteresis and kickdown.

    Up-shift when the engine speed reaches ``upshift_rpm(throttle)``, to the highest gear
    whose speed stays ``hysteresis_rpm`` above the down-shift line at the throttle that gear
    will need (throttle scaled by the ratio step), so an up-shift never lands below the
    down-shift line. Down-shift below ``downshift_rpm(throttle)`` to the highest gear back in
    the band. Kickdown (filtered throttle >= ``kickdown_throttle_pct``, held down to
    ``kickdown_release_pct``): down to the highest gear (not below ``kickdown_min_gear``)
    that reaches ``kickdown_rpm``, up-shifts only at the full-throttle line. A gear is kept
    ``min_time_in_gear_s`` after its shift ends (kickdown included) except below the hard
    lug limit (gear > 1 below ``lug_hard_rpm``) and at the over-speed limit; between
    ``lug_hard_rpm`` and ``lug_limit_rpm`` the lug limit's down-shift waits for the
    minimum time (WLTC 1434 s: 3 -> 2 under the brake, then 2 -> 1 at 1083 rpm 1.8 s
    later as the brake came off, the trace levelling at 19-22 km/h). Gears are skipped on
    an up-shift only while the throttle the skipped-to gear needs stays below
    ``skip_max_throttle_pct``. While the driver brakes, nothing shifts into 1st
    (``brake_min_gear``): 1st is the launch gear; a driver braking to a stop stays in 2nd and
    declutches (the driver's stop declutch, stop release and stall guard), and a 2 -> 1
    shift at 15-20 km/h under braking only adds a torque hole and a clutch re-engagement to
    the deceleration.
    With ``brake_stop_horizon_s`` set, :class:`Driver` applies that only while the trace
    reaches a standstill within it (braking to a crawl that is no stop may go to 1st;
    measured, not taken: None, the rule whenever the driver brakes; :meth:`step` itself
    takes ``braking`` as given). With ``brake_crawl_rpm`` set, :class:`Driver` does not
    apply it while the trace is at a crawl, now and ``preview_s`` ahead, at which
    ``brake_min_gear`` would turn the engine below ``brake_crawl_rpm`` (just above idle),
    and comes to no standstill within the driver's ``stop_declutch_horizon_s`` plus
    ``min_time_in_gear_s``, once the gear has been in for ``min_time_in_gear_s`` (without
    it, braking through 3 -> 2 into such a crawl held 2nd for under 2 s once on WLTC and on
    Artemis): 2nd can drive that crawl only on the engine's idle governor, pushing against
    the brake (WLTC's 12 km/h plateaus at 197, 1063 and 1152 s: 2nd at 700-770 rpm, 32 Nm
    of idle governor against a 2-4 % brake), and the 2 -> 1 came only as the brake lifted,
    into the acceleration that followed.
    A down-shift while the car decelerates (``accel_m_s2 < 0``) picks its gear for the speed
    ``decel_lookahead_s`` ahead, ``v + a t``: slowing from 60 km/h it goes 4 -> 2 at once,
    not 4 -> 3 and, 1.5 s later, 3 -> 2 (two torque holes and a gear held under 2 s).

    Demand look-ahead (``onset_s``, 0 = off): the cycle driver reads the trace, as a driver
    reads the road. When an acceleration phase (trace slope above ``onset_accel_m_s2``)
    starts within ``onset_s`` or is under way, it takes the tractive force each moment of
    the whole phase needs (up to ``phase_max_s`` ahead; the phase ends where the slope falls
    below half the onset value), ``F = m_eff(g) a + F_road(v)``, and for each moment the
    highest gear whose full-load force there covers it with ``full_load_share`` of it,
    between the lug limit and the full-throttle up-shift speed (:meth:`gear_for_demand`;
    samples below ``demand_min_speed_kmh`` are the launch's). The lowest of these caps the
    up-shifts, and if it is below the gear engaged while the phase is still ahead, the
    strategy shifts down to it now, but no further than a gear that keeps the engine at or
    below ``predictive_down_max_rpm`` at the speed now (one gear down is always allowed;
    the gear for an acceleration may rev higher than ``kickdown_rpm``, the limit of the
    slowing look-ahead: 5 -> 2 at 60 km/h is 3300 rpm; the phase's lowest gear may be one
    its later, slower part needs, so not up to the over-speed limit: with the limit set
    to 5650 rpm Artemis went 5 -> 1 at 54 km/h, 4970 rpm, into a 4 m/s^2 jolt). Once the
    phase is under way the look-ahead does not shift down; the kickdown, the lug limit and
    the down-shift line still do: an AMT's down-shift
    is a torque hole of 0.7-1.3 s, which costs a car cruising the road load only but one
    accelerating at 1 m/s^2 its whole acceleration (the "jolt" of a kickdown against an
    accelerating trace). Outside such phases the look-ahead is ``onset_s`` long and only
    caps up-shifts. A phase starting within ``upshift_onset_s`` (5 s) but not within
    ``onset_s`` caps up-shifts too, without the down-shift: an up-shift holds its gear for
    the minimum time in gear after a shift of ~1 s, so one 3-5 s before a phase that needs
    the gear left forces the down-shift into the phase itself (Artemis 965-969 s: 4 -> 5
    3.7 s before a 0.6 m/s^2 phase, then 5 -> 3 2.0 s after it, into the phase).
    While the engaged gear itself has the force for every accelerating sample of the
    look-ahead (:meth:`gear_has_force`), the throttle's down-shift line does not shift
    down (``demand_holds_down_line``; the lug limit and the kickdown still do): the line
    reads a pedal pressed for an acceleration the gear can make (WLTC 281 s: 2nd at
    1166 rpm, just under the line, a trace turning to 0.75-1 m/s^2 at 21 km/h, which 2nd
    pulls with 141 Nm of full load; the 2 -> 1 took the torque away at the start of the
    acceleration). The engine's full load alone counts (a driver does
    not count on the motor's boost). It is read only once the minimum time in gear has
    passed (it cannot act before).
    """

    throttle_points_pct: tuple[float, ...] = (0.0, 30.0, 60.0, 90.0)
    upshift_rpm: tuple[float, ...] = (1900.0, 2300.0, 3200.0, 5800.0)
    downshift_rpm: tuple[float, ...] = (1150.0, 1200.0, 1400.0, 1800.0)
    hysteresis_rpm: float = 150.0
    kickdown_throttle_pct: float = 95.0
    kickdown_release_pct: float = 60.0
    kickdown_rpm: float = 3000.0
    kickdown_min_gear: int = 2
    lug_limit_rpm: float = 1100.0
    lug_hard_rpm: float = 1000.0
    overspeed_rpm: float = 6200.0
    min_time_in_gear_s: float = 2.0
    throttle_filter_s: float = 0.5
    skip_max_throttle_pct: float = 70.0
    brake_min_gear: int = 2
    brake_stop_horizon_s: float | None = None
    brake_crawl_rpm: float | None = 900.0
    predictive_down_max_rpm: float = 3500.0
    demand_holds_down_line: bool = True
    decel_lookahead_s: float = 2.5
    onset_s: float = 3.0
    upshift_onset_s: float = 5.0
    onset_accel_m_s2: float = 0.2
    phase_max_s: float = 20.0
    full_load_share: float = 0.95
    demand_min_speed_kmh: float = 15.0

    def up_rpm(self, throttle_pct: float) -> float:
        return _interp(throttle_pct, self.throttle_points_pct, self.upshift_rpm)

    def down_rpm(self, throttle_pct: float) -> float:
        return _interp(throttle_pct, self.throttle_points_pct, self.downshift_rpm)

    def filter_throttle(self, s: ShiftState, throttle_pct: float, dt_s: float) -> ShiftState:
        """First-order filter of the throttle (the shift map reads the driver's intent)."""
        a = min(1.0, dt_s / self.throttle_filter_s)
        thr = s.throttle_filtered_pct + a * (throttle_pct - s.throttle_filtered_pct)
        kick = thr >= self.kickdown_throttle_pct or (
            s.kickdown and thr >= self.kickdown_release_pct
        )
        return replace(s, throttle_filtered_pct=thr, kickdown=kick)

    def _in_band(self, p: DriverParams, v: float, g_from: int, g: int, thr: float) -> bool:
        thr_g = min(100.0, thr * p.gear_ratios[g_from - 1] / p.gear_ratios[g - 1])
        return p.engine_speed_rpm(v, g) >= self.down_rpm(thr_g) + self.hysteresis_rpm

    def _down_target(self, p: DriverParams, v: float, g: int, thr: float) -> int:
        for g2 in range(g - 1, 0, -1):
            if self._in_band(p, v, g, g2, thr):
                return g2
        return 1

    def _kickdown_target(self, p: DriverParams, v: float, g: int) -> int:
        target = g
        for g2 in range(g - 1, self.kickdown_min_gear - 1, -1):
            n2 = p.engine_speed_rpm(v, g2)
            if n2 >= self.upshift_rpm[-1] - self.hysteresis_rpm:
                break
            target = g2
            if n2 >= self.kickdown_rpm:
                break
        return target

    def demand_window(self, samples: tuple[tuple[float, float], ...]) -> DemandAhead:
        """What the gear choice reads of ``samples`` (the trace's ``(speed_kmh, accel_m_s2)``
        every ``DEMAND_STEP_S`` from now, at least ``phase_max_s`` of it): through the end of
        an acceleration phase that is under way or starts within ``upshift_onset_s`` (the
        phase ends where the slope falls below half the onset value), else the next
        ``onset_s``; ``phase_ahead``: a phase starts within ``onset_s`` and is not under
        way yet (one starting later caps up-shifts only)."""
        n_on = int(round(self.onset_s / DEMAND_STEP_S))
        if n_on < 1 or not samples:
            return DemandAhead((), False)
        n_cap = max(n_on, int(round(self.upshift_onset_s / DEMAND_STEP_S)))
        start = next(
            (k for k, (_, a) in enumerate(samples[:n_cap]) if a > self.onset_accel_m_s2), None
        )
        if start is None:
            return DemandAhead(samples[:n_on], False)
        end_at = 0.5 * self.onset_accel_m_s2
        end = next((k for k in range(start + 1, len(samples)) if samples[k][1] < end_at), None)
        under_way = samples[0][1] >= end_at
        phase = samples[: len(samples) if end is None else end]
        return DemandAhead(phase, start < n_on and not under_way)

    def gear_for_demand(self, p: DriverParams, demand: tuple[tuple[float, float], ...]) -> int:
        """The up-shift cap of the demand look-ahead: the lowest over the samples of
        ``demand`` (``(speed_kmh, accel_m_s2)``, those accelerating by more than half
        ``onset_accel_m_s2`` from ``demand_min_speed_kmh`` up) of the highest gear whose
        full-load tractive force covers the sample's ``m_eff a + F_road`` with
        ``full_load_share`` of it, between the lug limit and the full-throttle up-shift
        speed there. A gear chosen by it has the force for the whole phase as far as
        the speed lets it be used (a later up-shift is no torque hole against the trace);
        a sample no gear has the force for is left to the kickdown; ``p.n_gears`` if nothing
        limits."""
        cap = p.n_gears
        a_min = 0.5 * self.onset_accel_m_s2
        for v, a in demand:
            if v < self.demand_min_speed_kmh or a <= a_min:
                continue
            for g in range(cap, 0, -1):
                n = p.engine_speed_rpm(v, g)
                if n < self.lug_limit_rpm:
                    continue  # lugging: a lower gear
                if n > self.upshift_rpm[-1]:
                    break  # lower gears rev higher still: no gear has the force
                if self._pulls(p, g, v, a, n):
                    cap = g
                    break
        return cap

    def _pulls(self, p: DriverParams, g: int, v: float, a: float, n: float) -> bool:
        """Whether gear ``g``'s full-load tractive force at engine speed ``n`` (rpm) covers
        ``m_eff a + F_road(v)`` with ``full_load_share`` of it."""
        f_avail = (
            p.full_load_torque_nm(n) * p.overall_ratio(g) * p.driveline_efficiency
        ) / p.wheel_radius_m
        return p.effective_mass_kg(g) * a + p.road_load_n(v) <= self.full_load_share * f_avail

    def gear_has_force(
        self, p: DriverParams, gear: int, demand: tuple[tuple[float, float], ...]
    ) -> bool:
        """Whether ``gear`` itself pulls every sample of ``demand`` that
        :meth:`gear_for_demand` reads (accelerating by more than half ``onset_accel_m_s2``
        from ``demand_min_speed_kmh`` up): the engine between the lug limit and the
        full-throttle up-shift speed there, its full-load force covering ``m_eff a +
        F_road`` with ``full_load_share`` of it; False if no sample is read (nothing
        confirms the gear). Unlike the cap of :meth:`gear_for_demand` (which leaves a
        sample no gear pulls to the kickdown), a sample the gear cannot pull is a no."""
        a_min = 0.5 * self.onset_accel_m_s2
        read = False
        for v, a in demand:
            if v < self.demand_min_speed_kmh or a <= a_min:
                continue
            read = True
            n = p.engine_speed_rpm(v, gear)
            if not self.lug_limit_rpm <= n <= self.upshift_rpm[-1]:
                return False
            if not self._pulls(p, gear, v, a, n):
                return False
        return read

    def gear_for_speed(self, speed_kmh: float, p: DriverParams) -> int:
        """Gear to coast in: the highest gear inside the band at closed throttle."""
        for g in range(p.n_gears, 0, -1):
            if p.engine_speed_rpm(speed_kmh, g) >= self.down_rpm(0.0) + self.hysteresis_rpm:
                return g
        return 1

    def step(
        self,
        s: ShiftState,
        p: DriverParams,
        *,
        speed_kmh: float,
        gear: int,
        t_s: float,
        braking: bool = False,
        accel_m_s2: float = 0.0,
        demand: DemandAhead | None = None,
    ) -> int:
        """Gear to demand now, given the current demand ``gear`` (call outside shifts);
        ``braking``: the driver is on the brake pedal (no shift into 1st); ``accel_m_s2``:
        the acceleration the driver expects (down-shifts while slowing look ahead);
        ``demand``: the trace ahead (:meth:`demand_window`; None: no demand look-ahead)."""
        v_ahead = speed_kmh
        if accel_m_s2 < 0.0:
            v_ahead = max(0.0, speed_kmh + 3.6 * accel_m_s2 * self.decel_lookahead_s)
        g_need, covered = p.n_gears, False
        if demand is not None and demand.samples and gear >= 1:
            g_need = self.gear_for_demand(p, demand.samples)
            covered = self.demand_holds_down_line and self.gear_has_force(p, gear, demand.samples)
        g = self._step(
            s,
            p,
            speed_kmh=speed_kmh,
            gear=gear,
            t_s=t_s,
            v_down_kmh=v_ahead,
            g_need=g_need,
            predictive_down=demand is not None and demand.phase_ahead,
            covered=covered,
        )
        if braking and g < gear and g < self.brake_min_gear:
            return max(g, min(gear, self.brake_min_gear))
        return g

    def _step(
        self,
        s: ShiftState,
        p: DriverParams,
        *,
        speed_kmh: float,
        gear: int,
        t_s: float,
        v_down_kmh: float | None = None,
        g_need: int | None = None,
        predictive_down: bool = False,
        covered: bool = False,
    ) -> int:
        v, thr, top = speed_kmh, s.throttle_filtered_pct, p.n_gears
        need = top if g_need is None else g_need
        # the gear a down-shift lands in: in the band at the speed ahead, never over-revving now
        v_dn = v if v_down_kmh is None else v_down_kmh
        if gear < 1:
            return self.gear_for_speed(v, p)
        n = p.engine_speed_rpm(v, gear)
        if n >= self.overspeed_rpm and gear < top:
            return gear + 1
        in_min_time = t_s - s.last_change_s < self.min_time_in_gear_s
        if gear > 1 and n < self.lug_limit_rpm and (n < self.lug_hard_rpm or not in_min_time):
            return self._safe_down(p, v, gear, self._down_target(p, v_dn, gear, thr))
        if in_min_time:
            return gear  # against hunting: kickdown waits for the timer too (lug limit not)
        if need < gear and predictive_down:  # the phase ahead needs a lower gear
            return self._safe_down(p, v, gear, need, self.predictive_down_max_rpm)
        if s.kickdown and n < self.kickdown_rpm:
            return self._kickdown_target(p, v, gear)
        up = self.upshift_rpm[-1] if s.kickdown else self.up_rpm(thr)
        if n >= up and gear < min(top, need):
            best = gear
            for g2 in range(gear + 1, min(top, need) + 1):
                skip_thr = thr * p.gear_ratios[gear - 1] / p.gear_ratios[g2 - 1]
                if not self._in_band(p, v, gear, g2, thr) or (
                    g2 > gear + 1 and skip_thr > self.skip_max_throttle_pct
                ):
                    break
                best = g2
            return best
        if gear > 1 and n < self.down_rpm(thr) and not covered:
            return self._safe_down(p, v, gear, self._down_target(p, v_dn, gear, thr))
        return gear

    def _safe_down(
        self, p: DriverParams, v: float, gear: int, g: int, limit_rpm: float | None = None
    ) -> int:
        """``g``, raised until the engine at the speed now stays at or below ``limit_rpm``
        (default ``kickdown_rpm``: a look-ahead target must not rev the engine up before the
        car has slowed; a driver slowing down goes 4 -> 2 at 35 km/h, not 4 -> 1), but never
        above ``gear - 1`` (one gear down is not limited)."""
        limit = self.kickdown_rpm if limit_rpm is None else limit_rpm
        while g < gear - 1 and p.engine_speed_rpm(v, g) > limit:
            g += 1
        return g


def start_state(speed_kmh: float, gear: int, standstill_kmh: float) -> DriverState:
    """The driver at t = 0, the one rule for every scenario: moving (faster than
    ``standstill_kmh``) in a gear means the clutch is locked; otherwise it is released."""
    moving = speed_kmh > standstill_kmh and gear >= 1
    return DriverState(
        mode=ClutchMode.ENGAGED if moving else ClutchMode.RELEASED,
        clutch_pct=0.0 if moving else 100.0,
        gear_demand=gear,
    )


@dataclass(frozen=True)
class DriverTuning:
    """Controller gains and thresholds of the driver.

    Attributes
    ----------
    kp_1_s, ki_1_s2:
        PI on the speed error, as acceleration per speed error (1/s) and per distance (1/s^2).
        The feed-forward knows the engine only, so the mild hybrid's boost reaches the
        loop as a disturbance (up to ~2.8 km/h ahead of the trace on Artemis). Measured
        and not taken (``benchmarks/driver_variants.py``, README; before
        ``filter_reference``): 1.6 and 0.3 (WLTC speed
        error where the car can follow 3.39 -> 3.02 km/h) make the catch-up after an
        up-shift floor the pedal into a kickdown (3-4-3-4 hunting in a steady 0.3 m/s^2
        ramp); 1.0 and 0.4 gain 0.1 km/h on WLTC for one more down-shift jolt.
    speed_filter_s:
        Time constant of the first-order filter on the measured speed the PI sees: the
        wheel speed carries the driveline shuffle (1.6-4.2 Hz), which an unfiltered
        proportional term, acting through the engine at the other end of the drive shafts,
        would pump instead of damp.
    filter_reference:
        The target speed passes through the same filter before the PI compares the two
        (True, the default), so the error is the filtered error: a car exactly on a ramp
        of ``a`` has none. False (before): the filtered speed lags the car by ``a tau``
        (2 m/s^2 x 0.3 s = 2.2 km/h), which the PI took for an error: on a hard stop it kept
        braking the car below the trace, on an acceleration it pressed the pedal harder.
    integrator_max_m_s2:
        Limit of the integral term.
    preview_s, lead_s:
        The feed-forward acceleration is the target's slope over a ``preview_s`` window
        centred ``lead_s`` ahead (it reaches ``lead_s + preview_s / 2`` into the future);
        ``preview_s`` is also the look-ahead of the launch and stop decisions.
    release_kmh:
        Below this speed the clutch is released when the target is falling (stopping).
    standstill_kmh, hold_brake_pct:
        Standstill threshold and the brake held there while the target is zero.
    stall_guard_rpm:
        Clutch released if the engine is dragged below this speed in gear.
    preselect_s:
        At standstill, 1st is selected this long before the target leaves zero (K1).
    gear_change_window_s:
        A prescribed gear-0 window this short between two gears is a gear change.
    shift_throttle_pct:
        Throttle while the TCU runs a shift; None (default): the pedal is lifted (0 %, the
        driver has no drive to control), and the TCU's torque-controlled up-shift hands back
        the torque the driver asked for when the shift began.
    brake_lead_s:
        ``lead_s`` of the feed-forward when it asks for braking (None, the default: ``lead_s``
        itself): the friction brakes act at once, so the powertrain's lead would brake the
        car ahead of the trace where the trace's deceleration grows (Artemis' hard stops).
        When the feed-forward at ``lead_s`` calls for braking and the one at
        ``brake_lead_s`` does not, the driver coasts (pedals off).
    stop_declutch_rpm, stop_declutch_horizon_s:
        While the trace does not rise (``preview_s`` ahead it is not above where it is
        now) and reaches a standstill within ``stop_declutch_horizon_s``, the driver
        declutches once the engine is below ``stop_declutch_rpm`` (the stall guard is the
        last resort; on a slow stop the horizon can come after the engine has passed the
        limit, then it declutches when the horizon does) and keeps the gear demand while
        the clutch is open and the trace does not rise (no down-shift into a gear held for
        a second before the stop; at standstill 1st or neutral is chosen as always, and if
        the trace rises before the car stands, the released-clutch gear choice picks the
        launch gear). With ``use_cycle_gears`` the schedule still rules the gear. 900 rpm
        by default, just above idle (800); None: off (the stall guard and ``release_kmh``
        alone, as before: on Artemis' hard stops the engine was dragged to the stall guard
        at 12 km/h in 2nd and the released clutch's gear choice went 2 -> 1 for the last
        second). In ``ShiftStrategy.brake_min_gear`` with the strategy choosing the gears,
        the horizon is ``stop_declutch_horizon_s`` plus ``ShiftStrategy.min_time_in_gear_s``,
        the horizon within which the brake crawl rule keeps that gear for the stop.
    brake_pi_in_shifts:
        False (the default): while the TCU runs a down-shift the driver brakes no harder
        than the trace's own deceleration asks (the feed-forward; behind the trace the PI
        may still brake less), and the integrator does not wind up on the error it then
        ignores: it does not take back a lead through the torque hole (that braking made
        2 -> 1 shifts at 15 km/h ahead of an accelerating trace "jolts"). Up-shifts keep
        the PI's braking: the torque-controlled engagement drives the car through them,
        and the ECU's fill adds its torque on top (README), which the PI's brake takes
        back. True: the PI brakes through every shift (before). A down-shift is a shift
        whose gear demand is below the one before it (``ShiftState.from_gear``).
    """

    kp_1_s: float = 0.8
    ki_1_s2: float = 0.15
    speed_filter_s: float = 0.3
    filter_reference: bool = True
    integrator_max_m_s2: float = 1.0
    preview_s: float = 1.0
    lead_s: float = 0.2
    release_kmh: float = 10.0
    standstill_kmh: float = 0.5
    hold_brake_pct: float = 20.0
    stall_guard_rpm: float = 700.0
    preselect_s: float = 3.0
    gear_change_window_s: float = 2.5
    shift_throttle_pct: float | None = None
    brake_lead_s: float | None = None
    stop_declutch_rpm: float | None = 900.0
    stop_declutch_horizon_s: float = 4.0
    brake_pi_in_shifts: bool = False
    launch: LaunchParams = field(default_factory=LaunchParams)


class ClutchMode(IntEnum):
    """What the driver's clutch pedal is doing."""

    RELEASED = 0
    LAUNCH = 1
    ENGAGED = 2


@dataclass(frozen=True)
class DriverObservation:
    """What the driver sees this step.

    Attributes
    ----------
    vehicle_speed_kmh, engine_speed_rpm:
        Vehicle and engine speed.
    gear_engaged:
        Gear the gearbox reports engaged (0 = neutral or synchronising).
    shift_in_progress, clutch_locked:
        TCU shift flag; clutch stuck (no slip).
    """

    vehicle_speed_kmh: float
    engine_speed_rpm: float
    gear_engaged: int
    shift_in_progress: bool
    clutch_locked: bool


@dataclass(frozen=True)
class DriverCommand:
    """Pedals and gear demand; clutch is release travel (0 % engaged, 100 % released).

    ``target_speed_kmh`` is the trace's target at this step (``None`` for profiles), for logs.
    """

    throttle_pct: float
    brake_pct: float
    gear_demand: int
    clutch_demand_pct: float
    target_speed_kmh: float | None = None


@dataclass(frozen=True)
class DriverState:
    """Driver memory between steps (also used by profile scenarios)."""

    mode: ClutchMode = ClutchMode.RELEASED
    clutch_pct: float = 100.0
    gear_demand: int = 0
    integrator_m_s2: float = 0.0
    #: Filtered measured speed seen by the PI (``None`` until the first step).
    speed_filtered_kmh: float | None = None
    #: The target speed through the same filter (``None`` until the first step).
    reference_filtered_kmh: float | None = None
    shift: ShiftState = field(default_factory=ShiftState)
    #: Time the scenario's end condition was first met (``None`` = not yet).
    end_reached_s: float | None = None
    #: Scenario repetition this state belongs to.
    loop_index: int = 0


@dataclass(frozen=True)
class Driver:
    """A driver following ``cycle``; gears from the cycle's schedule or from ``strategy``."""

    cycle: DriveCycle
    params: DriverParams = field(default_factory=DriverParams)
    tuning: DriverTuning = field(default_factory=DriverTuning)
    strategy: ShiftStrategy = field(default_factory=ShiftStrategy)
    use_cycle_gears: bool = False

    def __post_init__(self) -> None:
        if self.use_cycle_gears and not self.cycle.has_gears:
            raise ValueError(f"cycle {self.cycle.name!r} has no gear schedule to follow")

    def initial_state(self, speed_kmh: float = 0.0, gear: int = 0) -> DriverState:
        """State for a start at ``speed_kmh`` in ``gear`` (clutch locked if moving in gear)."""
        return start_state(speed_kmh, gear, self.tuning.standstill_kmh)

    # ------------------------------------------------------------------ pieces
    def _wants_launch(self, t_s: float, v_kmh: float, v_ref: float, a_ff: float) -> bool:
        v_ahead = self.cycle.speed_at(t_s + self.tuning.preview_s)
        return v_ahead > self.tuning.standstill_kmh and (v_ref > v_kmh + 0.3 or a_ff > 0.05)

    def _stopping(self, t_s: float, v_kmh: float) -> bool:
        tu = self.tuning
        v_ahead = self.cycle.speed_at(t_s + tu.preview_s)
        return v_kmh < tu.release_kmh and (v_ahead < v_kmh - 0.5 or v_ahead < tu.standstill_kmh)

    def _slowing_to_stop(self, t_s: float, gear_demand: int) -> bool:
        """With ``stop_declutch_rpm`` set: the trace does not rise (``preview_s`` ahead it is
        not above where it is now) and comes to a standstill within the stop declutch's
        horizon for ``gear_demand`` (:meth:`_stop_declutch_horizon_s`)."""
        tu, c = self.tuning, self.cycle
        return (
            tu.stop_declutch_rpm is not None
            and c.speed_at(t_s + tu.preview_s) <= c.speed_at(t_s)
            and self._stop_within(t_s, self._stop_declutch_horizon_s(gear_demand))
        )

    def _declutch_for_stop(self, obs: DriverObservation, t_s: float, gear_demand: int) -> bool:
        tu = self.tuning
        return (
            tu.stop_declutch_rpm is not None
            and obs.engine_speed_rpm < tu.stop_declutch_rpm
            and self._slowing_to_stop(t_s, gear_demand)
        )

    def _crawl_horizon_s(self) -> float:
        """How close a stop keeps ``brake_min_gear`` against the brake crawl rule:
        ``stop_declutch_horizon_s`` plus ``min_time_in_gear_s``."""
        return self.tuning.stop_declutch_horizon_s + self.strategy.min_time_in_gear_s

    def _stop_declutch_horizon_s(self, gear_demand: int) -> float:
        """``stop_declutch_horizon_s``; in ``brake_min_gear`` with the strategy choosing the
        gears and the brake crawl rule on, the crawl horizon (:meth:`_crawl_horizon_s`):
        a stop that close keeps that gear, so the driver declutches in it once the engine
        is below ``stop_declutch_rpm`` (with the 4 s horizon alone, a stop 4-6 s ahead
        left the engine dragged below idle in 2nd under the brake, to 700 rpm on Artemis
        at 1072 s, and the released clutch's gear choice then went 2 -> 1)."""
        st = self.strategy
        if (
            not self.use_cycle_gears
            and st.brake_crawl_rpm is not None
            and gear_demand == st.brake_min_gear
        ):
            return self._crawl_horizon_s()
        return self.tuning.stop_declutch_horizon_s

    def _next_mode(
        self, s: DriverState, obs: DriverObservation, t_s: float, v_ref: float, a_ff: float
    ) -> ClutchMode:
        tu = self.tuning
        v = obs.vehicle_speed_kmh
        in_gear = obs.gear_engaged >= 1 and s.gear_demand >= 1
        if not in_gear and not obs.shift_in_progress:
            return ClutchMode.RELEASED
        if obs.shift_in_progress:
            return s.mode  # the TCU owns the clutch until the shift is done
        if self._stopping(t_s, v) or self._declutch_for_stop(obs, t_s, s.gear_demand):
            return ClutchMode.RELEASED
        if s.mode is ClutchMode.ENGAGED:
            if obs.engine_speed_rpm < tu.stall_guard_rpm:
                return ClutchMode.RELEASED
            return ClutchMode.ENGAGED
        if s.mode is ClutchMode.LAUNCH:
            return ClutchMode.ENGAGED if obs.clutch_locked else ClutchMode.LAUNCH
        if obs.gear_engaged == s.gear_demand and self._wants_launch(t_s, v, v_ref, a_ff):
            return ClutchMode.LAUNCH
        return ClutchMode.RELEASED

    def _gear(
        self,
        s: DriverState,
        obs: DriverObservation,
        mode: ClutchMode,
        t_s: float,
        dt_s: float,
        throttle_pct: float,
        brake_pct: float = 0.0,
        accel_m_s2: float = 0.0,
    ) -> tuple[ShiftState, int]:
        """Gear demand: hold during shifts and launches, else the schedule or the strategy."""
        tu, p = self.tuning, self.params
        v = obs.vehicle_speed_kmh
        standstill = v < tu.standstill_kmh
        if obs.shift_in_progress:  # hold the filtered throttle through the torque hole
            # the minimum time in gear counts from the end of the shift: the time the gear
            # is driven in, not the time since it was asked for (a 0.6-1 s shift ate half
            # of the 2 s); the shift ends before the next driver step at the latest
            return replace(s.shift, last_change_s=t_s + dt_s), s.gear_demand
        sh = self.strategy.filter_throttle(s.shift, throttle_pct, dt_s)
        if mode is ClutchMode.LAUNCH:
            return sh, s.gear_demand
        if self.use_cycle_gears:
            g = self.cycle.gear_at(t_s)
            if g == 0:
                horizon = tu.preselect_s if standstill else tu.gear_change_window_s
                g = self.cycle.next_gear(t_s, horizon)
        elif standstill:
            # 1st if the trace moves off within preselect_s (not for a trace still creeping
            # down to zero that the car, stopped a moment early, sees above standstill now)
            ahead = max(self.cycle.speed_at(t_s + k * tu.preselect_s / 4.0) for k in range(1, 5))
            g = 1 if ahead > tu.standstill_kmh else 0
        elif mode is ClutchMode.RELEASED:
            if self._slowing_to_stop(t_s, s.gear_demand):
                g = s.gear_demand  # declutched for the stop: no shift with the clutch open
            else:  # (also when the trace turns up before the car has stopped: relaunch)
                g = self.strategy.gear_for_speed(v, p)
        else:
            g = self.strategy.step(
                sh,
                p,
                speed_kmh=v,
                gear=s.gear_demand,
                t_s=t_s,
                braking=brake_pct > 0.0
                and self._stop_within(t_s, self.strategy.brake_stop_horizon_s)
                and not (
                    t_s - sh.last_change_s >= self.strategy.min_time_in_gear_s
                    and self._crawl_below_brake_gear(t_s)
                ),
                accel_m_s2=accel_m_s2,
                demand=(
                    self._demand_ahead(t_s)
                    if t_s - sh.last_change_s >= self.strategy.min_time_in_gear_s
                    else None
                ),
            )
        if g != s.gear_demand:
            sh = replace(sh, last_change_s=t_s, from_gear=s.gear_demand)
        return sh, g

    def _crawl_below_brake_gear(self, t_s: float) -> bool:
        """With ``ShiftStrategy.brake_crawl_rpm`` set: the trace, now and ``preview_s``
        ahead, is at a speed at which ``brake_min_gear`` turns the engine below it, and
        comes to no standstill within ``stop_declutch_horizon_s`` plus
        ``min_time_in_gear_s`` (the 1st it would go to stays in for its minimum time before
        the stop declutch's horizon begins: with the stop horizon alone, WLTC had two
        2 -> 1 shifts 4.1-4.2 s before a stop)."""
        st, tu, c = self.strategy, self.tuning, self.cycle
        if st.brake_crawl_rpm is None:
            return False
        v_kmh = max(c.speed_at(t_s), c.speed_at(t_s + tu.preview_s))
        return self.params.engine_speed_rpm(
            v_kmh, st.brake_min_gear
        ) < st.brake_crawl_rpm and not self._stop_within(t_s, self._crawl_horizon_s())

    def _stop_within(self, t_s: float, horizon_s: float | None) -> bool:
        """Whether the trace comes to a standstill within ``horizon_s`` (sampled every
        ``DEMAND_STEP_S``; None: always true)."""
        if horizon_s is None:
            return True
        n = max(1, int(math.ceil(horizon_s / DEMAND_STEP_S)))
        speeds = self.cycle.speeds_at(t_s + DEMAND_STEP_S * np.arange(n + 1))
        return bool(speeds.min() < self.tuning.standstill_kmh)

    def _demand_ahead(self, t_s: float) -> DemandAhead | None:
        """The trace's ``(speed_kmh, accel_m_s2)`` at the middle of each ``DEMAND_STEP_S``
        over the next ``phase_max_s``, cut by :meth:`ShiftStrategy.demand_window`."""
        st = self.strategy
        if st.onset_s <= 0.0:
            return None
        n = max(1, int(round(max(st.phase_max_s, st.onset_s) / DEMAND_STEP_S)))
        v = self.cycle.speeds_at(t_s + DEMAND_STEP_S * np.arange(n + 1))
        a = np.diff(v) / (3.6 * DEMAND_STEP_S)
        mid = 0.5 * (v[1:] + v[:-1])
        return st.demand_window(tuple(zip(mid.tolist(), a.tolist())))

    # ------------------------------------------------------------------ step
    def step(
        self, state: DriverState, obs: DriverObservation, t_s: float, dt_s: float
    ) -> tuple[DriverState, DriverCommand]:
        """One driver step at cycle time ``t_s`` (s) over ``dt_s`` (s)."""
        p, tu, c = self.params, self.tuning, self.cycle
        v = obs.vehicle_speed_kmh
        v_ref = c.speed_at(t_s)
        t_mid = t_s + tu.lead_s
        a_ff = (
            (c.speed_at(t_mid + 0.5 * tu.preview_s) - c.speed_at(t_mid - 0.5 * tu.preview_s))
            / 3.6
            / tu.preview_s
        )
        mode = self._next_mode(state, obs, t_s, v_ref, a_ff)
        standstill = v < tu.standstill_kmh
        target_zero = max(v_ref, c.speed_at(t_s + tu.preview_s)) < tu.standstill_kmh
        hold = target_zero and v < tu.release_kmh

        # wheel force demand (N): feed-forward + PI on the filtered speed
        v_f = v if state.speed_filtered_kmh is None else state.speed_filtered_kmh
        w_f = min(1.0, dt_s / tu.speed_filter_s)
        v_f += w_f * (v - v_f)
        if tu.filter_reference:
            r_f = v_ref if state.reference_filtered_kmh is None else state.reference_filtered_kmh
            r_f += w_f * (v_ref - r_f)
        else:
            r_f = v_ref
        err_m_s = (r_f - v_f) / 3.6
        drive = (
            mode is not ClutchMode.RELEASED and obs.gear_engaged >= 1 and not obs.shift_in_progress
        )
        m_eff = p.effective_mass_kg(obs.gear_engaged if mode is ClutchMode.ENGAGED else 0)
        f_req = m_eff * (a_ff + tu.kp_1_s * err_m_s + state.integrator_m_s2) + p.road_load_n(v)
        throttle, brake = 0.0, 0.0
        f_coast = 0.0
        down_shift_ff = (
            not tu.brake_pi_in_shifts
            and obs.shift_in_progress
            and state.gear_demand < state.shift.from_gear
        )
        if drive:
            i_eta = p.overall_ratio(obs.gear_engaged) * p.driveline_efficiency
            f_coast = -p.engine_friction_torque_nm * i_eta / p.wheel_radius_m
        if f_req < f_coast and tu.brake_lead_s is not None:  # braking: the brakes' own lead
            t_b = t_s + tu.brake_lead_s
            a_b = (
                (c.speed_at(t_b + 0.5 * tu.preview_s) - c.speed_at(t_b - 0.5 * tu.preview_s))
                / 3.6
                / tu.preview_s
            )
            f_req = min(f_coast, f_req + m_eff * (a_b - a_ff))
        if drive:
            t_fric = p.engine_friction_torque_nm
            if f_req >= f_coast:
                t_req = f_req * p.wheel_radius_m / i_eta
                n = max(obs.engine_speed_rpm, p.engine_idle_speed_rpm)
                throttle = 100.0 * _clip(
                    (t_req + t_fric) / (p.full_load_torque_nm(n) + t_fric), 0.0, 1.0
                )
            else:
                brake = 100.0 * (f_coast - f_req) * p.wheel_radius_m / p.brake_torque_max_nm
            if mode is ClutchMode.LAUNCH:
                throttle = max(throttle, tu.launch.min_throttle_pct)
        else:
            f_brake = f_req
            if down_shift_ff:
                # through a down-shift's torque hole the driver brakes no harder than the
                # trace slows (the feed-forward): not to take back a lead with the clutch
                # open; behind the trace the PI may still brake less
                f_brake = max(f_req, m_eff * a_ff + p.road_load_n(v))
            brake = 100.0 * max(-f_brake, 0.0) * p.wheel_radius_m / p.brake_torque_max_nm
            if obs.shift_in_progress and tu.shift_throttle_pct is not None:
                throttle = tu.shift_throttle_pct
        if hold:  # stop and stay stopped
            throttle, brake = 0.0, max(brake, tu.hold_brake_pct)
        brake = _clip(brake, 0.0, 100.0)

        # integrator with anti-windup (conditional integration)
        integ = state.integrator_m_s2
        if hold and standstill:
            integ = 0.0
        elif drive or (err_m_s < 0.0 and not down_shift_ff):
            # (ahead of the trace in a down-shift the PI's brake is not applied: no windup)
            blocked = (err_m_s > 0.0 and throttle >= 99.9) or (err_m_s < 0.0 and brake >= 99.9)
            if not blocked:
                integ = _clip(
                    integ + tu.ki_1_s2 * err_m_s * dt_s,
                    -tu.integrator_max_m_s2,
                    tu.integrator_max_m_s2,
                )

        # clutch pedal
        if mode is ClutchMode.RELEASED:
            clutch = 100.0
        elif mode is ClutchMode.LAUNCH:
            clutch = launch_clutch_pct(tu.launch, obs.engine_speed_rpm, state.clutch_pct, dt_s)
        else:
            clutch = max(0.0, state.clutch_pct - tu.launch.lock_rate_pct_s * dt_s)

        shift, gear = self._gear(state, obs, mode, t_s, dt_s, throttle, brake, a_ff)
        if (
            gear != 0
            and obs.gear_engaged == 0
            and not obs.shift_in_progress
            and state.clutch_pct < 100.0
        ):
            gear = state.gear_demand  # release the clutch first, select on the next step
        new = replace(
            state,
            mode=mode,
            clutch_pct=clutch,
            gear_demand=gear,
            integrator_m_s2=integ,
            speed_filtered_kmh=v_f,
            reference_filtered_kmh=r_f,
            shift=shift,
        )
        return new, DriverCommand(
            throttle_pct=throttle,
            brake_pct=brake,
            gear_demand=gear,
            clutch_demand_pct=clutch,
            target_speed_kmh=v_ref,
        )
