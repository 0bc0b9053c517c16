"""Emulated transmission controller: the automated shift sequence of the AMT (rest-bus).

shift request -> clutch opens on a ramp -> gear out (neutral) -> synchroniser -> gear in ->
clutch closes on a ramp. Like a real AMT controller it also asks the engine for a torque
intervention: engine torque ramps down while the clutch opens, stays off in neutral and
returns while the clutch closes, so the driver keeps the pedal where it is. Outside a shift
the clutch follows the driver's demand (launch, stop). Pure logic: time passes in as data.

Rev-matched down-shifts (``ShiftTiming.rev_match``): from gear-out of a down-shift the TCU
asks the EMS to hold the engine at the new gear's input speed (``engine_speed_target_rpm``,
EMS speed control, :func:`hil.restbus.ems.speed_control_throttle_pct`), and the clutch stays
open after gear-in until the engine is within ``rev_match_tol_rpm`` of the gearbox input
(or ``rev_match_timeout_s`` has passed): the clutch then closes on matched speeds and does
not have to spin the engine up through the car (the down-shift jolt).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache

from dbc import ShiftPhase

__all__ = [
    "ShiftPhase",
    "ShiftTiming",
    "TcuOutputs",
    "TcuState",
    "idle_outputs",
    "tcu_quiet",
    "tcu_step",
]


@dataclass(frozen=True)
class ShiftTiming:
    """Durations and clutch travel points of an automated shift.

    The closing ramp goes quickly from fully released to the kiss point (where the clutch
    starts to carry torque), then slowly to fully engaged: that is where the re-engagement
    jerk is decided.
    """

    clutch_open_s: float = 0.15
    gear_out_s: float = 0.05
    sync_timeout_s: float = 0.6
    gear_in_s: float = 0.03
    clutch_to_kiss_s: float = 0.05
    clutch_close_s: float = 0.35
    clutch_released_pct: float = 100.0
    clutch_kiss_pct: float = 60.0
    rev_match: bool = True
    rev_match_tol_rpm: float = 100.0
    rev_match_hold_s: float = 0.02
    rev_match_timeout_s: float = 0.8

    def __post_init__(self) -> None:
        for name in (
            "clutch_open_s",
            "gear_out_s",
            "sync_timeout_s",
            "gear_in_s",
            "clutch_to_kiss_s",
            "clutch_close_s",
            "rev_match_timeout_s",
        ):
            v = getattr(self, name)
            if not 0.0 < v <= 5.0:
                raise ValueError(f"ShiftTiming.{name} = {v} outside (0, 5] s")
        if not 0.0 < self.clutch_kiss_pct < self.clutch_released_pct <= 100.0:
            raise ValueError("ShiftTiming: need 0 < clutch_kiss_pct < clutch_released_pct <= 100")

    @property
    def nominal_duration_s(self) -> float:
        return (
            self.clutch_open_s
            + self.gear_out_s
            + self.gear_in_s
            + self.clutch_to_kiss_s
            + self.clutch_close_s
        )


@dataclass(frozen=True)
class TcuState:
    phase: ShiftPhase = ShiftPhase.IDLE
    gear_request: int = 0
    gear_from: int = 0
    gear_target: int = 0
    phase_start_s: float = 0.0
    clutch_pct: float = 100.0
    clutch_start_pct: float = 100.0
    shifts_started: int = 0
    sync_timeouts: int = 0
    rev_match_timeouts: int = 0
    matched_since_s: float | None = None


@dataclass(frozen=True)
class TcuOutputs:
    clutch_position_pct: float
    gear_request: int
    gear_selected: int
    gear_target: int
    shift_phase: ShiftPhase
    shift_in_progress: bool
    #: engine torque intervention: the EMS scales the driver's throttle by this (0..1)
    engine_torque_factor: float = 1.0
    #: rev matching: the EMS holds the engine at this speed (None: no speed request)
    engine_speed_target_rpm: float | None = None
    #: while the clutch of a rev-matched down-shift closes, the EMS keeps the engine at zero
    #: net torque at least (the clutch then does not have to carry the engine's friction)
    engine_zero_torque_floor: bool = False


def _ramp(t_s: float, t0_s: float, dur_s: float, a: float, b: float) -> tuple[float, bool]:
    f = (t_s - t0_s) / dur_s
    if f >= 1.0:
        return b, True
    return a + (b - a) * max(0.0, f), False


def tcu_quiet(state: TcuState, *, gear_demand: int, clutch_demand_pct: float) -> bool:
    """True when :func:`tcu_step` would change nothing: no shift under way, none asked for,
    the clutch where the driver wants it. Its outputs are then :func:`idle_outputs` (which
    need no speeds: the caller may skip computing them)."""
    return (
        state.phase is ShiftPhase.IDLE
        and gear_demand == state.gear_request
        and state.clutch_pct == clutch_demand_pct
    )


@lru_cache(maxsize=256, typed=True)
def _idle_outputs(
    clutch_pct: float, sign: float, gear_request: int, gear_engaged: int
) -> TcuOutputs:
    return TcuOutputs(
        clutch_position_pct=clutch_pct,
        gear_request=gear_request,
        gear_selected=gear_engaged,
        gear_target=gear_request,
        shift_phase=ShiftPhase.IDLE,
        shift_in_progress=False,
    )


def idle_outputs(state: TcuState, gear_engaged: int) -> TcuOutputs:
    """The outputs of a step in which the TCU is :func:`tcu_quiet` (one shared immutable
    object per clutch position and gears: the base tick builds none)."""
    c = state.clutch_pct  # keyed by type and sign too: 0, 0.0 and -0.0 are one key else
    return _idle_outputs(c, math.copysign(1.0, c), state.gear_request, gear_engaged)


def tcu_step(
    state: TcuState,
    timing: ShiftTiming,
    *,
    gear_demand: int,
    clutch_demand_pct: float,
    gear_engaged: int,
    t_s: float,
    engine_speed_rpm: float = 0.0,
    target_input_speed_rpm: float = 0.0,
) -> tuple[TcuState, TcuOutputs]:
    """One TCU step at time ``t_s``.

    Parameters
    ----------
    gear_demand:
        Gear the driver (or shift strategy) wants, 0 = neutral.
    clutch_demand_pct:
        Driver's clutch release travel outside shifts (launch/stop).
    gear_engaged:
        Gear the gearbox reports engaged (0 while in neutral or synchronising).
    engine_speed_rpm, target_input_speed_rpm:
        Engine speed and the gearbox input speed of the target gear (output shaft speed
        times its ratio), for rev matching.
    """
    s = state
    if tcu_quiet(s, gear_demand=gear_demand, clutch_demand_pct=clutch_demand_pct):
        return s, idle_outputs(s, gear_engaged)
    ph = s.phase
    if ph is ShiftPhase.IDLE:
        if gear_demand != s.gear_request:
            start = ShiftPhase.CLUTCH_OPENING
            if s.clutch_pct >= timing.clutch_released_pct - 1e-9 or s.gear_request == 0:
                start = ShiftPhase.GEAR_OUT if s.gear_request else ShiftPhase.SYNCHRONISING
            s = replace(
                s,
                phase=start,
                gear_from=s.gear_request,
                gear_target=gear_demand,
                phase_start_s=t_s,
                clutch_start_pct=s.clutch_pct,
                shifts_started=s.shifts_started + 1,
            )
            if start is ShiftPhase.SYNCHRONISING:
                s = replace(s, gear_request=gear_demand)
                if gear_demand == 0:
                    s = replace(s, phase=ShiftPhase.IDLE)
        elif s.clutch_pct != clutch_demand_pct:
            s = replace(s, clutch_pct=clutch_demand_pct)
    ph = s.phase
    if ph is ShiftPhase.CLUTCH_OPENING:
        pct, done = _ramp(
            t_s,
            s.phase_start_s,
            timing.clutch_open_s,
            s.clutch_start_pct,
            timing.clutch_released_pct,
        )
        s = replace(s, clutch_pct=pct)
        if done:
            s = replace(s, phase=ShiftPhase.GEAR_OUT, phase_start_s=t_s, gear_request=0)
    elif ph is ShiftPhase.GEAR_OUT:
        s = replace(s, gear_request=0, clutch_pct=max(s.clutch_pct, timing.clutch_released_pct))
        if t_s - s.phase_start_s >= timing.gear_out_s:
            if s.gear_target == 0:
                s = replace(s, phase=ShiftPhase.IDLE, phase_start_s=t_s)
            else:
                s = replace(
                    s, phase=ShiftPhase.SYNCHRONISING, phase_start_s=t_s, gear_request=s.gear_target
                )
    elif ph is ShiftPhase.SYNCHRONISING:
        if gear_engaged == s.gear_target:
            s = replace(s, phase=ShiftPhase.GEAR_IN, phase_start_s=t_s)
        elif t_s - s.phase_start_s >= timing.sync_timeout_s:
            # the synchroniser could not match the speeds: back out, stay in neutral
            s = replace(
                s,
                phase=ShiftPhase.IDLE,
                gear_request=0,
                gear_target=0,
                sync_timeouts=s.sync_timeouts + 1,
                phase_start_s=t_s,
            )
    elif ph is ShiftPhase.GEAR_IN:
        waited = t_s - s.phase_start_s
        matching = _rev_matching(s, timing)
        near = abs(engine_speed_rpm - target_input_speed_rpm) <= timing.rev_match_tol_rpm
        since = (s.matched_since_s if s.matched_since_s is not None else t_s) if near else None
        s = replace(s, matched_since_s=since)
        matched = since is not None and t_s - since >= timing.rev_match_hold_s - 1e-9
        timeout = waited >= timing.gear_in_s + timing.rev_match_timeout_s
        if matching and timeout and not matched:
            s = replace(s, rev_match_timeouts=s.rev_match_timeouts + 1)
        if waited >= timing.gear_in_s and (not matching or matched or timeout):
            s = replace(
                s,
                phase=ShiftPhase.CLUTCH_CLOSING,
                phase_start_s=t_s,
                clutch_start_pct=s.clutch_pct,
                matched_since_s=None,
            )
    elif ph is ShiftPhase.CLUTCH_CLOSING:
        end = clutch_demand_pct
        kiss = max(timing.clutch_kiss_pct, end)
        t1 = s.phase_start_s + timing.clutch_to_kiss_s
        if t_s < t1:
            pct, _ = _ramp(t_s, s.phase_start_s, timing.clutch_to_kiss_s, s.clutch_start_pct, kiss)
            done = False
        else:
            pct, done = _ramp(t_s, t1, timing.clutch_close_s, kiss, end)
        s = replace(s, clutch_pct=pct)
        if done:
            s = replace(s, phase=ShiftPhase.IDLE, phase_start_s=t_s)
    factor = 1.0
    if s.phase is ShiftPhase.CLUTCH_OPENING:
        factor = 1.0 - min(1.0, max(0.0, (t_s - s.phase_start_s) / timing.clutch_open_s))
    elif s.phase in (ShiftPhase.GEAR_OUT, ShiftPhase.SYNCHRONISING, ShiftPhase.GEAR_IN):
        factor = 0.0
    elif s.phase is ShiftPhase.CLUTCH_CLOSING:
        closing = timing.clutch_to_kiss_s + timing.clutch_close_s
        factor = min(1.0, max(0.0, (t_s - s.phase_start_s) / closing))
    speed_target = None
    if _rev_matching(s, timing) and s.phase in (
        ShiftPhase.GEAR_OUT,
        ShiftPhase.SYNCHRONISING,
        ShiftPhase.GEAR_IN,
    ):
        speed_target = target_input_speed_rpm
    out = TcuOutputs(
        clutch_position_pct=s.clutch_pct,
        gear_request=s.gear_request,
        gear_selected=gear_engaged,
        gear_target=s.gear_target if s.phase is not ShiftPhase.IDLE else s.gear_request,
        shift_phase=s.phase,
        shift_in_progress=s.phase is not ShiftPhase.IDLE,
        engine_torque_factor=factor,
        engine_speed_target_rpm=speed_target,
        engine_zero_torque_floor=_rev_matching(s, timing) and s.phase is ShiftPhase.CLUTCH_CLOSING,
    )
    return s, out


def _rev_matching(s: TcuState, timing: ShiftTiming) -> bool:
    """A down-shift between forward gears with rev matching on."""
    return timing.rev_match and 0 < s.gear_target < s.gear_from
