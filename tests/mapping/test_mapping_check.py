"""`hil check-dbc --map`: the example passes; every kind of mistake is named exactly."""

from __future__ import annotations

import pytest

from dbc.check import Severity
from dbc.mapped.check import check_mapping, load_mapping, main_check_mapping
from dbc.mapped.format import MappingError, example_paths
from dbc.mapped.quantities import quantity_catalogue
from hil.cli.main import main

EXAMPLE_MAP, EXAMPLE_DBC = example_paths()


def test_example_passes_with_one_warning():
    report = check_mapping(EXAMPLE_MAP)
    assert report.ok, report.errors
    assert [(f.severity, f.where) for f in report.findings] == [(Severity.WARNING, "quantities")]
    assert "idle_active" in report.findings[0].text
    # every quantity but idle_active is bound; six messages, one of them received
    assert len(report.rows) == len(quantity_catalogue()) - 1
    assert len(report.resolved.messages) == 6
    assert [p.name for p in report.resolved.plans()] == [
        "ECM_EngData",
        "TCM_GearClutch",
        "VCM_VehData",
        "PIM_MotorState",
        "EDU_TrqReq",
        "BECM_Pack",
    ]


def test_cli_check_dbc_map(capsys):
    assert main(["check-dbc", "--map", str(EXAMPLE_MAP)]) == 0
    out = capsys.readouterr().out
    assert "OK (0 error(s), 1 warning(s))" in out
    assert "0x18FF3C40 BECM_Pack" in out and "0,1" in out
    assert "E2E P01 Data ID 0x01A0 (BOTH), CRC byte 7, counter bits 52..55" in out
    assert "v = -(q * 0.10472)" in out  # rpm -> rad/s, machine sense of rotation
    assert "-100..100 % -> -54..54 Nm" in out  # torque request decoded range
    # the DBC may be given explicitly
    assert main(["check-dbc", "--map", str(EXAMPLE_MAP), str(EXAMPLE_DBC)]) == 0


def test_cli_errors_exit_1_and_unreadable_exit_2(tmp_path, capsys, edited):
    bad = edited([('signal = "ECM_EngSpd"', 'signal = "ECM_EngSpeed"')])
    assert main(["check-dbc", "--map", str(bad)]) == 1
    assert "FAILED (1 error(s)" in capsys.readouterr().out
    broken = tmp_path / "broken.toml"
    broken.write_text("[bench\n")
    assert main(["check-dbc", "--map", str(broken)]) == 2
    assert "not valid TOML" in capsys.readouterr().err  # errors go to stderr
    assert main_check_mapping(str(tmp_path / "none.toml"), None)[0] == 2
    nodbc = edited([('dbc = "acme_edrive.dbc"', 'dbc = "missing.dbc"')])
    code, text = main_check_mapping(str(nodbc), None)
    assert code == 2 and "missing.dbc: no such DBC file" in text


# (id, mapping edits, DBC edits, where, text the finding must contain)
CASES = [
    (
        "unknown-message",
        [
            (
                'message = "ECM_EngData"\nsignal = "ECM_EngSpd"',
                'message = "ECM_EngDat"\nsignal = "ECM_EngSpd"',
            )
        ],
        [],
        "quantities.engine_speed_rpm",
        "message 'ECM_EngDat' is not in acme_edrive.dbc; did you mean ECM_EngData?",
    ),
    (
        "unknown-signal",
        [('signal = "ECM_EngSpd"', 'signal = "ECM_EngSpeed"')],
        [],
        "quantities.engine_speed_rpm",
        "signal 'ECM_EngSpeed' is not in message ECM_EngData; did you mean ECM_EngSpd?",
    ),
    (
        "signal-in-other-message",
        [
            (
                'message = "VCM_VehData"\nsignal = "VCM_BrkPedal"',
                'message = "ECM_EngData"\nsignal = "VCM_BrkPedal"',
            )
        ],
        [],
        "quantities.brake_pedal_pct",
        "signal 'VCM_BrkPedal' is not in message ECM_EngData (it is in VCM_VehData)",
    ),
    (
        "sender-not-plant",
        [('"BECM", "PIM"]', '"BECM"]')],
        [],
        "quantities.motor_speed_rpm",
        "PIM_MotorState is sent by PIM, not by a plant-side node (ECM, TCM, VCM, BECM): the bench "
        "only sends what the ECUs it emulates send",
    ),
    (
        "rx-from-plant",
        [
            (
                'message = "EDU_TrqReq"\nsignal = "EDU_TrqEna"',
                'message = "PIM_MotorState"\nsignal = "PIM_CmdRejCnt"',
            ),
            (
                '[quantities.inverter_cmd_rejects]\nmessage = "PIM_MotorState"\n'
                'signal = "PIM_CmdRejCnt"\n',
                "",
            ),
        ],
        [],
        "quantities.torque_enable",
        "PIM_MotorState is sent by plant-side node(s) PIM: torque_enable must come from the "
        "controller",
    ),
    (
        "range-not-covered",
        [],
        [
            (
                "ECM_EngSpd : 7|16@0+ (0.125,0) [0|8191.875]",
                "ECM_EngSpd : 7|16@0+ (0.125,0) [0|6000]",
            )
        ],
        "quantities.engine_speed_rpm",
        "ECM_EngData.ECM_EngSpd covers 0..6000 rpm, but engine_speed_rpm 0..8000 rpm needs "
        "0..8000 rpm",
    ),
    (
        "offset-wrong",
        [("scale = -0.01\noffset = 1.0", "scale = -0.01")],
        [],
        "quantities.clutch_position_pct",
        "covers 0..1.023, but clutch_position_pct 0..100 % needs -1..0",
    ),
    (
        "cycle-time-missing",
        [],
        [('BA_ "GenMsgCycleTime" BO_ 200 10;\n', "")],
        "messages.ECM_EngData",
        "ECM_EngData has no GenMsgCycleTime: the bench cannot schedule it",
    ),
    (
        "crc-overlaps-signal",
        [('crc_signal = "TCM_CRC"                 # byte 7', "crc_byte = 6")],
        [],
        "messages.TCM_GearClutch",
        "CRC byte 6 overlaps signal TCM_Counter (bits 52..55)",
    ),
    (
        "counter-overlaps-signal",
        [('counter_signal = "ECM_AliveCtr"', "counter_bit = 52")],
        [],
        "messages.ECM_EngData",
        "counter bits 52..55 overlaps signal ECM_CoolantTemp (bits 48..55)",
    ),
    (
        "p01-counter-not-nibble",
        [("crc_byte = 7\ncounter_bit = 52", "crc_byte = 7\ncounter_bit = 50")],
        [],
        "messages.EDU_TrqReq",
        "E2E P01 counter must be 4 bits on a nibble boundary (CounterOffset a multiple of 4), "
        "is bits 50..53",
    ),
    (
        "p01-no-data-id",
        [("data_id = 0x0D05\n", "")],
        [],
        "messages.TCM_GearClutch",
        "E2E P01 needs data_id (0..0xFFFF)",
    ),
    (
        "p01-no-crc-position",
        [("data_id = 0x01A0\ncrc_byte = 7\n", "data_id = 0x01A0\n")],
        [],
        "messages.EDU_TrqReq",
        "E2E P01 needs the CRC position: crc_byte or crc_signal",
    ),
    (
        "p02-fixed-header",
        [('protection = "P02"', 'protection = "P02"\ncrc_byte = 7')],
        [],
        "messages.VCM_VehData",
        "E2E P02 has a fixed header: the CRC is byte 0, not byte 7",
    ),
    (
        "counter-too-wide",
        [
            (
                'counter_signal = "ECM_AliveCtr"',
                'counter_signal = "ECM_AliveCtr"\ncounter_modulus = 32',
            )
        ],
        [],
        "messages.ECM_EngData",
        "counter_modulus 32 does not fit in 4 bits",
    ),
    (
        "data-id-twice",
        [("data_id = 0x0180", "data_id = 0x0D05")],
        [],
        "messages.PIM_MotorState",
        "data_id 0x0D05 is also used by TCM_GearClutch",
    ),
    (
        "enum-no-such-member",
        [('GEAR_5 = "G5", REVERSE', 'GEAR_5 = "G5", GEAR_6 = 6, REVERSE')],
        [],
        "quantities.gear_selected",
        "values.GEAR_6: Gear has no such member",
    ),
    (
        "enum-name-not-in-table",
        [('SYNCHRONISING = "Sync"', 'SYNCHRONISING = "Synch"')],
        [],
        "quantities.shift_phase",
        "values.SYNCHRONISING = 'Synch' is not in the value table of TCM_GearClutch.TCM_ShiftState",
    ),
    (
        "enum-member-missing",
        [('GEAR_OUT = "GearOut", ', "")],
        [],
        "quantities.shift_phase",
        "values: GEAR_OUT have no raw value; the bench sends them",
    ),
    (
        "rx-enum-ambiguous",
        [('SAFE = "Fault"', 'SAFE = "Derate"')],
        [],
        "quantities.mcu_mode",
        "raw 6 is mapped to both SAFE_RAMP and SAFE",
    ),
    (
        "required-missing",
        [('[quantities.soc_pct]\nmessage = "BECM_Pack"\nsignal = "BECM_SOC"\n', "")],
        [],
        "quantities.soc_pct",
        "required quantity (BMS_Status.soc_pct, %) is not mapped; bind it or "
        "list it in [bench] not_mapped",
    ),
    (
        "unknown-quantity",
        [("[quantities.fuel_cut]", "[quantities.fuel_cutoff]")],
        [],
        "quantities.fuel_cutoff",
        "unknown quantity; did you mean fuel_cut?",
    ),
    (
        "unknown-key",
        [("scale = -0.01", "scal = -0.01")],
        [],
        "quantities.clutch_position_pct.scal",
        "unknown key; did you mean scale",
    ),
    (
        "key-for-other-kind",
        [("invert = true", "invert = true\nscale = 2.0")],
        [],
        "quantities.motor_enable.scale",
        "does not apply to a bool quantity (it takes invert)",
    ),
    (
        "no-unit-conversion",
        [('unit = "m/s"', 'unit = "furlong/s"')],
        [],
        "quantities.vehicle_speed_kmh",
        "no built-in conversion from 'km/h' to 'furlong/s'",
    ),
    (
        "signal-twice",
        [('signal = "VCM_AccPedal"', 'signal = "VCM_BrkPedal"')],
        [],
        "quantities.brake_pedal_pct",
        "VCM_VehData.VCM_BrkPedal already carries accel_pedal_pct",
    ),
    (
        "mux-selector-bound",
        [('signal = "BECM_SOC"', 'signal = "BECM_MuxSel"')],
        [],
        "quantities.soc_pct",
        "BECM_Pack.BECM_MuxSel is the multiplexer selector",
    ),
    (
        "constant-out-of-range",
        [("ECM_CoolantTemp = 90.0", "ECM_CoolantTemp = 500.0")],
        [],
        "messages.ECM_EngData",
        "constants.ECM_CoolantTemp = 500 outside -40..215",
    ),
    (
        "constant-unknown",
        [("ECM_CoolantTemp = 90.0", "ECM_CoolTemp = 90.0")],
        [],
        "messages.ECM_EngData",
        "constants.ECM_CoolTemp is not a signal of ECM_EngData; did you mean ECM_CoolantTemp?",
    ),
    (
        "unknown-node",
        [('"BECM", "PIM"]', '"BECM", "PIMX"]')],
        [],
        "bench",
        "plant_nodes: 'PIMX' is not a node of acme_edrive.dbc; did you mean PIM?",
    ),
    (
        "rx-two-messages",
        [
            (
                'message = "EDU_TrqReq"\nsignal = "EDU_TrqEna"',
                'message = "EDU_Diag"\nsignal = "EDU_DtcCount"',
            )
        ],
        [],
        "quantities",
        "the received quantities must share one message, are in EDU_TrqReq: "
        "torque_cmd_nm, mcu_mode; EDU_Diag: torque_enable",
    ),
    (
        "options-unknown-message",
        [("[messages.BECM_Pack]", "[messages.BECM_Pak]")],
        [],
        "messages.BECM_Pak",
        "message 'BECM_Pak' is not in acme_edrive.dbc; did you mean BECM_Pack?",
    ),
    (
        "nibble-mode",
        [('data_id_mode = "ALT"', 'data_id_mode = "NIBBLE"')],
        [],
        "messages.PIM_MotorState",
        "(NIBBLE is not supported)",
    ),
]


@pytest.mark.parametrize(
    "toml_edits,dbc_edits,where,text", [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_mistake_is_named(edited, toml_edits, dbc_edits, where, text):
    report = check_mapping(edited(toml_edits, dbc_edits))
    assert not report.ok and report.resolved is None
    hits = [f for f in report.errors if f.where == where and text in f.text]
    assert hits, "\n".join(f"{f.where}: {f.text}" for f in report.findings)


def test_declared_range_accepts_a_narrower_signal(edited):
    edits = [('signal = "ECM_EngSpd"', 'signal = "ECM_EngSpd"\nrange = [0, 6000]')]
    path = edited(edits, [("[0|8191.875]", "[0|6000]")])
    assert check_mapping(path).ok


def test_not_mapped_excuses_a_required_quantity(edited):
    path = edited(
        [
            ('[quantities.soc_pct]\nmessage = "BECM_Pack"\nsignal = "BECM_SOC"\n', ""),
            ("not_mapped = []", 'not_mapped = ["soc_pct"]'),
        ]
    )
    report = check_mapping(path)
    assert report.ok, report.errors
    assert any(f.where == "messages.BECM_Pack" and "BECM_SOC" in f.text for f in report.findings)


def test_unit_mismatch_without_scale_is_a_warning(edited):
    path = edited([('unit = "m/s"                           # km/h -> m/s (scale 1/3.6)\n', "")])
    report = check_mapping(path)
    texts = [f.text for f in report.findings if f.where == "quantities.vehicle_speed_kmh"]
    assert any("is in 'm/s', vehicle_speed_kmh in 'km/h'" in t for t in texts), texts


def test_load_mapping_names_first_error_and_count(edited):
    path = edited(
        [
            ('signal = "ECM_EngSpd"', 'signal = "ECM_EngSpeed"'),
            ('signal = "ECM_IndTrq"', 'signal = "ECM_IndTorque"'),
        ]
    )
    with pytest.raises(
        MappingError,
        match=r"quantities.engine_speed_rpm: signal 'ECM_EngSpeed'"
        r".*\(and 1 more\).*hil check-dbc --map",
    ):
        load_mapping(path)
