"""Named measurements of the plant state, for the bench, the CAN frames and the logs."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, NamedTuple, Protocol

from plant.tables import PHYS_C1, PHYS_C2, PHYS_D, PHYS_E, PHYS_G, PHYS_M, PHYS_W, SpringRow
from plant.units import RPM_PER_RAD_S

if TYPE_CHECKING:
    from plant.state import PlantState, TopologyKey
    from plant.tables import TopologyTable
    from plant.vehicle import Vehicle


class PlantLike(Protocol):
    """What the readings need of :class:`plant.model.Plant` (a protocol: the model imports
    this module, not the other way round)."""

    vehicle: Vehicle
    #: :func:`reading_plan`'s cache, per topology
    reading_plans: dict[TopologyKey, Any]

    def table(self, key: TopologyKey) -> TopologyTable: ...


__all__ = [
    "READING_NAMES",
    "ReadingPlan",
    "Readings",
    "SpringTerms",
    "reading_plan",
    "readings",
]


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


class SpringTerms(NamedTuple):
    """A spring's torque ``-(k delta + c B_j omega)`` with the incidence row's zeros left out
    (the same sum in the same order: for finite speeds adding ``0 * omega`` changes no bit
    of it; a diverged state with an infinite speed gave NaN before, a number now)."""

    state_index: int
    stiffness_nm_rad: float
    damping_nms_rad: float
    terms: tuple[tuple[int, float], ...]

    def torque_nm(self, xl: list[float]) -> float:
        rate = 0.0
        for i, a in self.terms:
            rate += a * xl[i]
        return -(self.stiffness_nm_rad * xl[self.state_index] + self.damping_nms_rad * rate)


def _spring(row: SpringRow | None, n: int) -> SpringTerms | None:
    if row is None:
        return None
    j, k, c, inc = row
    return SpringTerms(j, k, c, tuple((i, float(a)) for i, a in enumerate(inc[:n]) if a != 0.0))


class ReadingPlan(NamedTuple):
    """What :func:`readings` needs of one topology, looked up once."""

    ie: int
    ic1: int
    ic2: int
    ig: int
    id_: int
    iw: int
    im: int
    theta_w: int
    drive: SpringTerms | None
    output: SpringTerms | None


def reading_plan(plant: PlantLike, key: TopologyKey) -> ReadingPlan:
    """The index lookups of topology ``key`` (cached in ``plant.reading_plans``)."""
    tab = plant.table(key)
    nm = tab.node_of
    rows = tab.spring_rows
    n = tab.n_nodes
    plan = ReadingPlan(
        nm[PHYS_E],
        nm[PHYS_C1],
        nm[PHYS_C2],
        nm[PHYS_G],
        nm[PHYS_D],
        nm[PHYS_W],
        nm[PHYS_M],
        tab.theta_w,
        _spring(rows.get("drive_shaft"), n),
        _spring(rows.get("output_shaft"), n),
    )
    plant.reading_plans[key] = plan
    return plan


#: the tuple's own constructor: a NamedTuple's ``__new__`` with 25 keywords costs more than
#: the rest of the readings
_tuple_new = tuple.__new__


def readings(plant: PlantLike, state: PlantState) -> Readings:
    """Measurements of ``state``."""
    key = state.key
    p = plant.reading_plans.get(key) or reading_plan(plant, key)
    xl = state.x.tolist()
    dp = plant.vehicle.driveline
    drive = 0.0 if p.drive is None else p.drive.torque_nm(xl)
    w_d = xl[p.id_]
    im = p.im
    motor_speed = xl[im] if im >= 0 else w_d
    return _tuple_new(
        Readings,
        (
            state.time_s,
            xl[p.iw] * dp.wheel_radius_m * 3.6,
            xl[p.theta_w] * dp.wheel_radius_m,
            xl[p.ie] * RPM_PER_RAD_S,
            xl[p.ig] * RPM_PER_RAD_S,
            w_d * RPM_PER_RAD_S,
            motor_speed * RPM_PER_RAD_S,
            key.gear,
            key.clutch_locked,
            (xl[p.ic1] - xl[p.ic2]) * RPM_PER_RAD_S,
            state.throttle_pct,
            state.engine_torque_nm,
            state.clutch_torque_nm,
            state.motor_torque_nm if dp.motor_present else 0.0,
            0.0 if p.output is None else p.output.torque_nm(xl),
            drive / dp.final_drive_ratio,
            drive,
            100.0 * state.battery.soc,
            state.battery_voltage_v,
            state.battery_current_a,
            state.battery_power_w,
            state.fuel_g,
            state.fuel_rate_g_s,
            state.motor_limited,
            state.battery_limited,
        ),
    )
