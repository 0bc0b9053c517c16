"""Latency on SocketCAN between two processes: one frame plant -> ECU, the command back.

This process plays the plant side (``TCU_ClutchGear`` packed by the plant nodes' packer), a
separate process the ECU side (:mod:`vcan_ping_peer`: parse, compute, pack, send). Reported:
the round trip in user space (``perf_counter`` from before ``send`` to after ``recv``
returned the checked answer) and its legs from the kernel receive timestamps of both sockets
(same clock as ``time.time()``): plant ``send`` -> ECU socket, ECU turnaround (receive
timestamp -> ``send`` returned), ECU ``send`` -> plant socket.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import can
import numpy as np
import pytest
from vcan_support import REPORT, add_lines, slowdown

import dbc

pytestmark = [pytest.mark.vcan, pytest.mark.timeout(900)]

N = 1000
WARMUP = 20
PEER = Path(__file__).with_name("vcan_ping_peer.py")


def _pct(a: list[float]) -> dict[str, float]:
    x = np.asarray(a) * 1e3
    return {
        "p50_ms": float(np.percentile(x, 50)),
        "p99_ms": float(np.percentile(x, 99)),
        "max_ms": float(x.max()),
        "n": int(x.size),
    }


def test_plant_to_ecu_and_back_latency(vcan_channel: str) -> None:
    contract = dbc.load_contract()
    cmd_id = contract.message(dbc.TorqueCmd.MESSAGE).frame_id
    packer = dbc.Packer(("EMS", "TCU", "VCU", "BMS", "INV"), contract=contract)
    parser = dbc.Parser(("EMS", "TCU", "VCU", "BMS", "INV"), contract=contract)
    total = N + WARMUP
    peer = subprocess.Popen(
        [sys.executable, str(PEER), vcan_channel, str(total)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert peer.stdout is not None
        assert peer.stdout.readline().strip() == "ready"
        rtt_s: list[float] = []
        send_s: list[float] = []
        back_s: list[float] = []
        with can.Bus(
            interface="socketcan",
            channel=vcan_channel,
            can_filters=[{"can_id": cmd_id, "can_mask": 0x7FF}],
        ) as bus:
            for i in range(total):
                pct = (i % 1000) / 10.0
                frame = packer.pack(
                    dbc.TcuClutchGear(
                        shift_phase=dbc.ShiftPhase.CLUTCH_OPENING,
                        clutch_position_pct=pct,
                        gear_selected=dbc.Gear.GEAR_2,
                        gear_target=dbc.Gear.GEAR_3,
                        shift_in_progress=True,
                        clutch_state=dbc.ClutchState.SLIPPING,
                    )
                )
                t_wall = time.time()
                t0 = time.perf_counter()
                bus.send(frame)
                answer = bus.recv(timeout=2.0 * slowdown())
                t1 = time.perf_counter()
                assert answer is not None, f"no answer to ping {i}"
                res = parser.parse(answer)
                assert isinstance(res, dbc.Accepted), res
                assert res.record.torque_nm == pytest.approx(pct / 2.0, abs=0.011)
                rtt_s.append(t1 - t0)
                send_s.append(t_wall)
                back_s.append(answer.timestamp)
        out, _ = peer.communicate(timeout=60 * slowdown())
    finally:
        if peer.poll() is None:
            peer.kill()
            peer.wait(timeout=30)
    assert peer.returncode == 0
    legs = json.loads(out.strip().splitlines()[-1])
    assert legs["rejected"] == 0
    sl = slice(WARMUP, None)
    rx, tx0, tx1 = (np.asarray(legs[k])[sl] for k in ("rx_s", "tx0_s", "tx1_s"))
    fig = {
        "round_trip": _pct(rtt_s[sl]),
        "plant_send_to_ecu_socket": _pct(list(rx - np.asarray(send_s)[sl])),
        "ecu_turnaround": _pct(list(tx1 - rx)),
        "ecu_send_to_plant_socket": _pct(list(np.asarray(back_s)[sl] - tx0)),
    }
    REPORT["latency"] = fig
    add_lines(
        f"latency, {N} pings between two processes on vcan0 (plant frame -> ECU "
        "-> torque command back):"
    )
    for name, v in fig.items():
        add_lines(
            f"  {name:<25} p50 {v['p50_ms']:6.2f} ms, p99 {v['p99_ms']:6.2f} ms, "
            f"max {v['max_ms']:6.2f} ms"
        )
    # latency is measured and reported, never bounded: on a shared 2-core host (and in a
    # TCG VM 30-40x slower) wall-clock figures say more about the neighbours than the bench
    rt = fig["round_trip"]
    assert rt["n"] == N
    assert 0.0 < rt["p50_ms"] <= rt["p99_ms"] <= rt["max_ms"], rt
    assert fig["plant_send_to_ecu_socket"]["p50_ms"] >= 0.0
