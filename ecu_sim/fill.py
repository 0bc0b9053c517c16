"""Torque-hole fill during a gear shift (paper sections 1.1 and 2.1).

While the clutch is open the engine is cut off from the wheels; the motor on the output shaft
holds the pre-shift output-shaft torque instead. The shift is detected from the clutch
position rising out of its engaged range with a gear engaged (or from the TCU's shift flag /
phase when it sends them): ``ShiftInProgress`` alone is not relied on.

Steps
-----
1. While the clutch is engaged in a forward gear and no shift is signalled, low-pass
   ``T_ice * i_gear + T_motor`` (output-shaft torque from ICE load and gear ratio, plus the
   motor's own last command without its anti-jerk part; ``fill_holds_motor_torque``
   False: the engine's part alone). The filter is frozen
   as soon as the clutch leaves its engaged range, so the latched value is the steady
   pre-shift torque, not the falling one while the clutch opens.
2. On detection, latch it: ``T_target = max(0, T_lp)``.
3. During the shift the motor fills what the clutch no longer transmits:
   ``T_fill = max(0, T_target - T_ice * i_now * f(x))``, ``f`` the clutch characteristic
   (``clutch_fraction``), ``i_now`` the ratio of the gear engaged now (0 in neutral).
4. When the clutch has re-engaged in the new gear, hand back: the fill ramps down at
   ``fill_handback_rate_nm_s`` (faster if the returning ICE torque already covers it).

Braking, standstill or disabling the function ends the fill at once (the output rate limit
still smooths the command); a fill lasting longer than ``fill_max_duration_s`` is handed back.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from ecu_sim.params import ControllerParams
from ecu_sim.signals import ControllerInputs, ShiftPhase
from ecu_sim.situation import braking, clutch_engaged, forward_gear, moving

__all__ = ["FillResult", "FillState", "clutch_fraction", "delivered", "fill_step"]


@dataclass(frozen=True)
class FillState:
    """State of the torque-fill function.

    Attributes
    ----------
    shaft_torque_lp_nm:
        Low-passed pre-shift output-shaft torque estimate, Nm.
    armed_gear:
        Forward gear of the last steady step (0: not armed, no shift can be detected).
    shift_active:
        A shift is in progress (detected, not yet re-engaged).
    latched_nm:
        Latched pre-shift output-shaft torque (fill target), Nm.
    shift_elapsed_s:
        Time since the shift was detected, s.
    fill_nm:
        Fill torque of the last step, Nm: the target, cut by the controller to the share the
        output limits let through (``delivered``), so the hand-back ramps from what the
        motor actually gave.
    prev_clutch_pct:
        Clutch position of the last step, %.
    """

    shaft_torque_lp_nm: float = 0.0
    armed_gear: int = 0
    shift_active: bool = False
    latched_nm: float = 0.0
    shift_elapsed_s: float = 0.0
    fill_nm: float = 0.0
    prev_clutch_pct: float = 0.0


@dataclass(frozen=True)
class FillResult:
    """Output of one fill step.

    Attributes
    ----------
    target_nm:
        Fill torque target before the output limits, Nm (>= 0).
    active:
        Shift in progress or hand-back still ramping.
    shift_active:
        Shift in progress.
    transmitted_nm:
        Estimated output-shaft torque still transmitted by the clutch, Nm.
    """

    target_nm: float = 0.0
    active: bool = False
    shift_active: bool = False
    transmitted_nm: float = 0.0


def clutch_fraction(clutch_position_pct: float, p: ControllerParams) -> float:
    """Fraction of the ICE torque the clutch transmits at a release travel (0..1).

    Documented simple characteristic, linear in the release travel ``x``::

        f(x) = 1                                   x <= x_touch  (3 %: full clamp load)
        f(x) = (x_open - x) / (x_open - x_touch)   in between
        f(x) = 0                                   x >= x_open   (60 %: plate lifted off)

    Parameters
    ----------
    clutch_position_pct:
        Release travel in % (0 engaged, 100 released).
    p:
        Calibration (``clutch_touch_pct``, ``clutch_open_pct``).
    """
    span = p.clutch_open_pct - p.clutch_touch_pct
    return min(1.0, max(0.0, (p.clutch_open_pct - clutch_position_pct) / span))


def _lowpass(previous: float, value: float, dt_s: float, tau_s: float) -> float:
    return value if tau_s <= 0.0 else previous + dt_s / (tau_s + dt_s) * (value - previous)


def fill_step(
    state: FillState,
    u: ControllerInputs,
    dt_s: float,
    p: ControllerParams,
    motor_cmd_nm: float = 0.0,
) -> tuple[FillState, FillResult]:
    """Advance the torque-fill function by one step.

    Parameters
    ----------
    state:
        Fill state of the previous step.
    u:
        This step's inputs (already checked plausible: finite, valid codes).
    dt_s:
        Step length in s.
    p:
        Calibration.
    motor_cmd_nm:
        The motor torque this controller commanded last step without its anti-jerk part,
        Nm (output shaft): part of the pre-shift output-shaft torque the fill holds
        (``fill_holds_motor_torque``).

    Returns
    -------
    state, result:
        New fill state and this step's fill target.
    """
    gear = int(u.gear_selected)
    forward = forward_gear(gear)
    clutch = u.clutch_position_pct
    engaged = clutch_engaged(u, p)
    tcu_shift = bool(u.shift_in_progress) or int(u.shift_phase) != ShiftPhase.IDLE
    is_moving, is_braking = moving(u, p), braking(u, p)
    shaft_now_nm = u.ice_torque_nm * p.ratio(gear)  # ratio 0 in neutral/reverse
    held_nm = shaft_now_nm + motor_cmd_nm if p.fill_holds_motor_torque else shaft_now_nm

    lp, armed = state.shaft_torque_lp_nm, state.armed_gear
    shift, latched, elapsed = state.shift_active, state.latched_nm, state.shift_elapsed_s
    if not shift:
        if forward and engaged and not tcu_shift:
            lp = _lowpass(lp, held_nm, dt_s, p.shift_torque_filter_tau_s)
            armed = gear
        if not is_moving:
            armed = 0
        opening = clutch > p.shift_detect_clutch_pct and clutch > state.prev_clutch_pct
        if p.fill_enabled and armed and not is_braking and (tcu_shift or opening):
            shift, latched, elapsed, armed = True, max(0.0, lp), 0.0, 0

    transmitted_nm = shaft_now_nm * clutch_fraction(clutch, p)
    gap_nm = max(0.0, latched - transmitted_nm)
    handback_nm = max(0.0, min(state.fill_nm - p.fill_handback_rate_nm_s * dt_s, gap_nm))
    if shift:
        elapsed += dt_s
        abort = is_braking or not is_moving or not p.fill_enabled
        reengaged = engaged and not tcu_shift  # in a forward gear: done; in N/R: nothing to fill
        if abort or (reengaged and not forward):
            shift, fill_nm = False, 0.0
        elif reengaged or elapsed > p.fill_max_duration_s:
            shift, fill_nm = False, handback_nm
        else:
            fill_nm = gap_nm
        if not shift:
            # Restart the estimate from the new gear, so the next latch is not stale.
            lp = held_nm if forward else 0.0
            armed = gear if forward and engaged and not tcu_shift and is_moving else 0
    else:
        fill_nm = handback_nm if is_moving and not is_braking and p.fill_enabled else 0.0

    new_state = FillState(
        shaft_torque_lp_nm=lp,
        armed_gear=armed,
        shift_active=shift,
        latched_nm=latched if (shift or fill_nm > 0.0) else 0.0,
        shift_elapsed_s=elapsed if shift else 0.0,
        fill_nm=fill_nm,
        prev_clutch_pct=clutch,
    )
    return new_state, FillResult(fill_nm, shift or fill_nm > 0.0, shift, transmitted_nm)


def delivered(state: FillState, fill_share_nm: float) -> FillState:
    """Record that only ``fill_share_nm`` (Nm) of the fill target reached the motor.

    Called by the controller after the output limits, so that the hand-back starts from the
    delivered torque (54 Nm, say), not from a target the envelope had cut (246 Nm).
    """
    share = min(state.fill_nm, max(0.0, fill_share_nm))
    return state if share == state.fill_nm else replace(state, fill_nm=share)
