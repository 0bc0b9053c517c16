"""Named measurements of the plant state, for the bench, the CAN frames and the logs."""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

from plant.tables import PHYS_C1, PHYS_C2, PHYS_D, PHYS_E, PHYS_G, PHYS_M, PHYS_W, SpringRow
from plant.units import RPM_PER_RAD_S

if TYPE_CHECKING:
    from plant.model import Plant, PlantState

__all__ = ["READING_NAMES", "Readings", "readings"]


class Readings(NamedTuple):
    """What sensors (and the rest-bus ECUs) would see of the plant at one instant.

    Torque sign: positive drives the vehicle forward. ``output_shaft_torque_nm`` is the
    torque the output shaft delivers into the final drive (gearbox plus motor, the paper's
    Fig. 6 quantity); ``gearbox_output_torque_nm`` the gearbox side alone (zero in neutral);
    ``drive_shaft_torque_nm`` the torque at the wheels. (A NamedTuple: built every tick.)
    """

    time_s: float
    vehicle_speed_kmh: float
    distance_m: float
    engine_speed_rpm: float
    gearbox_input_speed_rpm: float
    output_shaft_speed_rpm: float
    motor_speed_rpm: float
    gear_engaged: int
    clutch_locked: bool
    clutch_slip_rpm: float
    throttle_pct: float
    engine_torque_nm: float
    clutch_torque_nm: float
    motor_torque_nm: float
    gearbox_output_torque_nm: float
    output_shaft_torque_nm: float
    drive_shaft_torque_nm: float
    soc_pct: float
    battery_voltage_v: float
    battery_current_a: float
    battery_power_w: float
    fuel_g: float
    fuel_rate_g_s: float
    motor_limited: bool
    battery_limited: bool


READING_NAMES: tuple[str, ...] = Readings._fields


def _spring_torque(xl: list[float], n: int, row: SpringRow | None) -> float:
    if row is None:
        return 0.0
    j, k, c, inc = row
    rate = sum([a * b for a, b in zip(inc, xl[:n])])
    return -(k * xl[j] + c * rate)


def readings(plant: Plant, state: PlantState) -> Readings:
    """Measurements of ``state``."""
    tab = plant.table(state.key)
    nm = tab.node_of
    ie, ic1, ic2, ig = nm[PHYS_E], nm[PHYS_C1], nm[PHYS_C2], nm[PHYS_G]
    id_, iw, im = nm[PHYS_D], nm[PHYS_W], nm[PHYS_M]
    n = tab.n_nodes
    rows = tab.spring_rows
    xl = state.x.tolist()
    dp = plant.vehicle.driveline
    drive = _spring_torque(xl, n, rows.get("drive_shaft"))
    w_d = xl[id_]
    motor_speed = xl[im] if im >= 0 else w_d
    return Readings(
        time_s=state.time_s,
        vehicle_speed_kmh=xl[iw] * dp.wheel_radius_m * 3.6,
        distance_m=xl[tab.theta_w] * dp.wheel_radius_m,
        engine_speed_rpm=xl[ie] * RPM_PER_RAD_S,
        gearbox_input_speed_rpm=xl[ig] * RPM_PER_RAD_S,
        output_shaft_speed_rpm=w_d * RPM_PER_RAD_S,
        motor_speed_rpm=motor_speed * RPM_PER_RAD_S,
        gear_engaged=state.key.gear,
        clutch_locked=state.key.clutch_locked,
        clutch_slip_rpm=(xl[ic1] - xl[ic2]) * RPM_PER_RAD_S,
        throttle_pct=state.throttle_pct,
        engine_torque_nm=state.engine_torque_nm,
        clutch_torque_nm=state.clutch_torque_nm,
        motor_torque_nm=state.motor_torque_nm if dp.motor_present else 0.0,
        gearbox_output_torque_nm=_spring_torque(xl, n, rows.get("output_shaft")),
        output_shaft_torque_nm=drive / dp.final_drive_ratio,
        drive_shaft_torque_nm=drive,
        soc_pct=100.0 * state.battery.soc,
        battery_voltage_v=state.battery_voltage_v,
        battery_current_a=state.battery_current_a,
        battery_power_w=state.battery_power_w,
        fuel_g=state.fuel_g,
        fuel_rate_g_s=state.fuel_rate_g_s,
        motor_limited=state.motor_limited,
        battery_limited=state.battery_limited,
    )
