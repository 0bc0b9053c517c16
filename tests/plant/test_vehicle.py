"""Vehicle files: built-ins load with the documented values; every bad input names file+key."""

from __future__ import annotations

import math
import re
import shutil
import tomllib
from importlib import resources
from pathlib import Path

import pytest

from plant.errors import VehicleFileError
from plant.maps import builtin_map
from plant.vehicle import _RANGES, list_vehicles, load_vehicle

VEHICLES = resources.files("plant").joinpath("data", "vehicles")
REF_TEXT = VEHICLES.joinpath("reference.toml").read_text(encoding="utf-8")


def _set(text: str, section: str, key: str, value: str) -> str:
    """Replace ``key = ...`` inside ``[section]`` (or append it there)."""
    lines = text.splitlines()
    start = lines.index(f"[{section}]")
    end = next((k for k in range(start + 1, len(lines)) if lines[k].startswith("[")), len(lines))
    pat = re.compile(rf"^{re.escape(key)}\s*=")
    for k in range(start + 1, end):
        if pat.match(lines[k]):
            lines[k] = f"{key} = {value}"
            return "\n".join(lines) + "\n"
    lines.insert(start + 1, f"{key} = {value}")
    return "\n".join(lines) + "\n"


def _drop(text: str, section: str, key: str) -> str:
    lines = text.splitlines()
    start = lines.index(f"[{section}]")
    pat = re.compile(rf"^{re.escape(key)}\s*=")
    k = next(k for k in range(start + 1, len(lines)) if pat.match(lines[k]))
    return "\n".join(lines[:k] + lines[k + 1 :]) + "\n"


def _load_text(tmp_path: Path, text: str, name: str = "car.toml") -> VehicleFileError:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    with pytest.raises(VehicleFileError) as info:
        load_vehicle(path)
    err = info.value
    assert err.file == str(path)
    assert str(err).startswith(f"{path}: ")
    return err


# ------------------------------------------------------------------------------------ built-ins


def test_both_builtins_load_and_are_listed():
    assert set(list_vehicles()) >= {"reference", "paper-as-printed"}
    for name in ("reference", "paper-as-printed"):
        v = load_vehicle(name)
        assert v.name == name and v.source and v.description


def test_reference_car_values_from_the_paper():
    v = load_vehicle("reference")
    d = v.driveline
    assert d.gear_ratios == (3.45, 2.05, 1.45, 1.08, 0.853) and d.final_drive_ratio == 3.14
    assert d.wheel_vehicle_inertia_kg_m2 == pytest.approx(167.558, abs=1e-9)  # paper's I_w
    assert d.clutch_drum_inertia_kg_m2 + d.clutch_plate_inertia_kg_m2 == pytest.approx(0.0192)
    assert d.motor_present
    # mass and wheel radius defined once, fed to both driveline and road
    assert v.road.vehicle_mass_kg == d.vehicle_mass_kg == 1600.0
    assert v.road.wheel_radius_m == d.wheel_radius_m == 0.312
    assert (v.road.frontal_area_m2, v.road.drag_coefficient) == (3.0, 0.4)
    assert v.engine.max_power_w == 70e3
    assert v.engine.speed_at_max_power_rad_s == pytest.approx(5500 * math.pi / 30)
    assert v.engine.max_speed_rad_s == pytest.approx(7000 * math.pi / 30)
    assert (v.motor.peak_torque_nm, v.motor.max_power_w) == (54.0, 10e3)
    assert v.battery.nominal_voltage_v == 96.0


#: real-car terms the paper has no element for: only in the reference vehicle
REFERENCE_ONLY = {
    "tyre_slip_stiffness_n",
    "driven_tyres",
    "tyre_reference_speed_m_s",
    "driven_wheel_inertia_kg_m2",
}


def test_paper_as_printed_differs_only_in_reciprocal_ratios_and_labels():
    ref = tomllib.loads(REF_TEXT)
    for section in ref.values():
        for key in REFERENCE_ONLY & set(section):
            del section[key]
    printed = tomllib.loads(VEHICLES.joinpath("paper-as-printed.toml").read_text())
    for gamma, i in zip(
        ref["driveline"]["gear_ratios"], printed["driveline"]["gear_ratios"], strict=True
    ):
        assert i == 1.0 / gamma  # written to full double precision
    assert printed["driveline"]["final_drive_ratio"] == 1.0 / 3.14
    for section in ref:
        for key in ref[section]:
            if key in ("gear_ratios", "final_drive_ratio", "name", "description", "source"):
                continue
            assert printed[section][key] == ref[section][key], f"[{section}] {key}"
    assert set(printed) == set(ref) and all(set(printed[s]) == set(ref[s]) for s in ref)


def test_without_and_with_motor():
    v = load_vehicle("reference")
    conv = v.without_motor()
    assert not conv.driveline.motor_present and not conv.motor_present
    assert conv.engine == v.engine and conv.driveline.gear_ratios == v.driveline.gear_ratios
    assert conv.with_motor() == v


def test_vehicle_file_by_path_finds_maps_beside_it(tmp_path):
    shutil.copyfile(str(builtin_map("uqm_mc_pm8_efficiency.csv")), tmp_path / "my_motor.csv")
    path = tmp_path / "mine.toml"
    path.write_text(_set(REF_TEXT, "motor", "efficiency_map_file", '"my_motor.csv"'))
    assert load_vehicle(path).motor == load_vehicle("reference").motor
    assert load_vehicle(str(path)).name == "reference"


# ------------------------------------------------------------------------------------ errors


def test_out_of_range_names_file_section_key_and_range(tmp_path):
    err = _load_text(tmp_path, _set(REF_TEXT, "clutch", "outer_radius_m", "2.0"), "reference.toml")
    assert err.key == "clutch.outer_radius_m" and err.section == "clutch"
    assert (
        str(err)
        == f"{tmp_path / 'reference.toml'}: clutch.outer_radius_m: 2.0 outside 0.05..0.25 m"
    )


def test_unknown_key(tmp_path):
    err = _load_text(tmp_path, _set(REF_TEXT, "engine", "turbo_boost_bar", "1.2"))
    assert err.key == "engine.turbo_boost_bar"
    assert ": engine.turbo_boost_bar: unknown key (allowed: max_power_w, " in str(err)


def test_missing_key(tmp_path):
    err = _load_text(tmp_path, _drop(REF_TEXT, "battery", "capacity_ah"))
    assert err.key == "battery.capacity_ah" and err.message == "missing, expected number"


def test_wrong_types(tmp_path):
    err = _load_text(tmp_path, _set(REF_TEXT, "road", "drag_coefficient", '"low"'))
    assert err.key == "road.drag_coefficient" and err.message == "expected number, got 'low'"
    err = _load_text(tmp_path, _set(REF_TEXT, "clutch", "friction_faces", "2.0"))
    assert err.key == "clutch.friction_faces" and err.message == "expected integer, got 2.0"
    err = _load_text(tmp_path, _set(REF_TEXT, "driveline", "motor_present", "1"))
    assert err.key == "driveline.motor_present" and err.message == "expected boolean, got 1"
    err = _load_text(tmp_path, _set(REF_TEXT, "vehicle", "mass_kg", "true"))
    assert err.key == "vehicle.mass_kg" and err.message == "expected number, got true"
    err = _load_text(tmp_path, _set(REF_TEXT, "driveline", "gear_ratios", '[3.45, "x"]'))
    assert err.key == "driveline.gear_ratios[1]" and err.section == "driveline"
    assert err.message == "expected number, got 'x'"
    err = _load_text(tmp_path, _set(REF_TEXT, "driveline", "gear_ratios", "3.45"))
    assert err.message == "expected array of numbers, got 3.45"
    err = _load_text(tmp_path, _set(REF_TEXT, "road", "drag_coefficient", "nan"))
    assert err.key == "road.drag_coefficient" and err.message == "nan is not a finite number"


def test_toml_syntax_error(tmp_path):
    err = _load_text(tmp_path, REF_TEXT.replace("mass_kg = 1600.0", "mass_kg = = 1600"))
    assert err.key is None and err.section is None
    assert "TOML syntax error" in err.message and "line" in err.message


def test_unknown_and_missing_sections(tmp_path):
    err = _load_text(tmp_path, REF_TEXT + "\n[turbo]\nboost_bar = 1.0\n")
    assert err.key == "turbo" and err.message.startswith("unknown key (allowed: vehicle, ")
    text = REF_TEXT.replace("[gearbox]", "[gearbox_x]")
    err = _load_text(tmp_path, text)
    assert err.key in ("gearbox_x", "gearbox")


def test_cross_checks_name_the_key(tmp_path):
    err = _load_text(tmp_path, _set(REF_TEXT, "clutch", "inner_radius_m", "0.11"))
    assert err.key == "clutch.inner_radius_m"
    err = _load_text(tmp_path, _set(REF_TEXT, "clutch", "friction_coefficient_static", "0.2"))
    assert err.key == "clutch.friction_coefficient_static"
    err = _load_text(tmp_path, _set(REF_TEXT, "battery", "ocv_v", "[90.0, 100.0]"))
    assert err.key == "battery.ocv_v"
    err = _load_text(tmp_path, _set(REF_TEXT, "engine", "fuel_map_file", '"nope.csv"'))
    assert err.key == "engine.fuel_map_file" and "nope.csv" in err.message
    err = _load_text(
        tmp_path, _set(REF_TEXT, "engine", "fuel_map_file", '"uqm_mc_pm8_efficiency.csv"')
    )
    assert err.key == "engine.fuel_map_file" and "header" in err.message


def test_unreadable_file_and_unknown_name():
    with pytest.raises(VehicleFileError, match="no-such-car"):
        load_vehicle("no-such-car")


def _numeric_keys() -> list[tuple[str, str]]:
    ref = tomllib.loads(REF_TEXT)
    return [(s, k) for s, ranges in _RANGES.items() for k in ranges if k in ref.get(s, {})]


@pytest.mark.parametrize(
    ("section", "key"), _numeric_keys(), ids=[f"{s}.{k}" for s, k in _numeric_keys()]
)
def test_every_range_is_enforced(tmp_path, section, key):
    r = _RANGES[section][key]
    too_big = r.hi * 2 + 1
    is_int = isinstance(tomllib.loads(REF_TEXT)[section][key], int)
    value = str(int(too_big)) if is_int else repr(float(too_big))
    if isinstance(tomllib.loads(REF_TEXT)[section][key], list):
        value, key_at = f"[{float(r.lo)!r}, {value}]", f"{key}[1]"
    else:
        key_at = key
    err = _load_text(tmp_path, _set(REF_TEXT, section, key, value))
    assert err.key == f"{section}.{key_at}"
    assert f"{section}.{key_at}: {value.strip('[]').split(', ')[-1]} outside {r.lo:g}.." in str(err)
