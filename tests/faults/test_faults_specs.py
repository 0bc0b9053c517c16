"""Fault specs (CLI and scenario files), `hil faults`, and bad configuration stopping the run
with one line and exit code 2 before any bus is opened."""

from __future__ import annotations

import ast
import json
import tomllib
from pathlib import Path

import pytest

import dbc
import hil.run.closed_loop
from hil.cli.main import main
from hil.faults.specs import (
    KINDS,
    FaultSpec,
    FaultSpecError,
    parse_fault_spec,
    random_faults,
    split_scenario_faults,
)

C = dbc.load_contract()
HIL = Path(__file__).resolve().parents[2] / "hil"
FAULT_MODULES = [
    HIL / "faults" / "injector.py",
    HIL / "faults" / "specs.py",
    HIL / "cli" / "faults.py",
]


@pytest.mark.parametrize(
    "text, kind, target, start, end, params",
    [
        ("crc:MCU_TorqueCmd@2-2.5", "crc", "MCU_TorqueCmd", 2.0, 2.5, ()),
        ("silent@5", "silent", "plant", 5.0, None, ()),
        ("drop:ecu@1-3,p=0.2", "drop", "ecu", 1.0, 3.0, (("p", 0.2),)),
        (
            "babble:ecu@0.5-.75,load=0.5,id=0x7f0",
            "babble",
            "ecu",
            0.5,
            0.75,
            (("load", 0.5), ("id", 2032.0)),
        ),
        (
            "stuck:VCU_Vehicle.VCU_VehicleSpeed_kmh@1-2,value=50",
            "stuck",
            "VCU_Vehicle.VCU_VehicleSpeed_kmh",
            1.0,
            2.0,
            (("value", 50.0),),
        ),
        ("error-frames:plant@1e0-2", "error-frames", "plant", 1.0, 2.0, ()),
    ],
)
def test_parse_and_round_trip(text, kind, target, start, end, params):
    spec = parse_fault_spec(text)
    assert spec == FaultSpec(kind, target, start, end, params)
    assert parse_fault_spec(spec.text()) == spec


@pytest.mark.parametrize(
    "text, says",
    [
        ("crc", "expected KIND[:TARGET]@START_S"),
        ("crc@", "expected KIND"),
        ("crc@-1", "expected KIND"),
        ("cr c@1", "expected KIND"),
        ("explode@1", "unknown fault kind 'explode'"),
        ("crc:MCU_TorqCmd@1", "unknown target 'MCU_TorqCmd'"),
        ("crc:ecu@2-1", "must be after start"),
        ("crc:ecu@2-2", "must be after start"),
        ("drop@1,p=1.5", "drop p = 1.5"),
        ("drop@1,p=0", "drop p = 0"),
        ("drop@1,p", "is not KEY=NUMBER"),
        ("drop@1,p=x", "is not KEY=NUMBER"),
        ("burst@1,n=2.5", "must be an integer"),
        ("delay@1,q=1", "delay has no parameter 'q'"),
        ("babble:VCU_Vehicle@1", "takes a side"),
        ("babble@1,id=0x0A0", "is in the contract"),
        ("crc:MCU_TorqueCmd.MCU_Mode@1", "acts on whole frames"),
        ("stuck:MCU_TorqueCmd.Nope@1", "has no signal 'Nope'"),
        ("stuck:MCU_TorqueCmd.MCU_TorqueCmd_CRC@1", "is an E2E signal"),
        ("out-of-range:MCU_TorqueCmd.MCU_TorqueEnable@1", "no raw value outside"),
        ("stuck:VCU_Vehicle.VCU_VehicleSpeed_kmh@1,value=999", "outside"),
    ],
)
def test_malformed_specs_say_what(text, says):
    with pytest.raises(FaultSpecError) as exc:
        parse_fault_spec(text)
    msg = str(exc.value)
    assert says in msg and "\n" not in msg
    assert repr(text) in msg  # names the spec


def test_every_kind_parses_on_both_sides_and_each_message():
    for kind, info in KINDS.items():
        targets = ["plant", "ecu"] if info.targets == "side" else ["plant", "ecu", *C.message_names]
        for target in targets:
            if kind == "out-of-range":
                continue  # per signal; covered below
            assert parse_fault_spec(f"{kind}:{target}@1-2").target == target


def test_no_message_or_signal_names_outside_dbc():
    """Names come from the contract: no DBC message or signal name is spelled in the fault
    modules (they refer to the typed records instead)."""
    names = set(C.message_names) | {s.name for n in C.message_names for s in C.message(n).signals}
    for path in FAULT_MODULES:
        strings = {
            node.value
            for node in ast.walk(ast.parse(path.read_text()))
            if isinstance(node, ast.Constant) and isinstance(node.value, str)
        }
        assert not names & strings, (path.name, names & strings)


def test_no_clock_read_by_the_fault_layer():
    for path in FAULT_MODULES:
        tree = ast.parse(path.read_text())
        mods = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        mods |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
        assert not mods & {"time", "datetime", "threading"}, (path.name, mods)


def test_random_schedule_seeded_non_overlapping_and_valid():
    a = random_faults(7, 3600.0)
    assert a == random_faults(7, 3600.0)
    assert a != random_faults(8, 3600.0)
    assert {f.kind for f in a} == set(KINDS)
    assert {f.target for f in a} >= {"plant", "ecu"}
    for f, g in zip(a, a[1:]):
        assert f.end_s is not None and f.end_s < g.start_s
    assert all(parse_fault_spec(f.text()) == f for f in a)


SCENARIO = """\
[scenario]
name = "steady-3rd"
duration_s = 2.0
initial_speed_kmh = 40.0
initial_gear = 3

[[fault]]
kind = "crc"
target = "ecu"
start_s = 0.5
end_s = 0.7

[profile]
time_s = [0.0]
throttle_pct = [20.0]
gear_time_s = [0.0]
gear = [3]

[[fault]]   # the ECU's inputs lose frames
kind = "drop"
start_s = 1.0
end_s = 1.2
p = 0.3
"""


def test_scenario_file_faults_split_from_the_document():
    doc = tomllib.loads(SCENARIO)
    rest, faults = split_scenario_faults(doc, "s.toml")
    assert faults == (
        FaultSpec("crc", "ecu", 0.5, 0.7),
        FaultSpec("drop", "plant", 1.0, 1.2, (("p", 0.3),)),
    )
    assert "fault" not in rest and rest["profile"] == doc["profile"]
    assert "fault" in doc  # the caller's document is not changed


@pytest.mark.parametrize(
    "edit, says",
    [
        (("p = 0.3", "p = 3"), "fault[1].p: 3.0 outside 1e-06..1"),
        (('kind = "drop"', 'kind = "drip"'), "fault[1].kind: expected one of 'drop', 'burst', "),
        (('kind = "drop"', 'kind = "drip"'), ", 'error-frames', got 'drip'"),
        (("end_s = 0.7", "end_s = 0.7\nwhen = 1"), "fault[0].when: unknown key (allowed: kind,"),
        (("start_s = 1.0", 'start_s = "soon"'), "fault[1].start_s: expected number, got 'soon'"),
        (("p = 0.3", "p = 0.3\nn = 2"), "fault[1].n: unknown key (allowed: kind, target, start_s,"),
        (("end_s = 1.2", "end_s = 0.9"), "fault[1].end_s: 0.9 must be after start_s = 1.0"),
    ],
)
def test_scenario_file_fault_errors(tmp_path, capsys, edit, says):
    f = tmp_path / "s.toml"
    f.write_text(SCENARIO.replace(*edit))
    assert main(["simulate", str(f), "--json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0] and "s.toml" in err[0]


def test_simulate_json_faults_list(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text(SCENARIO)
    assert main(["simulate", str(f), "--json", "--fault", "silent:ecu@1.5-1.6"]) == 0
    s = json.loads(capsys.readouterr().out)
    keys = {
        "kind",
        "target",
        "start_s",
        "end_s",
        "detected_at_s",
        "safe_state_at_s",
        "recovered_at_s",
    }
    assert [x["spec"] for x in s["faults"]] == [
        "crc:ecu@0.5-0.7",
        "drop:plant@1-1.2,p=0.3",
        "silent:ecu@1.5-1.6",
    ]
    for x in s["faults"]:
        assert keys <= set(x)
        assert x["outcome"] == "recovered"
        assert x["start_s"] <= x["detected_at_s"] <= x["safe_state_at_s"] + 0.011
        assert x["end_s"] < x["recovered_at_s"] < x["end_s"] + 0.2


def test_hil_faults_lists_kinds_and_targets_one_line_each(capsys):
    assert main(["faults"]) == 0
    lines = capsys.readouterr().out.splitlines()
    for kind in KINDS:
        assert sum(1 for ln in lines if ln.split()[:1] == [kind]) == 1, kind
    for target in ("plant", "ecu", *C.message_names):
        assert sum(1 for ln in lines if ln.split()[:1] == [target]) == 1, target
    assert main(["faults", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert set(d["kinds"]) == set(KINDS) and set(d["targets"]) == {"plant", "ecu", *C.message_names}


def _vehicle(tmp_path, old, new, name):
    text = (Path(dbc.__file__).parents[1] / "plant/data/vehicles/reference.toml").read_text()
    assert old in text
    f = tmp_path / name
    f.write_text(text.replace(old, new, 1))
    return str(f)


@pytest.fixture
def no_bus(monkeypatch):
    """Fail the test if a run opens its bus: config errors must stop before any frame."""

    def opened(channel):
        raise AssertionError("a bus was opened before the configuration error")

    monkeypatch.setattr(hil.run.closed_loop, "_virtual_bus", opened)


@pytest.mark.parametrize(
    "argv, says",
    [
        (
            ["simulate", "upshifts-2-5", "--vehicle", "{car_key}"],
            ".bogus_key: unknown key (allowed: ",
        ),
        (
            ["simulate", "upshifts-2-5", "--vehicle", "{car_range}"],
            "vehicle.mass_kg: -5.0 outside 300..5000 kg",
        ),
        (["simulate", "upshifts-2-5", "--vehicle", "no-such-car"], "no-such-car"),
        (["simulate", "{bad_scenario}"], "scenario.initial_gear: 9 outside"),
        (["simulate", "no-such-scenario"], "no-such-scenario"),
        (["simulate", "upshifts-2-5", "--fault", "crc:MCU_TorqCmd@1"], "unknown target"),
        (["simulate", "upshifts-2-5", "--fault", "drop@1,p=2"], "drop p = 2"),
        (["simulate", "upshifts-2-5", "--duration", "-1"], "--duration -1: must be > 0"),
        (["bench", "upshifts-2-5", "--speed", "0"], "--speed 0: must be > 0"),
        (["simulate", "upshifts-2-5", "--can-log", "f.xyz"], "unknown log format"),
        (["ecu", "-i", "socketcan", "-c", "no-such-can9", "--duration", "1"], "cannot open bus"),
        (["plant", "-i", "virtual", "--speed", "-1"], "--speed -1: must be > 0"),
    ],
)
def test_bad_configuration_one_line_exit_2(tmp_path, capsys, no_bus, argv, says):
    bad = tmp_path / "bad.toml"
    bad.write_text(SCENARIO.replace("initial_gear = 3", "initial_gear = 9"))
    subst = {
        "{car_key}": _vehicle(tmp_path, "[engine]", "[engine]\nbogus_key = 1", "k.toml"),
        "{car_range}": _vehicle(tmp_path, "mass_kg = 1600.0", "mass_kg = -5.0", "r.toml"),
        "{bad_scenario}": str(bad),
    }
    assert main([subst.get(a, a) for a in argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0], err
    assert err[0].startswith(f"hil {argv[0]}: error: ")


@pytest.mark.parametrize("content", [None, "root:x:0:0:root:/root:/bin/bash\n"])
def test_unreadable_dbc_one_line_exit_2(tmp_path, capsys, content):
    f = tmp_path / "c.dbc"
    if content is not None:
        f.write_text(content)
    assert main(["check-dbc", str(f)]) == 2
    out = capsys.readouterr().err.strip().splitlines()  # errors go to stderr
    assert len(out) == 1 and "c.dbc" in out[0]
