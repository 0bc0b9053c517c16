"""Output limits of the torque command: motor envelope, battery power, rate.

The chain (``limit_torque``) is, in order: motor envelope at the current speed, battery
discharge/charge power, rate limit towards the demand, and the two hard limits once more so a
limit that shrank faster than the rate limit is still honoured (that last stage only ever
reduces the magnitude, since every hard limit contains zero). There is no integrator anywhere
in the controller, so nothing can wind up; the stage that last changed the demand is
reported as a ``LimitReason``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ecu_sim.params import RPM_TO_RAD_S, ControllerParams
from ecu_sim.signals import LimitReason

__all__ = [
    "Limits",
    "battery_torque_bounds_nm",
    "clamp_torque",
    "hard_limits",
    "limit_torque",
    "motor_envelope_nm",
    "rate_limit",
]


def motor_envelope_nm(speed_rad_s: float, p: ControllerParams) -> float:
    """Torque magnitude the motor can produce at ``speed_rad_s`` (both quadrants), in Nm.

    ``T_max = min(T_peak, P_max / |omega|) * taper``, where the taper falls linearly from 1 to
    0 over ``motor_overspeed_band_rpm`` below ``motor_max_speed_rpm`` (docs/model.md, section 2.6:
    54 Nm to base speed, 10 kW above). Zero at and beyond the maximum speed.

    Parameters
    ----------
    speed_rad_s:
        Motor speed in rad/s (finite; sign ignored).
    p:
        Calibration.
    """
    w = abs(speed_rad_s)
    w_max = p.motor_max_speed_rpm * RPM_TO_RAD_S
    band = p.motor_overspeed_band_rpm * RPM_TO_RAD_S
    taper = min(1.0, max(0.0, (w_max - w) / band))
    if taper == 0.0:
        return 0.0
    torque = p.motor_peak_torque_nm if w <= p.base_speed_rad_s else p.motor_max_power_w / w
    return min(p.motor_peak_torque_nm, torque) * taper


def battery_torque_bounds_nm(
    speed_rad_s: float, discharge_limit_kw: float, charge_limit_kw: float, p: ControllerParams
) -> tuple[float, float]:
    """Torque bounds ``(lo, hi)`` in Nm from the battery power limits.

    Motoring (``T omega > 0``) draws ``P_el = T omega / eta`` and must stay within the
    discharge limit; generating returns ``|T omega| eta`` and must stay within the charge
    limit. The speed is floored at ``power_limit_speed_floor_rad_s`` so the bounds stay finite
    at standstill. A non-finite limit gives no bound (the fault logic handles it); a negative
    one counts as zero.

    Parameters
    ----------
    speed_rad_s:
        Motor speed in rad/s (finite), positive forward.
    discharge_limit_kw, charge_limit_kw:
        BMS power limits in kW, positive magnitudes.
    p:
        Calibration.
    """
    w = max(abs(speed_rad_s), p.power_limit_speed_floor_rad_s)
    discharge_w = _limit_w(discharge_limit_kw)
    charge_w = _limit_w(charge_limit_kw)
    motoring_nm = discharge_w * p.motor_efficiency / w
    generating_nm = charge_w / (p.motor_efficiency * w)
    if speed_rad_s >= 0.0:
        return -generating_nm, motoring_nm
    return -motoring_nm, generating_nm


def _limit_w(limit_kw: float) -> float:
    if not math.isfinite(limit_kw):
        return math.inf
    return max(0.0, limit_kw) * 1000.0


def rate_limit(previous_nm: float, target_nm: float, max_step_nm: float) -> float:
    """Move from ``previous_nm`` towards ``target_nm`` by at most ``max_step_nm`` (Nm)."""
    return previous_nm + min(max_step_nm, max(-max_step_nm, target_nm - previous_nm))


@dataclass(frozen=True)
class Limits:
    """Hard torque limits at one operating point, in Nm.

    Attributes
    ----------
    envelope_nm:
        Motor envelope magnitude (``inf`` when the speed is unknown).
    battery_lo_nm, battery_hi_nm:
        Battery power bounds.
    """

    envelope_nm: float
    battery_lo_nm: float
    battery_hi_nm: float

    @property
    def available_nm(self) -> float:
        """Positive (driving) torque available, in Nm (0 when unknown)."""
        avail = min(self.envelope_nm, self.battery_hi_nm)
        return avail if math.isfinite(avail) else 0.0


def hard_limits(
    motor_speed_rpm: float, discharge_limit_kw: float, charge_limit_kw: float, p: ControllerParams
) -> Limits:
    """Envelope and battery limits at the current operating point.

    A non-finite motor speed gives no envelope bound: the command is then only ever ramped
    down by the safe reaction (a non-finite input is always a fault).
    """
    speed_rad_s = motor_speed_rpm * RPM_TO_RAD_S
    if not math.isfinite(speed_rad_s):
        return Limits(math.inf, -math.inf, math.inf)
    lo, hi = battery_torque_bounds_nm(speed_rad_s, discharge_limit_kw, charge_limit_kw, p)
    return Limits(motor_envelope_nm(speed_rad_s, p), lo, hi)


def _clamp(value: float, limits: Limits) -> tuple[float, LimitReason]:
    reason = LimitReason.NONE
    env = limits.envelope_nm
    if abs(value) > env:
        value = math.copysign(env, value)
        reason = LimitReason.ENVELOPE
    if value > limits.battery_hi_nm:
        value, reason = limits.battery_hi_nm, LimitReason.BATTERY_DISCHARGE
    elif value < limits.battery_lo_nm:
        value, reason = limits.battery_lo_nm, LimitReason.BATTERY_CHARGE
    return value, reason


def clamp_torque(value_nm: float, limits: Limits) -> float:
    """``value_nm`` within the envelope and the battery bounds (no rate limit), Nm."""
    return _clamp(value_nm, limits)[0]


def limit_torque(
    demand_nm: float,
    previous_nm: float,
    max_step_nm: float,
    limits: Limits,
    rate_reason: LimitReason = LimitReason.RATE,
) -> tuple[float, LimitReason]:
    """Run the output chain on a demand.

    Parameters
    ----------
    demand_nm:
        Torque demand in Nm (finite).
    previous_nm:
        Last command in Nm.
    max_step_nm:
        Rate limit for this step, ``rate * dt`` in Nm.
    limits:
        Hard limits at this operating point.
    rate_reason:
        Reason reported when the rate stage binds (``SAFE_RAMP`` during the safe ramp).

    Returns
    -------
    torque_nm, reason:
        Command in Nm and the last stage that changed it.
    """
    value, reason = _clamp(demand_nm, limits)
    ramped = rate_limit(previous_nm, value, max_step_nm)
    if ramped != value:
        reason = rate_reason
    final, final_reason = _clamp(ramped, limits)
    if final_reason != LimitReason.NONE:
        reason = final_reason
    return final, reason
