"""Campaign files: expansion, run keys, and bad files stopping with one line, exit 2, no run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hil.campaign.spec import load_campaign
from hil.cli.main import main
from hil.errors import ConfigError
from plant.vehicle import load_vehicle

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "campaigns" / "fill-calibration.toml"

GOOD = """
[campaign]
name = "t"
[base]
scenario = "upshifts-2-5"
duration_s = 4.0
[[factor]]
name = "ramp"
path = "controller.torque_ramp_rate_nm_s"
values = [400.0, 1500.0]
[[factor]]
name = "mass"
path = "vehicle.vehicle.mass_kg"
values = [1200.0, 1600.0]
[[criterion]]
name = "fill"
metric = "shifts[].fill_ratio"
op = ">="
value = 0.8
"""


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "c.toml"
    p.write_text(text)
    return p


def test_grid_expands_in_factor_order_with_stable_keys(tmp_path):
    c = load_campaign(write(tmp_path, GOOD))
    assert [dict(r.factors) for r in c.runs] == [
        {"ramp": 400.0, "mass": 1200.0},
        {"ramp": 400.0, "mass": 1600.0},
        {"ramp": 1500.0, "mass": 1200.0},
        {"ramp": 1500.0, "mass": 1600.0},
    ]
    keys = [r.key for r in c.runs]
    assert len(set(keys)) == 4 and all(len(k) == 16 for k in keys)
    # same file, same keys; a changed calibration value changes exactly its runs' keys
    assert [r.key for r in load_campaign(write(tmp_path, GOOD)).runs] == keys
    other = load_campaign(write(tmp_path, GOOD.replace("1500.0", "1400.0")))
    assert [r.key for r in other.runs][:2] == keys[:2]
    assert not set([r.key for r in other.runs][2:]) & set(keys)


def test_random_design_is_seeded(tmp_path):
    text = GOOD.replace(
        '[[factor]]\nname = "ramp"',
        '[design]\nkind = "random"\nsamples = 5\nseed = 7\n[[factor]]\nname = "ramp"',
    )
    text = text.replace("values = [400.0, 1500.0]", "range = [300.0, 1500.0]")
    a, b = load_campaign(write(tmp_path, text)), load_campaign(write(tmp_path, text))
    assert [r.key for r in a.runs] == [r.key for r in b.runs]
    ramps = [dict(r.factors)["ramp"] for r in a.runs]
    assert all(300.0 <= x <= 1500.0 for x in ramps) and len(set(ramps)) == len(ramps)
    c = load_campaign(write(tmp_path, text.replace("seed = 7", "seed = 8")))
    assert [dict(r.factors)["ramp"] for r in c.runs] != ramps


def test_example_campaign_loads_with_one_fault_per_seed():
    c = load_campaign(EXAMPLE)
    assert len(c.runs) == 24
    by_seed = {r.seed: r.faults for r in c.runs}
    assert set(by_seed) == {3, 8} and all(len(f) == 1 for f in by_seed.values())
    assert by_seed[3] != by_seed[8]
    assert {dict(r.factors)["mass"] for r in c.runs} == {1200.0, 1600.0}


def test_vehicle_override_is_validated_like_the_file():
    assert load_vehicle("reference", {"vehicle.mass_kg": 1600.0}).road.vehicle_mass_kg == 1600.0
    with pytest.raises(ValueError, match="mass_kg"):
        load_vehicle("reference", {"vehicle.mass_kg": 99999.0})
    with pytest.raises(ValueError, match="unknown vehicle field"):
        load_vehicle("reference", {"vehicle.mass": 1.0})


BAD = [
    (
        "unknown factor path",
        GOOD.replace("controller.torque_ramp_rate_nm_s", "controller.torque_ramp"),
        "unknown factor path 'controller.torque_ramp'",
    ),
    (
        "unknown vehicle field",
        GOOD.replace("vehicle.vehicle.mass_kg", "vehicle.vehicle.weight_kg"),
        "unknown factor path 'vehicle.vehicle.weight_kg'",
    ),
    ("bad criterion op", GOOD.replace('op = ">="', 'op = "=>"'), "op '=>'"),
    (
        "bad criterion metric",
        GOOD.replace("shifts[].fill_ratio", "shifts[].fill"),
        "unknown field 'fill'",
    ),
    ("empty grid", GOOD.replace("values = [400.0, 1500.0]", "values = []"), "empty"),
    (
        "duplicate factor names",
        GOOD.replace('name = "mass"', 'name = "ramp"'),
        "two factors are named 'ramp'",
    ),
    (
        "duplicate criterion names",
        GOOD + '[[criterion]]\nname = "fill"\nmetric = "fuel_g"\nop = "<"\nvalue = 1\n',
        "two criterions are named 'fill'",
    ),
    ("duplicate values", GOOD.replace("[1200.0, 1600.0]", "[1200.0, 1200.0]"), "appears twice"),
    (
        "out-of-range calibration",
        GOOD.replace("[400.0, 1500.0]", "[400.0, -5.0]"),
        "torque_ramp_rate_nm_s",
    ),
    ("out-of-range vehicle value", GOOD.replace("[1200.0, 1600.0]", "[1200.0, 1.0]"), "mass_kg"),
    (
        "bad fault spec",
        GOOD.replace("duration_s = 4.0", 'duration_s = 4.0\nfaults = ["crc:NoSuchMsg@1-2"]'),
        "NoSuchMsg",
    ),
    ("unknown scenario", GOOD.replace('"upshifts-2-5"', '"no-such-scenario"'), "no-such-scenario"),
    ("unknown section", GOOD + "[extra]\nx = 1\n", "unknown section [extra]"),
    (
        "range in a grid",
        GOOD.replace("values = [400.0, 1500.0]", "range = [1.0, 2.0]"),
        "range needs",
    ),
    ("toml syntax", GOOD + "[[factor]\n", "not valid TOML"),
]


@pytest.mark.parametrize(("what", "text", "needle"), BAD, ids=[b[0] for b in BAD])
def test_bad_file_one_line_exit_2_before_any_run(tmp_path, capsys, what, text, needle):
    f = write(tmp_path, text)
    out = tmp_path / "out"
    assert main(["campaign", str(f), "--out", str(out), "--workers", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert needle in err[0] and err[0].startswith("hil campaign: error:")
    assert not out.exists()  # nothing ran, nothing written
    with pytest.raises(ConfigError):
        load_campaign(f)


def test_existing_results_need_resume(tmp_path, capsys):
    f = write(tmp_path, GOOD)
    out = tmp_path / "out"
    out.mkdir()
    (out / "results.jsonl").write_text(json.dumps({"key": "x"}) + "\n")
    assert main(["campaign", str(f), "--out", str(out), "--workers", "1"]) == 2
    assert "--resume" in capsys.readouterr().err


def test_plan_prints_runs_and_keys(tmp_path, capsys):
    assert main(["campaign", str(write(tmp_path, GOOD)), "--plan"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 5 and lines[0].startswith("run-0001  ") and "ramp=400" in lines[0]
