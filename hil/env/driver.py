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

Gear choice where the cycle prescribes none: :class:`hil.env.shift_strategy.ShiftStrategy`
(with the rules here that read the trace: stop horizons, the brake crawl). What the driver
knows of the car: :class:`hil.env.driver_params.DriverParams`. Both are importable from
here too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import IntEnum

import numpy as np

from hil.env.cycles import DriveCycle
from hil.env.driver_params import DriverParams
from hil.env.shift_strategy import DEMAND_STEP_S, DemandAhead, ShiftState, ShiftStrategy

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


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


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
        second). In ``ShiftStrategy.brake_min_gear``, with the strategy choosing the gears
        and ``ShiftStrategy.brake_crawl_rpm`` set, the horizon is ``stop_declutch_horizon_s``
        plus ``ShiftStrategy.min_time_in_gear_s``, the horizon within which the brake crawl
        rule keeps that gear for the stop.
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
        left the engine dragged below idle in 2nd under the brake, to the 700 rpm stall
        guard on Artemis at 1072 s, and the released clutch's gear choice then went
        2 -> 1)."""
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
