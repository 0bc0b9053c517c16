"""Petrol engine: Simscape 'Generic Engine' full load, friction, fuel, idle control (sec. 2.6).

Full load (paper section 2.6, docs/model.md): the Simscape Generic Engine's power demand
``P = P_max [p1 x + p2 x^2 - p3 x^3]``, ``x = omega / omega_0``, with spark-ignition
coefficients ``p1 = p2 = p3 = 1``; the torque ``T = P / omega`` is evaluated in the form
``T = P_max / omega_0 (p1 + p2 x - p3 x^2)``, which is finite at ``omega -> 0`` (121.5 Nm for
the paper's 70 kW / 5500 rpm) and peaks at ``x = 1/2`` (151.9 Nm at 2750 rpm). Above the
maximum speed the engine makes no torque (rev limiter).

Part load: the throttle interpolates between the closed-throttle (motoring) curve and the full
load curve, ``T = f T_full(omega) - (1 - f) T_fric(omega)``, ``f = throttle / 100``. The
Generic Engine's curve is a *brake* torque, so at wide-open throttle the full-load curve is
reproduced exactly and at closed throttle the engine brakes with its friction torque. (The
Generic Engine itself scales the full-load torque by the throttle and has no engine braking;
the drag curve is what the paper's driveline needs at gear shifts and on overrun.)

A tabulated map ``(speed, throttle) -> brake torque`` (the paper's 3-D look-up table) can
replace the formula: :attr:`EngineParams.torque_map`. Either way the engine makes only its
friction torque when combustion is off: below the stall speed, above the maximum speed, and
under overrun fuel cut-off (closed throttle above ``fuel_cut_speed_rad_s``).

Fuel flow comes from a measured map (Saturn 1.9 L SOHC, ADVISOR ``FC_SI63_emis``) resized to
70 kW as ADVISOR resizes engines; see ``plant/data/maps/README.md``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from plant.maps import Table2D

__all__ = [
    "EngineParams",
    "IdleState",
    "combustion_on",
    "engine_torque_nm",
    "estimated_torque_nm",
    "friction_torque_nm",
    "fuel_rate_g_s",
    "full_load_torque_nm",
    "generic_engine_torque_map",
    "idle_control",
    "idle_feedforward_pct",
]


@dataclass(frozen=True, slots=True)
class EngineParams:
    """Engine parameters (Table 3, docs/model.md and documented typical values).

    Attributes
    ----------
    max_power_w, speed_at_max_power_rad_s, max_speed_rad_s:
        ``P_max``, ``omega_0`` and the speed above which the engine makes no torque (Table 3).
    power_coefficient_p1, power_coefficient_p2, power_coefficient_p3:
        Generic Engine polynomial coefficients (1, 1, 1 for spark ignition).
    idle_speed_rad_s:
        Target of the idle speed controller.
    stall_speed_rad_s:
        Below this speed the engine cannot sustain combustion (no combustion torque, no fuel).
    friction_torque_0_nm, friction_torque_1_nms_rad, friction_torque_2_nms2_rad2:
        Closed-throttle friction (motoring) torque ``T_f = a + b omega + c omega^2``.
    friction_zero_speed_band_rad_s:
        Below this speed the friction torque ramps linearly to zero, so that friction brings
        the engine to rest instead of driving it backwards (a Coulomb-like regularisation).
    fuel_cut_speed_rad_s, fuel_cut_throttle_pct:
        Overrun fuel cut-off: no fuel and no combustion torque when the throttle is at or below
        ``fuel_cut_throttle_pct`` and the speed is above ``fuel_cut_speed_rad_s``.
    idle_kp_pct_s_rad, idle_ki_pct_rad, idle_throttle_max_pct:
        Idle speed PI controller: proportional gain (% throttle per rad/s), integral gain
        (% throttle per rad/s per s) and output limit (% throttle).
    fuel_map:
        Fuel mass flow (g/s) over (speed rad/s, brake torque Nm).
    fuel_density_g_l, fuel_lower_heating_value_j_g:
        Petrol properties for volume and energy bookkeeping.
    torque_map:
        Optional brake torque (Nm) over (speed rad/s, throttle %), replacing the formula while
        combustion is on.
    """

    max_power_w: float
    speed_at_max_power_rad_s: float
    max_speed_rad_s: float
    power_coefficient_p1: float
    power_coefficient_p2: float
    power_coefficient_p3: float
    idle_speed_rad_s: float
    stall_speed_rad_s: float
    friction_torque_0_nm: float
    friction_torque_1_nms_rad: float
    friction_torque_2_nms2_rad2: float
    friction_zero_speed_band_rad_s: float
    fuel_cut_speed_rad_s: float
    fuel_cut_throttle_pct: float
    idle_kp_pct_s_rad: float
    idle_ki_pct_rad: float
    idle_throttle_max_pct: float
    fuel_map: Table2D
    fuel_density_g_l: float
    fuel_lower_heating_value_j_g: float
    torque_map: Table2D | None = None


@dataclass(frozen=True, slots=True)
class IdleState:
    """State of the idle speed controller: its integrator (% throttle)."""

    integrator_pct: float = 0.0


def full_load_torque_nm(p: EngineParams, speed_rad_s: float) -> float:
    """Wide-open-throttle brake torque of the Generic Engine (Nm), section 2.6.

    ``T = P_max / omega_0 (p1 + p2 x - p3 x^2)`` with ``x = omega / omega_0``, i.e.
    ``P(omega) / omega`` written without the division so that ``omega -> 0`` is safe. Zero for
    negative speeds and above ``max_speed_rad_s``; never negative.
    """
    if speed_rad_s < 0.0 or speed_rad_s > p.max_speed_rad_s:
        return 0.0
    w0 = p.speed_at_max_power_rad_s
    x = speed_rad_s / w0
    t = (
        p.max_power_w
        / w0
        * (p.power_coefficient_p1 + x * (p.power_coefficient_p2 - p.power_coefficient_p3 * x))
    )
    return t if t > 0.0 else 0.0


def friction_torque_nm(p: EngineParams, speed_rad_s: float) -> float:
    """Closed-throttle friction (motoring) torque (Nm), opposing the rotation.

    ``T_f = (a + b |omega| + c omega^2) min(1, |omega| / band) sign(omega)``: positive for
    forward rotation, zero at standstill.
    """
    w = abs(speed_rad_s)
    t = p.friction_torque_0_nm + w * (
        p.friction_torque_1_nms_rad + w * p.friction_torque_2_nms2_rad2
    )
    band = p.friction_zero_speed_band_rad_s
    if w < band:
        t *= w / band
    return t if speed_rad_s >= 0.0 else -t


def combustion_on(p: EngineParams, speed_rad_s: float, throttle_pct: float) -> bool:
    """Whether the engine is firing: not stalled, not over speed, not in overrun fuel cut."""
    if speed_rad_s < p.stall_speed_rad_s or speed_rad_s > p.max_speed_rad_s:
        return False
    return not (throttle_pct <= p.fuel_cut_throttle_pct and speed_rad_s > p.fuel_cut_speed_rad_s)


def engine_torque_nm(p: EngineParams, speed_rad_s: float, throttle_pct: float) -> float:
    """Net brake torque on the crankshaft (Nm); negative is engine braking.

    With combustion on: ``f T_full - (1 - f) T_f`` (``f`` = throttle fraction, clipped to
    0..1), or the tabulated :attr:`EngineParams.torque_map` when present. With combustion off
    (stall, over speed, fuel cut; :func:`combustion_on`): ``-T_f``.
    """
    if not combustion_on(p, speed_rad_s, throttle_pct):
        return -friction_torque_nm(p, speed_rad_s)
    if p.torque_map is not None:
        return p.torque_map(speed_rad_s, throttle_pct)
    f = throttle_pct * 0.01
    f = 0.0 if f < 0.0 else (1.0 if f > 1.0 else f)
    return f * full_load_torque_nm(p, speed_rad_s) - (1.0 - f) * friction_torque_nm(p, speed_rad_s)


def estimated_torque_nm(p: EngineParams, speed_rad_s: float, throttle_pct: float) -> float:
    """The 'ICE load' an engine management system reports, from speed and throttle (Nm).

    The paper's motor controller receives the ICE load "calculated from speed and throttle
    angle". An EMS has no torque sensor; it evaluates its engine model on the measured speed
    and the throttle it actually commands (including the idle controller's share). Here that
    model is the plant's own, so the estimate equals :func:`engine_torque_nm` exactly: any
    estimation error is for the ECU side to add deliberately.
    """
    return engine_torque_nm(p, speed_rad_s, throttle_pct)


def fuel_rate_g_s(
    p: EngineParams, speed_rad_s: float, brake_torque_nm: float, throttle_pct: float
) -> float:
    """Fuel mass flow (g/s) from the fuel map.

    Zero while combustion is off (fuel cut, stall, over speed). With combustion on, the map at
    ``max(brake_torque, 0)``: a firing engine at zero or negative brake torque (idling, or
    being pulled down with the throttle shut below the fuel cut speed) burns the map's
    zero-torque flow, the idle flow.
    """
    if not combustion_on(p, speed_rad_s, throttle_pct):
        return 0.0
    return p.fuel_map(speed_rad_s, brake_torque_nm if brake_torque_nm > 0.0 else 0.0)


def idle_feedforward_pct(p: EngineParams) -> float:
    """Throttle (%) holding the unloaded engine at idle speed: ``T_f / (T_full + T_f)``.

    It makes the engine torque zero at idle speed with the formula model; the PI integrator
    only has to cover loads (clutch drag, a tabulated map's deviation).
    """
    w = p.idle_speed_rad_s
    tf = friction_torque_nm(p, w)
    return 100.0 * tf / (full_load_torque_nm(p, w) + tf)


def idle_control(
    p: EngineParams,
    state: IdleState,
    speed_rad_s: float,
    throttle_request_pct: float,
    dt_s: float,
    feedforward_pct: float | None = None,
) -> tuple[IdleState, float]:
    """Idle speed controller: one step of a PI with feed-forward and anti-windup.

    ``u = u_ff + k_p e + I``, ``e = omega_idle - omega``, limited to
    ``0..idle_throttle_max_pct``; the throttle applied is ``max(request, u)`` (clipped to
    0..100 %), so the controller only ever adds throttle, when the driver's request is below
    what idling needs. Anti-windup by conditional integration: ``I`` does not integrate further
    into a saturated limit, nor upwards while the driver's request is in command; it is bounded
    to ``+-idle_throttle_max_pct``. Far above idle the (negative) proportional term drives
    ``u`` to 0, so overrun fuel cut-off is not disturbed.

    Parameters
    ----------
    state:
        Controller state from the previous step.
    speed_rad_s:
        Engine speed.
    throttle_request_pct:
        Driver's (or ECU's) throttle request.
    dt_s:
        Step.
    feedforward_pct:
        :func:`idle_feedforward_pct` of ``p`` if the caller has it (it is a constant of the
        engine); computed here otherwise.

    Returns
    -------
    (IdleState, float)
        New state and the throttle to apply (%).
    """
    umax = p.idle_throttle_max_pct
    e = p.idle_speed_rad_s - speed_rad_s
    integ = state.integrator_pct
    u_ff = idle_feedforward_pct(p) if feedforward_pct is None else feedforward_pct
    u = u_ff + p.idle_kp_pct_s_rad * e + integ
    request = throttle_request_pct
    if request != request:  # NaN request: treat as released pedal
        request = 0.0
    blocked = (e > 0.0 and (u >= umax or request >= u)) or (e < 0.0 and u <= 0.0)
    if not blocked:
        integ += p.idle_ki_pct_rad * e * dt_s
        integ = -umax if integ < -umax else (umax if integ > umax else integ)
    u = 0.0 if u < 0.0 else (umax if u > umax else u)
    throttle = request if request > u else u
    throttle = 0.0 if throttle < 0.0 else (100.0 if throttle > 100.0 else throttle)
    return IdleState(integ), throttle


def generic_engine_torque_map(
    p: EngineParams, speeds_rad_s: Sequence[float], throttles_pct: Sequence[float]
) -> Table2D:
    """Tabulate the formula model (combustion on) as a (speed, throttle) torque map.

    This is the paper's "3-D look-up table" built from its Generic Engine; useful as a starting
    point for a measured map and for checking the tabulated path.
    """
    rows = []
    for w in speeds_rad_s:
        tfull = full_load_torque_nm(p, w)
        tf = friction_torque_nm(p, w)
        rows.append(tuple(min(max(t * 0.01, 0.0), 1.0) * (tfull + tf) - tf for t in throttles_pct))
    return Table2D(tuple(speeds_rad_s), tuple(throttles_pct), tuple(rows))
