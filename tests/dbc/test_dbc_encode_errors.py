"""Strict encoding: bad values raise EncodeError naming message and signal; nothing is clipped."""

from __future__ import annotations

import dataclasses
import math

import pytest

from dbc import (
    ClutchState,
    ContractError,
    EmsEngine,
    EncodeError,
    Gear,
    InvMotor,
    InvState,
    McuFault,
    McuMode,
    McuStatus,
    Packer,
    ShiftPhase,
    TcuClutchGear,
    TorqueCmd,
    encode_frame,
)

CMD = TorqueCmd(10.0, True, McuMode.DAMPING)
STATUS = McuStatus(0, McuFault.NONE, 50.0, False, False, False)
TCU = TcuClutchGear(ShiftPhase.IDLE, 0.0, Gear.GEAR_1, Gear.GEAR_1, False, ClutchState.LOCKED)
INV = InvMotor(0.0, 0.0, InvState.READY, 0)


@pytest.mark.parametrize(
    "record, signal",
    [
        (dataclasses.replace(CMD, torque_nm=math.nan), "MCU_TorqueCmd_Nm"),
        (dataclasses.replace(CMD, torque_nm=math.inf), "MCU_TorqueCmd_Nm"),
        (dataclasses.replace(CMD, torque_nm=100.001), "MCU_TorqueCmd_Nm"),
        (dataclasses.replace(CMD, torque_nm=-100.5), "MCU_TorqueCmd_Nm"),
        (dataclasses.replace(CMD, torque_nm="10"), "MCU_TorqueCmd_Nm"),
        (dataclasses.replace(CMD, torque_nm=None), "MCU_TorqueCmd_Nm"),
        (dataclasses.replace(CMD, torque_nm=True), "MCU_TorqueCmd_Nm"),
        (dataclasses.replace(CMD, enable=2), "MCU_TorqueEnable"),
        (dataclasses.replace(CMD, enable=0.5), "MCU_TorqueEnable"),
        (dataclasses.replace(CMD, mode=8), "MCU_Mode"),
        (dataclasses.replace(CMD, mode=2.0), "MCU_Mode"),
        (dataclasses.replace(STATUS, fault_word=1024), "MCU_FaultWord"),
        (dataclasses.replace(STATUS, fault_word=-1), "MCU_FaultWord"),
        (dataclasses.replace(STATUS, active_fault=11), "MCU_ActiveFault"),
        (dataclasses.replace(STATUS, torque_avail_nm=-0.01), "MCU_TorqueAvail_Nm"),
        (dataclasses.replace(TCU, gear_selected=7), "TCU_GearSelected"),
        (dataclasses.replace(TCU, clutch_position_pct=100.1), "TCU_ClutchPosition_pct"),
        (dataclasses.replace(TCU, clutch_state=3), "TCU_ClutchState"),
        (dataclasses.replace(INV, cmd_rejects=256), "INV_CmdRejects"),
        (dataclasses.replace(INV, state=5), "INV_State"),
        (dataclasses.replace(INV, motor_speed_rpm=-8000.25), "INV_MotorSpeed_rpm"),
        (EmsEngine(8000.1, 0.0, 0.0, False, False), "EMS_EngineSpeed_rpm"),
    ],
)
def test_bad_field_raises_naming_message_and_signal(record, signal):
    with pytest.raises(EncodeError) as info:
        encode_frame(record, 0)
    err = info.value
    assert err.message == type(record).MESSAGE and err.signal == signal
    assert f"{type(record).MESSAGE}.{signal}" in str(err)
    assert isinstance(err, ContractError)


def test_limits_themselves_encode():
    for torque in (-100.0, 100.0, 0.0):
        encode_frame(dataclasses.replace(CMD, torque_nm=torque), 0)
    encode_frame(dataclasses.replace(STATUS, fault_word=1023), 0)
    encode_frame(dataclasses.replace(CMD, enable=1), 0)  # 0/1 ints are fine for flags
    encode_frame(dataclasses.replace(CMD, mode=7), 0)  # plain ints in the value table too


@pytest.mark.parametrize("counter", [-1, 15, 16, 1.0, True])
def test_bad_counter(counter):
    with pytest.raises(EncodeError) as info:
        encode_frame(CMD, counter)
    assert info.value.signal == "MCU_TorqueCmd_Counter"


def test_packer_only_packs_its_node_and_keeps_counter_on_error():
    packer = Packer("MCU")
    assert packer.messages == ("MCU_TorqueCmd", "MCU_Status")
    with pytest.raises(EncodeError, match="EMS_Engine"):
        packer.pack(EmsEngine(0.0, 0.0, 0.0, False, False))
    with pytest.raises(EncodeError):
        packer.pack(object())  # type: ignore[arg-type]
    packer.pack(CMD)
    with pytest.raises(EncodeError):
        packer.pack(dataclasses.replace(CMD, torque_nm=math.nan))
    assert packer.next_counter("MCU_TorqueCmd") == 1  # the failed frame consumed nothing
    assert packer.pack(CMD).data[1] & 0x0F == 1


def test_nibble_mode_refused():
    from dbc import DataIdMode

    with pytest.raises(ValueError):
        Packer("MCU", mode=DataIdMode.NIBBLE)


def test_unknown_node_refused():
    with pytest.raises(ContractError, match="XYZ"):
        Packer("XYZ")
