"""hil.Bench: stimuli at the tick applied and in the trace, overrides on the wire only, names
and values checked before anything is sent, BenchTimeout, cleanup, repeatable runs."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import uuid
from pathlib import Path

import can
import numpy as np
import pytest

import dbc
import hil
from hil.bench import BenchAssertionError, BenchTimeout, QuantityError
from hil.errors import ConfigError
from hil.faults.specs import FaultSpecError

DT = 1e-3


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _stimulate(b: hil.Bench) -> dict[str, hil.Stimulus]:
    """One of each stimulus kind, a few ticks apart."""
    b.run_for(0.2)
    ev = {"set": b.set("accel_pedal_pct", 40)}
    b.run_for(0.05)
    ev["ramp"] = b.ramp("brake_pedal_pct", 20, over_s=0.1)
    b.run_for(0.15)
    ev["set_grade"] = b.set("road_grade_pct", 5)
    b.run_for(0.01)
    ev["inject"] = b.inject("crc:VCU_Vehicle@0-0.1")
    b.run_for(0.4)
    ev["override"] = b.override("vehicle_speed_kmh", 80)
    b.run_for(0.1)
    ev["release"] = b.release("vehicle_speed_kmh")
    b.run_for(0.3)
    return ev


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("stimuli")
    with hil.Bench(initial_speed_kmh=25, initial_gear=2, evidence_dir=d) as b:
        events = _stimulate(b)
    return b, events, _rows(d / "trace.csv")


def test_every_stimulus_in_the_trace_at_the_tick_applied(run):
    b, ev, rows = run
    assert len(rows) == len(b.history("time_s")) == round(b.t_s / DT)
    for kind, e in ev.items():
        row = rows[e.tick]
        assert e.text() in row["event"], (kind, row["event"])
        assert float(row["time_s"]) == pytest.approx(e.t_s, abs=1e-9)
        assert rows[e.tick - 1]["event"] == "" and rows[e.tick + 1]["event"] == ""
    # the values take effect in that row, not before
    k = ev["set"].tick
    assert float(rows[k]["accel_pedal_pct"]) == 40.0
    assert float(rows[k - 1]["accel_pedal_pct"]) == 0.0
    k = ev["ramp"].tick  # one tick of a 0.1 s ramp 0 -> 20 %
    assert float(rows[k]["brake_pedal_pct"]) == pytest.approx(20 * DT / 0.1, rel=1e-6)
    assert float(rows[k - 1]["brake_pedal_pct"]) == 0.0
    assert float(rows[k + 99]["brake_pedal_pct"]) == pytest.approx(20.0)
    k = ev["set_grade"].tick
    assert float(rows[k]["road_grade_pct"]) == pytest.approx(5.0, rel=1e-6)
    assert float(rows[k - 1]["road_grade_pct"]) == 0.0
    # the events are in the summary too
    assert [e["kind"] for e in b.summary["bench"]["events"]] == [
        "set",
        "ramp",
        "set",
        "inject",
        "override",
        "release",
    ]


def test_override_and_release_on_the_wire_at_their_ticks(run):
    b, ev, _ = run
    t_on, t_off = ev["override"].t_s, ev["release"].t_s
    vcu = [f for f in b.frames("VCU_Vehicle") if f.error is None]
    during = [f for f in vcu if t_on <= f.t_s < t_off]
    before = [f for f in vcu if f.t_s < t_on]
    after = [f for f in vcu if f.t_s >= t_off]
    assert len(during) >= 4
    assert all(f["VCU_VehicleSpeed_kmh"] == pytest.approx(80.0) for f in during)
    assert all(f["VCU_VehicleSpeed_kmh"] < 40.0 for f in before + after)


def test_injected_fault_starts_at_the_tick_applied(run):
    b, ev, _ = run
    (fault,) = b.summary["faults"]
    assert fault["start_s"] == pytest.approx(ev["inject"].t_s, abs=1e-9)
    assert fault["end_s"] == pytest.approx(ev["inject"].t_s + 0.1, abs=1e-6)
    assert ev["inject"].t_s <= fault["first_hit_s"] < ev["inject"].t_s + 0.02 + 1e-9
    assert fault["ecu_fault"] == "E2E_CRC" and fault["outcome"] == "recovered"
    window = [f for f in b.frames("VCU_Vehicle") if ev["inject"].t_s <= f.t_s < fault["end_s"]]
    reasons = {dbc.Parser("MCU").parse(f.raw).reason for f in window}
    assert len(window) == 5 and reasons == {dbc.RejectReason.CRC_MISMATCH}


def test_an_override_shows_on_the_wire_but_not_in_the_plant_state():
    with hil.Bench(initial_speed_kmh=25, initial_gear=2) as b:
        b.set("accel_pedal_pct", 30)
        b.run_for(0.1)
        b.override("vehicle_speed_kmh", 80)
        b.override("accel_pedal_pct", 90)
        b.run_for(0.1)
        assert b.wire("vehicle_speed_kmh") == pytest.approx(80.0)
        assert b.wire("accel_pedal_pct") == pytest.approx(90.0, abs=0.4)  # 0.4 % resolution
        assert 20.0 < b.read("vehicle_speed_kmh") < 30.0  # the plant's own speed
        assert b.read("accel_pedal_pct") == 30.0  # the driver's pedal is untouched
        speed = b.history("vehicle_speed_kmh")
        assert speed.max() < 30.0
        # the controller under test received the overridden value
        assert b.ecu.latest[dbc.VcuVehicle].vehicle_speed_kmh == pytest.approx(80.0)


@pytest.mark.parametrize(
    "call, message",
    [
        (
            lambda b: b.set("accel_pedal", 10),
            "unknown quantity 'accel_pedal'; did you mean accel_pedal_pct",
        ),
        (
            lambda b: b.set("accel_pedal_pct", 120),
            "accel_pedal_pct = 120 % outside its range 0..100 %",
        ),
        (lambda b: b.set("gear_request", 2.5), "gear_request = 2.5 must be an integer"),
        (lambda b: b.set("accel_pedal_pct", "lots"), "accel_pedal_pct = 'lots' is not a number"),
        (
            lambda b: b.set("torque_cmd_nm", 5),
            "torque_cmd_nm is received from the controller under test",
        ),
        (lambda b: b.set("vehicle_speed_kmh", 5), "use override('vehicle_speed_kmh', value)"),
        (lambda b: b.set("gear", 3), "gear is a plant state (read only)"),
        (lambda b: b.override("torque_cmd_nm", 5), "torque_cmd_nm is received from the controller"),
        (
            lambda b: b.override("vehicle_speed_kmh", 400),
            "vehicle_speed_kmh = 400 km/h outside its range 0..250 km/h",
        ),
        (lambda b: b.override("gear_selected", 9), "gear_selected = 9 is not a Gear"),
        (lambda b: b.override("gear_request", 3), "gear_request is not on the wire"),
        (lambda b: b.override("vehicle_sped_kmh", 3), "did you mean vehicle_speed_kmh"),
        (lambda b: b.release("vehicle_speed_kmh"), "release: vehicle_speed_kmh is not overridden"),
        (lambda b: b.ramp("brake_pedal_pct", 10, over_s=0), "over_s = 0 must be > 0 s"),
        (lambda b: b.read("engine_sped_rpm"), "did you mean engine_speed_rpm"),
        (lambda b: b.history("vehicle_speed"), "did you mean vehicle_speed_kmh"),
        (
            lambda b: b.frames("VCU_Vehicel"),
            "unknown message 'VCU_Vehicel'; did you mean VCU_Vehicle",
        ),
        (lambda b: b.read("VCU_Vehicle.Speed"), "VCU_Vehicle has no signal 'Speed'"),
    ],
)
def test_bad_names_and_values_are_refused_before_anything_is_sent(call, message):
    with hil.Bench(initial_speed_kmh=25, initial_gear=2) as b:
        b.run_for(0.05)
        sent = dict(b.plant.sent)
        with pytest.raises(QuantityError) as info:
            call(b)
        assert message in str(info.value)
        assert "\n" not in str(info.value)
        assert b.events == [] and b.plant.wire_overrides == {}
        b.run_for(0.02)  # nothing pending either: the next ticks run as before
        assert b.plant.wire_overrides == {}
        assert sum(b.plant.sent.values()) > sum(sent.values())


def test_a_bad_fault_spec_is_refused_with_the_fault_message():
    with hil.Bench() as b, pytest.raises(FaultSpecError, match="unknown fault kind 'crcx'"):
        b.inject("crcx:VCU_Vehicle")
    assert b.events == []


def test_bench_timeout_names_the_predicate_and_the_last_values():
    with hil.Bench(initial_speed_kmh=25, initial_gear=2) as b:
        b.run_for(0.1)
        with pytest.raises(BenchTimeout) as info:
            b.run_until(
                lambda b: b.read("vehicle_speed_kmh") > 200 and b.read("gear") == 5,
                timeout_s=0.25,
            )
    e = info.value
    assert e.predicate == 'lambda b: b.read("vehicle_speed_kmh") > 200 and b.read("gear") == 5'
    assert e.timeout_s == 0.25
    assert e.started_s == pytest.approx(0.1) and e.ended_s == pytest.approx(0.35)
    assert list(e.last_values) == ["vehicle_speed_kmh"]  # `and` stopped at the first term
    assert 20.0 < e.last_values["vehicle_speed_kmh"] < 30.0
    text = str(e)
    assert text.startswith('run_until(lambda b: b.read("vehicle_speed_kmh") > 200')
    assert "still false after 0.25 s (t = 0.100 .. 0.350 s)" in text
    assert "last values: vehicle_speed_kmh=2" in text
    with hil.Bench() as b, pytest.raises(BenchTimeout, match=r"run_until\(stopped\)"):
        b.run_until(lambda b: b.read("gear") == 4, timeout_s=0.01, what="stopped")


def test_run_until_returns_the_time_the_predicate_first_held():
    with hil.Bench(initial_speed_kmh=25, initial_gear=2) as b:
        b.set("gear_request", 3)
        t = b.run_until(lambda b: b.read("gear_target") == 3, timeout_s=1.0)
        gt = b.history("gear_target")
        times = b.history("time_s")
        first = times[np.argmax(gt == 3)]
        assert t == pytest.approx(first) and b.t_s == pytest.approx(t)
        assert b.run_until(lambda b: b.read("gear_target") == 3, timeout_s=1.0) == t


def test_assertion_helpers_fail_with_when_and_what():
    with hil.Bench(initial_speed_kmh=25, initial_gear=2) as b:
        b.set("accel_pedal_pct", 60)
        lo, hi = b.stays_within("gear", 2, 2, for_s=0.2)
        assert lo == hi == 2
        with pytest.raises(
            BenchAssertionError,
            match=r"vehicle_speed_kmh = 25\.\d+ at t = 0\.\d+ s, outside \[-inf, 25\]",
        ):
            b.stays_within("vehicle_speed_kmh", hi=25.0, for_s=1.0)
        b.check_within("gear", 2, 2, start_s=0.0)
        with pytest.raises(BenchAssertionError, match="outside"):
            b.check_within("vehicle_speed_kmh", 0, 25.0)
        ev = b.inject("crc:VCU_Vehicle@0-0.2")
        with pytest.raises(BenchAssertionError) as info:
            b.reacts_within(lambda b: b.read("mcu_safe_state") == 1, 0.005, after=ev)
        msg = str(info.value)
        assert (
            'no reaction lambda b: b.read("mcu_safe_state") == 1 within 5 ms of inject crc:VCU_Vehicle'
            in msg
        )
        assert msg.endswith("last values: mcu_safe_state=0")
        dt = b.reacts_within(lambda b: b.read("mcu_safe_state") == 1, 0.1, after=ev)
        assert 0.005 < dt <= 0.051


def test_virtual_clock_runs_are_bit_identical(tmp_path):
    traces, summaries = [], []
    for i in range(2):
        d = tmp_path / str(i)
        with hil.Bench(initial_speed_kmh=25, initial_gear=2, evidence_dir=d, seed=3) as b:
            _stimulate(b)
            b.set("gear_request", 3)
            b.inject("drop:plant@0-0.05,p=0.3")  # seeded random choices
            b.run_for(0.5)
        traces.append((d / "trace.csv").read_bytes())
        s = json.loads((d / "summary.json").read_text())
        for k in ("wall_time_s", "plant_cpu_share"):
            s.pop(k)
        s["bench"].pop("evidence")
        summaries.append(s)
    assert len(traces[0]) > 100_000
    assert traces[0] == traces[1]
    assert summaries[0] == summaries[1]


def test_cleanup_on_a_failure_or_an_interrupt(tmp_path):
    for exc in (AssertionError("boom"), KeyboardInterrupt()):
        d = tmp_path / type(exc).__name__
        with pytest.raises(type(exc)), hil.Bench(evidence_dir=d) as b:
            b.set("accel_pedal_pct", 10)
            b.run_for(0.3)
            raise exc
        assert all(getattr(bus, "_is_shutdown", True) for bus in b.loop._buses)
        rows = _rows(d / "trace.csv")
        assert len(rows) == 300 and rows[0]["event"] == "set accel_pedal_pct=10"
        with can.ASCReader(str(d / "frames.asc")) as reader:
            frames = list(reader)
        assert len(frames) == b.store.count > 100
        summary = json.loads((d / "summary.json").read_text())
        assert summary["duration_s"] == pytest.approx(0.3)


def test_external_controller_on_a_python_can_bus():
    """The bench against a peer on a virtual channel (wall clock: no timing asserted)."""
    channel = f"bench-{uuid.uuid4().hex}-x"
    peer = can.Bus(interface="virtual", channel=channel)
    try:
        ctl = hil.ExternalBus(interface="virtual", channel=channel)
        with hil.Bench(controller=ctl, speed=20.0) as b:
            assert b.clock == "wall" and b.ecu is None
            b.override("soc_pct", 12.5)
            b.run_for(0.1)
            status = dbc.Packer("MCU").pack(
                dbc.McuStatus(
                    fault_word=0,
                    active_fault=dbc.McuFault.NONE,
                    torque_avail_nm=0.0,
                    fill_active=False,
                    anti_jerk_active=False,
                    safe_state=True,
                )
            )
            peer.send(status)
            b.run_for(0.05)
            assert b.read("mcu_safe_state") == 1
            assert [f.direction for f in b.frames("MCU_Status")] == ["received"]
        got = []
        while (m := peer.recv(0.0)) is not None:
            got.append(m)
        soc = [
            dbc.load_contract().database.decode_message(m.arbitration_id, m.data)["BMS_SOC_pct"]
            for m in got
            if m.arbitration_id == dbc.load_contract().message("BMS_Status").frame_id
        ]
        assert soc and all(v == pytest.approx(12.5) for v in soc)
        assert len(b.frames("BMS_Status")) == len(soc)
    finally:
        peer.shutdown()


def test_a_bus_that_cannot_be_opened_is_a_bus_unavailable_error():
    with pytest.raises(hil.BusUnavailable, match="cannot open bus interface=socketcan"):
        hil.Bench(controller=hil.ExternalBus(interface="socketcan", channel="nosuch0")).start()
    with pytest.raises(ConfigError, match="use clock='wall'"):
        hil.Bench(controller=hil.ExternalBus(interface="virtual"), clock="virtual")


def test_import_hil_stays_light_and_exports_the_bench():
    out = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys, hil; print(sorted(m for m in sys.modules if m.startswith(('hil.', 'numpy', 'can'))))",
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.strip() == "[]"
    for name in ("Bench", "BenchTimeout", "BenchAssertionError", "ExternalBus", "Emulator"):
        assert name in hil.__all__
        assert getattr(hil, name) is getattr(hil.bench, name)


def test_a_mapping_file_keeps_the_vocabulary():
    """Behind a mapping (the ACME e-drive example: vehicle speed in m/s on VCM_VehData), the
    quantity names stay the same and an override is converted like the plant's own value."""
    from dbc.mapped.format import example_paths

    channel = f"bench-{uuid.uuid4().hex}-m"
    peer = can.Bus(interface="virtual", channel=channel)
    try:
        mapping = example_paths()[0]
        ctl = hil.ExternalBus(interface="virtual", channel=channel, mapping=mapping)
        with hil.Bench(controller=ctl, speed=20.0, initial_speed_kmh=30, initial_gear=3) as b:
            b.run_for(0.05)
            assert b.wire("vehicle_speed_kmh") == pytest.approx(
                b.read("vehicle_speed_kmh"), abs=0.1
            )
            b.override("vehicle_speed_kmh", 80)
            b.run_for(0.05)
            assert b.wire("vehicle_speed_kmh") == pytest.approx(80.0, abs=0.1)
            assert b.read("vehicle_speed_kmh") < 35.0
            kmh = b.frames("VCM_VehData")[-1].signals
            assert any(v == pytest.approx(80 / 3.6, abs=0.01) for v in kmh.values())
            with pytest.raises(QuantityError, match="did you mean VCM_VehData"):
                b.frames("VCM_VehDat")
            with pytest.raises(ConfigError, match="not a mapping"):
                b.inject("crc:VCU_Vehicle")
    finally:
        peer.shutdown()


def test_a_set_takes_over_from_a_scenario():
    """A profile scenario's table and a drive cycle's driver both give way to set()."""
    with hil.Bench(scenario="upshifts-2-5") as b:
        b.run_for(0.5)
        assert b.read("accel_pedal_pct") == pytest.approx(60.0)
        b.set("accel_pedal_pct", 10)
        b.run_for(0.5)  # past several 10 ms driver updates
        assert set(b.history("accel_pedal_pct")[500:]) == {10.0}
    with hil.Bench(scenario="nedc") as b:
        b.set("brake_pedal_pct", 35)
        b.set("soc_pct", 42)
        b.run_for(0.1)
        assert set(b.history("brake_pedal_pct")) == {35.0}
        assert b.read("soc_pct") == pytest.approx(42.0, abs=0.01)
    assert b.summary["soc_start_pct"] == pytest.approx(42.0)
    assert b.summary["scenario"] == "nedc"


def test_the_injector_takes_faults_while_running_but_not_in_the_past():
    from hil.faults.injector import FaultInjector, FaultSpec

    inj = FaultInjector([FaultSpec("drop", "plant", 0.5, 0.6)])
    inj.advance(0.3)
    inj.add(FaultSpec("crc", "VCU_Vehicle", 0.3, 0.4))
    inj.add(FaultSpec("dlc", "VCU_Vehicle", 0.35, 0.4))
    assert [f.spec.kind for f in inj._order] == ["crc", "dlc", "drop"]
    with pytest.raises(FaultSpecError, match=r"starts at 0.1 s, before the bus time 0.3 s"):
        inj.add(FaultSpec("crc", "VCU_Vehicle", 0.1, 0.2))
    assert [r["spec"] for r in inj.report()] == [
        "drop:plant@0.5-0.6",
        "crc:VCU_Vehicle@0.3-0.4",
        "dlc:VCU_Vehicle@0.35-0.4",
    ]
