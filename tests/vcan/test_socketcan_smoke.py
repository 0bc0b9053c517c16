"""SocketCAN smoke test, outside the vcan marker so that `make test` shows whether this
machine can run the tier (skipped with the reason where it cannot)."""

from __future__ import annotations

import can

import dbc


def test_two_sockets_exchange_a_contract_frame(vcan_channel: str) -> None:
    frame = dbc.Packer("MCU").pack(
        dbc.TorqueCmd(torque_nm=12.5, enable=True, mode=dbc.McuMode.DAMPING)
    )
    with (
        can.Bus(interface="socketcan", channel=vcan_channel) as rx,
        can.Bus(interface="socketcan", channel=vcan_channel) as tx,
    ):
        tx.send(frame)
        got = rx.recv(timeout=10.0)
    assert got is not None, "frame not received within 10 s"
    res = dbc.Parser("INV").parse(got)
    assert isinstance(res, dbc.Accepted), res
    assert res.record == dbc.TorqueCmd(torque_nm=12.5, enable=True, mode=dbc.McuMode.DAMPING)
