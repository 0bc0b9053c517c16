"""Brushless PM motor on the gearbox output shaft: envelope, efficiency, response (sec. 2.6).

The paper drives its 10 kW / 54 Nm / 96 V machine from a look-up table "acquired from
ADVISOR on the basis of the Unique Mobility 10 kW brushless motor". Here:

* Envelope: ``peak_torque_nm`` up to the base speed ``P_max / T_peak``, constant power
  ``P_max / |omega|`` above it, zero above ``max_speed_rad_s``; the same in all four quadrants.
* Efficiency: ADVISOR's UQM MC_PM8 map (motoring quadrant) resized to this machine (torque and
  speed scale factors, ADVISOR's practice; values in the vehicle file, derivation in
  ``plant/data/maps/README.md``). The map's placeholder entries at zero torque and zero speed
  (0.1) are replaced by the neighbouring column/row, the value ADVISOR says to use there, and
  the efficiency is floored at ``efficiency_floor`` so the poorly measured low-speed corner
  cannot produce absurd losses. Generating uses the same *losses* as motoring at the same
  ``|torque|`` and speed (ADVISOR's symmetric-loss assumption), which gives the generating
  efficiency ``eta_g = 2 - 1 / eta_m``; with the 0.5 floor ``eta_g >= 0``, i.e. the machine
  never draws from the battery while braking.
* Torque response: first order with time constant ``time_constant_s`` (current/torque loop of
  the inverter), discretised exactly.

Rotor inertia belongs to the driveline (``DrivelineParams.motor_inertia_kg_m2``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from plant.maps import Table2D

__all__ = [
    "MotorParams",
    "base_speed_rad_s",
    "efficiency",
    "electrical_power_w",
    "prepare_efficiency_map",
    "torque_limit_nm",
    "torque_response",
]


@dataclass(frozen=True, slots=True)
class MotorParams:
    """Motor/inverter parameters.

    Attributes
    ----------
    peak_torque_nm:
        Torque limit below the base speed (Table 3: 54 Nm).
    max_power_w:
        Mechanical power limit above the base speed (Table 3: 10 kW).
    max_speed_rad_s:
        No torque above this speed.
    time_constant_s:
        First-order torque response time constant.
    efficiency_map:
        Motoring efficiency over (``|speed|`` rad/s, ``|torque|`` Nm), already resized and
        cleaned (:func:`prepare_efficiency_map`).
    efficiency_floor:
        Lower bound on the motoring efficiency.
    """

    peak_torque_nm: float
    max_power_w: float
    max_speed_rad_s: float
    time_constant_s: float
    efficiency_map: Table2D
    efficiency_floor: float


def prepare_efficiency_map(raw: Table2D, *, speed_scale: float, torque_scale: float) -> Table2D:
    """Resize an ADVISOR motor efficiency map and replace its zero-torque/zero-speed entries.

    Parameters
    ----------
    raw:
        Efficiency over (speed, torque) in the file's SI-converted axes, motoring quadrant,
        first row at zero speed and first column at zero torque.
    speed_scale, torque_scale:
        Axis multipliers (ADVISOR's ``mc_spd_scale``, ``mc_trq_scale``); efficiency values are
        dimensionless and unchanged.

    Notes
    -----
    ADVISOR fills zero torque and zero speed with a placeholder and states that losses there
    equal those at the lowest positive torque / speed. On an efficiency map the corresponding
    choice is to copy the neighbouring column (row); it keeps the interpolated efficiency near
    zero torque or speed from collapsing towards the placeholder.
    """
    z = [list(row) for row in raw.z]
    if raw.y[0] == 0.0:
        for row in z:
            row[0] = row[1]
    if raw.x[0] == 0.0:
        z[0] = list(z[1])
    return raw.with_values(z).scaled(speed_scale, torque_scale)


def base_speed_rad_s(p: MotorParams) -> float:
    """Corner of the envelope, ``P_max / T_peak`` (rad/s)."""
    return p.max_power_w / p.peak_torque_nm


def torque_limit_nm(p: MotorParams, speed_rad_s: float) -> float:
    """Available torque magnitude (Nm) at ``speed_rad_s``, motoring and generating alike."""
    w = abs(speed_rad_s)
    if w > p.max_speed_rad_s:
        return 0.0
    if w * p.peak_torque_nm <= p.max_power_w:
        return p.peak_torque_nm
    return p.max_power_w / w


def efficiency(p: MotorParams, speed_rad_s: float, torque_nm: float) -> float:
    """Efficiency of the quadrant the operating point is in (0..1).

    Motoring (``torque * speed >= 0``): ``eta_m = max(map(|omega|, |T|), floor)``.
    Generating: ``eta_g = 2 - 1 / eta_m`` (same losses as motoring, ADVISOR's assumption).
    """
    eta = p.efficiency_map(abs(speed_rad_s), abs(torque_nm))
    eta = max(eta, p.efficiency_floor)
    if torque_nm * speed_rad_s >= 0.0:
        return eta
    return 2.0 - 1.0 / eta


def electrical_power_w(p: MotorParams, speed_rad_s: float, torque_nm: float) -> float:
    """DC power at the inverter (W), positive when drawn from the battery.

    Motoring ``P_mech / eta_m``; generating ``P_mech eta_g`` (negative, charging), with
    ``P_mech = T omega``. The loss ``P_el - P_mech`` is never negative.
    """
    p_mech = torque_nm * speed_rad_s
    eta = p.efficiency_map(abs(speed_rad_s), abs(torque_nm))
    eta = max(eta, p.efficiency_floor)
    if p_mech >= 0.0:
        return p_mech / eta
    return p_mech * (2.0 - 1.0 / eta)


def torque_response(p: MotorParams, torque_nm: float, command_nm: float, dt_s: float) -> float:
    """Torque after ``dt_s`` of the first-order response to a held command (exact).

    ``T(t + dt) = T_cmd + (T(t) - T_cmd) exp(-dt / tau)``. Limit the command
    (:func:`torque_limit_nm`, battery power) before calling.
    """
    return command_nm + (torque_nm - command_nm) * math.exp(-dt_s / p.time_constant_s)
