"""What the cycle driver knows of the car: masses, ratios, road load, a generic engine
full load (:class:`DriverParams`, the feed-forward's model; :mod:`hil.env.driver` and
:mod:`hil.env.shift_strategy` read it). Pure: no bus, no clock."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from plant.units import RAD_S_PER_RPM

if TYPE_CHECKING:  # pragma: no cover - typing only
    from plant.vehicle import Vehicle

__all__ = ["RPM", "DriverParams"]

#: rad/s per rpm
RPM = RAD_S_PER_RPM  # rad/s per rpm (plant.units)


@dataclass(frozen=True)
class DriverParams:
    """What the driver model knows of the car (feed-forward only; the PI trims the rest).

    Defaults are the paper's car as in ``plant/data/vehicles/reference.toml`` (Table 3,
    docs/model.md); :meth:`from_vehicle` takes them from any plant vehicle.
    """

    mass_kg: float = 1600.0
    wheel_radius_m: float = 0.312
    drag_coefficient: float = 0.4
    frontal_area_m2: float = 3.0
    rolling_resistance_coefficient: float = 0.012
    air_density_kg_m3: float = 1.2
    gravity_m_s2: float = 9.81
    #: Rotating inertia beyond ``M r_w^2`` at the wheels (wheels, differential, output shaft).
    wheel_inertia_kg_m2: float = 15.03
    #: Engine + flywheel + clutch inertia, reflected through the engaged gear.
    engine_inertia_kg_m2: float = 0.619
    engine_peak_torque_nm: float = 151.9
    engine_peak_torque_speed_rpm: float = 2750.0
    engine_idle_speed_rpm: float = 800.0
    engine_max_speed_rpm: float = 7000.0
    #: Closed-throttle drag torque assumed by the feed-forward (Nm).
    engine_friction_torque_nm: float = 15.0
    gear_ratios: tuple[float, ...] = (3.45, 2.05, 1.45, 1.08, 0.853)
    final_drive_ratio: float = 3.14
    driveline_efficiency: float = 0.95
    brake_torque_max_nm: float = 5500.0

    @property
    def n_gears(self) -> int:
        return len(self.gear_ratios)

    def overall_ratio(self, gear: int) -> float:
        """Engine-to-wheel reduction ``i_t i_f`` of forward gear ``gear`` (1-based)."""
        return self.gear_ratios[gear - 1] * self.final_drive_ratio

    def engine_speed_rpm(self, speed_kmh: float, gear: int) -> float:
        """Engine speed with the clutch locked in ``gear`` at vehicle speed ``speed_kmh``."""
        return speed_kmh / 3.6 / self.wheel_radius_m * self.overall_ratio(gear) / RPM

    def full_load_torque_nm(self, engine_speed_rpm: float) -> float:
        """Generic Engine full load (Nm), docs/model.md section 2.6.

        ``T_pk (1 + x - x^2) / 1.25`` with ``x = n / (2 n_pk)``; zero above the maximum speed.
        """
        if engine_speed_rpm > self.engine_max_speed_rpm:
            return 0.0
        x = max(engine_speed_rpm, 0.0) / (2.0 * self.engine_peak_torque_speed_rpm)
        return max(self.engine_peak_torque_nm * (1.0 + x - x * x) / 1.25, 0.0)

    def road_load_n(self, speed_kmh: float) -> float:
        """Eq. 17 on the level, as a force (N): rolling resistance + aerodynamic drag."""
        v = speed_kmh / 3.6
        return (
            self.rolling_resistance_coefficient * self.mass_kg * self.gravity_m_s2
            + 0.5 * self.drag_coefficient * self.air_density_kg_m3 * self.frontal_area_m2 * v * v
        )

    def effective_mass_kg(self, gear: int) -> float:
        """Translational equivalent of the moving masses; ``gear`` 0 = engine not coupled."""
        r = self.wheel_radius_m
        m = self.mass_kg + self.wheel_inertia_kg_m2 / (r * r)
        if gear >= 1:
            m += self.engine_inertia_kg_m2 * (self.overall_ratio(gear) / r) ** 2
        return m

    @classmethod
    def from_vehicle(cls, vehicle: Vehicle) -> DriverParams:
        """Take the parameters from a :class:`plant.vehicle.Vehicle` (drag at 2000 rpm)."""
        from plant.engine import friction_torque_nm  # plant is pure physics: safe to import

        road, dl, eng = vehicle.road, vehicle.driveline, vehicle.engine
        w0 = eng.speed_at_max_power_rad_s
        n_pk = 0.5 * w0 / RPM  # p1 = p2 = p3 = 1: the torque peaks at half the power speed
        t_pk = (
            eng.max_power_w
            / w0
            * (
                eng.power_coefficient_p1
                + 0.5 * eng.power_coefficient_p2
                - 0.25 * eng.power_coefficient_p3
            )
        )
        # differential on the wheel side; output shaft and motor rotor turn i_f times faster
        i_w = (
            dl.wheel_inertia_kg_m2
            + dl.differential_inertia_kg_m2
            + (dl.output_shaft_inertia_kg_m2 + dl.motor_inertia_kg_m2) * dl.final_drive_ratio**2
        )
        return cls(
            mass_kg=road.vehicle_mass_kg,
            wheel_radius_m=road.wheel_radius_m,
            drag_coefficient=road.drag_coefficient,
            frontal_area_m2=road.frontal_area_m2,
            rolling_resistance_coefficient=road.rolling_resistance_coefficient,
            air_density_kg_m3=road.air_density_kg_m3,
            gravity_m_s2=road.gravity_m_s2,
            wheel_inertia_kg_m2=i_w,
            engine_inertia_kg_m2=(
                dl.engine_inertia_kg_m2
                + dl.flywheel_inertia_kg_m2
                + dl.clutch_drum_inertia_kg_m2
                + dl.clutch_plate_inertia_kg_m2
            ),
            engine_peak_torque_nm=t_pk,
            engine_peak_torque_speed_rpm=n_pk,
            engine_idle_speed_rpm=eng.idle_speed_rad_s / RPM,
            engine_max_speed_rpm=eng.max_speed_rad_s / RPM,
            engine_friction_torque_nm=friction_torque_nm(eng, 2000.0 * RPM),
            gear_ratios=tuple(dl.gear_ratios),
            final_drive_ratio=dl.final_drive_ratio,
            brake_torque_max_nm=road.brake_torque_max_nm,
        )
