"""The cycle driver's gear choice: an engine-speed shift map with throttle-dependent
thresholds, hysteresis, kickdown, lug and over-speed limits, and a look-ahead on the trace
(:class:`ShiftStrategy`; :class:`hil.env.driver.Driver` calls it every driver step).
Pure: time and the trace ahead arrive as data."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

from hil.env.driver_params import DriverParams

__all__ = ["DEMAND_STEP_S", "DemandAhead", "ShiftState", "ShiftStrategy"]

#: sample spacing of the demand look-ahead (s): the trace's slope over each half second
DEMAND_STEP_S = 0.5


class DemandAhead(NamedTuple):
    """What the shift strategy reads of the trace ahead (:meth:`ShiftStrategy.demand_window`).

    ``samples``: ``(speed_kmh, accel_m_s2)`` every ``DEMAND_STEP_S``; ``phase_ahead``: an
    acceleration phase starts within ``onset_s`` and is not under way yet (the look-ahead's
    down-shift waits for that)."""

    samples: tuple[tuple[float, float], ...]
    phase_ahead: bool


def _interp(x: float, xp: tuple[float, ...], fp: tuple[float, ...]) -> float:
    if x <= xp[0]:
        return fp[0]
    for k in range(1, len(xp)):
        if x <= xp[k]:
            f = (x - xp[k - 1]) / (xp[k] - xp[k - 1])
            return fp[k - 1] + f * (fp[k] - fp[k - 1])
    return fp[-1]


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

    (``Driver`` below is :class:`hil.env.driver.Driver`.)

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
