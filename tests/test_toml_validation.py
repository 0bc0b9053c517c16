"""One mechanism for every TOML file: the same mistake reads the same in each file kind.

Vehicle files (plant.vehicle), scenario files (hil.env.scenarios), ``[[fault]]`` tables
(hil.faults.specs) and bring-your-own-DBC mapping files (dbc.mapped.format) are all checked by
msgspec through ``plant.schema`` / ``dbc.schema`` (one file, two layers). Each case below makes
one mistake in a valid shipped file and asserts the whole one-line error:
``FILE: KEY: MESSAGE`` with the key's dotted path and the message of that kind of mistake.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import msgspec
import pytest

from dbc.mapped.format import example_paths, parse_mapping
from hil.env.scenarios import ScenarioError, load_scenario_file
from hil.faults.specs import FaultSpecError, split_scenario_faults
from plant import schema
from plant.errors import VehicleFileError
from plant.vehicle import _RANGES, _SCHEMA, _struct, load_vehicle

ROOT = Path(__file__).resolve().parents[1]
VEHICLE = resources.files("plant").joinpath("data", "vehicles", "reference.toml").read_text()
SCENARIO = """\
[scenario]
name = "steady-3rd"
duration_s = 2.0
initial_speed_kmh = 40.0
initial_gear = 3

[profile]
time_s = [0.0]
throttle_pct = [20.0]

[[fault]]
kind = "burst"
target = "ecu"
start_s = 1.0
n = 5
"""


def _edit(text: str, table: str, key: str, value: str | None) -> str:
    """``key = value`` inside ``table`` (the header line as written): replaced, appended when
    absent, removed when ``value`` is None. The table must exist."""
    lines = text.splitlines()
    start = next(k for k, line in enumerate(lines) if line.split("#")[0].strip() == table)
    end = next((k for k in range(start + 1, len(lines)) if lines[k].startswith("[")), len(lines))
    pat = re.compile(rf"^{re.escape(key)}\s*=")
    hit = next((k for k in range(start + 1, end) if pat.match(lines[k])), None)
    if value is None:
        assert hit is not None, f"{key} not in {table}"
        del lines[hit]
    elif hit is None:
        lines.insert(start + 1, f"{key} = {value}")
    else:
        lines[hit] = f"{key} = {value}"
    return "\n".join(lines) + "\n"


def _vehicle_error(tmp: Path, table: str, key: str, value: str | None) -> str:
    path = tmp / "car.toml"
    path.write_text(_edit(VEHICLE, table, key, value), encoding="utf-8")
    with pytest.raises(VehicleFileError) as info:
        load_vehicle(path)
    return str(info.value)


def _scenario_error(tmp: Path, table: str, key: str, value: str | None) -> str:
    path = tmp / "s.toml"
    path.write_text(
        _edit(SCENARIO.split("[[fault]]", maxsplit=1)[0], table, key, value), encoding="utf-8"
    )
    with pytest.raises(ScenarioError) as info:
        load_scenario_file(path)
    return str(info.value)


def _fault_error(tmp: Path, table: str, key: str, value: str | None) -> str:
    path = tmp / "s.toml"
    path.write_text(_edit(SCENARIO, table, key, value), encoding="utf-8")
    doc = tomllib.loads(path.read_text(encoding="utf-8"))
    with pytest.raises(FaultSpecError) as info:
        split_scenario_faults(doc, str(path))
    return str(info.value)


def _mapping_error(tmp: Path, table: str, key: str, value: str | None) -> str:
    src = Path(example_paths()[0])
    path = tmp / src.name
    path.write_text(_edit(src.read_text(encoding="utf-8"), table, key, value), encoding="utf-8")
    _, findings = parse_mapping(path)
    assert findings, "the mistake was not found"
    first = findings[0]
    return f"{path}: {first.where}: {first.text}"  # as dbc.mapped.check.load_mapping says it


LOADERS = {
    "vehicle": (_vehicle_error, "car.toml"),
    "scenario": (_scenario_error, "s.toml"),
    "fault": (_fault_error, "s.toml"),
    "mapping": (_mapping_error, "acme_edrive.toml"),
}
UNKNOWN = r"unknown key(; did you mean .+\?)? \(allowed: [a-z0-9_]+(, [a-z0-9_]+)*\)"

# (kind, mistake, table, key, new value (None: remove), key path, message)
CASES = [
    ("vehicle", "unknown", "[road]", "colour", '"red"', "road.colour", UNKNOWN),
    ("scenario", "unknown", "[scenario]", "colour", '"red"', "scenario.colour", UNKNOWN),
    ("fault", "unknown", "[[fault]]", "colour", '"red"', "fault[0].colour", UNKNOWN),
    (
        "mapping",
        "unknown",
        "[quantities.engine_speed_rpm]",
        "colour",
        '"red"',
        "quantities.engine_speed_rpm.colour",
        UNKNOWN,
    ),
    ("vehicle", "type", "[road]", "drag_coefficient", '"x"', "road.drag_coefficient", None),
    ("scenario", "type", "[scenario]", "duration_s", '"x"', "scenario.duration_s", None),
    ("fault", "type", "[[fault]]", "start_s", '"x"', "fault[0].start_s", None),
    (
        "mapping",
        "type",
        "[quantities.engine_speed_rpm]",
        "scale",
        '"x"',
        "quantities.engine_speed_rpm.scale",
        None,
    ),
    ("vehicle", "integer", "[clutch]", "friction_faces", "2.5", "clutch.friction_faces", None),
    ("scenario", "integer", "[scenario]", "initial_gear", "2.5", "scenario.initial_gear", None),
    ("fault", "integer", "[[fault]]", "n", "2.5", "fault[0].n", None),
    (
        "mapping",
        "integer",
        "[messages.PIM_MotorState]",
        "crc_byte",
        "2.5",
        "messages.PIM_MotorState.crc_byte",
        None,
    ),
    (
        "vehicle",
        "missing",
        "[battery]",
        "capacity_ah",
        None,
        "battery.capacity_ah",
        "missing, expected number",
    ),
    (
        "scenario",
        "missing",
        "[profile]",
        "throttle_pct",
        None,
        "profile.throttle_pct",
        "missing, expected array of numbers",
    ),
    (
        "fault",
        "missing",
        "[[fault]]",
        "start_s",
        None,
        "fault[0].start_s",
        "missing, expected number",
    ),
    (
        "mapping",
        "missing",
        "[quantities.engine_speed_rpm]",
        "signal",
        None,
        "quantities.engine_speed_rpm.signal",
        "missing, expected string",
    ),
    (
        "vehicle",
        "value",
        "[clutch]",
        "outer_radius_m",
        "2.0",
        "clutch.outer_radius_m",
        r"2\.0 outside 0\.05\.\.0\.25 m",
    ),
    (
        "scenario",
        "value",
        "[scenario]",
        "initial_gear",
        "7",
        "scenario.initial_gear",
        r"7 outside 0\.\.5",
    ),
    ("fault", "value", "[[fault]]", "n", "0", "fault[0].n", r"0 outside 1\.\.100000"),
    (
        "mapping",
        "value",
        "[messages.PIM_MotorState]",
        "crc_byte",
        "99",
        "messages.PIM_MotorState.crc_byte",
        r"99 outside 0\.\.63",
    ),
]
#: The message of a mistake that is the same text in every file kind.
SAME = {"type": r"expected number, got 'x'", "integer": r"expected integer, got 2\.5"}


@pytest.mark.parametrize(
    ("kind", "mistake", "table", "key", "value", "path", "message"),
    CASES,
    ids=[f"{c[0]}-{c[1]}" for c in CASES],
)
def test_the_same_mistake_reads_the_same_in_every_file_kind(
    tmp_path, kind, mistake, table, key, value, path, message
):
    load, name = LOADERS[kind]
    text = load(tmp_path, table, key, value)
    file = re.escape(str(tmp_path / name))
    want = message or SAME[mistake]
    assert "\n" not in text
    assert re.fullmatch(rf"{file}: {re.escape(path)}: {want}", text), text


def test_every_kind_and_mistake_is_covered():
    assert {(c[0], c[1]) for c in CASES} == {
        (k, m) for k in LOADERS for m in ("unknown", "type", "integer", "missing", "value")
    }


def test_the_two_schema_modules_are_one_file():
    """dbc may not import plant, so dbc/schema.py is a copy of plant/schema.py: kept equal."""
    assert (ROOT / "dbc" / "schema.py").read_text() == (ROOT / "plant" / "schema.py").read_text()


# ------------------------------------------------------------------ vehicle keys are data


def test_vehicle_keys_are_the_dataclass_fields():
    ref = tomllib.loads(VEHICLE)
    assert list(ref) == list(_SCHEMA)
    for section, spec in _SCHEMA.items():
        keys = {k[0] for k in spec.entries()}
        if spec.params is not None:
            own = {f.name for f in dataclasses.fields(spec.params)} - set(spec.derived)
            assert own <= keys, section
        assert set(ref[section]) <= keys, section
        required = {k[0] for k in spec.entries() if len(k) == 2}
        assert required <= set(ref[section]), section


def test_every_numeric_vehicle_key_has_a_range_and_every_range_a_key():
    for section, spec in _SCHEMA.items():
        numeric = {
            k[0]
            for k in spec.entries()
            if k[1] in (float, int) or k[1] == tuple[float, ...] or k[1] == tuple[int, ...]
        }
        assert numeric == set(_RANGES.get(section, {})), section


def test_a_new_dataclass_field_is_a_new_key_without_validator_code():
    @dataclasses.dataclass(frozen=True)
    class TyreParams:
        grip_coefficient: float
        plies: int = 2

    from plant.vehicle import _Section

    struct = _struct("TyreSection", _Section(TyreParams).entries())

    def problem(data: dict[str, Any]) -> tuple[str, str]:
        with pytest.raises(schema.SchemaError) as info:
            schema.convert(data, struct, at="tyre")
        return info.value.key, info.value.message

    assert schema.convert({"grip_coefficient": 1}, struct).plies == 2
    assert problem({"grip_coefficient": "x"}) == (
        "tyre.grip_coefficient",
        "expected number, got 'x'",
    )
    assert problem({}) == ("tyre.grip_coefficient", "missing, expected number")
    assert problem({"grip_coefficient": 1.0, "plys": 2}) == (
        "tyre.plys",
        "unknown key; did you mean plies? (allowed: grip_coefficient, plies)",
    )


# ------------------------------------------------------------------ the helper itself


@pytest.mark.parametrize(
    ("type_", "name"),
    [
        (float, "number"),
        (int, "integer"),
        (str, "string"),
        (bool, "boolean"),
        (tuple[float, ...], "array of numbers"),
        (list[int | str], "array of integers or strings"),
        (tuple[float, float], "array of 2 numbers"),
        (dict[str, float], "table"),
        (float | None, "number"),
    ],
)
def test_type_names_are_tomls(type_, name):
    assert schema.type_name(type_) == name


class _Inner(msgspec.Struct, forbid_unknown_fields=True):
    gear: tuple[int, ...]


class _Outer(msgspec.Struct, forbid_unknown_fields=True):
    step: list[_Inner]


def test_errors_deep_in_arrays_and_tables_name_the_whole_path():
    with pytest.raises(schema.SchemaError) as info:
        schema.convert({"step": [{"gear": [1]}, {"gear": [2, True]}]}, _Outer, at="x")
    assert (info.value.key, info.value.message) == (
        "x.step[1].gear[1]",
        "expected integer, got true",
    )


def test_ranges_and_lengths_in_the_same_form():
    with pytest.raises(schema.SchemaError, match=r"^a\[1\]: nan is not a finite number$"):
        schema.check_range("a", (1.0, math.nan), 0.0, 2.0)
    with pytest.raises(schema.SchemaError, match=r"^a: has 1 values, expected 2\.\.3$"):
        schema.check_length("a", (1.0,), 2, 3)
    schema.check_ranges("t", {"x": 1.0, "s": "text", "b": True, "n": None}, {})
    with pytest.raises(schema.SchemaError, match=r"^t\.x: 5 outside 0\.\.1 V$"):
        schema.check_ranges("t", {"x": 5}, {"x": schema.Range(0, 1, "V")})


def test_a_mapping_file_reports_every_bad_key_and_reads_the_rest(tmp_path):
    """The mapping check lists all problems (``hil check-dbc --map``): a bad key is reported
    and left out, the rest of its table still read."""
    src = Path(example_paths()[0])
    text = _edit(src.read_text(encoding="utf-8"), "[messages.BECM_Pack]", "crc_byte", '"x"')
    text = _edit(text, "[messages.BECM_Pack]", "pages", "[]")
    text = _edit(text, "[quantities.engine_speed_rpm]", "offset", "true")
    path = tmp_path / src.name
    path.write_text(text, encoding="utf-8")
    spec, findings = parse_mapping(path)
    assert [(f.where, f.text) for f in findings] == [
        ("quantities.engine_speed_rpm.offset", "expected number, got true"),
        ("messages.BECM_Pack.crc_byte", "expected integer, got 'x'"),
        ("messages.BECM_Pack.pages", "has 0 values, expected at least 1"),
    ]
    assert spec.messages["BECM_Pack"].constants == (("BECM_PackTemp", 25.0),)
    assert any(q.quantity.name == "engine_speed_rpm" for q in spec.quantities)
