"""The A2L (ASAM MCD-2 MC 1.71) of the ECU emulator, generated from the same tables the
XCP slave serves: :data:`~ecu_sim.calibration.CALIBRATION` (CHARACTERISTIC: address, type,
unit, limits) and :data:`~ecu_sim.measurements.MEASUREMENTS` (MEASUREMENT), with the XCP on
CAN ``IF_DATA`` (protocol layer, dynamic DAQ with the controller-step event, CAN IDs from
:data:`dbc.services.SERVICE_IDS`, passed in).

The A2ML block (the ASAM XCP meta-language that describes ``IF_DATA XCP``) is passed in
(``hil a2l --a2ml`` takes the one pyxcp ships); without it a tool that needs it takes it from
its own XCP driver.
"""

from __future__ import annotations

from collections.abc import Iterable

from ecu_sim.calibration import CAL_BASE, CAL_SIZE, CALIBRATION, AsamType, CalParam
from ecu_sim.measurements import MEAS_BASE, MEAS_SIZE, MEASUREMENTS, Measurement
from ecu_sim.uds import SOFTWARE_VERSION
from ecu_sim.xcp.slave import XcpSlaveConfig

__all__ = ["a2l_text"]

_FORMAT = {AsamType.FLOAT32_IEEE: "%10.4", AsamType.UBYTE: "%3.0", AsamType.UWORD: "%5.0"}


def _cm_name(unit: str, t: AsamType) -> str:
    stem = "".join(c if c.isalnum() else "_" for c in unit) or "none"
    return f"CM_{stem}_{'F' if t is AsamType.FLOAT32_IEEE else 'I'}"


def _num(x: float) -> str:
    return f"{x:.10g}"


def _compu_methods(items: Iterable[tuple[str, AsamType]]) -> list[str]:
    out = []
    for unit, t in sorted(set(items), key=lambda u: _cm_name(*u)):
        fmt = _FORMAT.get(t, "%10.0")
        out.append(
            f'    /begin COMPU_METHOD {_cm_name(unit, t)} "identity, {unit or "no unit"}"\n'
            f'      IDENTICAL "{fmt}" "{unit}"\n'
            "    /end COMPU_METHOD"
        )
    return out


def _characteristic(p: CalParam) -> str:
    kind = "VAL_BLK" if p.count > 1 else "VALUE"
    lines = [
        f'    /begin CHARACTERISTIC {p.name} "ControllerParams.{p.name}"',
        f"      {kind} 0x{p.address:08X} RL_{p.asam_type.name} 0"
        f" {_cm_name(p.unit, p.asam_type)} {_num(p.lower)} {_num(p.upper)}",
    ]
    if p.count > 1:
        lines.append(f"      MATRIX_DIM {p.count} 1 1")
    if p.unit:
        lines.append(f'      PHYS_UNIT "{p.unit}"')
    lines.append("    /end CHARACTERISTIC")
    return "\n".join(lines)


def _measurement(m: Measurement) -> str:
    lines = [
        f'    /begin MEASUREMENT {m.name} "{m.description}"',
        f"      {m.asam_type.name} {_cm_name(m.unit, m.asam_type)} 0 0"
        f" {_num(m.lower)} {_num(m.upper)}",
        f"      ECU_ADDRESS 0x{m.address:08X}",
    ]
    if m.unit:
        lines.append(f'      PHYS_UNIT "{m.unit}"')
    lines.append("    /end MEASUREMENT")
    return "\n".join(lines)


def _if_data(cfg: XcpSlaveConfig, can_id_master: int, can_id_slave: int, bitrate: int) -> str:
    events = "\n".join(
        f'        /begin EVENT "{name}" "{name[:8]}" {i} DAQ 0xFF {cycle_ms} 6 0\n'
        "        /end EVENT"
        for i, (name, cycle_ms) in enumerate(cfg.event_channels)
    )
    return f"""    /begin IF_DATA XCP
      /begin PROTOCOL_LAYER
        0x0100 2000 2000 2000 2000 2000 2000 2000 {cfg.max_cto} {cfg.max_dto}
        BYTE_ORDER_MSB_LAST ADDRESS_GRANULARITY_BYTE
        OPTIONAL_CMD GET_COMM_MODE_INFO
        OPTIONAL_CMD GET_ID
        OPTIONAL_CMD SHORT_UPLOAD
        OPTIONAL_CMD SHORT_DOWNLOAD
        OPTIONAL_CMD DOWNLOAD
        OPTIONAL_CMD GET_DAQ_PROCESSOR_INFO
        OPTIONAL_CMD GET_DAQ_RESOLUTION_INFO
        OPTIONAL_CMD GET_DAQ_EVENT_INFO
        OPTIONAL_CMD FREE_DAQ
        OPTIONAL_CMD ALLOC_DAQ
        OPTIONAL_CMD ALLOC_ODT
        OPTIONAL_CMD ALLOC_ODT_ENTRY
      /end PROTOCOL_LAYER
      /begin DAQ
        DYNAMIC 0 {len(cfg.event_channels)} 0 OPTIMISATION_TYPE_DEFAULT ADDRESS_EXTENSION_FREE
        IDENTIFICATION_FIELD_TYPE_ABSOLUTE GRANULARITY_ODT_ENTRY_SIZE_DAQ_BYTE
        {cfg.max_dto - 1} NO_OVERLOAD_INDICATION
{events}
      /end DAQ
      /begin XCP_ON_CAN
        0x0100
        CAN_ID_MASTER 0x{can_id_master:X}
        CAN_ID_SLAVE 0x{can_id_slave:X}
        BAUDRATE {bitrate}
      /end XCP_ON_CAN
    /end IF_DATA"""


def a2l_text(
    can_id_master: int,
    can_id_slave: int,
    *,
    bitrate: int = 500_000,
    version: str = "",
    a2ml: str = "",
) -> str:
    """The A2L of the MCU emulator.

    Parameters
    ----------
    can_id_master, can_id_slave:
        XCP on CAN identifiers: commands to the ECU, responses and DAQ from it.
    bitrate:
        Bus bit rate in bit/s (the contract's 500 kbit/s).
    version:
        Version string for the HEADER (default: the emulator's software version).
    a2ml:
        The A2ML declarations (without ``/begin A2ML``), or "" for none.
    """
    cfg = XcpSlaveConfig()
    units = [(p.unit, p.asam_type) for p in CALIBRATION]
    units += [(m.unit, m.asam_type) for m in MEASUREMENTS]
    layouts = "\n".join(
        f"    /begin RECORD_LAYOUT RL_{t.name}\n"
        f"      FNC_VALUES 1 {t.name} ROW_DIR DIRECT\n"
        "    /end RECORD_LAYOUT"
        for t in sorted({p.asam_type for p in CALIBRATION}, key=lambda t: t.name)
    )
    parts = [
        "ASAP2_VERSION 1 71",
        '/begin PROJECT MHEV_HIL "mhev-hil: motor-controller ECU emulator"',
        f'  /begin HEADER "MCU emulator" VERSION "{version or SOFTWARE_VERSION}"',
        "  /end HEADER",
        '  /begin MODULE MCU "motor controller (emulated), calibration page and RAM"',
        *([f"    /begin A2ML\n{a2ml}\n    /end A2ML"] if a2ml else []),
        '    /begin MOD_COMMON ""',
        "      BYTE_ORDER MSB_LAST",
        "      ALIGNMENT_BYTE 1 ALIGNMENT_WORD 2 ALIGNMENT_LONG 4 ALIGNMENT_FLOAT32_IEEE 4",
        "    /end MOD_COMMON",
        '    /begin MOD_PAR ""',
        f'      /begin MEMORY_SEGMENT CAL_PAGE "calibration page" DATA FLASH INTERN'
        f" 0x{CAL_BASE:08X} 0x{CAL_SIZE:X} -1 -1 -1 -1 -1",
        "      /end MEMORY_SEGMENT",
        f'      /begin MEMORY_SEGMENT MEAS_RAM "measurement RAM" VARIABLES RAM INTERN'
        f" 0x{MEAS_BASE:08X} 0x{MEAS_SIZE:X} -1 -1 -1 -1 -1",
        "      /end MEMORY_SEGMENT",
        "    /end MOD_PAR",
        _if_data(cfg, can_id_master, can_id_slave, bitrate),
        *_compu_methods(units),
        layouts,
        *(_characteristic(p) for p in CALIBRATION),
        *(_measurement(m) for m in MEASUREMENTS),
        "  /end MODULE",
        "/end PROJECT",
        "",
    ]
    return "\n".join(parts)
