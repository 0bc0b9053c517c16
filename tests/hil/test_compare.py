"""`hil compare` (issue 17): a run against itself is zero; a changed calibration is found,
in the traces and in the controller outputs of the frame logs; one-line errors."""

from __future__ import annotations

import dataclasses
import json

import pytest

from ecu_sim.params import ControllerParams
from hil.cli.main import main
from hil.env.scenarios import get_scenario
from hil.run.closed_loop import RunConfig, run_closed_loop
from plant.vehicle import load_vehicle

pytest.importorskip("asammdf", reason="the mdf extra (asammdf) is not installed")

#: the changed calibration: anti-jerk damping off (the default has it on)
NO_ANTIJERK = dataclasses.replace(ControllerParams(), antijerk_enabled=False)
DURATION_S = 5.0  # the first up-shift 2->3 starts at 3 s


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("compare")
    out = {}
    for name, params in (("ref", None), ("same", None), ("changed", NO_ANTIJERK)):
        trace, frames = d / f"{name}.mf4", d / f"{name}_frames.mf4"
        run_closed_loop(
            RunConfig(
                vehicle=load_vehicle("reference"),
                scenario=get_scenario("upshifts-2-5"),
                duration_s=DURATION_S,
                ecu_params=params,
                trace_path=str(trace),
                can_log_path=str(frames),
            )
        )
        out[name] = (trace, frames)
    csv = d / "ref.csv"
    run_closed_loop(
        RunConfig(
            vehicle=load_vehicle("reference"),
            scenario=get_scenario("upshifts-2-5"),
            duration_s=DURATION_S,
            trace_path=str(csv),
        )
    )
    out["csv"] = (csv, None)
    return out


def _json(capsys, argv, rc):
    assert main(argv) == rc
    return json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("kind", [0, 1])
def test_a_run_against_itself_and_its_rerun_is_zero(runs, capsys, kind):
    ref, same = runs["ref"][kind], runs["same"][kind]
    for b in (ref, same):
        c = _json(capsys, ["compare", str(ref), str(b), "--json"], 0)
        assert c["beyond_tolerance"] == []
        assert c["signals"] >= (25 if kind == 0 else 9)
        assert all(d["max_abs_diff"] == 0.0 for d in c["diffs"])
        assert all(d["samples"] > 100 for d in c["diffs"])


def test_csv_and_mf4_traces_of_one_run_agree_to_csv_precision(runs, capsys):
    argv = ["compare", str(runs["ref"][0]), str(runs["csv"][0]), "--json"]
    c = _json(capsys, argv, 1)  # tolerance 0: the CSV's 6 digits differ
    worst = max(d["max_abs_diff"] for d in c["diffs"])
    assert 0 < worst < 0.1
    c = _json(capsys, [*argv, "--tolerance", "0.1"], 0)
    assert c["beyond_tolerance"] == []


def test_a_changed_calibration_is_found_in_the_trace(runs, capsys, tmp_path):
    fig = tmp_path / "worst.png"
    argv = ["compare", str(runs["ref"][0]), str(runs["changed"][0]), "--tolerance", "0.5"]
    c = _json(capsys, [*argv, "--figure", str(fig), "--json"], 1)
    assert c["worst"].endswith("_nm")  # a torque: anti-jerk damping acts on the driveline
    cmd = next(d for d in c["diffs"] if d["signal"] == "motor_torque_cmd_nm")
    assert cmd["beyond"] and cmd["max_abs_diff"] > 5.0  # the damping torque is tens of Nm
    # anti-jerk damps from the first ticks on the reference car since its tyre element and
    # the energy management (issue 15), not only after the first shift
    assert 0.0 < cmd["at_s"] <= DURATION_S
    assert "gear" not in c["beyond_tolerance"]  # same shifts: the change is the damping
    assert fig.stat().st_size > 10_000
    # a tolerance wide enough for the worst signal: nothing beyond it
    wide = [f"--tolerance={d['signal']}={d['max_abs_diff'] * 2 + 1}" for d in c["diffs"]]
    assert main(["compare", str(runs["ref"][0]), str(runs["changed"][0]), *wide]) == 0
    out = capsys.readouterr().out
    assert "0 beyond tolerance" in out


def test_a_changed_calibration_is_found_in_the_controller_outputs(runs, capsys):
    a, b = runs["ref"][1], runs["changed"][1]
    c = _json(capsys, ["compare", str(a), str(b), "--tolerance", "0.05", "--json"], 1)
    assert c["kind"] == "frame logs"
    assert c["worst"] == "MCU_TorqueCmd.MCU_TorqueCmd_Nm"
    assert "MCU_Status.MCU_AntiJerkActive" in c["beyond_tolerance"]
    assert not any("Counter" in d["signal"] or "CRC" in d["signal"] for d in c["diffs"])
    assert c["diffs"][0]["max_abs_diff"] > 5.0
    from hil.io.readers import read_trace

    assert read_trace(runs["changed"][0]).metadata["ecu_calibration"] == "antijerk_enabled=False"
    assert read_trace(runs["ref"][0]).metadata["ecu_calibration"] == "default"


def test_open_loop_regression_with_a_changed_calibration(runs, capsys, tmp_path):
    """The regression the issue asks for: the plant side of a recorded run replayed to the
    ECU emulator with a new calibration; its answers compared with the recorded ones."""
    rec = runs["ref"][1]
    same, new = tmp_path / "same.mf4", tmp_path / "new.mf4"
    base = ["replay", str(rec), "--only", "plant", "--with-ecu", "--virtual-clock"]
    assert main([*base, "--can-log", str(same)]) == 0
    assert main([*base, "--ecu-param", "antijerk_enabled=false", "--can-log", str(new)]) == 0
    capsys.readouterr()
    assert main(["compare", str(rec), str(same)]) == 0
    capsys.readouterr()
    c = _json(capsys, ["compare", str(rec), str(new), "--json"], 1)
    assert c["worst"] == "MCU_TorqueCmd.MCU_TorqueCmd_Nm"


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["TRACE", "FRAMES"], "two traces or two frame logs"),
        (["TRACE", "TRACE", "--tolerance", "x"], "not a number"),
        (["TRACE", "TRACE", "--signals", "nope"], "nope"),
        (["TRACE", "missing.mf4"], "missing.mf4"),
        (["TRACE", "BROKEN"], "broken.mf4"),
    ],
)
def test_bad_compare_input_is_one_line_exit_2(runs, capsys, tmp_path, argv, needle):
    broken = tmp_path / "broken.mf4"
    broken.write_bytes(runs["ref"][0].read_bytes()[:3000])
    subst = {"TRACE": str(runs["ref"][0]), "FRAMES": str(runs["ref"][1]), "BROKEN": str(broken)}
    rc = main(["compare", *[subst.get(x, x) for x in argv]])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and needle in err[0], err
