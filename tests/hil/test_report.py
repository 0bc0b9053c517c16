"""`hil report`: the quick case set into a temporary folder, tables parsed back and compared
with the run files; the trace-derived quantities on synthetic traces."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from hil.cli.main import main
from hil.report.runs import (
    QUICK_CYCLE_S,
    QUICK_STOP_AFTER_100_S,
    case_set,
    derive,
    shift_excitations,
)
from hil.report.text import pair_shifts
from plant.paper import paper_tables

DASH = "–"
FIGURES = (
    "modes-real-car.png",
    "fig5-accel-0-100.png",
    "fig6-upshifts-2-5.png",
    "cycle-artemis-rural.png",
    "cycle-nedc.png",
)


# --------------------------------------------------------------------------- helpers


def parse_tables(md: str) -> dict[str, list[dict[str, str]]]:
    """Every table marked ``<!-- table: ID -->``: a list of {header: cell} rows."""
    lines = md.splitlines()
    out: dict[str, list[dict[str, str]]] = {}
    for i, line in enumerate(lines):
        m = re.fullmatch(r"<!-- table: (\S+) -->", line)
        if not m:
            continue
        head = [c.strip() for c in lines[i + 1].strip().strip("|").split("|")]
        assert set(lines[i + 2].replace("|", "").replace(":", "")) <= {"-"}, lines[i + 2]
        rows = []
        for row in lines[i + 3 :]:
            if not row.startswith("|"):
                break
            cells = [c.strip() for c in row.strip().strip("|").split("|")]
            assert len(cells) == len(head), row
            rows.append(dict(zip(head, cells)))
        out[m.group(1)] = rows
    return out


def shows(cell: str, value: float | None) -> bool:
    """The cell shows ``value`` at the cell's own printed precision (or a dash for None)."""
    if cell == DASH:
        return value is None
    if value is None:
        return False
    decimals = len(cell.split(".")[1]) if "." in cell else 0
    return abs(float(cell) - value) <= 0.5001 * 10.0**-decimals


def check(cell: str, value: float | None, what: str) -> None:
    assert shows(cell, value), f"{what}: table shows {cell!r}, run file has {value!r}"


# --------------------------------------------------------------------------- the run


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("report")
    assert main(["report", "--quick", "--out", str(out)]) == 0
    md = (out / "report.md").read_text(encoding="utf-8")
    runs = {
        p.stem: json.loads(p.read_text(encoding="utf-8")) for p in (out / "runs").glob("*.json")
    }
    return {"dir": out, "md": md, "tables": parse_tables(md), "runs": runs}


def test_report_files_and_figures_exist(report, capsys):
    out: Path = report["dir"]
    for name in FIGURES:
        png = out / "figures" / name
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        assert png.stat().st_size > 20_000, name  # a plot, not an empty canvas
        assert f"](figures/{name})" in report["md"], f"{name} not embedded"
    for c in case_set(quick=True):
        assert c.name in report["runs"], c.name
        assert (out / "runs" / f"{c.name}.csv").stat().st_size > 0
    assert set(report["tables"]) >= {
        "table2-ice",
        "table2-mhev",
        "table1",
        "real-ice",
        "real-mhev",
        "accel",
        "shifts-accel-0-100",
        "shifts-upshifts-2-5",
        "excitations-upshifts-2-5",
        "cycles",
    }


def test_report_states_provenance(report):
    md = report["md"]
    for pkg in ("python", "numpy", "scipy", "python-can", "cantools", "mhev-hil"):
        assert re.search(rf"{re.escape(pkg)} \d+\.\d+", md), pkg
    assert re.search(r"Generated \d{4}-\d\d-\d\d \d\d:\d\d UTC", md)
    assert "plant/data/vehicles/reference.toml" in md
    assert f"hil report --out {report['dir']} --quick" in md
    assert "Quick case set" in md


def test_quick_case_set_lengths(report):
    runs = report["runs"]
    for cyc in ("nedc", "artemis-rural"):
        for v in ("conventional", "mild-hybrid"):
            assert runs[f"{cyc}_{v}"]["duration_s"] == pytest.approx(QUICK_CYCLE_S, abs=1e-3)
    assert runs["upshifts-2-5_mild-hybrid"]["duration_s"] == pytest.approx(15.0, abs=1e-3)
    for v in ("conventional", "mild-hybrid", "no-boost", "fill-only"):
        s = runs[f"accel-0-100_{v}"]
        assert s["time_0_100_s"] is not None, v
        assert s["duration_s"] == pytest.approx(
            s["time_0_100_s"] + QUICK_STOP_AFTER_100_S, abs=2e-3
        )


def test_modal_tables_equal_mode_records(report):
    tabs = paper_tables()
    for key, table_ids in (
        ("modal-paper-as-printed", ("table2-ice", "table2-mhev")),
        ("modal-vehicle", ("real-ice", "real-mhev")),
    ):
        recs = {
            (r["model"], r["mode"], r["gear"]): r
            for r in report["runs"][key]
            if r["clutch"] == "locked"
        }
        for tid in table_ids:
            model = tid.split("-")[1]
            rows = report["tables"][tid]
            assert rows, tid
            for row in rows:
                k = int(row["mode"])
                for g in tabs.gears:
                    cell = row[f"gear {g}"]
                    r = recs[(model, k, g)]
                    f = r["natural_frequency_hz"]
                    if row["row"] in ("model Hz", "f Hz"):
                        check(cell, f, f"{tid} mode {k} gear {g}")
                    elif row["row"] == "paper Hz":
                        check(cell, tabs.frequency_hz[model][k - 1][g - 1], f"{tid} paper")
                    elif row["row"] == "error %":
                        p = tabs.frequency_hz[model][k - 1][g - 1]
                        check(cell, 100 * (f - p) / p, f"{tid} error")
                    else:
                        assert row["row"] == "zeta %"
                        check(cell, r["damping_ratio_percent"], f"{tid} zeta")
    recs = {
        (r["model"], r["mode"]): r
        for r in report["runs"]["modal-paper-as-printed"]
        if r["clutch"] == "locked" and r["gear"] == 1
    }
    for row in report["tables"]["table1"]:
        r = recs[(row["model"], int(row["mode"]))]
        check(row["model zeta %"], r["damping_ratio_percent"], "table1")
        pz = tabs.damping_percent_gear1[row["model"]][int(row["mode"]) - 1]
        assert float(row["paper zeta %"]) == pz
        check(row["difference (points)"], r["damping_ratio_percent"] - pz, "table1 diff")
    # the printed-ratio model reproduces the paper's Table 2 (docs/model.md)
    errs = [
        abs(float(r[f"gear {g}"]))
        for t in ("table2-ice", "table2-mhev")
        for r in report["tables"][t]
        if r["row"] == "error %"
        for g in tabs.gears
    ]
    assert max(errs) < 0.01


SHIFT_COLS = {
    "start s": "start_s",
    "T_ref Nm": "reference_torque_nm",
    "hole depth Nm": "hole_depth_nm",
    "hole duration s": "hole_duration_s",
    "hole area Nms": "hole_area_nms",
    "peak jerk m/s^3": "peak_jerk_m_s3",
    "fill ratio": "fill_ratio",
    "shuffle RMS Nm": "shuffle_rms_nm",
}
EXC_COLS = {
    "disengaged s": "disengaged_s",
    "synchronised s": "synchronised_s",
    "re-engaged s": "reengaged_s",
}


@pytest.mark.parametrize("scenario", ["upshifts-2-5", "accel-0-100"])
def test_shift_tables_equal_run_summaries(report, scenario):
    rows = report["tables"][f"shifts-{scenario}"]
    expected = []
    for name, s in report["runs"].items():
        if name.startswith(scenario + "_"):
            expected += [(s["case"]["variant"], sh, ex) for sh, ex in pair_shifts(s)]
    assert len(rows) == len(expected) > 0
    by_variant: dict[str, list] = {}
    for v, sh, ex in expected:
        by_variant.setdefault(v, []).append((sh, ex))
    seen: dict[str, int] = {}
    for row in rows:
        v = row["variant"]
        sh, ex = by_variant[v][seen.get(v, 0)]
        seen[v] = seen.get(v, 0) + 1
        assert row["shift"] == f"{sh['from_gear']}->{sh['to_gear']}"
        for col, key in SHIFT_COLS.items():
            check(row[col], sh[key], f"{scenario} {v} {row['shift']} {col}")
        for col, key in EXC_COLS.items():
            check(row[col], (ex or {}).get(key), f"{scenario} {v} {row['shift']} {col}")


def test_upshift_run_has_three_shifts_with_three_ordered_excitations(report):
    for v in ("conventional", "mild-hybrid"):
        s = report["runs"][f"upshifts-2-5_{v}"]
        pairs = pair_shifts(s)
        assert [(a["from_gear"], a["to_gear"]) for a, _ in pairs] == [(2, 3), (3, 4), (4, 5)]
        for sh, ex in pairs:
            assert ex is not None
            assert (
                sh["start_s"]
                < ex["disengaged_s"]
                < ex["synchronised_s"]
                < ex["reengaged_s"]
                <= sh["end_s"] + 0.02
            )


def test_accel_and_cycle_tables_equal_run_summaries(report):
    runs = report["runs"]
    t_c = runs["accel-0-100_conventional"]["time_0_100_s"]
    for row in report["tables"]["accel"]:
        s = runs[f"accel-0-100_{row['variant']}"]
        d = s["derived"]
        check(row["0-100 km/h s"], s["time_0_100_s"], "0-100")
        check(row["gain vs conventional s"], t_c - s["time_0_100_s"], "gain")
        check(row["time in shifts s"], d["time_in_shifts_to_100_s"], "time in shifts")
        check(row["motor driving in shifts kJ"], d["motor_drive_in_shifts_to_100_kj"], "E in")
        check(row["motor absorbing kJ"], d["motor_absorbed_to_100_kj"], "E absorbed")
        check(row["SOC at end %"], s["soc_end_pct"], "soc")
    cols = {
        "simulated s": "duration_s",
        "distance km": "distance_km",
        "fuel l/100 km": "fuel_l_per_100km",
        "CO2 g/km": "co2_g_per_km",
        "SOC start %": "soc_start_pct",
        "SOC end %": "soc_end_pct",
        "speed error max km/h": "speed_error_max_kmh",
        "speed error RMS km/h": "speed_error_rms_kmh",
    }
    dcols = {
        "fuel SOC-corrected l/100 km": "fuel_soc_corrected_l_per_100km",
        "regen into battery kJ": "battery_charge_braking_kj",
        "regen motor mech kJ": "motor_regen_mech_kj",
        "motor absorbed, not braking kJ": "motor_absorbed_not_braking_kj",
        "net battery kJ": "battery_net_kj",
        "engine work kJ": "engine_positive_work_kj",
    }
    rows = report["tables"]["cycles"]
    assert {(r["cycle"], r["variant"]) for r in rows} == {
        (c, v) for c in ("nedc", "artemis-rural") for v in ("conventional", "mild-hybrid")
    }
    for row in rows:
        s = runs[f"{row['cycle']}_{row['variant']}"]
        for col, key in cols.items():
            check(row[col], s[key], f"{row['cycle']} {row['variant']} {col}")
        for col, key in dcols.items():
            check(row[col], s["derived"][key], f"{row['cycle']} {row['variant']} {col}")
        assert int(row["up-shifts"]) == s["upshifts"]
        if row["variant"] == "conventional":  # no battery, no motor
            assert float(row["regen into battery kJ"]) == 0.0
            assert float(row["fuel SOC-corrected l/100 km"]) == pytest.approx(
                float(row["fuel l/100 km"]), abs=1e-3
            )


# --------------------------------------------------------------------------- derived


def _trace(n: int, dt: float = 0.01, **cols: np.ndarray) -> dict[str, np.ndarray]:
    base = {
        k: np.zeros(n)
        for k in (
            "vehicle_speed_kmh",
            "engine_speed_rpm",
            "motor_speed_rpm",
            "gear",
            "gear_target",
            "shift_phase",
            "clutch_position_pct",
            "engine_torque_nm",
            "motor_torque_nm",
            "output_shaft_torque_nm",
            "brake_pct",
            "battery_voltage_v",
            "battery_current_a",
            "mcu_mode",
        )
    }
    base["time_s"] = dt * np.arange(1, n + 1)
    base.update(cols)
    return base


def test_excitation_instants_from_phase_transitions():
    # one shift 2 -> 3: phases 1 (10 samples) 2 (5) 3 (8) 4 (3) 5 (20), then idle
    ph = np.array([0] * 20 + [1] * 10 + [2] * 5 + [3] * 8 + [4] * 3 + [5] * 20 + [0] * 30)
    gear = np.where(np.arange(ph.size) < 25, 2, 3)
    gear[25:46] = 0
    tr = _trace(
        ph.size,
        shift_phase=ph.astype(float),
        gear=gear.astype(float),
        gear_target=np.full(ph.size, 3.0),
    )
    (ex,) = shift_excitations(tr)
    t = tr["time_s"]
    assert (ex["from_gear"], ex["to_gear"]) == (2, 3)
    assert ex["start_s"] == pytest.approx(t[20])
    assert ex["disengaged_s"] == pytest.approx(t[30])
    assert ex["synchronised_s"] == pytest.approx(t[43])
    assert ex["reengaged_s"] == pytest.approx(t[66])


def test_battery_and_motor_energies_from_trace():
    n = 400  # 4 s at 10 ms: 2 s charging at 1 kW while braking, 2 s discharging at 500 W
    brake = np.r_[np.full(200, 20.0), np.zeros(200)]
    current = np.r_[np.full(200, -10.0), np.full(200, 5.0)]
    # motor: -20 Nm at 1000 rpm while braking, +10 Nm after
    torque = np.r_[np.full(200, -20.0), np.full(200, 10.0)]
    tr = _trace(
        n,
        brake_pct=brake,
        battery_current_a=current,
        battery_voltage_v=np.full(n, 100.0),
        motor_torque_nm=torque,
        motor_speed_rpm=np.full(n, 1000.0),
    )
    d = derive(tr, 42600.0, {"fuel_g": 0.0, "distance_km": 0.0, "fuel_l_per_100km": None})
    w = 1000.0 * np.pi / 30.0
    assert d["battery_charge_kj"] == pytest.approx(2.0)
    assert d["battery_charge_braking_kj"] == pytest.approx(2.0)
    assert d["battery_discharge_kj"] == pytest.approx(1.0)
    assert d["battery_net_kj"] == pytest.approx(-1.0)
    # energies are rounded to 10 J in the run files
    assert d["motor_regen_mech_kj"] == pytest.approx(20 * w * 2.0 / 1e3, abs=0.005)
    assert d["motor_absorbed_not_braking_kj"] == 0.0
    assert d["motor_drive_outside_shifts_to_100_kj"] == pytest.approx(10 * w * 2.0 / 1e3, abs=0.005)
