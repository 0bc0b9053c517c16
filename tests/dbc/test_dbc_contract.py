"""The DBC file: loading, helpers, enums vs value tables, check_contract, bus load."""

from __future__ import annotations

import dataclasses
import re
import shutil
import subprocess
import sys
from pathlib import Path

import cantools
import pytest

from dbc import (
    RECORD_TYPES,
    ContractError,
    Gear,
    McuFault,
    McuStatus,
    check_contract,
    cycle_time_s,
    fault_word,
    faults_in_word,
    format_report,
    frame_bits_worst_case,
    frame_ids_owned_by,
    load_contract,
    main_check_dbc,
    messages_received_by,
    messages_sent_by,
    read_contract,
    schedule_table,
)
from dbc.records import FieldKind, bindings

DBC_FILE = Path(__file__).resolve().parents[2] / "dbc" / "mhev.dbc"
PLANT = ("EMS", "TCU", "VCU", "BMS", "INV")


def test_loads_strict_with_cantools_and_dumps():
    db = cantools.database.load_file(str(DBC_FILE), strict=True)
    assert {m.name for m in db.messages} == set(RECORD_TYPES)
    assert db.dbc.attributes["Baudrate"].value == 500000
    for m in db.messages:
        assert m.length == 8 and not m.is_extended_frame and m.frame_id <= 0x7FF
        assert all(s.byte_order == "little_endian" for s in m.signals)
        assert m.dbc.attributes["E2EProfile"].value == "P01"
        crc, ctr = m.get_signal_by_name(f"{m.name}_CRC"), m.get_signal_by_name(f"{m.name}_Counter")
        assert (crc.start, crc.length, ctr.start, ctr.length, ctr.maximum) == (0, 8, 8, 4, 14)
        assert all(s.comment for s in m.signals), m.name
    out = subprocess.run(
        [sys.executable, "-m", "cantools", "dump", str(DBC_FILE)],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "MCU_TorqueCmd" in out and "Cycle time:     10 ms" in out


def test_load_contract_is_cached_package_data_and_accepts_a_user_file(tmp_path):
    c = load_contract()
    assert c is load_contract() and "package data" in c.source
    copy = tmp_path / "user.dbc"
    shutil.copy(DBC_FILE, copy)
    user = load_contract(copy)
    assert user is not c and user.source == str(copy) and user.message_names == c.message_names


def test_helpers():
    assert cycle_time_s("MCU_TorqueCmd") == 0.010 and cycle_time_s("BMS_Status") == 0.020
    assert messages_sent_by("MCU") == ("MCU_TorqueCmd", "MCU_Status")
    assert messages_received_by("MCU") == (
        "EMS_Engine",
        "TCU_ClutchGear",
        "VCU_Vehicle",
        "INV_Motor",
        "BMS_Status",
    )
    assert messages_received_by(PLANT) == ("MCU_TorqueCmd", "MCU_Status")
    assert frame_ids_owned_by(PLANT) == {0x100, 0x110, 0x120, 0x130, 0x200}
    assert frame_ids_owned_by("MCU") == {0x0A0, 0x0A8}
    c = load_contract()
    assert c.nodes == ("EMS", "TCU", "VCU", "BMS", "INV", "MCU") and c.baudrate_bps == 500_000
    assert c.sender("TCU_ClutchGear") == "TCU" and c.receivers("MCU_Status") == (
        "EMS",
        "TCU",
        "VCU",
    )
    with pytest.raises(ContractError, match="NOPE"):
        c.message("NOPE")


def test_data_ids_distinct():
    c = load_contract()
    ids = [c.e2e_data_id(n) for n in c.message_names]
    assert len(set(ids)) == len(ids)


def test_enums_equal_dbc_value_tables():
    c = load_contract()
    seen = set()
    for name, cls in RECORD_TYPES.items():
        for b in bindings(cls):
            if b.kind is FieldKind.ENUM:
                sig = c.message(name).get_signal_by_name(b.signal)
                assert {int(k): str(v) for k, v in sig.choices.items()} == {
                    m.value: m.name for m in b.enum
                }
                seen.add(b.enum.__name__)
    assert seen == {"McuMode", "McuFault", "ShiftPhase", "Gear", "ClutchState", "InvState"}


def test_records_bind_every_signal_exactly_once():
    c = load_contract()
    for name, cls in RECORD_TYPES.items():
        signals = {s.name for s in c.message(name).signals} - {f"{name}_CRC", f"{name}_Counter"}
        bound = [b.signal for b in bindings(cls)]
        assert sorted(bound) == sorted(signals), name
        for b in bindings(cls):
            if b.kind is FieldKind.BOOL:
                assert c.message(name).get_signal_by_name(b.signal).length == 1


def test_fault_word_helpers():
    assert (
        fault_word([McuFault.TIMEOUT_EMS]) == 1 and fault_word([McuFault.OVERTEMP_RESERVED]) == 512
    )
    assert fault_word([McuFault.NONE]) == 0
    every = set(McuFault) - {McuFault.NONE}
    assert fault_word(every) == 0x3FF and faults_in_word(0x3FF) == every
    assert McuStatus(0x21, McuFault.TIMEOUT_EMS, 0.0, False, False, False).faults == {
        McuFault.TIMEOUT_EMS,
        McuFault.E2E_CRC,
    }
    assert Gear(15) is Gear.INVALID


# -- check_contract ---------------------------------------------------------------------------
def test_shipped_contract_passes():
    report = check_contract()
    assert report.ok and report.findings == ()
    code, text = main_check_dbc(None)
    assert code == 0 and "OK" in text and "14.85 %" in text


def test_bus_load_matches_hand_computation():
    # 135 bits per DLC-8 frame; 4 messages at 100 Hz and 3 at 50 Hz:
    # (4 * 100 + 3 * 50) * 135 = 74 250 bit/s -> 14.85 % of 500 kbit/s.
    assert frame_bits_worst_case(8) == 47 + 64 + (34 + 64 - 1) // 4 == 135
    assert frame_bits_worst_case(0) == 55 and frame_bits_worst_case(8, extended=True) == 160
    table = schedule_table(load_contract())
    assert table.bits_per_s == pytest.approx(74_250, rel=1e-9)
    assert table.load_fraction == pytest.approx(0.1485, abs=1e-6)  # stated tolerance: 1e-6 absolute
    assert table.hyperperiod_s == pytest.approx(0.020)
    assert table.synchronous_burst_s == pytest.approx(7 * 135 / 500_000)
    assert {r.message: r.period_ticks for r in table.rows}["VCU_Vehicle"] == 20


def _mutated(tmp_path: Path, old: str, new: str, count: int = 1) -> Path:
    text = DBC_FILE.read_text()
    assert text.count(old) >= 1, old
    path = tmp_path / "mutated.dbc"
    path.write_text(text.replace(old, new, count))
    return path


@pytest.mark.parametrize(
    "old, new, where, words",
    [
        (
            'BA_ "GenMsgCycleTime" BO_ 256 10;',
            'BA_ "GenMsgCycleTime" BO_ 256 15;',
            "EMS_Engine",
            "GenMsgCycleTime must be 10 ms",
        ),
        ("SG_ EMS_FuelCut :", "SG_ EMS_FuelCutX :", "EMS_Engine.EMS_FuelCut", "signal is missing"),
        (
            "BO_ 272 TCU_ClutchGear: 8 TCU",
            "BO_ 272 TCU_ClutchGear: 8 VCU",
            "TCU_ClutchGear",
            "sender must be TCU",
        ),
        ('BA_ "E2EDataID" BO_ 512 1824;', "", "BMS_Status", "E2EDataID attribute is missing"),
        (
            'BA_ "E2EDataID" BO_ 512 1824;',
            'BA_ "E2EDataID" BO_ 512 1555;',
            "BMS_Status",
            "already used by INV_Motor",
        ),
        (
            'BA_ "E2EProfile" BO_ 304 "P01";',
            'BA_ "E2EProfile" BO_ 304 "P05";',
            "INV_Motor",
            "E2EProfile must be",
        ),
        ('4 "FAULT" ;', '4 "FAULTY" ;', "INV_Motor.INV_State", "differs from InvState"),
        (
            'BA_ "Baudrate" 500000;',
            'BA_ "Baudrate" 250000;',
            "<network>",
            "Baudrate must be 500000",
        ),
        (
            "SG_ VCU_MotorEnable : 49|1@1+",
            "SG_ VCU_MotorEnable : 49|2@1+",
            "VCU_Vehicle.VCU_MotorEnable",
            "flag must be 1 bit",
        ),
        (
            "SG_ INV_Motor_Counter : 8|4@1+",
            "SG_ INV_Motor_Counter : 8|3@1+",
            "INV_Motor.INV_Motor_Counter",
            "must be unsigned 8|4",
        ),
        # the BA_ lines then refer to an ID without a message: cantools drops them silently
        ("BO_ 512 BMS_Status", "BO_ 513 BMS_Status", "BMS_Status", "GenMsgCycleTime is missing"),
        ("SG_ EMS_FuelCut : 57|1@1+", "SG_ EMS_FuelCut : 56|1@1+", None, None),  # overlap: no parse
    ],
)
def test_mutated_copy_fails_with_a_clear_message(tmp_path, old, new, where, words):
    path = _mutated(tmp_path, old, new)
    try:
        report = check_contract(path)
    except ContractError as err:  # some mutations already break the parse
        assert where is None and str(path) in str(err)
        return
    assert not report.ok
    assert any(f.where == where and words in f.text for f in report.errors), report.errors
    code, text = main_check_dbc(str(path))
    assert code == 1 and "FAILED" in text and words in text


def test_missing_message_is_reported(tmp_path):
    text = DBC_FILE.read_text()
    # drop BMS_Status: its BO_ block and every line that refers to ID 512
    text = re.sub(r"BO_ 512 BMS_Status:.*?\n\n", "", text, flags=re.S)
    text = "\n".join(line for line in text.splitlines() if " 512 " not in line)
    path = tmp_path / "no_bms.dbc"
    path.write_text(text)
    report = check_contract(path)
    assert [f.where for f in report.errors] == ["BMS_Status"]
    assert "message is missing" in report.errors[0].text


def test_base_tick_must_divide_periods():
    report = check_contract(base_tick_s=0.003)
    assert not report.ok
    assert any("not an integer multiple of the base tick 3 ms" in f.text for f in report.errors)
    assert report.schedule.hyperperiod_s is None


def test_broken_file_gives_contract_error_not_traceback(tmp_path):
    path = _mutated(tmp_path, "BO_ 160 MCU_TorqueCmd: 8 MCU", "BO_ 160 MCU_TorqueCmd 8 MCU")
    with pytest.raises(ContractError) as info:
        read_contract(path)
    assert str(path) in str(info.value) and "cannot load DBC" in str(info.value)
    code, text = main_check_dbc(str(path))
    assert code == 2 and str(path) in text and "Traceback" not in text
    code, text = main_check_dbc(str(tmp_path / "absent.dbc"))
    assert code == 2 and "absent.dbc" in text


def test_extra_message_is_a_warning(tmp_path):
    path = _mutated(
        tmp_path,
        '\n\n\nCM_ "mhev-hil',
        "\n\nBO_ 1792 DIAG_Extra: 8 VCU\n"
        ' SG_ DIAG_X : 0|8@1+ (1,0) [0|255] "" MCU\n\n\nCM_ "mhev-hil',
    )
    report = check_contract(path)
    assert report.ok
    assert [(f.severity.value, f.where) for f in report.findings] == [("warning", "DIAG_Extra")]
    assert "DIAG_Extra" in format_report(report)


def test_weak_data_id_reported(tmp_path):
    # 0x01A0: the high byte 0x01 leaves the CRC-8 register unchanged (fixed point)
    path = _mutated(tmp_path, 'BA_ "E2EDataID" BO_ 160 2208;', 'BA_ "E2EDataID" BO_ 160 416;')
    report = check_contract(path)
    assert any(f.where == "MCU_TorqueCmd" and "high byte" in f.text for f in report.errors)


def test_records_are_dataclasses_with_message_names():
    for name, cls in RECORD_TYPES.items():
        assert dataclasses.is_dataclass(cls) and cls.MESSAGE == name
