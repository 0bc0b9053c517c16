"""Vehicle description: every parameter set of the plant, loaded from one TOML file.

A vehicle file has the sections ``[vehicle]`` (name, source, description and the two values
shared by the driveline and the road load: mass and wheel radius), ``[driveline]``,
``[clutch]``, ``[engine]``, ``[motor]``, ``[battery]``, ``[gearbox]`` and ``[road]``. Every key
is checked once, at load time, against one table of allowed types and ranges per section
(``_SECTIONS``); unknown, missing, mistyped and out-of-range keys and TOML syntax errors raise
:class:`plant.errors.VehicleFileError` naming the file, section and key.

Built-in vehicles are ``plant/data/vehicles/<name>.toml`` (package data, read with
:mod:`importlib.resources`): ``reference`` (the paper's car with its real gear ratios) and
``paper-as-printed`` (the ratios the paper's matrices use, see MODEL.md). Map files named in a
vehicle file are looked up beside the file first, then among the built-in maps
(``plant/data/maps``).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, replace
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any

from plant.battery import BatteryParams
from plant.clutch import ClutchParams
from plant.driveline import DrivelineParams
from plant.engine import EngineParams
from plant.errors import VehicleFileError
from plant.gearbox import GearboxParams
from plant.maps import MapCsv, Table1D, builtin_map, read_map_csv
from plant.motor import MotorParams, prepare_efficiency_map
from plant.road import RoadParams

__all__ = ["RPM", "Vehicle", "list_vehicles", "load_vehicle"]

#: rad/s per rpm
RPM = math.pi / 30.0


@dataclass(frozen=True)
class Vehicle:
    """All parameter sets of one car.

    Attributes
    ----------
    name, source, description:
        From ``[vehicle]``.
    driveline, clutch, engine, motor, battery, gearbox, road:
        The component parameters (mass and wheel radius appear in both ``driveline`` and
        ``road``, from the single ``[vehicle]`` entries).
    """

    name: str
    source: str
    description: str
    driveline: DrivelineParams
    clutch: ClutchParams
    engine: EngineParams
    motor: MotorParams
    battery: BatteryParams
    gearbox: GearboxParams
    road: RoadParams

    @property
    def motor_present(self) -> bool:
        return self.driveline.motor_present

    def without_motor(self) -> Vehicle:
        """The conventional car: the same vehicle with the motor node removed."""
        return replace(self, driveline=replace(self.driveline, motor_present=False))

    def with_motor(self) -> Vehicle:
        """The mild hybrid: the same vehicle with the motor node present."""
        return replace(self, driveline=replace(self.driveline, motor_present=True))


# --------------------------------------------------------------------------- validation table


@dataclass(frozen=True)
class _Spec:
    """Allowed type and range of one key. ``kind``: float, int, bool, str, floats."""

    kind: str
    lo: float = -math.inf
    hi: float = math.inf
    unit: str = ""
    required: bool = True
    default: Any = None
    min_len: int = 1
    max_len: int = 64

    def range_text(self) -> str:
        if self.kind in ("bool", "str"):
            return self.kind
        unit = f" {self.unit}" if self.unit else ""
        return f"{self.lo:g}..{self.hi:g}{unit}"


def _f(lo: float, hi: float, unit: str = "", **kw: Any) -> _Spec:
    return _Spec("float", lo, hi, unit, **kw)


def _fl(lo: float, hi: float, unit: str = "", **kw: Any) -> _Spec:
    return _Spec("floats", lo, hi, unit, **kw)


_STR = _Spec("str")
_INERTIA = "kg m^2"
_K = "Nm/rad"
_C = "Nms/rad"

_SECTIONS: dict[str, dict[str, _Spec]] = {
    "vehicle": {
        "name": _STR,
        "source": _STR,
        "description": _STR,
        "mass_kg": _f(300.0, 5000.0, "kg"),
        "wheel_radius_m": _f(0.15, 0.6, "m"),
    },
    "driveline": {
        "engine_inertia_kg_m2": _f(1e-3, 5.0, _INERTIA),
        "flywheel_inertia_kg_m2": _f(1e-3, 5.0, _INERTIA),
        "clutch_drum_inertia_kg_m2": _f(1e-5, 1.0, _INERTIA),
        "clutch_plate_inertia_kg_m2": _f(1e-5, 1.0, _INERTIA),
        "gearbox_input_inertia_kg_m2": _f(1e-6, 1.0, _INERTIA),
        "gearbox_output_gear_inertia_kg_m2": _f(0.0, 1.0, _INERTIA),
        "output_shaft_inertia_kg_m2": _f(1e-5, 10.0, _INERTIA),
        "differential_inertia_kg_m2": _f(0.0, 20.0, _INERTIA),
        "wheel_inertia_kg_m2": _f(0.1, 200.0, _INERTIA),
        "motor_inertia_kg_m2": _f(1e-6, 1.0, _INERTIA),
        "crankshaft_stiffness_nm_rad": _f(10.0, 1e7, _K),
        "crankshaft_damping_nms_rad": _f(0.0, 1000.0, _C),
        "clutch_spring_stiffness_nm_rad": _f(10.0, 1e7, _K),
        "clutch_spring_damping_nms_rad": _f(0.0, 1000.0, _C),
        "input_shaft_stiffness_nm_rad": _f(10.0, 1e7, _K),
        "input_shaft_damping_nms_rad": _f(0.0, 1000.0, _C),
        "output_shaft_stiffness_nm_rad": _f(10.0, 1e7, _K),
        "output_shaft_damping_nms_rad": _f(0.0, 1000.0, _C),
        "drive_shaft_stiffness_nm_rad": _f(10.0, 1e7, _K),
        "drive_shaft_damping_nms_rad": _f(0.0, 1000.0, _C),
        "motor_coupling_stiffness_nm_rad": _f(10.0, 1e7, _K),
        "motor_coupling_damping_nms_rad": _f(0.0, 1000.0, _C),
        "gear_ratios": _fl(0.1, 10.0, "", max_len=10),
        "final_drive_ratio": _f(0.1, 10.0),
        "motor_present": _Spec("bool"),
        "gearbox_input_loss_nms_rad": _f(0.0, 10.0, _C, required=False, default=0.0),
        "tyre_slip_stiffness_n": _f(0.0, 1e6, "N", required=False, default=0.0),
        "driven_tyres": _Spec("int", 1, 8, required=False, default=2),
        "tyre_reference_speed_m_s": _f(1.0, 60.0, "m/s", required=False, default=11.0),
        "driven_wheel_inertia_kg_m2": _f(0.0, 200.0, _INERTIA, required=False, default=0.0),
    },
    "clutch": {
        "friction_faces": _Spec("int", 1, 16),
        "friction_coefficient_dynamic": _f(0.05, 0.8),
        "friction_coefficient_static": _f(0.05, 1.0),
        "outer_radius_m": _f(0.05, 0.25, "m"),
        "inner_radius_m": _f(0.02, 0.2, "m"),
        "clamp_force_max_n": _f(100.0, 50000.0, "N"),
        "release_travel_pct": _fl(0.0, 100.0, "%", min_len=2),
        "clamp_force_fraction": _fl(0.0, 1.0, "", min_len=2),
        "slip_damping_nms_rad": _f(0.0, 10.0, _C),
    },
    "engine": {
        "max_power_w": _f(1e3, 1e6, "W"),
        "speed_at_max_power_rad_s": _f(50.0, 1500.0, "rad/s"),
        "max_speed_rad_s": _f(50.0, 1500.0, "rad/s"),
        "power_coefficient_p1": _f(0.0, 10.0),
        "power_coefficient_p2": _f(0.0, 10.0),
        "power_coefficient_p3": _f(0.0, 10.0),
        "idle_speed_rad_s": _f(20.0, 300.0, "rad/s"),
        "stall_speed_rad_s": _f(0.0, 200.0, "rad/s"),
        "friction_torque_0_nm": _f(0.0, 300.0, "Nm"),
        "friction_torque_1_nms_rad": _f(0.0, 2.0, _C),
        "friction_torque_2_nms2_rad2": _f(0.0, 0.01, "Nm s^2/rad^2"),
        "friction_zero_speed_band_rad_s": _f(0.01, 100.0, "rad/s"),
        "fuel_cut_speed_rad_s": _f(0.0, 1500.0, "rad/s"),
        "fuel_cut_throttle_pct": _f(0.0, 20.0, "%"),
        "idle_kp_pct_s_rad": _f(0.0, 100.0, "% s/rad"),
        "idle_ki_pct_rad": _f(0.0, 1000.0, "%/rad"),
        "idle_throttle_max_pct": _f(0.0, 100.0, "%"),
        "fuel_map_file": _STR,
        "fuel_map_speed_scale": _f(0.1, 10.0, required=False, default=1.0),
        "fuel_map_torque_scale": _f(0.1, 10.0),
        "fuel_map_fuel_scale": _f(0.1, 10.0),
        "fuel_density_g_l": _f(600.0, 900.0, "g/l"),
        "fuel_lower_heating_value_j_g": _f(20e3, 60e3, "J/g"),
        "torque_map_file": _Spec("str", required=False, default=""),
    },
    "motor": {
        "peak_torque_nm": _f(1.0, 2000.0, "Nm"),
        "max_power_w": _f(100.0, 1e6, "W"),
        "max_speed_rad_s": _f(10.0, 3000.0, "rad/s"),
        "time_constant_s": _f(1e-4, 0.5, "s"),
        "efficiency_map_file": _STR,
        "efficiency_map_speed_scale": _f(0.01, 100.0),
        "efficiency_map_torque_scale": _f(0.01, 100.0),
        "efficiency_floor": _f(0.05, 0.99),
    },
    "battery": {
        "nominal_voltage_v": _f(6.0, 1000.0, "V"),
        "capacity_ah": _f(0.1, 1000.0, "Ah"),
        "internal_resistance_ohm": _f(1e-4, 10.0, "ohm"),
        "ocv_soc": _fl(0.0, 1.0, "", min_len=2),
        "ocv_v": _fl(1.0, 1500.0, "V", min_len=2),
        "soc_min": _f(0.0, 1.0),
        "soc_max": _f(0.0, 1.0),
        "soc_initial": _f(0.0, 1.0),
        "soc_taper_band": _f(1e-3, 0.5),
        "discharge_current_max_a": _f(0.0, 5000.0, "A"),
        "charge_current_max_a": _f(0.0, 5000.0, "A"),
        "discharge_power_max_w": _f(0.0, 1e6, "W"),
        "charge_power_max_w": _f(0.0, 1e6, "W"),
    },
    "gearbox": {
        "synchroniser_capacity_nm": _f(0.5, 500.0, "Nm"),
        "synchroniser_lock_tolerance_rad_s": _f(1e-4, 50.0, "rad/s"),
    },
    "road": {
        "frontal_area_m2": _f(0.5, 15.0, "m^2"),
        "drag_coefficient": _f(0.1, 1.5),
        "rolling_resistance_coefficient": _f(0.002, 0.05),
        "air_density_kg_m3": _f(0.5, 1.5, "kg/m^3"),
        "gravity_m_s2": _f(9.7, 9.9, "m/s^2"),
        "brake_torque_max_nm": _f(0.0, 1e5, "Nm"),
    },
}


def _check_value(file: str, section: str, key: str, spec: _Spec, value: Any) -> Any:
    def err(message: str) -> VehicleFileError:
        return VehicleFileError(file, f"{section}.{key}", message)

    def number(v: Any, what: str) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise err(f"{what} = {v!r} must be a number ({spec.range_text()})")
        if not math.isfinite(v) or not spec.lo <= v <= spec.hi:
            raise err(f"{what} = {v!r} outside {spec.range_text()}")
        return float(v)

    if spec.kind == "str":
        if not isinstance(value, str):
            raise err(f"{key} = {value!r} must be a string")
        return value
    if spec.kind == "bool":
        if not isinstance(value, bool):
            raise err(f"{key} = {value!r} must be true or false")
        return value
    if spec.kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise err(f"{key} = {value!r} must be an integer ({spec.range_text()})")
        if not spec.lo <= value <= spec.hi:
            raise err(f"{key} = {value!r} outside {spec.range_text()}")
        return value
    if spec.kind == "floats":
        if not isinstance(value, list):
            raise err(f"{key} = {value!r} must be a list of numbers ({spec.range_text()})")
        if not spec.min_len <= len(value) <= spec.max_len:
            raise err(f"{key} has {len(value)} entries, needs {spec.min_len}..{spec.max_len}")
        return tuple(number(v, f"{key}[{k}]") for k, v in enumerate(value))
    return number(value, key)


def _check_section(file: str, doc: Mapping[str, Any], section: str) -> dict[str, Any]:
    specs = _SECTIONS[section]
    table = doc.get(section)
    if table is None:
        raise VehicleFileError(file, section, f"missing section [{section}]")
    if not isinstance(table, dict):
        raise VehicleFileError(file, section, f"{section} must be a table [{section}]")
    for key in table:
        if key not in specs:
            raise VehicleFileError(
                file, f"{section}.{key}", f"unknown key {key!r} (expected: {', '.join(specs)})"
            )
    out: dict[str, Any] = {}
    for key, spec in specs.items():
        if key not in table:
            if spec.required:
                raise VehicleFileError(
                    file, f"{section}.{key}", f"missing key {key!r} ({spec.range_text()})"
                )
            out[key] = spec.default
        else:
            out[key] = _check_value(file, section, key, spec, table[key])
    return out


# --------------------------------------------------------------------------- building


class _Ctx:
    """What the builders need to report errors and find map files."""

    def __init__(self, file: str, base_dir: Path | None) -> None:
        self.file = file
        self.base_dir = base_dir

    def error(self, section: str, key: str, message: str) -> VehicleFileError:
        return VehicleFileError(self.file, f"{section}.{key}", message)

    def require(self, ok: bool, section: str, key: str, message: str) -> None:
        if not ok:
            raise self.error(section, key, message)

    def map(self, section: str, key: str, name: str, row: str, quantity: str, unit: str) -> MapCsv:
        """Read map ``name`` and check its header names ``row``/``quantity``/``unit``."""
        source: Path | Traversable | None = None
        if self.base_dir is not None and (self.base_dir / name).is_file():
            source = self.base_dir / name
        else:
            try:
                source = builtin_map(name)
            except FileNotFoundError as e:
                where = "beside the file or " if self.base_dir is not None else ""
                raise self.error(
                    section,
                    key,
                    f"{key} = {name!r}: not found {where}among the built-in maps ({e})",
                ) from None
        try:
            m = read_map_csv(source)
        except ValueError as e:
            raise self.error(section, key, f"{key} = {name!r}: {e}") from None
        got = (m.row_label, m.quantity, m.column_unit)
        if got != (row, quantity, unit):
            raise self.error(
                section,
                key,
                f"{key} = {name!r}: header gives rows/quantity/"
                f"column unit {got}, expected {(row, quantity, unit)}",
            )
        return m


def _monotonic(values: tuple[float, ...], strict: bool, increasing: bool) -> bool:
    pairs = zip(values, values[1:])
    if increasing:
        return all(b > a if strict else b >= a for a, b in pairs)
    return all(b < a if strict else b <= a for a, b in pairs)


def _clutch(c: _Ctx, s: dict[str, Any]) -> ClutchParams:
    sec = "clutch"
    c.require(
        s["inner_radius_m"] < s["outer_radius_m"],
        sec,
        "inner_radius_m",
        f"inner_radius_m = {s['inner_radius_m']!r} must be below outer_radius_m = "
        f"{s['outer_radius_m']!r}",
    )
    c.require(
        s["friction_coefficient_static"] >= s["friction_coefficient_dynamic"],
        sec,
        "friction_coefficient_static",
        "friction_coefficient_static = "
        f"{s['friction_coefficient_static']!r} must be >= friction_coefficient_dynamic",
    )
    travel, frac = s["release_travel_pct"], s["clamp_force_fraction"]
    c.require(
        len(travel) == len(frac),
        sec,
        "clamp_force_fraction",
        f"clamp_force_fraction has {len(frac)} entries, release_travel_pct {len(travel)}",
    )
    c.require(
        _monotonic(travel, True, True) and travel[0] == 0.0,
        sec,
        "release_travel_pct",
        "release_travel_pct must start at 0 and increase strictly",
    )
    c.require(
        _monotonic(frac, False, False) and frac[0] == 1.0 and frac[-1] == 0.0,
        sec,
        "clamp_force_fraction",
        "clamp_force_fraction must fall from 1 to 0, never increasing",
    )
    return ClutchParams(
        friction_faces=s["friction_faces"],
        friction_coefficient_dynamic=s["friction_coefficient_dynamic"],
        friction_coefficient_static=s["friction_coefficient_static"],
        outer_radius_m=s["outer_radius_m"],
        inner_radius_m=s["inner_radius_m"],
        clamp_force_max_n=s["clamp_force_max_n"],
        release_characteristic=Table1D(travel, frac),
        slip_damping_nms_rad=s["slip_damping_nms_rad"],
    )


def _engine(c: _Ctx, s: dict[str, Any]) -> EngineParams:
    sec = "engine"
    c.require(
        s["max_speed_rad_s"] > s["speed_at_max_power_rad_s"],
        sec,
        "max_speed_rad_s",
        "max_speed_rad_s must exceed speed_at_max_power_rad_s",
    )
    c.require(
        s["stall_speed_rad_s"] < s["idle_speed_rad_s"],
        sec,
        "stall_speed_rad_s",
        "stall_speed_rad_s must be below idle_speed_rad_s",
    )
    c.require(
        s["idle_speed_rad_s"] < s["fuel_cut_speed_rad_s"],
        sec,
        "fuel_cut_speed_rad_s",
        "fuel_cut_speed_rad_s must exceed idle_speed_rad_s",
    )
    fuel = c.map(sec, "fuel_map_file", s["fuel_map_file"], "speed_rpm", "fuel_g_s", "nm")
    fuel_map = fuel.table2d(
        RPM * s["fuel_map_speed_scale"], s["fuel_map_torque_scale"], s["fuel_map_fuel_scale"]
    )
    c.require(
        min(min(r) for r in fuel_map.z) >= 0.0,
        sec,
        "fuel_map_file",
        f"fuel_map_file = {s['fuel_map_file']!r} has negative fuel flows",
    )
    torque_map = None
    if s["torque_map_file"]:
        tm = c.map(sec, "torque_map_file", s["torque_map_file"], "speed_rpm", "torque_nm", "pct")
        torque_map = tm.table2d(RPM)
    return EngineParams(
        **{k: s[k] for k in _SECTIONS[sec] if not k.startswith(("fuel_map", "torque_map"))},
        fuel_map=fuel_map,
        torque_map=torque_map,
    )


def _motor(c: _Ctx, s: dict[str, Any]) -> MotorParams:
    sec = "motor"
    c.require(
        s["max_speed_rad_s"] > s["max_power_w"] / s["peak_torque_nm"],
        sec,
        "max_speed_rad_s",
        "max_speed_rad_s must exceed the base speed max_power_w / peak_torque_nm",
    )
    m = c.map(sec, "efficiency_map_file", s["efficiency_map_file"], "speed_rpm", "eff", "nm")
    raw = m.table2d(RPM)
    c.require(
        all(0.0 < v <= 1.0 for r in raw.z for v in r),
        sec,
        "efficiency_map_file",
        f"efficiency_map_file = {s['efficiency_map_file']!r}: efficiencies must be in (0, 1]",
    )
    eff = prepare_efficiency_map(
        raw,
        speed_scale=s["efficiency_map_speed_scale"],
        torque_scale=s["efficiency_map_torque_scale"],
    )
    return MotorParams(
        peak_torque_nm=s["peak_torque_nm"],
        max_power_w=s["max_power_w"],
        max_speed_rad_s=s["max_speed_rad_s"],
        time_constant_s=s["time_constant_s"],
        efficiency_map=eff,
        efficiency_floor=s["efficiency_floor"],
    )


def _battery(c: _Ctx, s: dict[str, Any]) -> BatteryParams:
    sec = "battery"
    soc, ocv = s["ocv_soc"], s["ocv_v"]
    c.require(
        len(soc) == len(ocv), sec, "ocv_v", f"ocv_v has {len(ocv)} entries, ocv_soc {len(soc)}"
    )
    c.require(
        _monotonic(soc, True, True) and soc[0] == 0.0 and soc[-1] == 1.0,
        sec,
        "ocv_soc",
        "ocv_soc must run from 0 to 1, strictly increasing",
    )
    c.require(_monotonic(ocv, True, True), sec, "ocv_v", "ocv_v must increase strictly")
    c.require(s["soc_min"] < s["soc_max"], sec, "soc_min", "soc_min must be below soc_max")
    c.require(
        ocv[0] <= s["nominal_voltage_v"] <= ocv[-1],
        sec,
        "nominal_voltage_v",
        f"nominal_voltage_v = {s['nominal_voltage_v']!r} outside the OCV table "
        f"{ocv[0]:g}..{ocv[-1]:g} V",
    )
    fields = {k: s[k] for k in _SECTIONS[sec] if not k.startswith("ocv_")}
    return BatteryParams(**fields, open_circuit_voltage=Table1D(soc, ocv))


def _build(c: _Ctx, doc: Mapping[str, Any]) -> Vehicle:
    for section in doc:
        if section not in _SECTIONS:
            raise VehicleFileError(
                c.file, section, f"unknown section [{section}] (expected: {', '.join(_SECTIONS)})"
            )
    s = {name: _check_section(c.file, doc, name) for name in _SECTIONS}
    veh = s["vehicle"]
    shared = {"vehicle_mass_kg": veh["mass_kg"], "wheel_radius_m": veh["wheel_radius_m"]}
    drv = dict(s["driveline"])
    drv["gear_ratios"] = tuple(drv["gear_ratios"])
    if drv["tyre_slip_stiffness_n"] > 0.0:
        c.require(
            0.0 < drv["driven_wheel_inertia_kg_m2"] < drv["wheel_inertia_kg_m2"],
            "driveline",
            "driven_wheel_inertia_kg_m2",
            f"driven_wheel_inertia_kg_m2 = {drv['driven_wheel_inertia_kg_m2']!r} must lie "
            f"between 0 and wheel_inertia_kg_m2 = {drv['wheel_inertia_kg_m2']!r} when "
            "tyre_slip_stiffness_n > 0 (the driven wheels are part of all wheels)",
        )
    return Vehicle(
        name=veh["name"],
        source=veh["source"],
        description=veh["description"],
        driveline=DrivelineParams(**drv, **shared),
        clutch=_clutch(c, s["clutch"]),
        engine=_engine(c, s["engine"]),
        motor=_motor(c, s["motor"]),
        battery=_battery(c, s["battery"]),
        gearbox=GearboxParams(**s["gearbox"]),
        road=RoadParams(**s["road"], **shared),
    )


def _parse(file: str, data: bytes) -> dict[str, Any]:
    try:
        return tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError as e:
        raise VehicleFileError(file, None, f"not UTF-8 text ({e})") from None
    except tomllib.TOMLDecodeError as e:
        raise VehicleFileError(file, None, f"TOML syntax error: {e}") from None


def _vehicles_dir() -> Traversable:
    return resources.files("plant").joinpath("data", "vehicles")


def list_vehicles() -> tuple[str, ...]:
    """Names of the built-in vehicles (``plant/data/vehicles/*.toml``)."""
    return tuple(sorted(p.name[:-5] for p in _vehicles_dir().iterdir() if p.name.endswith(".toml")))


def load_vehicle(name_or_path: str | Path) -> Vehicle:
    """Load a built-in vehicle by name, or a vehicle file by path.

    Parameters
    ----------
    name_or_path:
        A name from :func:`list_vehicles` (e.g. ``"reference"``), or a path to a TOML file.

    Raises
    ------
    VehicleFileError
        The file does not exist or cannot be parsed, or any key is unknown, missing, of the
        wrong type or out of range (the error names the file, section and key).
    """
    if isinstance(name_or_path, str) and name_or_path in list_vehicles():
        file = f"{name_or_path}.toml"
        data = _vehicles_dir().joinpath(file).read_bytes()
        return _build(_Ctx(file, None), _parse(file, data))
    path = Path(name_or_path)
    file = str(name_or_path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise VehicleFileError(
            file,
            None,
            f"not a built-in vehicle and cannot be read as a "
            f"file ({e.strerror}); built-in vehicles: "
            f"{', '.join(list_vehicles())}",
        ) from None
    return _build(_Ctx(file, path.parent), _parse(file, data))
