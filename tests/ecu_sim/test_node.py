"""The ECU node against a scripted plant on the virtual bus (time passed in, no sleeping)."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import uuid

import can
import pytest

import dbc
from ecu_sim.node import EcuNode

PLANT_NODES = ("EMS", "TCU", "VCU", "BMS", "INV")


def _plant_records(gear: int = 3, clutch_pct: float = 0.0):
    return [
        dbc.EmsEngine(
            engine_speed_rpm=2000.0,
            ice_torque_nm=80.0,
            throttle_pct=30.0,
            idle_active=False,
            fuel_cut=False,
        ),
        dbc.TcuClutchGear(
            shift_phase=dbc.ShiftPhase.IDLE,
            clutch_position_pct=clutch_pct,
            gear_selected=dbc.Gear(gear),
            gear_target=dbc.Gear(gear),
            shift_in_progress=False,
            clutch_state=dbc.ClutchState.LOCKED,
        ),
        dbc.VcuVehicle(
            vehicle_speed_kmh=50.0,
            accel_pedal_pct=30.0,
            brake_pedal_pct=0.0,
            brake_switch=False,
            motor_enable=True,
        ),
        # motor on the output shaft: 50 km/h -> v / r_w * i_final
        dbc.InvMotor(
            motor_speed_rpm=50 / 3.6 / 0.312 * 3.14 * 30 / math.pi,
            motor_torque_nm=0.0,
            state=dbc.InvState.READY,
            cmd_rejects=0,
        ),
        dbc.BmsStatus(
            voltage_v=96.0,
            current_a=0.0,
            soc_pct=60.0 - 3.0 * (50.0 / 120.0) ** 2,  # on the SOC target at 50 km/h
            discharge_limit_kw=12.0,
            charge_limit_kw=10.0,
        ),
    ]


@pytest.fixture()
def buses():
    ch = f"t-{uuid.uuid4().hex}"
    a = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
    b = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
    yield a, b
    a.shutdown()
    b.shutdown()


def _run(plant_bus, node, seconds, stop_plant_at=None):
    packer = dbc.Packer(PLANT_NODES)
    contract = packer.contract
    recs = {type(r).MESSAGE: r for r in _plant_records()}
    got = []
    for k in range(int(seconds * 1000)):
        t = k * 1e-3
        if stop_plant_at is None or t < stop_plant_at:
            for name, rec in recs.items():
                if k % round(contract.cycle_time_s(name) * 1000) == 0:
                    plant_bus.send(packer.pack(rec, timestamp_s=t))
        node.tick(t)
        while (m := plant_bus.recv(0.0)) is not None:
            got.append(m)
    return got


def test_torque_command_cycle_counters_crc(buses):
    plant_bus, ecu_bus = buses
    node = EcuNode(ecu_bus)
    frames = _run(plant_bus, node, 2.0)
    cmd_id = node.contract.message("MCU_TorqueCmd").frame_id
    cmds = [m for m in frames if m.arbitration_id == cmd_id]
    assert len(cmds) == 200
    periods = [b.timestamp - a.timestamp for a, b in zip(cmds, cmds[1:])]
    assert all(abs(p - 0.010) < 1e-9 for p in periods)
    parser = dbc.Parser("INV")
    results = [parser.parse(m) for m in cmds]
    assert all(isinstance(r, dbc.Accepted) for r in results)
    assert [r.counter for r in results[:16]] == list(range(15)) + [0]
    # valid inputs for long enough: the controller left OFF/SAFE and is ready
    assert results[-1].record.mode in (dbc.McuMode.STANDBY, dbc.McuMode.DAMPING)
    status_id = node.contract.message("MCU_Status").frame_id
    assert sum(m.arbitration_id == status_id for m in frames) == pytest.approx(100, abs=1)


def test_plant_silent_safe_state_reported(buses):
    plant_bus, ecu_bus = buses
    node = EcuNode(ecu_bus)
    frames = _run(plant_bus, node, 1.5, stop_plant_at=1.0)
    parser = dbc.Parser(("EMS", "TCU", "VCU"))
    status = [
        r.record
        for r in map(parser.parse, frames)
        if isinstance(r, dbc.Accepted) and isinstance(r.record, dbc.McuStatus)
    ]
    last = status[-1]
    assert last.safe_state
    assert dbc.McuFault.TIMEOUT_EMS in last.faults


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_hil_ecu_process_clean_shutdown(tmp_path, sig):
    """`hil ecu` as its own process on a virtual bus: a signal ends it cleanly, log closed."""
    log = tmp_path / "ecu.asc"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hil",
            "ecu",
            "-i",
            "virtual",
            "-c",
            "alone",
            "--can-log",
            str(log),
            "--json",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        line = proc.stderr.readline()  # "hil ecu: bus ..." once the loop starts
        assert "hil ecu: bus" in line
        import time

        time.sleep(1.0)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=120)  # a hang guard only
    finally:
        proc.kill()
    assert proc.returncode == 128 + sig, err  # 130 after SIGINT, 143 after SIGTERM
    import json

    summary = json.loads(out)
    assert summary["interrupted"] is True
    frames = list(can.ASCReader(str(log)))
    assert len(frames) == sum(summary["sent"].values()) > 0
