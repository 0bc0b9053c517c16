"""Road load at the wheels (paper eq. 17) and service brakes.

Eq. 17: ``T_v = (mu_rr M g cos(theta) + M g sin(theta) + 1/2 C_d rho A v^2) r_w`` with
``v = omega_w r_w``. Sign convention here: a *load* torque is positive when it opposes forward
(positive) wheel rotation, so the wheel node sees ``-T_v``.

* The grade term ``M g sin(theta) r_w`` always acts downhill, whatever the motion
  (``theta > 0`` uphill: positive load).
* Rolling resistance and aerodynamic drag oppose the velocity. At standstill they are
  Coulomb-like: they can hold the car against a smaller torque but cannot push it. So the
  velocity-opposing part is returned as a magnitude (:func:`road_load_components`) for the
  stepper to apply as friction; :func:`road_load_torque_nm` gives the signed total for a moving
  car (the resistive part is dropped at exactly zero speed).

Wind, tyre slip and the road-adhesion limit are not modelled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = [
    "RoadParams",
    "brake_torque_capacity_nm",
    "road_load_components",
    "road_load_torque_nm",
]


@dataclass(frozen=True, slots=True)
class RoadParams:
    """Vehicle and road parameters of eq. 17 and the brakes (Table 3 and typical values).

    Attributes
    ----------
    vehicle_mass_kg, frontal_area_m2, drag_coefficient, wheel_radius_m:
        ``M``, ``A``, ``C_d``, ``r_w`` (Table 3).
    rolling_resistance_coefficient:
        ``mu_rr`` (not in the paper).
    air_density_kg_m3, gravity_m_s2:
        ``rho``, ``g``.
    brake_torque_max_nm:
        Total service-brake torque at the wheels at 100 % brake.
    """

    vehicle_mass_kg: float
    frontal_area_m2: float
    drag_coefficient: float
    wheel_radius_m: float
    rolling_resistance_coefficient: float
    air_density_kg_m3: float
    gravity_m_s2: float
    brake_torque_max_nm: float


def road_load_components(
    p: RoadParams, wheel_speed_rad_s: float, grade_rad: float
) -> tuple[float, float]:
    """Split eq. 17 into ``(grade_torque_nm, resistive_torque_magnitude_nm)`` at the wheels.

    Returns
    -------
    grade_torque_nm:
        ``M g sin(theta) r_w``, signed: positive (opposing forward motion) uphill.
    resistive_torque_magnitude_nm:
        ``(mu_rr M g cos(theta) + 1/2 C_d rho A v^2) r_w >= 0``, to be applied against the
        wheel speed (Coulomb-like at standstill).
    """
    mg_rw = p.vehicle_mass_kg * p.gravity_m_s2 * p.wheel_radius_m
    v = wheel_speed_rad_s * p.wheel_radius_m
    drag_n = 0.5 * p.drag_coefficient * p.air_density_kg_m3 * p.frontal_area_m2 * v * v
    resist = (
        p.rolling_resistance_coefficient * mg_rw * abs(math.cos(grade_rad))
        + drag_n * p.wheel_radius_m
    )
    return mg_rw * math.sin(grade_rad), resist


def road_load_torque_nm(p: RoadParams, wheel_speed_rad_s: float, grade_rad: float) -> float:
    """Signed road-load torque ``T_v`` of eq. 17 (Nm), opposing the motion.

    ``grade + sign(omega_w) * resistive``; at exactly zero speed only the grade term (the
    resistive part then is static friction, see :func:`road_load_components`).
    """
    grade, resist = road_load_components(p, wheel_speed_rad_s, grade_rad)
    if wheel_speed_rad_s > 0.0:
        return grade + resist
    if wheel_speed_rad_s < 0.0:
        return grade - resist
    return grade


def brake_torque_capacity_nm(p: RoadParams, brake_pct: float) -> float:
    """Service-brake friction torque magnitude (Nm) at ``brake_pct`` (linear, clipped 0..100)."""
    f = brake_pct * 0.01
    f = 0.0 if not f > 0.0 else (1.0 if f > 1.0 else f)
    return p.brake_torque_max_nm * f
