"""Telemetry: a snapshot sent over UDP on 127.0.0.1 decodes to every field, with the values
the nodes hold; non-blocking sends drop and count; the closed loop and node processes
publish through the seam they are given."""

from __future__ import annotations

import dataclasses
import json
import socket
from typing import Any

import pytest

import dbc
import hil
from hil.errors import ConfigError
from hil.io.trace import TRACE_COLUMNS
from hil.live.address import Address, parse_address
from hil.live.telemetry import NodeTelemetry, TelemetryPublisher
from hil.run.closed_loop import RunConfig, run_closed_loop


def _receiver() -> socket.socket:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    # the test reads after the run: room for every snapshot (a live reader keeps up)
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(5.0)
    return rx


def _drain(rx: socket.socket) -> list[dict[str, Any]]:
    out = []
    rx.settimeout(0.5)
    try:
        while True:
            out.append(json.loads(rx.recv(65536)))
    except TimeoutError:
        pass
    return out


def _telemetry(rx: socket.socket, rate_hz: float = 20.0) -> NodeTelemetry:
    addr = Address(host="127.0.0.1", port=rx.getsockname()[1])
    return NodeTelemetry(TelemetryPublisher(addr, rate_hz=rate_hz, wall=False), "bench")


def test_round_trip_decodes_every_field():
    rx = _receiver()
    tel = _telemetry(rx)
    with hil.Bench(initial_speed_kmh=30, initial_gear=2) as bench:
        bench.set("accel_pedal_pct", 30)
        for _ in range(1500):
            bench.step()
            tel.after_tick(bench.t_s, bench.plant, bench.ecu, bench.loop.clock)
        tel.after_tick(bench.t_s, bench.plant, bench.ecu, bench.loop.clock, force=True)
        row = dict(zip(bench.rows.columns, bench.rows.last()))
        sent_records = bench.plant.records()
        ecu_out = bench.ecu.outputs
        contract = dbc.load_contract()
    snaps = _drain(rx)
    tel.close()
    rx.close()
    # 1.5 s of simulated time at 20 Hz: a snapshot at 0.001, 0.051, ... 1.451 s, and the forced
    assert len(snaps) == 31
    times = [s["timestamp"] for s in snaps[:-1]]
    assert times == pytest.approx([0.001 + 0.05 * i for i in range(30)], abs=1e-9)
    assert [s["seq"] for s in snaps] == list(range(1, 32))
    last = snaps[-1]
    assert last["timestamp"] == pytest.approx(1.5)
    assert last["source"] == "bench" and last["clock"] == "virtual" and last["tick"] == 1500
    assert last["telemetry"] == {"sent": 30, "dropped": 0, "errors": 0}
    assert [i for i, s in enumerate(snaps) if "units" in s["plant"]] == [0, 20]
    assert set(last["lateness_ms"]) == {"p50", "p99", "max", "missed", "n"}
    plant = last["plant"]
    # the units (constant) come with the first snapshot and every UNITS_EVERY-th after it
    first = snaps[0]
    assert "units" not in plant and "units" not in snaps[1]["ecu"]
    plant_units, ecu_units = first["plant"]["units"], first["ecu"]["units"]
    # every trace column, with the value of the bench's last row and its unit
    assert list(plant["state"]) == list(TRACE_COLUMNS)
    for c in TRACE_COLUMNS:
        v = row[c]
        if v is None or v != v:  # no value yet, NaN: JSON null
            assert plant["state"][c] is None, c
        else:
            assert plant["state"][c] == pytest.approx(v, rel=1e-12, abs=1e-12), c
    assert list(first["plant"]["state_units"]) == list(TRACE_COLUMNS)
    assert first["plant"]["state_units"]["vehicle_speed_kmh"] == "km/h"
    # every field of every message the plant sends, its unit from the DBC
    for msg, rec in sent_records.items():
        fields = [f.name for f in dataclasses.fields(rec)]
        assert list(plant["signals"][msg]) == fields, msg
        assert set(plant_units[msg]) == set(fields)
        for f in fields:
            assert plant["signals"][msg][f] == pytest.approx(float(getattr(rec, f))), (msg, f)
        m = plant["messages"][msg]
        assert m["cycle_ms"] == pytest.approx(contract.cycle_time_s(msg) * 1e3)
        assert m["dir"] == "tx"
        assert m["period_ms"] == pytest.approx(m["cycle_ms"], rel=0.05), msg
    assert plant_units["VCU_Vehicle"]["vehicle_speed_kmh"] == "km/h"
    assert plant_units["INV_Motor"]["motor_speed_rpm"] == "rpm"
    # what the plant received from the ECU: valid records, their age, their rates
    assert plant["messages"]["MCU_TorqueCmd"]["dir"] == "rx"
    assert plant["messages"]["MCU_TorqueCmd"]["period_ms"] == pytest.approx(10.0, rel=0.05)
    assert 0.0 <= plant["age_s"]["MCU_TorqueCmd"] <= 0.011
    assert set(plant["node"]) >= {"inverter_state", "mcu_mode", "mcu_fault_word", "overrides"}
    assert set(plant["watchdog"]) == {"tripped", "trips", "rejects", "implausible", "applied_nm"}
    assert plant["watchdog"]["tripped"] == 0
    assert set(plant["rejects"]) == {r.value for r in dbc.parser.RejectReason}
    assert sum(plant["rejects"].values()) == 0
    ecu = last["ecu"]
    assert ecu["node"]["mode"] == int(ecu_out.mode)
    assert ecu["node"]["mode_name"] == dbc.McuMode(int(ecu_out.mode)).name
    assert ecu["node"]["fault_word"] == ecu_out.fault_word
    assert ecu["node"]["safe_state"] == int(ecu_out.safe_state)
    assert ecu["signals"]["MCU_TorqueCmd"]["torque_nm"] == pytest.approx(ecu_out.torque_cmd_nm)
    assert ecu_units["MCU_TorqueCmd"]["torque_nm"] == "Nm"
    assert set(ecu["signals"]) >= set(sent_records)  # the ECU received every plant message
    for msg in sent_records:  # what the ECU accepted, at the plant's cycle
        m = ecu["messages"][msg]
        assert m["dir"] == "rx" and m["period_ms"] == pytest.approx(m["cycle_ms"], rel=0.05)


def test_full_socket_drops_and_counts(tmp_path):
    """A receiver that does not read: the sends never block, the excess is dropped and
    counted (a Unix datagram socket pushes back once its queue is full; UDP on loopback
    would lose them in the receiver's queue, unseen by the sender)."""
    path = str(tmp_path / "rx.sock")
    rx = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    rx.bind(path)
    pub = TelemetryPublisher(Address(path=path), wall=False)
    results = [pub.send({"timestamp": float(i), "pad": "x" * 3000}) for i in range(500)]
    assert pub.dropped > 0 and pub.errors == 0
    assert pub.sent + pub.dropped == 500 and results.count(True) == pub.sent
    assert results[: pub.sent] == [True] * pub.sent  # the queue filled, then every one dropped
    rx.settimeout(1.0)
    first = json.loads(rx.recv(65536))
    assert first["timestamp"] == 0.0 and first["telemetry"]["dropped"] == 0
    rx.close()
    pub.close()


def test_closed_loop_publishes_through_its_seam():
    rx = _receiver()
    tel = _telemetry(rx, rate_hz=10.0)
    cfg = RunConfig(
        vehicle=hil.bench.bench.vehicle_or_fail("reference"),
        scenario=hil.bench.bench.scenario_or_fail("upshifts-2-5"),
        duration_s=1.0,
        publisher=tel,
    )
    run_closed_loop(cfg)
    snaps = _drain(rx)
    tel.close()
    rx.close()
    assert len(snaps) == 10
    assert {"plant", "ecu"} <= set(snaps[-1])
    assert snaps[-1]["timestamp"] == pytest.approx(0.901)


@pytest.mark.parametrize(
    ("text", "why"),
    [
        ("127.0.0.1:9000", "expected udp://"),
        ("udp://127.0.0.1", "port"),
        ("udp://bench.local:9000", "numeric IP"),
        ("tcp://127.0.0.1:9000", "expected udp://"),
    ],
)
def test_bad_addresses_are_one_line(text, why):
    with pytest.raises(ConfigError, match=why):
        parse_address(text, "--telemetry")


def test_non_loopback_only_when_given_and_warned():
    assert parse_address("udp://127.0.0.1:9000", "--telemetry").warning("x") is None
    a = parse_address("udp://192.0.2.5:9000", "--telemetry")
    assert "not a loopback address" in (a.warning("--telemetry") or "")
