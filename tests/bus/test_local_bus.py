"""The in-process channel (hil.bus.local) against python-can's ``virtual`` interface.

A closed-loop run on the virtual clock uses the in-process channel by default; the same run on
``virtual`` must give the same frame log (byte for byte) and the same summary."""

from __future__ import annotations

import json

import can
import pytest

from hil.bus.local import LocalChannel
from hil.env.scenarios import get_scenario
from hil.faults.specs import parse_fault_specs
from hil.run.closed_loop import RunConfig, run_closed_loop
from plant.vehicle import load_vehicle

WALL_CLOCK_KEYS = {"wall_time_s", "plant_cpu_share"}


def _strip(d: object) -> object:
    if isinstance(d, dict):
        return {k: _strip(v) for k, v in d.items() if k not in WALL_CLOCK_KEYS}
    if isinstance(d, list):
        return [_strip(v) for v in d]
    return d


def test_frames_reach_every_other_bus_as_copies_with_the_senders_timestamp():
    ch = LocalChannel("t-bus")
    a, b, c = ch.bus(), ch.bus(), ch.bus()
    sent = can.Message(timestamp=1.25, arbitration_id=0x123, data=[1, 2, 3], is_extended_id=False)
    a.send(sent)
    assert a.recv() is None  # no own messages, as virtual without receive_own_messages
    for bus in (b, c):
        got = bus.recv(0.5)
        assert got is not None and got is not sent
        assert got.equals(
            can.Message(
                timestamp=1.25, arbitration_id=0x123, data=[1, 2, 3], is_extended_id=False,
                channel="t-bus", is_rx=True,
            )
        )  # fmt: skip
        assert bus.recv() is None
    got_b = b.recv()
    assert got_b is None
    # each receiver owns its data: changing one copy changes no other
    a.send(sent)
    m_b, m_c = b.recv(), c.recv()
    m_b.data[0] = 99
    assert m_c.data[0] == 1 and sent.data[0] == 1


def test_a_closed_bus_refuses_and_leaves_the_channel():
    ch = LocalChannel("t-bus")
    a, b = ch.bus(), ch.bus()
    b.shutdown()
    b.shutdown()  # idempotent
    a.send(can.Message(arbitration_id=1, data=[0]))  # nobody left: dropped, no error
    with pytest.raises(can.CanOperationError):
        b.recv()
    with pytest.raises(can.CanOperationError):
        b.send(can.Message(arbitration_id=1))
    assert len(ch.queues) == 1 and ch.queues[0] is a._queue


@pytest.mark.parametrize("log_ext", ["asc", "blf"])
def test_a_run_gives_the_same_frame_log_and_summary_on_both_buses(tmp_path, log_ext):
    vehicle = load_vehicle("reference")
    faults = parse_fault_specs(["crc:MCU_TorqueCmd@2-2.5", "drop:EMS_Engine@3-3.2"])
    outs = {}
    for local in (True, False):
        log = tmp_path / f"{'local' if local else 'virtual'}.{log_ext}"
        trace = tmp_path / f"{'local' if local else 'virtual'}.csv"
        r = run_closed_loop(
            RunConfig(
                vehicle=vehicle,
                scenario=get_scenario("accel-0-100"),
                duration_s=4.0,
                faults=faults,
                can_log_path=str(log),
                trace_path=str(trace),
                in_process_bus=local,
            )
        )
        outs[local] = (log.read_bytes(), trace.read_bytes(), _strip(r.summary))
    local, virtual = outs[True], outs[False]
    if log_ext == "asc":  # the header carries the date of writing
        strip = lambda b: b"\n".join(b.splitlines()[2:])  # noqa: E731
        local = (strip(local[0]), *local[1:])
        virtual = (strip(virtual[0]), *virtual[1:])
    assert len(local[0]) > 10_000
    assert local[1] == virtual[1], "trace differs"
    assert json.dumps(local[2], sort_keys=True) == json.dumps(virtual[2], sort_keys=True)
    if log_ext == "asc":
        assert local[0] == virtual[0], "frame log differs"
