"""Motor-controller ECU core: ``step(state, inputs, dt_s, params) -> (state, outputs)``.

A pure function on frozen dataclasses: no clock, no bus, no globals. One step:

1. diagnostics (timeouts from the ages, E2E results, plausibility) -> fault word;
2. if fault-free: torque fill, anti-jerk filters, regen/boost/damping requests
   (with a fault, the function states are held and no request is made);
3. ``modes.next_mode`` picks the mode;
4. the demand of that mode (+ damping) goes through the output chain
   (``limits.limit_torque``: envelope, battery power, rate); in SAFE_RAMP the command falls
   to zero at ``T_peak / safe_ramp_time_s``, in SAFE it is zero and the inverter disabled;
5. fault word, active fault and flags are reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ecu_sim.antijerk import NO_CHANNEL, AntiJerkState, antijerk_step, reference_speed_rad_s
from ecu_sim.diagnostics import FaultReport, as_code, detect_faults, lowest_fault
from ecu_sim.energy import blended_regen_nm, regen_budget, soc_traction_nm
from ecu_sim.fill import FillResult, FillState, delivered, fill_step
from ecu_sim.limits import Limits, clamp_torque, hard_limits, limit_torque
from ecu_sim.modes import FUNCTIONAL_MODES, SAFE_MODES, ModeConditions, next_mode
from ecu_sim.params import RPM_TO_RAD_S, ControllerParams
from ecu_sim.signals import (
    ClutchState,
    ControllerInputs,
    ControllerOutputs,
    Fault,
    InverterState,
    LimitReason,
    Mode,
    ShiftPhase,
    fault_bit,
)
from ecu_sim.situation import braking, clutch_engaged, forward_gear, moving

__all__ = [
    "ClutchState",
    "ControllerInputs",
    "ControllerOutputs",
    "ControllerState",
    "Fault",
    "InverterState",
    "LimitReason",
    "Mode",
    "ShiftPhase",
    "initial_state",
    "regen_torque_nm",
    "step",
]

#: Name of the motor-vs-vehicle speed plausibility check (debounced).
_SPEED_CHECK = "motor_speed_vs_vehicle_speed"

#: Float tolerance for "the ramp has reached zero", Nm.
_ZERO_NM = 1e-9


@dataclass(frozen=True)
class ControllerState:
    """Everything the controller remembers between steps.

    Attributes
    ----------
    mode:
        Mode of the last step.
    torque_cmd_nm:
        Last torque command, Nm (the rate limit starts from it).
    safe_ramp_elapsed_s:
        Time spent in SAFE_RAMP, s.
    valid_steps:
        Consecutive fault-free steps in SAFE_RAMP/SAFE (capped at ``recovery_valid_steps``).
    latched_fault_word:
        Faults seen since the safe state was entered (cleared on recovery).
    root_fault:
        Fault that caused the current safe state.
    fill, antijerk:
        Function states.
    speed_mismatch_steps:
        Consecutive steps the motor-vs-vehicle speed check failed.
    function_nm:
        What the functions (fill, regeneration, boost and SOC assist) asked of the motor last
        step, without the anti-jerk's damping, within the hard limits, Nm: the fill's
        pre-shift estimate takes this, not the command (the shuffle the damping works
        against is no part of the torque to hold, and the command's rate limit mixes the
        two).
    """

    mode: Mode = Mode.OFF
    torque_cmd_nm: float = 0.0
    safe_ramp_elapsed_s: float = 0.0
    valid_steps: int = 0
    latched_fault_word: int = 0
    root_fault: Fault = Fault.NONE
    fill: FillState = field(default_factory=FillState)
    antijerk: AntiJerkState = field(default_factory=AntiJerkState)
    speed_mismatch_steps: int = 0
    function_nm: float = 0.0


def initial_state() -> ControllerState:
    """State at power-up: OFF, zero torque, filters unseeded."""
    return ControllerState()


@dataclass(frozen=True)
class _Requests:
    """Function requests and demands of one fault-free step."""

    motor_enable: bool = False
    fill: FillResult = field(default_factory=FillResult)
    regen: bool = False
    regen_nm: float = 0.0
    boost: bool = False
    boost_nm: float = 0.0
    damping: bool = False
    damping_nm: float = 0.0


def regen_torque_nm(u: ControllerInputs, p: ControllerParams) -> float:
    """Regeneration torque demand (<= 0, Nm) before the output limits.

    With ``regen_blended`` the series-blended request of :func:`ecu_sim.energy.blended_regen_nm`;
    otherwise ``-T_regen_max * clip(brake_pedal / regen_full_pedal, 0, 1) * fade(v)``; ``fade``
    is 0 at ``regen_min_speed_kmh`` and 1 from ``regen_fade_speed_kmh``. Envelope and charge
    limit are applied by the output chain; the SOC limit gates the request.
    """
    if p.regen_blended:
        return blended_regen_nm(u, p)
    pedal = min(1.0, max(0.0, u.brake_pedal_pct / p.regen_full_pedal_pct))
    v = abs(u.vehicle_speed_kmh)
    span = p.regen_fade_speed_kmh - p.regen_min_speed_kmh
    fade = (
        (1.0 if v >= p.regen_fade_speed_kmh else 0.0)
        if span <= 0.0
        else min(1.0, max(0.0, (v - p.regen_min_speed_kmh) / span))
    )
    return -p.regen_max_torque_nm * pedal * fade


def _antijerk(
    state: AntiJerkState,
    u: ControllerInputs,
    gear: int,
    in_gear_locked: bool,
    dt_s: float,
    p: ControllerParams,
) -> tuple[AntiJerkState, float]:
    """Feed the anti-jerk filters with this step's measurement (see ``antijerk``)."""
    motor_rad_s = u.motor_speed_rpm * RPM_TO_RAD_S
    ref_rad_s = reference_speed_rad_s(u.vehicle_speed_kmh, p)
    if p.antijerk_engine_speed_sensor:
        if not in_gear_locked:
            return antijerk_step(state, NO_CHANNEL, 0.0, 0.0, 0.0, dt_s, p)
        measured_rad_s = u.engine_speed_rpm * RPM_TO_RAD_S / p.ratio(gear)
        channel = gear
    else:
        measured_rad_s, channel = motor_rad_s, 0
    return antijerk_step(state, channel, measured_rad_s, ref_rad_s, p.antijerk_gain(gear), dt_s, p)


def _requests(
    state: ControllerState, u: ControllerInputs, dt_s: float, p: ControllerParams
) -> tuple[FillState, AntiJerkState, _Requests]:
    """Advance the functions on fault-free inputs and collect their requests."""
    fill_state, fill = fill_step(state.fill, u, dt_s, p, state.function_nm)
    gear = int(u.gear_selected)
    forward = forward_gear(gear)
    engaged = clutch_engaged(u, p)
    locked = engaged and as_code(u.clutch_state) == ClutchState.LOCKED
    aj_state, damping_nm = _antijerk(state.antijerk, u, gear, forward and locked, dt_s, p)

    speed_kmh = abs(u.vehicle_speed_kmh)
    is_moving, is_braking = moving(u, p), braking(u, p)
    inverter_ok = as_code(u.inverter_state) not in (
        InverterState.WATCHDOG_ZERO,
        InverterState.FAULT,
    )
    # P3: the motor sits on the output shaft, so blended regeneration works in neutral too
    regen = (
        p.regen_enabled
        and is_braking
        and (forward or (p.regen_blended and gear == 0 and u.vehicle_speed_kmh > 0.0))
        and speed_kmh > p.regen_min_speed_kmh
        and regen_budget(u.soc_pct, p) > 0.0
    )
    regen_nm = regen_torque_nm(u, p) if regen else 0.0
    traction = forward and engaged and not fill.shift_active and is_moving and not is_braking
    boost = (
        p.boost_enabled
        and traction
        and u.throttle_pct >= p.boost_throttle_pct
        and u.soc_pct >= p.boost_min_soc_pct
    )
    boost_nm = p.boost_torque_nm if boost else 0.0
    if not boost and not regen and traction and u.throttle_pct >= p.assist_min_throttle_pct:
        soc_nm = soc_traction_nm(u, p)  # SOC window: assist above the target, charge below
        if soc_nm > 0.0:
            boost, boost_nm = True, soc_nm
        elif soc_nm < 0.0:
            regen, regen_nm = True, soc_nm
    # Damping only with the clutch engaged: with it open or slipping the shuffle mode is not
    # there, and the remaining output-side mode (> 10 Hz) is beyond the loop's bandwidth.
    damping = (
        p.antijerk_enabled
        and is_moving
        and speed_kmh >= p.antijerk_min_speed_kmh
        and forward
        and locked
    )
    return (
        fill_state,
        aj_state,
        _Requests(
            motor_enable=bool(u.motor_enable) and inverter_ok,
            fill=FillResult(
                fill.target_nm, fill.active and is_moving, fill.shift_active, fill.transmitted_nm
            ),
            regen=regen,
            regen_nm=regen_nm,
            boost=boost,
            boost_nm=boost_nm,
            damping=damping,
            damping_nm=damping_nm if damping else 0.0,
        ),
    )


def _demand_nm(mode: Mode, r: _Requests, p: ControllerParams) -> float:
    """Base demand of the mode (Nm), before damping and limits."""
    if mode == Mode.TORQUE_FILL:
        return r.fill.target_nm
    if mode == Mode.REGEN:
        return r.regen_nm
    if mode == Mode.BOOST:
        return r.boost_nm
    return 0.0


def step(
    state: ControllerState, inputs: ControllerInputs, dt_s: float, params: ControllerParams
) -> tuple[ControllerState, ControllerOutputs]:
    """Advance the motor controller by one step.

    Parameters
    ----------
    state:
        State after the previous step (``initial_state()`` at power-up).
    inputs:
        Decoded inputs with their freshness. Any values are accepted: NaN, inf, out-of-range
        numbers or unknown codes are faults (safe reaction), never exceptions.
    dt_s:
        Time since the previous step in s (finite, > 0).
    params:
        Calibration.

    Returns
    -------
    state, outputs:
        New state and this step's command and status.

    Raises
    ------
    ValueError
        If ``dt_s`` is not a finite positive number (a programming error).
    """
    if (
        isinstance(dt_s, bool)
        or not isinstance(dt_s, (int, float))
        or not (math.isfinite(dt_s) and dt_s > 0.0)
    ):
        raise ValueError(f"dt_s = {dt_s!r}: must be a finite number > 0")
    p = params
    report: FaultReport = detect_faults(inputs, p)
    # debounce the speed cross-check (a sustained mismatch, not driveline wind-up)
    mismatch = _SPEED_CHECK in report.implausible
    mismatch_steps = state.speed_mismatch_steps + 1 if mismatch else 0
    if mismatch and mismatch_steps < p.speed_mismatch_debounce_steps:
        others = tuple(n for n in report.implausible if n != _SPEED_CHECK)
        word = report.word if others else report.word & ~fault_bit(Fault.IMPLAUSIBLE_INPUT)
        report = FaultReport(word, others)
    limits: Limits = hard_limits(
        inputs.motor_speed_rpm, inputs.discharge_limit_kw, inputs.charge_limit_kw, p
    )
    if report.any:
        # the anti-jerk filters restart from the next good measurement: high-passing the
        # difference across the gap would turn it into a damping torque after the recovery
        fill_state, aj_state, req = state.fill, AntiJerkState(), _Requests()
    else:
        fill_state, aj_state, req = _requests(state, inputs, dt_s, p)

    in_safe = state.mode in SAFE_MODES
    valid = (
        0 if report.any else (min(state.valid_steps + 1, p.recovery_valid_steps) if in_safe else 0)
    )
    elapsed = state.safe_ramp_elapsed_s if state.mode == Mode.SAFE_RAMP else 0.0
    safe_nm, safe_reason = limit_torque(
        0.0, state.torque_cmd_nm, p.safe_ramp_rate_nm_s * dt_s, limits, LimitReason.SAFE_RAMP
    )
    ramp_complete = abs(safe_nm) <= _ZERO_NM or elapsed + dt_s >= p.safe_ramp_time_s - 1e-12

    mode = next_mode(
        state.mode,
        ModeConditions(
            fault=report.any,
            ramp_complete=ramp_complete,
            recovered=valid >= p.recovery_valid_steps,
            motor_enable=req.motor_enable,
            fill=req.fill.active,
            regen=req.regen,
            boost=req.boost,
            damping=req.damping,
        ),
    )

    antijerk_active = req.damping and mode in FUNCTIONAL_MODES
    damping_nm = req.damping_nm if antijerk_active else 0.0
    demand = _demand_nm(mode, req, p) + damping_nm
    if mode == Mode.SAFE:
        torque, reason, demand = 0.0, LimitReason.DISABLED, 0.0
    elif mode == Mode.SAFE_RAMP:
        torque, reason, demand = safe_nm, safe_reason, 0.0
    else:
        torque, reason = limit_torque(
            demand, state.torque_cmd_nm, p.torque_ramp_rate_nm_s * dt_s, limits
        )
        if mode == Mode.TORQUE_FILL:
            fill_state = delivered(fill_state, torque - damping_nm)

    safe = mode in SAFE_MODES
    function_nm = 0.0
    if not safe and mode != Mode.OFF:
        function_nm = clamp_torque(demand - damping_nm, limits)
    if safe:
        latched = (state.latched_fault_word if in_safe else 0) | report.word
        root = state.root_fault if in_safe else lowest_fault(report.word)
    else:
        latched, root = 0, Fault.NONE
    current = lowest_fault(report.word)
    new_state = ControllerState(
        mode=mode,
        torque_cmd_nm=torque,
        safe_ramp_elapsed_s=elapsed + dt_s if mode == Mode.SAFE_RAMP else 0.0,
        valid_steps=valid if safe else 0,
        latched_fault_word=latched,
        root_fault=root,
        fill=fill_state,
        antijerk=aj_state,
        speed_mismatch_steps=min(mismatch_steps, p.speed_mismatch_debounce_steps),
        function_nm=function_nm,
    )
    outputs = ControllerOutputs(
        torque_cmd_nm=torque,
        enable=(mode != Mode.SAFE) and (mode != Mode.OFF or torque != 0.0),
        mode=mode,
        fault_word=latched | report.word,
        active_fault=current if current != Fault.NONE else root,
        torque_avail_nm=0.0 if safe or mode == Mode.OFF else limits.available_nm,
        fill_active=mode == Mode.TORQUE_FILL,
        antijerk_active=antijerk_active,
        safe_state=safe,
        fill_target_nm=req.fill.target_nm,
        damping_nm=damping_nm,
        demand_nm=demand,
        limit_reason=reason,
        detected_fault_word=report.word,
    )
    return new_state, outputs
