"""The XCP slave's protocol logic, bytes in / bytes out (no bus): every command, the negative
responses, the DAQ sequence; and no request, however malformed, raises."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ecu_sim.calibration import CalibrationPage, parameter
from ecu_sim.measurements import MEAS_BASE, MEAS_SIZE, measurement
from ecu_sim.xcp import Cmd, EcuMemory, Err, XcpSlave, XcpSlaveConfig
from ecu_sim.xcp.memory import ID_BASE

OK = 0xFF


def _slave(max_cto: int = 8) -> XcpSlave:
    mem = EcuMemory(CalibrationPage(), strings={"ascii": b"MCU EMU", "a2l_name": b"mcu"})
    s = XcpSlave(mem, XcpSlaveConfig(max_cto=max_cto))
    return s


def _one(s: XcpSlave, *cro: int, t: float = 0.0) -> bytes:
    out = s.handle(bytes(cro), t)
    assert len(out) == 1, out
    return out[0]


def _err(code: Err) -> bytes:
    return bytes((0xFE, int(code)))


def _connected(max_cto: int = 8) -> XcpSlave:
    s = _slave(max_cto)
    assert _one(s, Cmd.CONNECT, 0)[0] == OK
    return s


def _addr(a: int) -> tuple[int, ...]:
    return tuple(struct.pack("<I", a))


def test_connect_response_announces_cal_daq_intel_byte_8_8():
    s = _slave()
    r = _one(s, Cmd.CONNECT, 0)
    assert r == bytes((0xFF, 0x05, 0x80, 8, 8, 0, 1, 1))
    assert _one(s, Cmd.GET_STATUS) == bytes((0xFF, 0, 0, 0, 0, 0))
    assert _one(s, Cmd.GET_COMM_MODE_INFO)[0] == OK
    assert _one(s, Cmd.DISCONNECT) == bytes((0xFF,))


def test_commands_while_disconnected_get_no_answer_and_are_counted():
    s = _slave()
    for cro in ([Cmd.GET_STATUS], [Cmd.SHORT_UPLOAD, 4, 0, 0, *_addr(MEAS_BASE)], [0x42]):
        assert s.handle(bytes(cro), 0.0) == []
    assert s.stats["ignored"] == 3
    assert _one(s, Cmd.CONNECT, 0)[0] == OK  # and CONNECT still works


@pytest.mark.parametrize(
    ("cro", "err"),
    [
        ((0x42,), Err.ERR_CMD_UNKNOWN),
        ((Cmd.SET_MTA, 0, 0), Err.ERR_CMD_SYNTAX),  # too short
        ((Cmd.SHORT_UPLOAD, 4, 0, 0, *_addr(0x0)), Err.ERR_OUT_OF_RANGE),
        ((Cmd.SHORT_UPLOAD, 4, 0, 1, *_addr(MEAS_BASE)), Err.ERR_OUT_OF_RANGE),  # extension
        ((Cmd.SHORT_UPLOAD, 8, 0, 0, *_addr(MEAS_BASE)), Err.ERR_OUT_OF_RANGE),  # > MAX_CTO-1
        ((Cmd.SHORT_UPLOAD, 4, 0, 0, *_addr(MEAS_BASE + MEAS_SIZE - 2)), Err.ERR_OUT_OF_RANGE),
        ((Cmd.DOWNLOAD, 7, 1, 2, 3, 4, 5, 6, 7), Err.ERR_OUT_OF_RANGE),  # no block mode
        ((Cmd.DOWNLOAD, 4, 1, 2), Err.ERR_CMD_SYNTAX),  # shorter than its length byte
        ((Cmd.SHORT_DOWNLOAD, 1, 0, 0, *_addr(MEAS_BASE)), Err.ERR_OUT_OF_RANGE),  # CAN: no room
        ((Cmd.ALLOC_DAQ, 0, 1, 0), Err.ERR_SEQUENCE),  # before FREE_DAQ
        ((Cmd.WRITE_DAQ, 0xFF, 4, 0, *_addr(MEAS_BASE)), Err.ERR_SEQUENCE),  # no DAQ pointer
        ((Cmd.SYNCH,), Err.ERR_CMD_SYNCH),
    ],
)
def test_bad_requests_get_their_negative_response(cro, err):
    s = _connected()
    assert _one(s, *cro) == _err(err)
    assert s.connected


def test_write_to_measurement_ram_or_id_is_write_protected():
    s = _connected()
    assert _one(s, Cmd.SET_MTA, 0, 0, 0, *_addr(MEAS_BASE)) == bytes((OK,))
    assert _one(s, Cmd.DOWNLOAD, 4, 0, 0, 0, 0) == _err(Err.ERR_WRITE_PROTECTED)
    _one(s, Cmd.SET_MTA, 0, 0, 0, *_addr(ID_BASE))
    assert _one(s, Cmd.DOWNLOAD, 1, 0) == _err(Err.ERR_WRITE_PROTECTED)


def test_download_checked_logged_and_mta_advances():
    s = _connected()
    p = parameter("fill_max_duration_s")
    _one(s, Cmd.SET_MTA, 0, 0, 0, *_addr(p.address))
    assert _one(s, Cmd.DOWNLOAD, 4, *struct.pack("<f", 1.5), t=3.25) == bytes((OK,))
    assert s.memory.page.params.fill_max_duration_s == 1.5
    assert s.mta == p.address + 4
    _one(s, Cmd.SET_MTA, 0, 0, 0, *_addr(p.address))
    assert _one(s, Cmd.DOWNLOAD, 4, *struct.pack("<f", 50.0)) == _err(Err.ERR_OUT_OF_RANGE)
    assert s.memory.page.params.fill_max_duration_s == 1.5
    log = s.memory.page.log
    assert log[0].t_s == 3.25 and log[0].error is None
    assert "outside [0.05, 10]" in (log[1].error or "")
    # read back what was written
    assert _one(s, Cmd.SHORT_UPLOAD, 4, 0, 0, *_addr(p.address))[1:] == struct.pack("<f", 1.5)


def test_short_download_with_a_larger_cto():
    s = _connected(max_cto=16)
    p = parameter("boost_torque_nm")
    r = _one(s, Cmd.SHORT_DOWNLOAD, 4, 0, 0, *_addr(p.address), *struct.pack("<f", 20.0))
    assert r == bytes((OK,))
    assert s.memory.page.params.boost_torque_nm == 20.0


def test_get_id_and_upload_in_pieces():
    s = _connected()
    r = _one(s, Cmd.GET_ID, 0)
    assert r[:4] == bytes((OK, 0, 0, 0)) and struct.unpack("<I", r[4:8])[0] == 7
    text = _one(s, Cmd.UPLOAD, 4)[1:] + _one(s, Cmd.UPLOAD, 3)[1:]
    assert text == b"MCU EMU"
    assert struct.unpack("<I", _one(s, Cmd.GET_ID, 9)[4:8])[0] == 0  # unknown type: length 0


def _configure_daq(s: XcpSlave, entries: list[tuple[int, int]], prescaler: int = 1) -> int:
    assert _one(s, Cmd.FREE_DAQ) == bytes((OK,))
    assert _one(s, Cmd.ALLOC_DAQ, 0, 1, 0) == bytes((OK,))
    assert _one(s, Cmd.ALLOC_ODT, 0, 0, 0, 1) == bytes((OK,))
    assert _one(s, Cmd.ALLOC_ODT_ENTRY, 0, 0, 0, 0, len(entries)) == bytes((OK,))
    assert _one(s, Cmd.SET_DAQ_PTR, 0, 0, 0, 0, 0) == bytes((OK,))
    for a, n in entries:
        assert _one(s, Cmd.WRITE_DAQ, 0xFF, n, 0, *_addr(a)) == bytes((OK,))
    assert _one(s, Cmd.SET_DAQ_LIST_MODE, 0, 0, 0, 0, 0, prescaler, 0) == bytes((OK,))
    r = _one(s, Cmd.START_STOP_DAQ_LIST, 2, 0, 0)
    assert _one(s, Cmd.START_STOP_SYNCH, 1) == bytes((OK,))
    return r[1]


def test_daq_list_sends_one_dto_per_event_with_prescaler():
    s = _connected()
    counter = measurement("step_counter")
    mode = measurement("mode")
    pid = _configure_daq(s, [(counter.address, 4), (mode.address, 1)], prescaler=2)
    assert pid == 0
    assert _one(s, Cmd.GET_STATUS)[1] & 0x40  # DAQ running
    dtos = []
    for k in range(6):
        s.memory.ram = struct.pack("<I", k) + s.memory.ram[4:]
        dtos += s.event(0)
    assert [struct.unpack("<I", d[1:5])[0] for d in dtos] == [0, 2, 4]
    assert all(len(d) == 6 and d[0] == 0 for d in dtos)
    assert s.event(1) == []  # another event channel
    assert _one(s, Cmd.START_STOP_SYNCH, 0) == bytes((OK,))
    assert s.event(0) == []


def test_daq_odt_overflow_and_mode_checks():
    s = _connected()
    _one(s, Cmd.FREE_DAQ)
    _one(s, Cmd.ALLOC_DAQ, 0, 1, 0)
    _one(s, Cmd.ALLOC_ODT, 0, 0, 0, 1)
    _one(s, Cmd.ALLOC_ODT_ENTRY, 0, 0, 0, 0, 3)
    _one(s, Cmd.SET_DAQ_PTR, 0, 0, 0, 0, 0)
    assert _one(s, Cmd.WRITE_DAQ, 0xFF, 4, 0, *_addr(MEAS_BASE)) == bytes((OK,))
    # 4 + 4 > 7 bytes of one DTO
    assert _one(s, Cmd.WRITE_DAQ, 0xFF, 4, 0, *_addr(MEAS_BASE + 4)) == _err(Err.ERR_DAQ_CONFIG)
    assert _one(s, Cmd.WRITE_DAQ, 0xFF, 2, 0, *_addr(0x100)) == _err(Err.ERR_OUT_OF_RANGE)
    assert _one(s, Cmd.SET_DAQ_LIST_MODE, 0x10, 0, 0, 0, 0, 1, 0) == _err(Err.ERR_MODE_NOT_VALID)
    assert _one(s, Cmd.SET_DAQ_LIST_MODE, 0, 0, 0, 5, 0, 1, 0) == _err(Err.ERR_OUT_OF_RANGE)
    assert _one(s, Cmd.ALLOC_ODT, 0, 7, 0, 1) == _err(Err.ERR_SEQUENCE)  # after entries
    # DISCONNECT frees the DAQ lists
    _one(s, Cmd.DISCONNECT)
    assert s.daq == []


_CRO = st.one_of(
    st.binary(min_size=0, max_size=8),
    st.tuples(st.sampled_from([int(c) for c in Cmd]), st.binary(min_size=0, max_size=7)).map(
        lambda t: bytes((t[0],)) + t[1]
    ),
)


@settings(max_examples=400, deadline=None)
@given(st.lists(_CRO, min_size=1, max_size=30))
def test_no_request_sequence_raises(cros):
    s = _slave()
    s.handle(bytes((Cmd.CONNECT, 0)), 0.0)
    for k, cro in enumerate(cros):
        out = s.handle(cro, float(k))
        assert len(out) <= 1
        for packet in out:
            assert packet[0] in (0xFF, 0xFE) and len(packet) <= 8
        s.event(0)
