"""The CAN contract: the DBC file and its typed codec.

``dbc/mhev.dbc`` is the single source of truth (package data). Typical use::

    from dbc import Packer, Parser, Supervisor, TorqueCmd, McuMode, Accepted

    packer = Packer("MCU")                  # counters + CRC filled in
    frame = packer.pack(TorqueCmd(torque_nm=12.5, enable=True, mode=McuMode.DAMPING))
    parser = Parser("INV")                  # accepts what INV receives
    result = parser.parse(frame)            # Accepted(...) or Rejected(reason, detail)
    supervisor = Supervisor("INV")          # ages / timeouts, time passed in
    supervisor.observe(result, now_s=0.0)

Message and signal names are spelled here only; the rest of the project uses the
records, enums and helpers below.
"""

from __future__ import annotations

from .check import CheckReport, Finding, Severity, check_contract, format_report, main_check_dbc
from .codec import MessageCodec, Packer, encode_frame, message_codec
from .contract import (
    Contract,
    clear_contract_cache,
    cycle_time_s,
    frame_ids_owned_by,
    load_contract,
    messages_received_by,
    messages_sent_by,
    read_contract,
)
from .e2e_profiles import DataIdMode
from .errors import ContractError, EncodeError
from .parser import Accepted, Parser, ParseResult, ParserStats, Rejected, RejectReason
from .records import (
    RECORD_TYPES,
    BmsStatus,
    ClutchState,
    EmsEngine,
    Gear,
    InvMotor,
    InvState,
    McuFault,
    McuMode,
    McuStatus,
    Record,
    ShiftPhase,
    TcuClutchGear,
    TorqueCmd,
    VcuVehicle,
    fault_word,
    faults_in_word,
    record_type,
)
from .schedule import ScheduleRow, ScheduleTable, frame_bits_worst_case, schedule_table
from .supervisor import Supervisor

__all__ = [
    "RECORD_TYPES",
    "Accepted",
    "BmsStatus",
    "CheckReport",
    "ClutchState",
    "Contract",
    "ContractError",
    "DataIdMode",
    "EmsEngine",
    "EncodeError",
    "Finding",
    "Gear",
    "InvMotor",
    "InvState",
    "McuFault",
    "McuMode",
    "McuStatus",
    "MessageCodec",
    "Packer",
    "ParseResult",
    "Parser",
    "ParserStats",
    "Record",
    "RejectReason",
    "Rejected",
    "ScheduleRow",
    "ScheduleTable",
    "Severity",
    "ShiftPhase",
    "Supervisor",
    "TcuClutchGear",
    "TorqueCmd",
    "VcuVehicle",
    "check_contract",
    "clear_contract_cache",
    "cycle_time_s",
    "encode_frame",
    "fault_word",
    "faults_in_word",
    "format_report",
    "frame_bits_worst_case",
    "frame_ids_owned_by",
    "load_contract",
    "main_check_dbc",
    "message_codec",
    "messages_received_by",
    "messages_sent_by",
    "read_contract",
    "record_type",
    "schedule_table",
]
