"""Golden frames: typed values -> exact bytes (worked out by hand) and back.

Bytes 1..7 are derived by hand from the layout (Intel, start bit | length):
raw = round(value / factor), negative raws in two's complement of the signal width.
Byte 0 is the E2E P01 CRC, computed here with an independent bitwise CRC-8 over
[Data ID low, Data ID high, bytes 1..7] (register start 0x00, no final XOR).
"""

from __future__ import annotations

import dataclasses

import pytest

from dbc import (
    Accepted,
    BmsStatus,
    ClutchState,
    DataIdMode,
    EmsEngine,
    Gear,
    InvMotor,
    InvState,
    McuFault,
    McuMode,
    McuStatus,
    Packer,
    Parser,
    ShiftPhase,
    TcuClutchGear,
    TorqueCmd,
    VcuVehicle,
    encode_frame,
    fault_word,
    load_contract,
)

# Data IDs as written in the DBC (attribute E2EDataID), repeated here on purpose.
DATA_ID = {
    "MCU_TorqueCmd": 0x08A0,
    "MCU_Status": 0x02A8,
    "EMS_Engine": 0x0301,
    "TCU_ClutchGear": 0x0411,
    "VCU_Vehicle": 0x0512,
    "INV_Motor": 0x0613,
    "BMS_Status": 0x0720,
}
FRAME_ID = {
    "MCU_TorqueCmd": 0x0A0,
    "MCU_Status": 0x0A8,
    "EMS_Engine": 0x100,
    "TCU_ClutchGear": 0x110,
    "VCU_Vehicle": 0x120,
    "INV_Motor": 0x130,
    "BMS_Status": 0x200,
}
# field -> factor (resolution) for the round-trip tolerance
FACTOR = {
    "torque_nm": 0.01,
    "torque_avail_nm": 0.01,
    "engine_speed_rpm": 0.25,
    "ice_torque_nm": 0.1,
    "throttle_pct": 0.4,
    "clutch_position_pct": 0.1,
    "vehicle_speed_kmh": 0.01,
    "accel_pedal_pct": 0.4,
    "brake_pedal_pct": 0.4,
    "motor_speed_rpm": 0.25,
    "motor_torque_nm": 0.01,
    "voltage_v": 0.05,
    "current_a": 0.25,
    "soc_pct": 0.5,
    "discharge_limit_kw": 0.1,
    "charge_limit_kw": 0.1,
}


def _crc8_p01(data: bytes) -> int:
    crc = 0x00
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def _expected(message: str, tail_hex: str, mode: DataIdMode = DataIdMode.BOTH) -> bytes:
    tail = bytes.fromhex(tail_hex)
    assert len(tail) == 7
    data_id = DATA_ID[message]
    if mode is DataIdMode.BOTH:
        prefix = bytes([data_id & 0xFF, data_id >> 8])
    else:  # ALT: low byte for even counters, high byte for odd
        prefix = bytes([data_id & 0xFF]) if tail[0] % 2 == 0 else bytes([data_id >> 8])
    return bytes([_crc8_p01(prefix + tail)]) + tail


GOLDEN = [
    # TorqueCmd: b1 = mode<<4 | counter; b2-3 torque raw int16; b4 bit0 enable
    (TorqueCmd(-12.34, True, McuMode.TORQUE_FILL), 0, "20 2e fb 01 00 00 00"),  # -1234 = 0xFB2E
    (TorqueCmd(100.0, False, McuMode.SAFE), 14, "7e 10 27 00 00 00 00"),  # 10000 = 0x2710
    (TorqueCmd(-100.0, True, McuMode.OFF), 5, "05 f0 d8 01 00 00 00"),  # -10000 = 0xD8F0
    # McuStatus: b2-3 fault word; b4 active fault; b5-6 torque avail; b7 bits fill/antijerk/safe
    (
        McuStatus(
            fault_word({McuFault.TIMEOUT_EMS, McuFault.E2E_CRC}),
            McuFault.TIMEOUT_EMS,
            55.5,
            True,
            False,
            True,
        ),
        0,
        "00 21 00 01 ae 15 05",
    ),  # 0x21, 5550 = 0x15AE
    (
        McuStatus(0x3FF, McuFault.OVERTEMP_RESERVED, 0.0, False, True, False),
        9,
        "09 ff 03 0a 00 00 02",
    ),
    # EmsEngine: b2-3 speed/0.25; b4-5 ice torque/0.1 int16; b6 throttle/0.4; b7 idle|fuelcut<<1
    (EmsEngine(850.25, -12.3, 0.0, True, False), 0, "00 49 0d 85 ff 00 01"),  # 3401, -123 = 0xFF85
    (EmsEngine(8000.0, 300.0, 100.0, False, True), 3, "03 00 7d b8 0b fa 02"),  # 32000, 3000, 250
    (EmsEngine(0.0, -100.0, 40.0, False, False), 14, "0e 00 00 18 fc 64 00"),  # -1000 = 0xFC18, 100
    # TcuClutchGear: b1 = phase<<4 | counter; b2-3 clutch/0.1; b4 = target<<4 | selected;
    # b5 = shift_in_progress | clutch_state<<1
    (
        TcuClutchGear(
            ShiftPhase.SYNCHRONISING, 100.0, Gear.NEUTRAL, Gear.GEAR_3, True, ClutchState.OPEN
        ),
        1,
        "31 e8 03 30 05 00 00",
    ),  # 1000 = 0x03E8
    (
        TcuClutchGear(ShiftPhase.IDLE, 0.0, Gear.GEAR_5, Gear.GEAR_5, False, ClutchState.LOCKED),
        7,
        "07 00 00 55 00 00 00",
    ),
    (
        TcuClutchGear(
            ShiftPhase.CLUTCH_CLOSING, 12.3, Gear.REVERSE, Gear.INVALID, True, ClutchState.SLIPPING
        ),
        12,
        "5c 7b 00 f6 03 00 00",
    ),  # 123 = 0x7B
    # VcuVehicle: b2-3 speed/0.01; b4 accel/0.4; b5 brake/0.4; b6 switch | enable<<1
    (VcuVehicle(123.45, 40.0, 0.0, False, True), 2, "02 39 30 64 00 02 00"),  # 12345 = 0x3039
    (VcuVehicle(250.0, 0.0, 100.0, True, True), 10, "0a a8 61 00 fa 03 00"),  # 25000 = 0x61A8
    # InvMotor: b1 = state<<4 | counter; b2-3 speed/0.25 int16; b4-5 torque/0.01 int16; b6 rejects
    (InvMotor(-1500.5, 45.67, InvState.RUNNING, 3), 4, "24 8e e8 d7 11 03 00"),  # -6002, 4567
    (InvMotor(8000.0, -100.0, InvState.FAULT, 255), 0, "40 00 7d f0 d8 ff 00"),
    (
        InvMotor(-8000.0, 0.0, InvState.WATCHDOG_ZERO, 0),
        13,
        "3d 00 83 00 00 00 00",
    ),  # -32000 = 0x8300
    # BmsStatus: bits 16-27 voltage/0.05; bits 28-39 current/0.25 int12; b5 soc/0.5; b6, b7 kW/0.1
    (BmsStatus(48.2, -123.25, 55.5, 12.5, 8.0), 6, "06 c4 33 e1 6f 7d 50"),  # 964=0x3C4, -493=0xE13
    (
        BmsStatus(200.0, 500.0, 100.0, 25.0, 0.0),
        11,
        "0b a0 0f 7d c8 fa 00",
    ),  # 4000=0xFA0, 2000=0x7D0
    (BmsStatus(0.0, -500.0, 0.0, 0.0, 25.0), 0, "00 00 00 83 00 00 fa"),  # -2000 = 0x830
]


def _id(case):
    record, counter, _ = case
    return f"{type(record).MESSAGE}-{counter}"


@pytest.mark.parametrize("case", GOLDEN, ids=_id)
def test_encode_golden(case):
    record, counter, tail = case
    name = type(record).MESSAGE
    frame = encode_frame(record, counter)
    assert frame.arbitration_id == FRAME_ID[name]
    assert not frame.is_extended_id and frame.dlc == 8
    assert bytes(frame.data).hex(" ") == _expected(name, tail).hex(" ")


@pytest.mark.parametrize("case", GOLDEN, ids=_id)
def test_decode_golden(case):
    record, counter, tail = case
    name = type(record).MESSAGE
    parser = Parser(None)
    import can

    result = parser.parse(
        can.Message(
            arbitration_id=FRAME_ID[name],
            is_extended_id=False,
            data=_expected(name, tail),
            timestamp=1.5,
        )
    )
    assert isinstance(result, Accepted), result
    assert result.message == name and result.counter == counter and result.timestamp_s == 1.5
    for f in dataclasses.fields(record):
        got, want = getattr(result.record, f.name), getattr(record, f.name)
        if f.name in FACTOR:
            assert abs(got - want) <= FACTOR[f.name] / 2 + 1e-9, f.name
        else:
            assert got == want and type(got) is type(want), f.name


def test_every_message_has_golden_frames():
    assert {type(r).MESSAGE for r, _, _ in GOLDEN} == set(load_contract().message_names)


def test_data_ids_as_in_dbc():
    c = load_contract()
    assert {n: c.e2e_data_id(n) for n in c.message_names} == DATA_ID


def test_alt_mode_golden():
    # counter 0 (even: Data ID low byte) and counter 1 (odd: high byte)
    packer = Packer("MCU", mode=DataIdMode.ALT)
    f0 = packer.pack(TorqueCmd(-12.34, True, McuMode.TORQUE_FILL))
    f1 = packer.pack(TorqueCmd(-12.34, True, McuMode.TORQUE_FILL))
    assert bytes(f0.data) == _expected("MCU_TorqueCmd", "20 2e fb 01 00 00 00", DataIdMode.ALT)
    assert bytes(f1.data) == _expected("MCU_TorqueCmd", "21 2e fb 01 00 00 00", DataIdMode.ALT)
    alt = Parser("INV", mode=DataIdMode.ALT)
    assert isinstance(alt.parse(f0), Accepted) and isinstance(alt.parse(f1), Accepted)
    both = Parser("INV")
    assert both.parse(f0).reason.name == "CRC_MISMATCH"  # type: ignore[union-attr]


def test_packer_counts_0_to_14_and_wraps():
    packer = Packer("EMS")
    record = EmsEngine(850.25, -12.3, 0.0, True, False)
    counters = [packer.pack(record, timestamp_s=0.01 * k).data[1] & 0x0F for k in range(32)]
    assert counters == [k % 15 for k in range(32)]
    frame = packer.pack(record, timestamp_s=0.42)
    assert frame.timestamp == 0.42
    assert packer.next_counter("EMS_Engine") == 3
    packer.reset()
    assert bytes(packer.pack(record).data) == _expected("EMS_Engine", "00 49 0d 85 ff 00 01")
