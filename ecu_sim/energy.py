"""Energy management of the P3 mild hybrid: blended regeneration and the SOC window.

Why here: in this architecture the motor controller is the only ECU that decides the motor
torque (there is no separate hybrid control unit on the contract; the emulated EMS, TCU, VCU
and BMS only report). So the mild-hybrid energy management lives in the motor controller,
beside torque fill and anti-jerk, and uses only what the bus gives it: the brake pedal and
vehicle speed (VCU), the SOC and power limits (BMS), gear and clutch (TCU).

Three pure functions, each switchable in :class:`~ecu_sim.params.ControllerParams`:

* :func:`blended_regen_nm` (``regen_blended``): series-blended regenerative braking. The
  driver's brake request as a wheel torque, ``T_req = brake_pedal * brake_torque_per_pct``,
  is asked of the motor first, ``T_m = -T_req / i_f`` (the motor is on the output shaft,
  before the final drive), up to the motor envelope and the battery charge limit (output
  chain of :mod:`ecu_sim.limits`); the brake system (the plant's ESC emulation) applies
  only the rest with the friction brakes, so the car decelerates as the driver asks.
* :func:`regen_budget` (``soc_window_enabled``): regeneration fades to zero over
  ``soc_regen_fade_pct`` below ``regen_max_soc_pct``.
* :func:`soc_traction_nm` (``soc_window_enabled``): in traction the motor assists with a
  torque proportional to the SOC surplus over ``soc_target_pct`` (up to
  ``assist_max_torque_nm`` at ``soc_window_pct`` above it) and charges, by shifting the
  engine's load point up, proportionally to the deficit (up to ``charge_max_torque_nm``):
  a proportional SOC controller that makes the car charge-sustaining over a cycle. The
  target falls with the kinetic energy (:func:`soc_target_pct`): at speed the battery keeps
  room for what the next stop will regenerate.
"""

from __future__ import annotations

import math

from ecu_sim.params import ControllerParams
from ecu_sim.signals import ControllerInputs

__all__ = [
    "blended_regen_nm",
    "brake_request_wheel_nm",
    "regen_budget",
    "soc_target_pct",
    "soc_traction_nm",
]


def _clip01(x: float) -> float:
    return 1.0 if x > 1.0 else (0.0 if x < 0.0 else x)


def brake_request_wheel_nm(u: ControllerInputs, p: ControllerParams) -> float:
    """The driver's brake request as a torque at the wheels (Nm, >= 0)."""
    return max(0.0, u.brake_pedal_pct) * p.brake_torque_per_pct_nm


def regen_budget(soc_pct: float, p: ControllerParams) -> float:
    """Share 0..1 of the regeneration request allowed at ``soc_pct``: 1 up to
    ``regen_max_soc_pct - soc_regen_fade_pct``, falling linearly to 0 at ``regen_max_soc_pct``
    (1 below the maximum when the SOC window is off)."""
    if not p.soc_window_enabled:
        return 1.0 if soc_pct < p.regen_max_soc_pct else 0.0
    return _clip01((p.regen_max_soc_pct - soc_pct) / p.soc_regen_fade_pct)


def _speed_fade(u: ControllerInputs, p: ControllerParams) -> float:
    v = abs(u.vehicle_speed_kmh)
    span = p.regen_fade_speed_kmh - p.regen_min_speed_kmh
    if span <= 0.0:
        return 1.0 if v >= p.regen_fade_speed_kmh else 0.0
    return _clip01((v - p.regen_min_speed_kmh) / span)


def blended_regen_nm(u: ControllerInputs, p: ControllerParams) -> float:
    """Regeneration torque demand at the motor (<= 0, Nm) for series blending.

    ``-T_req / i_f * fade(v) * budget(SOC)``; the envelope and the battery charge limit are
    applied afterwards by the output chain, so the motor takes as much of the request as it
    and the battery can, and the friction brakes the rest.
    """
    t = brake_request_wheel_nm(u, p) / p.final_drive_ratio
    return -t * _speed_fade(u, p) * regen_budget(u.soc_pct, p)


def soc_target_pct(vehicle_speed_kmh: float, p: ControllerParams) -> float:
    """SOC target at a vehicle speed (%): ``SOC_t0 - dSOC * (v / v_ref)^2``.

    The kinetic energy ``m v^2 / 2`` is what the next stop can regenerate; lowering the
    target in proportion to it (``soc_target_drop_pct`` at ``soc_target_drop_speed_kmh``)
    leaves room for it: a common rule of charge-sustaining HEV energy management (an SOC
    reference that falls with the vehicle's kinetic energy). Not below 0.
    """
    ratio = abs(vehicle_speed_kmh) / p.soc_target_drop_speed_kmh
    return max(0.0, p.soc_target_pct - p.soc_target_drop_pct * ratio * ratio)


def soc_traction_nm(u: ControllerInputs, p: ControllerParams) -> float:
    """SOC-window torque in traction (Nm): assist (> 0) above the target, charge (< 0) below.

    ``T = T_assist * clip((SOC - SOC_t) / W, 0, 1) - T_charge * clip((SOC_t - SOC) / W, 0, 1)``
    with a dead band of ``soc_deadband_pct`` around the speed-dependent target
    ``SOC_t(v)`` (:func:`soc_target_pct`).
    """
    if not p.soc_window_enabled:
        return 0.0
    v = u.vehicle_speed_kmh
    e = u.soc_pct - soc_target_pct(v if math.isfinite(v) else 0.0, p)
    band = p.soc_deadband_pct
    span = p.soc_window_pct - band
    if e > band:
        return p.assist_max_torque_nm * _clip01((e - band) / span)
    if e < -band:
        return -p.charge_max_torque_nm * _clip01((-e - band) / span)
    return 0.0
