"""Fault memory (ISO 14229-1 status bits, table-driven) and the UDS server's bytes."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ecu_sim.calibration import CalibrationPage
from ecu_sim.dtc import DTCS, FaultMemory, Snapshot
from ecu_sim.signals import Fault, Mode, fault_bit
from ecu_sim.uds import LiveValues, UdsServer

CRC = 0xC41500
SNAP = Snapshot(1.0, 50.0, 1500.0, 10.0, 3, 0)


def _run(memory: FaultMemory, word_per_step: list[int], t0: float = 1.0) -> list[int]:
    """Status of the E2E CRC DTC after each step."""
    out = []
    for k, word in enumerate(word_per_step):
        memory.update(t0 + 0.01 * k, word, Mode.DAMPING, SNAP)
        out.append(memory.records[CRC].status)
    return out


CRC_BIT = fault_bit(Fault.E2E_CRC)


@pytest.mark.parametrize(
    ("steps", "expected"),
    [
        ([0], [0x00]),  # test ran and passed: not-completed bits cleared
        ([CRC_BIT], [0x27]),  # failed now: failed, this cycle, pending, since clear
        ([CRC_BIT, 0], [0x27, 0x26]),  # passed again: testFailed cleared
        ([CRC_BIT] * 5, [0x27] * 4 + [0x2F]),  # confirmed after 5 failing steps
        ([CRC_BIT] * 5 + [0, 0], [0x27] * 4 + [0x2F, 0x2E, 0x2E]),
        ([CRC_BIT, 0] * 3, [0x27, 0x26] * 3),  # intermittent: never confirmed
    ],
)
def test_status_bits(steps, expected):
    assert _run(FaultMemory(confirm_steps=5), steps) == expected


def test_power_up_clear_and_enable_condition():
    m = FaultMemory(enable_after_s=0.5)
    assert m.records[CRC].status == 0x50  # not completed since clear / this cycle
    m.update(0.2, CRC_BIT, Mode.SAFE, SNAP)  # before the enable condition: no test runs
    assert m.records[CRC].status == 0x50 and m.records[CRC].snapshot is None
    _run(m, [CRC_BIT] * 6)
    assert m.records[CRC].status == 0x2F
    assert m.records[CRC].snapshot == SNAP
    assert m.clear() == len(DTCS)
    assert m.records[CRC].status == 0x50 and m.records[CRC].snapshot is None
    assert m.by_mask(0x2F) == []


def test_derating_dtc_follows_the_safe_modes():
    m = FaultMemory()
    derating = next(d for d in DTCS if d.name == "SAFE_DERATING")
    m.update(1.0, 0, Mode.SAFE_RAMP, SNAP)
    assert m.records[derating.code].status & 0x01
    m.update(1.01, 0, Mode.STANDBY, SNAP)
    assert m.records[derating.code].status == 0x26
    assert derating.sae == "P0A0F-00"
    assert next(d for d in DTCS if d.fault == Fault.TIMEOUT_EMS).sae == "U0100-00"


def _server() -> UdsServer:
    m = FaultMemory()
    _run(m, [CRC_BIT] * 5)
    return UdsServer(m, CalibrationPage(), lambda: LiveValues(2.0, 36.5, 2000.0, -12.34, 3, 0))


@pytest.mark.parametrize(
    ("req", "resp"),
    [
        (b"\x10\x03", b"\x50\x03\x00\x32\x01\xf4"),
        (b"\x10\x83", None),  # suppressPosRspMsgIndicationBit
        (b"\x10\x02", b"\x7f\x10\x12"),
        (b"\x10", b"\x7f\x10\x13"),
        (b"\x3e\x00", b"\x7e\x00"),
        (b"\x3e\x80", None),
        (b"\x22\x01\x00\x01\x02", b"\x62\x01\x00\x0e\x42\x01\x02\xfb\x2e"),  # 36.5 km/h, -12.34 Nm
        (b"\x22\x12\x34", b"\x7f\x22\x31"),
        (b"\x22\x01", b"\x7f\x22\x13"),
        (b"\x19\x01\x08", b"\x59\x01\x7f\x01\x00\x01"),  # one confirmed DTC
        (b"\x19\x02\x08", b"\x59\x02\x7f\xc4\x15\x00\x2f"),
        (b"\x19\x02\x80", b"\x59\x02\x7f"),  # bit 7 not supported: none
        (b"\x19\x03", b"\x7f\x19\x12"),
        (b"\x14\xff\xff\xff", b"\x54"),
        (b"\x14\x12\x34\x56", b"\x7f\x14\x31"),
        (b"\x31\x01\x02\x00", b"\x7f\x31\x11"),
    ],
)
def test_uds_requests(req, resp):
    assert _server().handle(req, 2.0) == resp


def test_snapshot_record_bytes():
    r = _server().handle(b"\x19\x04\xc4\x15\x00\x01", 2.0)
    assert r is not None and r[:6] == b"\x59\x04\xc4\x15\x00\x2f"
    assert r[6:8] == b"\x01\x06"  # record 1, six DIDs
    assert r[8:12] == b"\x01\x00\x13\x88"  # DID 0x0100: 50.00 km/h


def test_session_falls_back_to_default_after_s3():
    s = _server()
    s.handle(b"\x10\x03", 0.0)
    assert s.session == 3
    s.handle(b"\x3e\x00", 4.0)
    assert s.session == 3
    s.handle(b"\x3e\x00", 9.5)  # 5.5 s without a request
    assert s.session == 1


@settings(max_examples=300, deadline=None)
@given(st.binary(min_size=0, max_size=12))
def test_no_request_raises(req):
    r = _server().handle(req, 1.0)
    assert r is None or (len(r) >= 1 and (r[0] == 0x7F or r[0] == (req[0] + 0x40) & 0xFF))
