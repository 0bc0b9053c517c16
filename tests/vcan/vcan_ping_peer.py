"""ECU side of the latency ping (run as a separate process by test_latency.py).

    python vcan_ping_peer.py CHANNEL N

Answers each of N ``TCU_ClutchGear`` frames with one ``MCU_TorqueCmd`` computed from it
(torque = clutch position / 2), through the contract's parser and packer (E2E checked and
filled), on python-can's socketcan interface. Prints ``ready`` once its socket is bound,
and at the end one JSON line: per frame the kernel receive timestamp and the wall time
before and after ``send`` (``time.time()``, the clock of the kernel timestamps).
"""

from __future__ import annotations

import json
import sys
import time

import can

import dbc


def main(channel: str, n: int) -> int:
    contract = dbc.load_contract()
    tcu_id = contract.message(dbc.TcuClutchGear.MESSAGE).frame_id
    parser = dbc.Parser("MCU", contract=contract)
    packer = dbc.Packer("MCU", contract=contract)
    rx_s: list[float] = []
    tx0_s: list[float] = []
    tx1_s: list[float] = []
    rejected = 0
    with can.Bus(
        interface="socketcan", channel=channel, can_filters=[{"can_id": tcu_id, "can_mask": 0x7FF}]
    ) as bus:
        print("ready", flush=True)
        while len(rx_s) < n:
            msg = bus.recv(timeout=60.0)
            if msg is None:
                break
            res = parser.parse(msg)
            if not isinstance(res, dbc.Accepted) or not isinstance(res.record, dbc.TcuClutchGear):
                rejected += 1
                continue
            cmd = dbc.TorqueCmd(
                torque_nm=res.record.clutch_position_pct / 2.0,
                enable=True,
                mode=dbc.McuMode.TORQUE_FILL,
            )
            t0 = time.time()
            bus.send(packer.pack(cmd))
            tx1_s.append(time.time())
            tx0_s.append(t0)
            rx_s.append(msg.timestamp)
    print(
        json.dumps({"rx_s": rx_s, "tx0_s": tx0_s, "tx1_s": tx1_s, "rejected": rejected}), flush=True
    )
    return 0 if len(rx_s) == n else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], int(sys.argv[2])))
