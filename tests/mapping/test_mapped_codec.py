"""The mapped codec: bit fields and CRCs against references, golden bytes, round trips, rejects."""

from __future__ import annotations

import math

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import dbc
from dbc.e2e_profiles import DataIdMode, p01_crc
from dbc.mapped.check import load_mapping
from dbc.mapped.codec import MappedFrame, MappedPacker, MappedParser, MappedRecordParser
from dbc.mapped.e2e import extract_bits, insert_bits, p01_crc_at, signal_bits
from dbc.mapped.quantities import Direction, quantity_catalogue


def _values(**over):
    """A full set of plant-side quantity values (the catalogue's defaults, overridden)."""
    out = {q.name: q.default for q in quantity_catalogue().values() if q.direction is Direction.TX}
    out["gear_target"] = dbc.Gear.NEUTRAL
    out.update(over)
    return out


def _frame(packer, name, **over):
    return packer.pack(name, _values(**over), timestamp_s=0.0)


# -- references ------------------------------------------------------------------------
def test_bit_fields_agree_with_cantools(example_mapping):
    """For every signal of the example DBC (Intel and Motorola), the absolute bit positions
    hold exactly the raw value cantools encodes."""
    db = example_mapping.contract.database
    for msg in db.messages:
        for sig in msg.signals:
            bits = signal_bits(sig)
            assert len(bits) == sig.length
            raws = (1, (1 << sig.length) - 1, 0b1011 % (1 << sig.length))
            if sig.is_multiplexer:  # the selector: only pages the DBC defines decode
                raws = (0, 1)
            for raw in raws:
                data = bytearray(msg.length)
                insert_bits(data, bits, raw)
                if sig.is_multiplexer or not sig.multiplexer_ids:
                    mux = {}
                else:
                    mux = {sig.multiplexer_signal: sig.multiplexer_ids[0]}
                    selector = msg.get_signal_by_name(sig.multiplexer_signal)
                    insert_bits(data, signal_bits(selector), sig.multiplexer_ids[0])
                decoded = msg.decode(bytes(data), decode_choices=False, scaling=False)
                expected = (
                    raw - (1 << sig.length) if sig.is_signed and raw >> (sig.length - 1) else raw
                )
                assert decoded[sig.name] == expected, (msg.name, sig.name, raw, mux)
                assert extract_bits(data, bits) == raw


@settings(max_examples=200, deadline=None)
@given(
    payload=st.binary(min_size=8, max_size=8),
    data_id=st.integers(0, 0xFFFF),
    mode=st.sampled_from([DataIdMode.BOTH, DataIdMode.ALT, DataIdMode.LOW]),
)
def test_p01_crc_at_byte_0_is_the_packages(payload, data_id, mode):
    counter = payload[1] & 0x0F
    assert p01_crc_at(payload, 0, data_id, mode, counter) == p01_crc(payload, data_id, mode=mode)


@settings(max_examples=100, deadline=None)
@given(
    payload=st.binary(min_size=8, max_size=8),
    crc_byte=st.integers(0, 7),
    data_id=st.integers(0, 0xFFFF),
)
def test_p01_crc_elsewhere_is_the_crc_over_the_other_bytes(payload, crc_byte, data_id):
    """AUTOSAR: the CRC runs over the Data ID and all bytes but the CRC byte, in order. With the
    other seven bytes moved behind a CRC byte 0, the package computes the same CRC."""
    counter = 3
    rest = payload[:crc_byte] + payload[crc_byte + 1 :]
    assert p01_crc_at(payload, crc_byte, data_id, DataIdMode.BOTH, counter) == p01_crc(
        bytes([0]) + rest, data_id
    )


def test_golden_torque_request(example_mapping):
    """27 Nm = 50 % of 54 Nm -> raw (50 + 100) / 0.05 = 3000 = 0xBB8, Motorola from bit 7:
    byte 0 = 0xBB, high nibble of byte 1 = 0x8; enable in bit 8; TORQUE_FILL -> 'Fill' = 4 in
    byte 2; counter 0 in bits 52..55; P01 CRC (Data ID 0x01A0) in byte 7."""
    packer = MappedPacker(example_mapping, Direction.RX)
    msg = packer.pack(
        "EDU_TrqReq",
        {"torque_cmd_nm": 27.0, "torque_enable": True, "mcu_mode": dbc.McuMode.TORQUE_FILL},
    )
    assert (msg.arbitration_id, msg.is_extended_id, msg.dlc) == (0x1A0, False, 8)
    body = bytes([0xBB, 0x81, 0x04, 0, 0, 0, 0x00])
    crc = p01_crc(bytes([0]) + body, 0x01A0)
    assert bytes(msg.data) == body + bytes([crc])
    # and the next frame carries counter 1 in the high nibble of byte 6
    nxt = packer.pack(
        "EDU_TrqReq",
        {"torque_cmd_nm": 27.0, "torque_enable": True, "mcu_mode": dbc.McuMode.TORQUE_FILL},
    )
    assert nxt.data[6] == 0x10


# -- round trips -----------------------------------------------------------------------
_TX = [q for q in quantity_catalogue().values() if q.direction is Direction.TX]


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_tx_round_trip_within_half_a_bit(example_mapping, data):
    """Any in-range values survive pack -> parse to within half a bit of their signal; enums,
    flags and counts exactly. The battery message needs both of its pages."""
    values = {}
    for q in _TX:
        if q.kind is dbc.records.FieldKind.FLOAT:
            values[q.name] = data.draw(st.floats(q.minimum, q.maximum), label=q.name)
        elif q.kind is dbc.records.FieldKind.INT:
            values[q.name] = data.draw(st.integers(int(q.minimum), int(q.maximum)), label=q.name)
        elif q.kind is dbc.records.FieldKind.BOOL:
            values[q.name] = data.draw(st.booleans(), label=q.name)
        else:
            values[q.name] = data.draw(st.sampled_from(sorted(q.emitted)), label=q.name)
    packer = MappedPacker(example_mapping)
    parser = MappedParser(example_mapping, Direction.TX)
    got = {}
    for name in packer.messages:
        for _ in example_mapping.messages[name].pages:
            res = parser.parse(packer.pack(name, values))
            assert isinstance(res, MappedFrame), res
            got.update(res.values)
    assert packer.saturated == {}
    bindings = {b.name: b for p in example_mapping.plans(Direction.TX) for b in p.bindings}
    assert set(got) == set(bindings)
    for name, b in bindings.items():
        if b.quantity.kind is dbc.records.FieldKind.FLOAT:
            tol = b.signal.scale / abs(b.qmap.scale) / 2 + 1e-9
            assert got[name] == pytest.approx(values[name], abs=tol), name
        else:
            assert int(got[name]) == int(values[name]), name


def test_pages_alternate_and_counters_wrap(example_mapping):
    packer = MappedPacker(example_mapping)
    pages = [_frame(packer, "BECM_Pack").data[0] & 0b11 for _ in range(5)]
    assert pages == [0, 1, 0, 1, 0]
    ecm = [_frame(packer, "ECM_EngData").data[7] >> 4 for _ in range(18)]
    assert ecm == list(range(16)) + [0, 1]  # plain 4-bit counter: 0..15
    tcm = [_frame(packer, "TCM_GearClutch").data[6] >> 4 for _ in range(17)]
    assert tcm == list(range(15)) + [0, 1]  # E2E P01: 0..14
    vcm = [_frame(packer, "VCM_VehData").data[1] & 0x0F for _ in range(17)]
    assert vcm == list(range(16)) + [0]  # E2E P02: 0..15


def test_sender_saturates_and_counts(example_mapping):
    packer = MappedPacker(example_mapping)
    parser = MappedParser(example_mapping, Direction.TX)
    res = parser.parse(_frame(packer, "ECM_EngData", engine_speed_rpm=9000.0))
    assert res.values["engine_speed_rpm"] == pytest.approx(8191.875)
    assert packer.saturated == {"ECM_EngData.ECM_EngSpd": 1}
    res = parser.parse(_frame(packer, "ECM_EngData", engine_speed_rpm=math.nan))
    assert res.values["engine_speed_rpm"] == 0.0


def test_conversions_on_the_wire(example_mapping):
    """Clutch release 25 % -> engagement 0.75; 3000 rpm -> -314.16 rad/s (machine sense);
    100 km/h -> 27.78 m/s; 12.5 kW -> 12500 W (page 1); motor_enable True -> inhibit 0."""
    packer = MappedPacker(example_mapping)
    db = example_mapping.contract.database

    def decode(name, **over):
        return db.decode_message(packer.plan(name).frame_id, _frame(packer, name, **over).data)

    assert decode("TCM_GearClutch", clutch_position_pct=25.0)[
        "TCM_ClutchEngagement"
    ] == pytest.approx(0.75)
    assert decode("PIM_MotorState", motor_speed_rpm=3000.0)["PIM_MotSpd"] == pytest.approx(
        -3000 * math.pi / 30, abs=0.025
    )
    assert decode("VCM_VehData", vehicle_speed_kmh=100.0)["VCM_VehSpd"] == pytest.approx(
        27.78, abs=0.005
    )
    assert decode("VCM_VehData", motor_enable=True)["VCM_EDriveInhibit"] == 0
    decode("BECM_Pack")  # page 0
    assert decode("BECM_Pack", discharge_limit_kw=12.5)["BECM_DischPwrLim"] == 12500
    gear = decode("TCM_GearClutch", gear_selected=dbc.Gear.NEUTRAL)["TCM_GearAct"]
    assert str(gear) == "N"
    assert decode("ECM_EngData")["ECM_CoolantTemp"] == 90  # constant


# -- the receive side ------------------------------------------------------------------
def _cmd(packer, torque=27.0, enable=True, mode=dbc.McuMode.TORQUE_FILL):
    return packer.pack(
        "EDU_TrqReq", {"torque_cmd_nm": torque, "torque_enable": enable, "mcu_mode": mode}
    )


def test_record_parser_gives_the_contract_record(example_mapping):
    ecu = MappedPacker(example_mapping, Direction.RX)
    plant = MappedRecordParser(example_mapping)
    res = plant.parse(_cmd(ecu, -13.5, True, dbc.McuMode.REGEN))
    assert isinstance(res, dbc.Accepted) and res.message == "MCU_TorqueCmd"
    assert res.record.torque_nm == pytest.approx(-13.5, abs=0.014)
    assert res.record.enable is True and res.record.mode is dbc.McuMode.REGEN
    assert plant.stats.accepted == {"MCU_TorqueCmd": 1}


def _again(msg, data=None, dlc=None, ext=None):
    return can.Message(
        arbitration_id=msg.arbitration_id,
        is_extended_id=msg.is_extended_id if ext is None else ext,
        data=bytes(msg.data) if data is None else data,
        dlc=msg.dlc if dlc is None else dlc,
    )


def test_rejects_in_the_documented_order(example_mapping):
    ecu = MappedPacker(example_mapping, Direction.RX)
    plant = MappedRecordParser(example_mapping)
    R = dbc.RejectReason
    first = _cmd(ecu)
    assert isinstance(plant.parse(first), dbc.Accepted)
    assert plant.parse(_again(first)).reason is R.COUNTER_REPEATED
    bad = bytearray(_cmd(ecu).data)
    bad[7] ^= 0x01
    assert plant.parse(_again(first, bytes(bad))).reason is R.CRC_MISMATCH
    assert plant.parse(_again(first, bytes(first.data[:6]), dlc=6)).reason is R.WRONG_DLC
    jump = _cmd(ecu)  # counter 2 after 0 (1 was the corrupted frame): one lost, max delta 1
    assert plant.parse(jump).reason is R.COUNTER_JUMP
    assert isinstance(plant.parse(_cmd(ecu)), dbc.Accepted)  # resynchronised
    assert plant.parse(_again(first, ext=True)).reason is R.UNKNOWN_ID
    # a mode raw value the mapping does not know, correctly protected
    plan = example_mapping.messages["EDU_TrqReq"]
    odd = bytearray(_cmd(ecu).data)
    odd[2] = 0x0F
    plan.protection.protect(odd, plan.protection.counter_of(odd))
    res = plant.parse(_again(first, bytes(odd)))
    assert res.reason is R.OUT_OF_RANGE and "EDU_OpMode value 15" in res.detail
    # counter 15 is invalid in profile 1
    inv = bytearray(_cmd(ecu).data)
    plan.protection.protect(inv, 15)
    assert plant.parse(_again(first, bytes(inv))).reason is R.COUNTER_INVALID
    assert plant.stats.rejected["MCU_TorqueCmd"][R.CRC_MISMATCH] == 1


def test_rx_sign_and_offset_inverted(edited):
    """The receive conversion is the inverse of value = sign * (q * scale + offset)."""
    path = edited([("percent_of = 54.0", "percent_of = 54.0\nsign = -1\noffset = 10.0")])
    mapping = load_mapping(path)
    ecu = MappedPacker(mapping, Direction.RX)
    res = MappedRecordParser(mapping).parse(_cmd(ecu, 20.0))
    assert res.record.torque_nm == pytest.approx(20.0, abs=0.014)
    # on the wire: -(20 * 100/54 + 10) % = -47.04 %
    db = mapping.contract.database
    assert db.decode_message(0x1A0, _cmd(ecu, 20.0).data)["EDU_TrqReqPct"] == pytest.approx(
        -(20 * 100 / 54 + 10), abs=0.03
    )
