"""Named measurements of the plant state, for the bench, the CAN frames and the logs."""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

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


def _reader(plant: Plant, key: object) -> tuple:
    """Per-topology indices and spring rows, built once (readings run every tick)."""
    topo = plant.topology(key)  # type: ignore[arg-type]

    def idx(node: str) -> int:
        try:
            return topo.index(node)
        except KeyError:
            return -1

    def spring(name: str) -> tuple[int, float, float, list[float]] | None:
        for j, sp in enumerate(topo.springs):
            if sp.name == name:
                return (
                    topo.n_nodes + j,
                    sp.stiffness_nm_rad,
                    sp.damping_nms_rad,
                    topo.incidence[j].tolist(),
                )
        return None

    n_x = topo.n_nodes + topo.n_springs
    return (
        idx("e"),
        idx("c1"),
        idx("c2"),
        idx("g"),
        idx("d"),
        idx("w"),
        idx("m"),
        n_x,
        topo.n_nodes,
        spring("drive_shaft"),
        spring("output_shaft"),
    )


def _spring_torque(xl: list[float], n: int, row: tuple | None) -> float:
    if row is None:
        return 0.0
    j, k, c, inc = row
    rate = sum([a * b for a, b in zip(inc, xl[:n])])
    return -(k * xl[j] + c * rate)


def readings(plant: Plant, state: PlantState) -> Readings:
    """Measurements of ``state``."""
    cache = plant.__dict__.setdefault("_readers", {})
    rd = cache.get(state.key)
    if rd is None:
        rd = cache[state.key] = _reader(plant, state.key)
    ie, ic1, ic2, ig, id_, iw, im, itw, n, drive_row, os_row = rd
    xl = state.x.tolist()
    dp = plant.vehicle.driveline
    drive = _spring_torque(xl, n, drive_row)
    w_d = xl[id_]
    motor_speed = xl[im] if im >= 0 else w_d
    return Readings(
        time_s=state.time_s,
        vehicle_speed_kmh=xl[iw] * dp.wheel_radius_m * 3.6,
        distance_m=xl[itw] * dp.wheel_radius_m,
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
        gearbox_output_torque_nm=_spring_torque(xl, n, os_row),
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
