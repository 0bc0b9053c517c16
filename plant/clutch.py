"""Single dry-plate clutch: friction capacity from release travel (paper eqs. 14-16).

While slipping the clutch transmits ``T_c = n mu F_n R_a sign(omega_1 - omega_2)`` (eq. 14,
times the number of friction faces ``n``, 2 for a single plate between flywheel and pressure
plate); it stays stuck while the torque the lock must carry is below
``T_max = n mu_static F_n R_a`` (eq. 15). ``R_a`` is the active radius of an annular facing
under uniform pressure (eq. 16). The sign handling and the stick/slip switching belong to the
stepper; this module gives the magnitudes as functions of the actuator position.

The actuator position is the *release* travel in percent: 0 % = pedal up / actuator home =
fully engaged with the full diaphragm-spring clamp load, 100 % = fully released. The clamp load
as a fraction of its maximum follows a tabulated characteristic (``ClutchParams.release_*``).
"""

from __future__ import annotations

from dataclasses import dataclass

from plant.maps import Table1D

__all__ = [
    "ClutchParams",
    "active_radius_m",
    "clamp_force_n",
    "slip_torque_capacity_nm",
    "static_torque_capacity_nm",
]


@dataclass(frozen=True, slots=True)
class ClutchParams:
    """Dry clutch geometry, friction and actuator characteristic.

    Attributes
    ----------
    friction_faces:
        Number of friction interfaces (2 for a single dry plate).
    friction_coefficient_dynamic:
        Sliding friction coefficient ``mu`` of eq. 14.
    friction_coefficient_static:
        Sticking friction coefficient ``mu_static`` of eq. 15 (``>= mu``).
    outer_radius_m, inner_radius_m:
        Facing radii ``r_o > r_i`` of eq. 16.
    clamp_force_max_n:
        Diaphragm-spring clamp load ``F_n`` with the clutch fully engaged (0 % travel).
    release_characteristic:
        Release travel (%) -> clamp-load fraction (1 at 0 %, non-increasing, 0 when open).
    slip_damping_nms_rad:
        Viscous term ``C_c`` acting on the slip speed while slipping (docs/model.md: "C_c while
        slipping"); small, dry friction is essentially Coulomb.
    """

    friction_faces: int
    friction_coefficient_dynamic: float
    friction_coefficient_static: float
    outer_radius_m: float
    inner_radius_m: float
    clamp_force_max_n: float
    release_characteristic: Table1D
    slip_damping_nms_rad: float


def active_radius_m(p: ClutchParams) -> float:
    """Active (mean friction) radius of the facing, eq. 16.

    ``R_a = 2/3 (r_o^3 - r_i^3) / (r_o^2 - r_i^2)`` (uniform contact pressure).
    """
    ro, ri = p.outer_radius_m, p.inner_radius_m
    return 2.0 / 3.0 * (ro * ro * ro - ri * ri * ri) / (ro * ro - ri * ri)


def clamp_force_n(p: ClutchParams, position_pct: float) -> float:
    """Clamp load ``F_n`` (N) at release travel ``position_pct`` (clamped to the table)."""
    return p.clamp_force_max_n * p.release_characteristic(position_pct)


def slip_torque_capacity_nm(p: ClutchParams, position_pct: float) -> float:
    """Magnitude of the slipping friction torque, eq. 14: ``n mu F_n R_a`` (Nm, >= 0)."""
    return (
        p.friction_faces
        * p.friction_coefficient_dynamic
        * clamp_force_n(p, position_pct)
        * active_radius_m(p)
    )


def static_torque_capacity_nm(p: ClutchParams, position_pct: float) -> float:
    """Largest torque the stuck clutch can carry, eq. 15: ``n mu_static F_n R_a`` (Nm)."""
    return (
        p.friction_faces
        * p.friction_coefficient_static
        * clamp_force_n(p, position_pct)
        * active_radius_m(p)
    )
