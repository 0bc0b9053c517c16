"""Bench safety for a real ECU: transmit guard, listen-only, torque limits, a clean stop."""

from __future__ import annotations

import csv
import os
import signal
import uuid

import can
import pytest

import dbc
from dbc.mapped.quantities import Direction
from hil.bus.mapped import TxGuard
from hil.cli._common import watchdog_or_fail
from hil.cli.main import build_parser, main
from hil.env.scenarios import get_scenario
from hil.errors import ForeignFrameError
from hil.restbus.inverter import WatchdogParams
from hil.restbus.plantnode import PlantNode, PlantNodeConfig
from hil.run.standalone import run_plant_process
from plant.vehicle import load_vehicle

VEHICLE = load_vehicle("reference")
SCENARIO = get_scenario("upshifts-2-5")
CONTRACT_PLANT_IDS = {
    (0x100, False),
    (0x110, False),
    (0x120, False),
    (0x130, False),
    (0x200, False),
}


def _channel() -> str:
    return f"safety-{uuid.uuid4().hex}"


def _drain(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (m := bus.recv(0.0)) is not None:
        out.append(m)
    return out


class _Recorder:
    def __init__(self) -> None:
        self.sent: list[can.Message] = []

    def send(self, msg, timeout=None):
        self.sent.append(msg)


# -- the transmit guard ----------------------------------------------------------------
def test_guard_passes_owned_and_refuses_foreign_ids():
    inner = _Recorder()
    guard = TxGuard(inner, {(0x100, False), (0x18FF3C40, True)})
    guard.send(can.Message(arbitration_id=0x100, is_extended_id=False, data=bytes(8)))
    guard.send(can.Message(arbitration_id=0x18FF3C40, is_extended_id=True, data=bytes(8)))
    for foreign in (
        can.Message(arbitration_id=0x0A0, is_extended_id=False, data=bytes(8)),
        can.Message(arbitration_id=0x100, is_extended_id=True, data=bytes(8)),
        can.Message(arbitration_id=0x100, is_extended_id=False, is_remote_frame=True),
    ):
        with pytest.raises(ForeignFrameError, match="refusing to send"):
            guard.send(foreign)
    assert [m.arbitration_id for m in inner.sent] == [0x100, 0x18FF3C40]
    assert guard.refused == 3


def test_guard_in_listen_only_refuses_everything():
    inner = _Recorder()
    guard = TxGuard(inner, CONTRACT_PLANT_IDS, listen_only=True)
    with pytest.raises(ForeignFrameError, match="listen-only"):
        guard.send(can.Message(arbitration_id=0x100, is_extended_id=False, data=bytes(8)))
    assert inner.sent == []


def test_plant_owns_exactly_its_contract_or_mapping_ids(example_mapping):
    bus = can.Bus(interface="virtual", channel=_channel())
    try:
        assert PlantNode(VEHICLE, SCENARIO, bus).bus.owned == CONTRACT_PLANT_IDS
        mapped = PlantNode(VEHICLE, SCENARIO, bus, config=PlantNodeConfig(mapping=example_mapping))
        assert mapped.bus.owned == example_mapping.frame_keys(Direction.TX)
        assert (0x1A0, False) not in mapped.bus.owned  # the ECU's torque request
    finally:
        bus.shutdown()


def test_a_foreign_frame_never_reaches_the_bus(monkeypatch):
    """Whatever builds a frame with the ECU's ID (a bug, a bad mapping), the guard stops the
    run before the frame is on the bus."""
    ch = _channel()
    bus, watch = can.Bus(interface="virtual", channel=ch), can.Bus(interface="virtual", channel=ch)
    try:
        node = PlantNode(VEHICLE, SCENARIO, bus)
        for _ in range(20):
            node.tick()
        assert len(_drain(watch)) > 0
        monkeypatch.setattr(
            node,
            "_pack",
            lambda name, t: dbc.Packer("MCU").pack(
                dbc.TorqueCmd(torque_nm=50.0, enable=True, mode=dbc.McuMode.BOOST)
            ),
        )
        with pytest.raises(ForeignFrameError, match="refusing to send 0x0A0"):
            for _ in range(20):
                node.tick()
        assert _drain(watch) == []
    finally:
        bus.shutdown()
        watch.shutdown()


# -- torque plausibility and rate limit ------------------------------------------------
def test_torque_limit_and_rate_limit_on_the_plant_side():
    """Commands of +-50 Nm against a 20 Nm limit and 1000 Nm/s: the applied torque never
    exceeds 20 Nm, moves at most 1 Nm per 1 ms tick, reaches the limit, and every command
    beyond it is counted as implausible."""
    wp = WatchdogParams(torque_limit_nm=20.0, rate_limit_nm_s=1000.0)
    node = PlantNode(VEHICLE, SCENARIO, None, config=PlantNodeConfig(watchdog=wp))
    mcu = dbc.Packer("MCU")
    applied = [0.0]
    for k in range(200):
        if k % 10 == 0:
            torque = 50.0 if k < 100 else -50.0
            node.receive(
                mcu.pack(dbc.TorqueCmd(torque_nm=torque, enable=True, mode=dbc.McuMode.DAMPING))
            )
        node.tick()
        applied.append(node.watchdog.applied_nm)
    assert max(abs(a) for a in applied) <= 20.0 + 1e-9
    assert max(abs(b - a) for a, b in zip(applied, applied[1:])) <= 1.0 + 1e-9
    assert applied[99] == pytest.approx(20.0) and applied[-1] == pytest.approx(-20.0)
    assert node.watchdog.implausible == 20


def test_torque_flags_reach_the_watchdog(capsys):
    args = build_parser().parse_args(["plant", "--torque-limit", "20", "--torque-rate", "1000"])
    assert watchdog_or_fail(args) == WatchdogParams(torque_limit_nm=20.0, rate_limit_nm_s=1000.0)
    defaults = watchdog_or_fail(build_parser().parse_args(["plant"]))
    assert defaults == WatchdogParams()
    assert main(["plant", "--torque-limit", "5000", "-i", "virtual", "-c", _channel()]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "torque_limit_nm outside 0..1000 Nm" in err[0]


# -- listen-only -----------------------------------------------------------------------
def test_listen_only_sends_nothing_and_reports_what_the_ecu_sends(capsys):
    ch = _channel()
    plant_bus, ecu, watch = (can.Bus(interface="virtual", channel=ch) for _ in range(3))
    mcu = dbc.Packer("MCU")
    for _ in range(20):
        ecu.send(mcu.pack(dbc.TorqueCmd(torque_nm=5.0, enable=True, mode=dbc.McuMode.STANDBY)))
    bad = mcu.pack(dbc.TorqueCmd(torque_nm=5.0, enable=True, mode=dbc.McuMode.STANDBY))
    bad.data[0] ^= 0xFF
    ecu.send(bad)
    # someone else already sends an ID the bench would send
    ecu.send(
        dbc.Packer("EMS").pack(
            dbc.EmsEngine(
                engine_speed_rpm=800.0,
                ice_torque_nm=0.0,
                throttle_pct=0.0,
                idle_active=True,
                fuel_cut=False,
            )
        )
    )
    args = build_parser().parse_args(
        ["plant", "--listen-only", "--duration", "0.05", "--speed", "5", "-i", "virtual", "-c", ch]
    )
    try:
        summary = run_plant_process(plant_bus, VEHICLE, SCENARIO, args)
        assert summary["listen_only"] is True
        assert summary["frames"]["plant_sent"] == {}
        assert len(_drain(watch)) == 22  # the ECU's frames only
    finally:
        ecu.shutdown()
        watch.shutdown()
    rep = {e["id"]: e for e in summary["rx_report"]["ids"]}
    cmd = rep["0x0A0"]
    assert (cmd["message"], cmd["sender"], cmd["frames"]) == ("MCU_TorqueCmd", "MCU", 21)
    assert cmd["accepted"] == 20 and cmd["rejected"] == {"crc_mismatch": 1}
    assert cmd["last"]["MCU_TorqueCmd_Nm"] == pytest.approx(5.0)
    assert cmd["last"]["MCU_Mode"] == "STANDBY"
    assert any(
        "0x100 EMS_Engine is sent by another node" in w for w in summary["rx_report"]["warnings"]
    )
    err = capsys.readouterr().err
    assert "hil plant --listen-only: received 22 frame(s) on 2 identifier(s)" in err


def test_listen_only_on_a_mapped_matrix(example_mapping):
    from dbc.mapped.codec import MappedPacker

    ch = _channel()
    plant_bus, ecu = (
        can.Bus(interface="virtual", channel=ch),
        can.Bus(interface="virtual", channel=ch),
    )
    edu = MappedPacker(example_mapping, Direction.RX)
    for _ in range(5):
        ecu.send(
            edu.pack(
                "EDU_TrqReq",
                {"torque_cmd_nm": 10.8, "torque_enable": True, "mcu_mode": dbc.McuMode.TORQUE_FILL},
            )
        )
    args = build_parser().parse_args(
        ["plant", "--listen-only", "--duration", "0.03", "--speed", "5", "-i", "virtual", "-c", ch]
    )
    try:
        summary = run_plant_process(plant_bus, VEHICLE, SCENARIO, args, mapping=example_mapping)
    finally:
        ecu.shutdown()
    (entry,) = summary["rx_report"]["ids"]
    assert (entry["id"], entry["message"], entry["accepted"]) == ("0x1A0", "EDU_TrqReq", 5)
    assert entry["last"]["EDU_TrqReqPct"] == pytest.approx(20.0)
    assert entry["last"]["EDU_OpMode"] == "Fill"
    assert summary["frames"]["plant_received"] == {"MCU_TorqueCmd": 5}


# -- a clear stop on Ctrl-C ------------------------------------------------------------
class _CtrlCAfter:
    """The plant's bus; after `n` frames the process gets SIGINT, as from Ctrl-C."""

    def __init__(self, bus: can.BusABC, n: int) -> None:
        self.bus, self.n = bus, n
        self.sent = 0
        self.flushed = self.shut = False

    def send(self, msg, timeout=None):
        self.bus.send(msg, timeout)
        self.sent += 1
        if self.sent == self.n:
            os.kill(os.getpid(), signal.SIGINT)

    def recv(self, timeout=None):
        return self.bus.recv(timeout)

    def flush_tx_buffer(self):
        self.flushed = True

    def shutdown(self):
        self.shut = True
        self.bus.shutdown()


@pytest.mark.wallclock
def test_ctrl_c_stops_emulated_frames_and_closes_logs(tmp_path, capsys):
    ch = _channel()
    watch = can.Bus(interface="virtual", channel=ch)
    bus = _CtrlCAfter(can.Bus(interface="virtual", channel=ch), n=150)
    log, trace = tmp_path / "bus.log", tmp_path / "trace.csv"
    args = build_parser().parse_args(
        [
            "plant",
            "--speed",
            "10",
            "--duration",
            "60",
            "--can-log",
            str(log),
            "--trace",
            str(trace),
            "-i",
            "virtual",
            "-c",
            ch,
        ]
    )
    try:
        summary = run_plant_process(bus, VEHICLE, SCENARIO, args)
        assert summary["interrupted"] is True and summary["terminated"] is False
        assert summary["duration_s"] < 5.0
        # the tick in progress completes (at most its five due messages), then nothing
        assert 150 <= bus.sent <= 155
        frames = _drain(watch)
        assert len(frames) == bus.sent and watch.recv(0.05) is None
    finally:
        watch.shutdown()
    assert bus.flushed and bus.shut
    assert summary["bench_safety"]["tx_queue_at_stop"] == "flushed"
    with can.LogReader(str(log)) as reader:  # the log is complete and readable
        assert sum(1 for _ in reader) == bus.sent
    rows = list(csv.reader(trace.open()))
    assert rows[0][0] == "time_s" and all(len(r) == len(rows[0]) for r in rows)
    assert "hil plant: stopped at t = " in capsys.readouterr().err
