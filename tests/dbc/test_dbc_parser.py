"""Parser: reject reasons, counter supervision, stats, node filtering, fuzzing."""

from __future__ import annotations

import dataclasses
import math

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dbc import (
    RECORD_TYPES,
    Accepted,
    ClutchState,
    EmsEngine,
    Gear,
    McuMode,
    Packer,
    Parser,
    Rejected,
    RejectReason,
    ShiftPhase,
    TcuClutchGear,
    TorqueCmd,
    encode_frame,
    load_contract,
)
from dbc.e2e_profiles import p01_protect
from dbc.records import FieldKind, bindings

CONTRACT = load_contract()
DATA_ID = {
    "MCU_TorqueCmd": 0x08A0,
    "MCU_Status": 0x02A8,
    "EMS_Engine": 0x0301,
    "TCU_ClutchGear": 0x0411,
    "VCU_Vehicle": 0x0512,
    "INV_Motor": 0x0613,
    "BMS_Status": 0x0720,
}
NAME_BY_ID = {
    0x0A0: "MCU_TorqueCmd",
    0x0A8: "MCU_Status",
    0x100: "EMS_Engine",
    0x110: "TCU_ClutchGear",
    0x120: "VCU_Vehicle",
    0x130: "INV_Motor",
    0x200: "BMS_Status",
}
MCU_RX = {0x100, 0x110, 0x120, 0x130, 0x200}
EMS = EmsEngine(850.25, -12.3, 10.0, True, False)


def _crc(data_id: int, tail: bytes) -> int:
    crc = 0
    for byte in bytes([data_id & 0xFF, data_id >> 8]) + tail:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def _oracle(msg: can.Message, receivers: set[int]) -> RejectReason | None:
    """Independent statement of what a fresh parser must do with `msg`."""
    if msg.is_error_frame or msg.is_remote_frame:
        return RejectReason.REMOTE_OR_ERROR_FRAME
    if msg.is_extended_id:
        return RejectReason.EXTENDED_ID
    if msg.arbitration_id not in receivers:
        return RejectReason.UNKNOWN_ID
    data = bytes(msg.data)
    if msg.is_fd or msg.dlc != 8 or len(data) != 8:
        return RejectReason.WRONG_DLC
    name = NAME_BY_ID[msg.arbitration_id]
    if data[0] != _crc(DATA_ID[name], data[1:]):
        return RejectReason.CRC_MISMATCH
    if data[1] & 0x0F == 15:
        return RejectReason.COUNTER_INVALID
    dbc_msg = CONTRACT.message(name)
    values = dbc_msg.decode(data, decode_choices=False, scaling=True)
    for sig in dbc_msg.signals:
        if sig.name.endswith(("_CRC", "_Counter")):
            continue
        v, tol = values[sig.name], abs(sig.scale) * 1e-6
        if not sig.minimum - tol <= v <= sig.maximum + tol or (
            sig.choices and int(v) not in sig.choices
        ):
            return RejectReason.OUT_OF_RANGE
    return None


# -- round trip of random in-range records -------------------------------------------------------
def _record_strategy(name: str):
    cls = RECORD_TYPES[name]
    msg = CONTRACT.message(name)
    fields = {}
    for b in bindings(cls):
        sig = msg.get_signal_by_name(b.signal)
        if b.kind is FieldKind.FLOAT:
            fields[b.field] = st.floats(sig.minimum, sig.maximum, allow_nan=False)
        elif b.kind is FieldKind.BOOL:
            fields[b.field] = st.booleans()
        elif b.kind is FieldKind.INT:
            fields[b.field] = st.integers(int(sig.minimum), int(sig.maximum))
        else:
            fields[b.field] = st.sampled_from(list(b.enum))
    return st.builds(cls, **fields)


RECORDS = st.one_of([_record_strategy(n) for n in NAME_BY_ID.values()])


@st.composite
def frames(draw):
    """Arbitrary frames, biased so that every check of the parser gets exercised."""
    branch = draw(st.sampled_from(["random", "contract", "packed", "packed"]))
    ts = draw(st.floats(0, 1e6))
    if branch == "packed":  # a valid frame, maybe with one corrupted byte, maybe re-CRCed
        frame = encode_frame(draw(RECORDS), draw(st.integers(0, 14)))
        data = bytearray(frame.data)
        if draw(st.booleans()):
            data[draw(st.integers(0, 7))] ^= draw(st.integers(1, 255))
            if draw(st.booleans()):
                data[0] = _crc(DATA_ID[NAME_BY_ID[frame.arbitration_id]], bytes(data[1:]))
        return can.Message(
            timestamp=ts, arbitration_id=frame.arbitration_id, is_extended_id=False, data=data
        )
    if branch == "contract":  # right ID and length, random payload, mostly a valid CRC
        fid = draw(st.sampled_from(list(NAME_BY_ID)))
        data = bytearray(draw(st.binary(min_size=8, max_size=8)))
        if draw(st.integers(0, 3)):
            data[0] = _crc(DATA_ID[NAME_BY_ID[fid]], bytes(data[1:]))
        return can.Message(timestamp=ts, arbitration_id=fid, is_extended_id=False, data=data)
    fid = draw(
        st.one_of(
            st.sampled_from(list(NAME_BY_ID)), st.integers(0, 0x7FF), st.integers(0, 0x1FFFFFFF)
        )
    )
    extended = True if fid > 0x7FF else draw(st.sampled_from([False, False, False, True]))
    kind = draw(st.sampled_from(["data"] * 8 + ["remote", "error"]))
    dlc = draw(st.integers(0, 8))
    n_bytes = dlc if draw(st.integers(0, 9)) else draw(st.integers(0, 8))  # sometimes len != dlc
    data = bytearray(draw(st.binary(min_size=n_bytes, max_size=n_bytes)))
    return can.Message(
        timestamp=ts,
        arbitration_id=fid,
        is_extended_id=extended,
        is_remote_frame=kind == "remote",
        is_error_frame=kind == "error",
        is_fd=draw(st.sampled_from([False] * 15 + [True])),
        dlc=dlc,
        data=data,
        check=False,
    )


@settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(msg=frames())
def test_fuzz_fresh_parser_matches_oracle(msg):
    parser = Parser("MCU")
    result = parser.parse(msg)
    expected = _oracle(msg, MCU_RX)
    if expected is None:
        assert isinstance(result, Accepted), result
    else:
        assert isinstance(result, Rejected) and result.reason is expected, (result, expected)
        assert result.detail and result.frame_id == msg.arbitration_id
    stats = parser.stats
    assert stats.total_accepted + stats.total_rejected == 1


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(batch=st.lists(frames(), min_size=1, max_size=40))
def test_fuzz_stream_never_raises_and_counts_everything(batch):
    parser = Parser(None)
    everything = set(NAME_BY_ID)
    n_accepted = 0
    for msg in batch:
        result = parser.parse(msg)
        assert isinstance(result, (Accepted, Rejected))
        if isinstance(result, Accepted):
            n_accepted += 1
            assert _oracle(msg, everything) is None  # history can only add rejections
        else:
            assert isinstance(result.reason, RejectReason) and result.detail
    stats = parser.stats
    assert stats.total_accepted == n_accepted
    assert stats.total_accepted + stats.total_rejected == len(batch)
    assert sum(sum(r.values()) for r in stats.rejected.values()) + sum(
        stats.unknown_ids.values()
    ) <= len(batch)


@settings(max_examples=400, deadline=None)
@given(records=st.lists(RECORDS, min_size=1, max_size=20))
def test_roundtrip_within_resolution(records):
    packer, parser = Packer(None), Parser(None)
    for k, record in enumerate(records):
        frame = packer.pack(record, timestamp_s=0.001 * k)
        result = parser.parse(frame)
        assert isinstance(result, Accepted), result
        assert result.timestamp_s == pytest.approx(0.001 * k)
        msg = CONTRACT.message(type(record).MESSAGE)
        for b in bindings(type(record)):
            got, want = getattr(result.record, b.field), getattr(record, b.field)
            if b.kind is FieldKind.FLOAT:
                assert abs(got - want) <= msg.get_signal_by_name(b.signal).scale / 2 + 1e-9
            else:
                assert got == want and type(got) is type(want)


# -- counter supervision ----------------------------------------------------------------------
def _ems(counter: int) -> can.Message:
    return encode_frame(EMS, counter)


def _outcomes(parser: Parser, counters: list[int]) -> list[str]:
    out = []
    for c in counters:
        r = parser.parse(_ems(c))
        out.append("ok" if isinstance(r, Accepted) else r.reason.name)
    return out


def test_first_frame_accepted_with_any_counter():
    assert _outcomes(Parser("MCU"), [9]) == ["ok"]


def test_repeated_counter_is_no_new_data():
    parser = Parser("MCU")
    assert _outcomes(parser, [3, 3, 3, 4]) == ["ok", "COUNTER_REPEATED", "COUNTER_REPEATED", "ok"]
    assert parser.stats.rejected["EMS_Engine"] == {RejectReason.COUNTER_REPEATED: 2}
    assert parser.stats.accepted["EMS_Engine"] == 2


def test_wrap_14_to_0_is_consecutive():
    assert _outcomes(Parser("MCU"), [13, 14, 0, 1]) == ["ok"] * 4


def test_one_lost_frame_rejects_exactly_one_frame_by_default():
    # frame with counter 2 lost: 3 is a jump (rejected, resync), 4 is accepted again
    assert _outcomes(Parser("MCU"), [0, 1, 3, 4, 5]) == ["ok", "ok", "COUNTER_JUMP", "ok", "ok"]


def test_max_delta_2_tolerates_one_lost_frame_and_reports_it():
    parser = Parser("MCU", max_delta_counter=2)
    results = [parser.parse(_ems(c)) for c in (0, 1, 3, 4)]
    assert all(isinstance(r, Accepted) for r in results)
    assert [r.lost_frames for r in results] == [0, 0, 1, 0]  # type: ignore[union-attr]
    assert _outcomes(parser, [7, 8]) == ["COUNTER_JUMP", "ok"]  # two lost: 5, 6


def test_jump_across_wrap():
    assert _outcomes(Parser("MCU"), [13, 1, 2]) == ["ok", "COUNTER_JUMP", "ok"]


@pytest.mark.parametrize("bad", [0, 3, -1])
def test_max_delta_counter_validated(bad):
    with pytest.raises(ValueError):
        Parser("MCU", max_delta_counter=bad)


def _with_counter_15() -> can.Message:
    data = bytearray(_ems(0).data)
    data[1] |= 0x0F
    p01_protect(data, DATA_ID["EMS_Engine"])  # valid CRC over the invalid counter
    return can.Message(arbitration_id=0x100, is_extended_id=False, data=data)


def test_counter_15_invalid_and_leaves_state():
    parser = Parser("MCU")
    assert _outcomes(parser, [4]) == ["ok"]
    r = parser.parse(_with_counter_15())
    assert isinstance(r, Rejected) and r.reason is RejectReason.COUNTER_INVALID
    assert _outcomes(parser, [5]) == ["ok"]


def test_crc_mismatch_leaves_counter_state():
    parser = Parser("MCU")
    assert _outcomes(parser, [4]) == ["ok"]
    bad = _ems(5)
    bad.data[0] ^= 0xFF
    r = parser.parse(bad)
    assert (
        isinstance(r, Rejected)
        and r.reason is RejectReason.CRC_MISMATCH
        and "EMS_Engine" in r.detail
    )
    assert _outcomes(parser, [5]) == ["ok"]


def test_out_of_range_counts_as_received_for_the_counter():
    parser = Parser("MCU")
    good = TcuClutchGear(ShiftPhase.IDLE, 0.0, Gear.GEAR_2, Gear.GEAR_2, False, ClutchState.LOCKED)
    assert isinstance(parser.parse(encode_frame(good, 0)), Accepted)
    data = bytearray(encode_frame(good, 1).data)
    data[4] = 0x29  # gear selected 9: not in the value table
    p01_protect(data, DATA_ID["TCU_ClutchGear"])
    r = parser.parse(can.Message(arbitration_id=0x110, is_extended_id=False, data=data))
    assert isinstance(r, Rejected) and r.reason is RejectReason.OUT_OF_RANGE
    assert "TCU_GearSelected" in r.detail
    assert isinstance(parser.parse(encode_frame(good, 2)), Accepted)


def test_out_of_range_physical_value():
    data = bytearray(_ems(0).data)
    data[2:4] = (32001).to_bytes(2, "little")  # 8000.25 rpm > 8000
    p01_protect(data, DATA_ID["EMS_Engine"])
    r = Parser("MCU").parse(can.Message(arbitration_id=0x100, is_extended_id=False, data=data))
    assert isinstance(r, Rejected) and r.reason is RejectReason.OUT_OF_RANGE
    assert "EMS_EngineSpeed_rpm" in r.detail


def test_reset_accepts_next_frame_as_first():
    parser = Parser("MCU")
    assert _outcomes(parser, [0, 1]) == ["ok", "ok"]
    parser.reset("EMS_Engine")
    assert _outcomes(parser, [9]) == ["ok"]
    parser.reset()
    assert _outcomes(parser, [9]) == ["ok"]


@settings(max_examples=200, deadline=None)
@given(received=st.lists(st.booleans(), min_size=1, max_size=80), max_delta=st.sampled_from([1, 2]))
def test_counter_supervision_against_send_index(received, max_delta):
    """Accepted iff the previous *received* frame was at most `max_delta` sends earlier."""
    # cap runs of losses at 13 so the 4-bit counter stays unambiguous
    sent, run = [], 0
    for i, keep in enumerate(received):
        run = 0 if keep else run + 1
        if keep or run > 13:
            sent.append(i)
            run = 0
    parser = Parser("MCU", max_delta_counter=max_delta)
    previous = None
    for i in sent:
        r = parser.parse(_ems(i % 15))
        ok = previous is None or i - previous <= max_delta
        assert isinstance(r, Accepted) == ok, (i, previous, r)
        if ok:
            assert r.lost_frames == (0 if previous is None else i - previous - 1)  # type: ignore[union-attr]
        else:
            assert r.reason is RejectReason.COUNTER_JUMP  # type: ignore[union-attr]
        previous = i


# -- node filtering, frame kinds, stats ----------------------------------------------------------
def test_node_filtering():
    cmd = encode_frame(TorqueCmd(5.0, True, McuMode.DAMPING), 0)
    r = Parser("MCU").parse(cmd)
    assert isinstance(r, Rejected) and r.reason is RejectReason.UNKNOWN_ID
    assert "MCU_TorqueCmd" in r.detail and "not received by MCU" in r.detail
    assert isinstance(Parser("INV").parse(cmd), Accepted)
    assert isinstance(Parser(["EMS", "INV"]).parse(cmd), Accepted)
    assert isinstance(Parser(None).parse(cmd), Accepted)
    assert Parser("MCU").messages == (
        "EMS_Engine",
        "TCU_ClutchGear",
        "VCU_Vehicle",
        "INV_Motor",
        "BMS_Status",
    )
    assert Parser("EMS").messages == ("MCU_Status",)


def test_not_in_contract():
    r = Parser(None).parse(can.Message(arbitration_id=0x7FF, is_extended_id=False, data=bytes(8)))
    assert (
        isinstance(r, Rejected)
        and r.reason is RejectReason.UNKNOWN_ID
        and "not in the contract" in r.detail
    )


def test_remote_error_extended_dlc():
    parser = Parser("MCU")
    remote = can.Message(arbitration_id=0x100, is_extended_id=False, is_remote_frame=True, dlc=8)
    error = can.Message(arbitration_id=0, is_error_frame=True)
    ext = can.Message(arbitration_id=0x100, is_extended_id=True, data=_ems(0).data)
    short = can.Message(arbitration_id=0x100, is_extended_id=False, data=bytes(_ems(0).data)[:7])
    fd = can.Message(arbitration_id=0x100, is_extended_id=False, is_fd=True, data=_ems(0).data)
    reasons = [parser.parse(m).reason for m in (remote, error, ext, short, fd)]  # type: ignore[union-attr]
    assert reasons == [
        RejectReason.REMOTE_OR_ERROR_FRAME,
        RejectReason.REMOTE_OR_ERROR_FRAME,
        RejectReason.EXTENDED_ID,
        RejectReason.WRONG_DLC,
        RejectReason.WRONG_DLC,
    ]
    s = parser.stats
    assert s.rejected["EMS_Engine"] == {
        RejectReason.REMOTE_OR_ERROR_FRAME: 1,
        RejectReason.WRONG_DLC: 2,
    }
    assert (
        s.by_reason[RejectReason.EXTENDED_ID] == 1
        and s.total_rejected == 5
        and s.total_accepted == 0
    )


def test_stats_snapshot_is_read_only():
    parser = Parser("MCU")
    parser.parse(_ems(0))
    stats = parser.stats
    with pytest.raises(TypeError):
        stats.accepted["EMS_Engine"] = 5  # type: ignore[index]
    parser.parse(_ems(1))
    assert stats.accepted["EMS_Engine"] == 1 and parser.stats.accepted["EMS_Engine"] == 2


def test_can_filters_match_frame_ids():
    parser = Parser("MCU")
    assert {f["can_id"] for f in parser.can_filters()} == parser.frame_ids == MCU_RX


def test_records_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        EMS.fuel_cut = True  # type: ignore[misc]
    assert math.isclose(EMS.engine_speed_rpm, 850.25)


def test_reset_of_unknown_message_is_an_error():
    with pytest.raises(KeyError):
        Parser("MCU").reset("MCU_TorqueCmd")
    with pytest.raises(KeyError):
        Packer("MCU").reset("EMS_Engine")
