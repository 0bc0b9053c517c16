"""MDF4 frame logs and traces (issue 17): round trips, header metadata, asammdf decoding.

Everything on the virtual bus and the virtual clock; asammdf is in the ``mdf`` extra,
which the ``test`` extra includes.
"""

from __future__ import annotations

import copy
import hashlib
import sys
from importlib import resources

import can
import numpy as np
import pytest

from hil.cli.main import main
from hil.env.scenarios import get_scenario
from hil.io.mdf import MdfTraceWriter
from hil.io.readers import read_frames, read_trace
from hil.io.trace import TRACE_COLUMNS, TRACE_SPEC, TRACE_UNITS
from hil.restbus.plantnode import PlantNodeConfig
from hil.run.closed_loop import RunConfig, run_closed_loop
from plant.vehicle import load_vehicle

asammdf = pytest.importorskip("asammdf", reason="the mdf extra (asammdf) is not installed")

VEHICLE = load_vehicle("reference")
DBC = str(resources.files("dbc").joinpath("mhev.dbc"))


class _TeeSends:
    """Every frame a node sends also goes to a second writer (the BLF of the same run)."""

    def __init__(self, bus, writer):
        self.bus, self.writer = bus, writer

    def send(self, msg, timeout=None):
        self.bus.send(msg, timeout)
        self.writer.on_message_received(copy.copy(msg))

    def recv(self, timeout=None):
        return self.bus.recv(timeout)

    def shutdown(self):
        self.bus.shutdown()


def _run(tmp_path, duration_s=2.0, **kw):
    cfg = RunConfig(
        vehicle=VEHICLE, scenario=get_scenario("upshifts-2-5"), duration_s=duration_s, **kw
    )
    return run_closed_loop(cfg)


def test_mf4_frame_log_equals_blf_of_the_same_run(tmp_path):
    """The MF4 log (the log bus) and a BLF of every frame sent (the nodes) of one run."""
    blf_path, mf4_path = tmp_path / "run.blf", tmp_path / "run.mf4"
    blf = can.BLFWriter(str(blf_path))
    try:
        _run(
            tmp_path,
            can_log_path=str(mf4_path),
            wrap_buses=lambda pb, eb: (_TeeSends(pb, blf), _TeeSends(eb, blf)),
        )
    finally:
        blf.stop()
    a, b = read_frames(mf4_path), read_frames(blf_path)
    assert len(a) == len(b) > 1000
    for fa, fb in zip(a, b):
        assert fa.arbitration_id == fb.arbitration_id
        assert bytes(fa.data) == bytes(fb.data)
        assert (fa.dlc, fa.is_extended_id, fa.is_fd) == (fb.dlc, fb.is_extended_id, fb.is_fd)
    # MF4 keeps the run's times exactly; BLF's header start time has 1 ms resolution, so
    # compare the times since the first frame (BLF object times are in ns)
    ta = np.array([m.timestamp for m in a])
    tb = np.array([m.timestamp for m in b])
    assert ta[0] == pytest.approx(1e-3, abs=1e-9)
    np.testing.assert_allclose(ta - ta[0], tb - tb[0], atol=1e-6)


def test_mf4_frame_log_header_and_attached_dbc(tmp_path):
    path = tmp_path / "run.mf4"
    _run(tmp_path, duration_s=0.5, can_log_path=str(path), fault_seed=7)
    with asammdf.MDF(str(path)) as mdf:
        from hil.io.mdf import header_properties

        meta = header_properties(mdf)
        assert [a.file_name for a in mdf.attachments] == ["mhev.dbc"]
    digest = hashlib.sha256(resources.files("dbc").joinpath("mhev.dbc").read_bytes()).hexdigest()
    assert meta["vehicle"] == "reference"
    assert meta["scenario"] == "upshifts-2-5"
    assert meta["fault_seed"] == "7"
    assert meta["ecu_calibration"] == "default"
    assert meta["dbc_sha256"] == digest
    assert meta["mhev_hil_version"]


def test_mf4_trace_round_trip_every_column_and_units(tmp_path):
    """The rows the plant node traces, written as MDF4 and read back: equal to float64."""
    path = tmp_path / "trace.mf4"
    rows = []

    def grab(t, plant, ecu):
        if plant.k % 10 == 0:  # the trace's own ticks (trace period 10 ms)
            rows.append(plant.trace_row())

    _run(tmp_path, duration_s=3.0, trace_path=str(path), on_tick=grab)
    tr = read_trace(path)
    assert len(rows) == len(tr.time_s) == 300
    expected = np.array(rows, dtype=float)
    np.testing.assert_array_equal(tr.time_s, expected[:, 0])
    assert list(tr.columns) == list(TRACE_COLUMNS[1:])
    for i, name in enumerate(TRACE_COLUMNS[1:], start=1):
        np.testing.assert_allclose(
            tr.columns[name].astype(float), expected[:, i], rtol=1e-15, err_msg=name
        )
        assert tr.units[name] == TRACE_UNITS[name], name
    assert tr.units["vehicle_speed_kmh"] == "km/h"
    assert tr.units["engine_torque_nm"] == "Nm"
    assert tr.columns["gear"].dtype.kind == "i"  # states stay integers
    from hil.io.trace import value_texts

    tables = value_texts()
    assert set(tables) == {"gear", "gear_target", "shift_phase", "inverter_state", "mcu_mode"}
    with asammdf.MDF(str(path)) as mdf:  # ... and MDF4 tools show their names (DBC tables)
        for name, table in tables.items():
            texts = [t.decode() for t in mdf.get(name).samples]
            assert texts == [table[int(v)] for v in tr.columns[name]], name
        assert set(mdf.get("gear").samples) == {b"GEAR_2"}
    assert tr.metadata["scenario"] == "upshifts-2-5"
    assert tr.metadata["vehicle"] == "reference"


def test_mf4_trace_equals_csv_trace_of_the_same_run(tmp_path):
    """CSV stays the default (6 significant digits); the MF4 trace holds the same values."""
    _run(tmp_path, duration_s=1.0, trace_path=str(tmp_path / "t.mf4"))
    _run(tmp_path, duration_s=1.0, trace_path=str(tmp_path / "t.csv"))
    m, c = read_trace(tmp_path / "t.mf4"), read_trace(tmp_path / "t.csv")
    np.testing.assert_allclose(m.time_s, c.time_s, rtol=1e-6)
    for name in TRACE_COLUMNS[1:]:
        np.testing.assert_allclose(
            m.columns[name].astype(float), c.columns[name], rtol=1e-5, atol=1e-9, err_msg=name
        )


def test_mdf_trace_writer_buffers_across_flushes(tmp_path):
    path = tmp_path / "w.mf4"
    w = MdfTraceWriter(path, TRACE_SPEC, flush_rows=7)
    n = len(TRACE_SPEC)
    for k in range(50):
        w.write((k * 0.01,) + tuple(float(k * j) + 0.125 for j in range(1, n)))
    w.close()
    w.close()  # twice is harmless
    tr = read_trace(path)
    assert len(tr.time_s) == 50
    np.testing.assert_array_equal(tr.columns["fuel_g"], [k * 21 + 0.125 for k in range(50)])


#: trace column -> the DBC signal the plant sends it in
DECODED = {
    "vehicle_speed_kmh": "VCU_VehicleSpeed_kmh",
    "engine_speed_rpm": "EMS_EngineSpeed_rpm",
    "motor_speed_rpm": "INV_MotorSpeed_rpm",
    "throttle_pct": "EMS_Throttle_pct",
    "clutch_position_pct": "TCU_ClutchPosition_pct",
    "gear": "TCU_GearSelected",
    "shift_phase": "TCU_ShiftPhase",
    "soc_pct": "BMS_SOC_pct",
    "battery_voltage_v": "BMS_Voltage_V",
    "battery_current_a": "BMS_Current_A",
    "motor_torque_nm": "INV_MotorTorque_Nm",
}


def test_asammdf_bus_logging_decoding_equals_the_trace(tmp_path):
    """asammdf's extract_bus_logging of the MF4 frame log with dbc/mhev.dbc gives, at each
    frame's time, the value the trace shows at that time (within the signal's resolution)."""
    frames, trace = tmp_path / "f.mf4", tmp_path / "t.mf4"
    _run(
        tmp_path,
        duration_s=4.0,
        can_log_path=str(frames),
        trace_path=str(trace),
        plant=PlantNodeConfig(trace_period_s=1e-3),  # a trace row at every frame time
    )
    tr = read_trace(trace)
    with asammdf.MDF(str(frames)) as mdf:
        decoded = mdf.extract_bus_logging({"CAN": [(DBC, 0)]})
    t_ms = np.round(tr.time_s * 1e3).astype(int)
    import cantools

    scale = {s.name: s.scale for m in cantools.database.load_file(DBC).messages for s in m.signals}
    checked = 0
    for column, signal in DECODED.items():
        sig = decoded.get(signal, raw=True)  # raw: enumerations as numbers, not texts
        resolution = scale[signal]
        f_ms = np.round(sig.timestamps * 1e3).astype(int)
        common, i_f, i_t = np.intersect1d(f_ms, t_ms, return_indices=True)
        assert len(common) >= len(sig.timestamps) - 1 > 50, signal
        got = sig.samples[i_f].astype(float) * resolution  # all offsets are 0 here
        want = tr.columns[column][i_t].astype(float)
        if column == "vehicle_speed_kmh":
            want = np.abs(want)
        err = np.abs(got - want)
        assert err.max() <= resolution / 2 * (1 + 1e-9), (signal, err.max(), resolution)
        checked += len(common)
    assert checked > 2000


def test_mf4_without_asammdf_is_one_line_exit_2_before_any_frame(tmp_path, monkeypatch, capsys):
    """asammdf missing (import simulated to fail): one line naming the extra, nothing run."""
    monkeypatch.setitem(sys.modules, "asammdf", None)  # `import asammdf` raises ImportError
    for option, name in (("--can-log", "f.mf4"), ("--trace", "t.mf4")):
        out = tmp_path / name
        rc = main(["simulate", "upshifts-2-5", "--duration", "0.2", option, str(out)])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2
        assert len(err) == 1 and "mhev-hil[mdf]" in err[0] and name in err[0], err
        assert not out.exists()
    # the stand-alone ECU: refused before its bus is opened
    rc = main(
        ["ecu", "-i", "virtual", "-c", "mdf-no-asammdf", "--can-log", str(tmp_path / "e.mf4")]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "asammdf" in err[0]


def test_trace_and_frame_log_must_differ(tmp_path, capsys):
    f = str(tmp_path / "same.mf4")
    assert (
        main(["simulate", "upshifts-2-5", "--duration", "0.2", "--trace", f, "--can-log", f]) == 2
    )
    assert "same file" in capsys.readouterr().err


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf", ".mf4"])
def test_corrupt_and_truncated_logs_are_one_line(tmp_path, suffix):
    from hil.errors import ConfigError

    good = tmp_path / f"good{suffix}"
    _run(tmp_path, duration_s=0.5, can_log_path=str(good))
    n = len(read_frames(good))
    data = good.read_bytes()
    cut = tmp_path / f"cut{suffix}"
    half = len(data) // 2
    while data[half - 1 : half] == b"\n":  # a cut inside a line (or a record)
        half += 1
    cut.write_bytes(data[:half])
    with pytest.raises(ConfigError, match="cut") as e1:
        read_frames(cut)
    junk = tmp_path / f"junk{suffix}"
    junk.write_bytes(bytes(range(256)) * 20)
    with pytest.raises(ConfigError, match="junk") as e2:
        read_frames(junk)
    for e in (e1, e2):
        assert "\n" not in str(e.value)
    assert n > 100


def test_stand_alone_nodes_write_mf4_logs_and_traces(tmp_path, capsys):
    """`hil ecu` and `hil plant` (wall clock, virtual bus): MF4 frame log and trace."""
    import json

    ecu_log = tmp_path / "ecu.mf4"
    argv = ["ecu", "-i", "virtual", "-c", "mdf-alone", "--duration", "0.5", "--speed", "10"]
    assert main([*argv, "--can-log", str(ecu_log), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    frames = read_frames(ecu_log)
    assert len(frames) == sum(summary["sent"].values()) > 0
    assert all(m.timestamp > 1e9 for m in frames)  # wall clock: Unix times kept
    with asammdf.MDF(str(ecu_log)) as mdf:
        from hil.io.mdf import header_properties

        assert header_properties(mdf)["node"] == "ecu"
    p_log, p_trace = tmp_path / "plant.mf4", tmp_path / "plant_trace.mf4"
    argv = ["plant", "upshifts-2-5", "-i", "virtual", "-c", "mdf-alone-2", "--speed", "10"]
    rc = main([*argv, "--duration", "0.5", "--can-log", str(p_log), "--trace", str(p_trace)])
    assert rc == 0
    capsys.readouterr()
    tr = read_trace(p_trace)
    assert len(tr.time_s) == 50 and tr.metadata["node"] == "plant"
    assert len(read_frames(p_log)) > 100


def test_reading_mf4_without_asammdf_is_one_line(tmp_path, monkeypatch, capsys):
    """hil replay and hil compare of an .mf4 without the extra: one line naming it."""
    log = tmp_path / "run.mf4"
    _run(tmp_path, duration_s=0.2, can_log_path=str(log))
    monkeypatch.setitem(sys.modules, "asammdf", None)
    for argv in (
        ["replay", str(log), "--virtual-clock"],
        ["compare", str(log), str(log)],
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "mhev-hil[mdf]" in err[0], err


def test_trace_row_fields_are_the_spec_columns():
    """One column definition: TraceRow's fields are TRACE_SPEC's names, each with a unit."""
    from hil.io.trace import TRACE_COLUMNS, TRACE_SPEC, TRACE_UNITS, TraceRow

    assert TraceRow._fields == tuple(c.name for c in TRACE_SPEC) == TRACE_COLUMNS
    assert set(TRACE_UNITS) == set(TRACE_COLUMNS)
