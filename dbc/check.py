"""Start-up check of a DBC file against what the codec needs.

:func:`check_contract` returns data (a :class:`CheckReport` with findings and the
bus schedule of :mod:`dbc.schedule`); :func:`format_report` turns it into text;
:func:`main_check_dbc` is the body of ``hil check-dbc [FILE]``.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass
from enum import Enum

from .codec import FRAME_DLC, SUPPORTED_E2E_PROFILE, MessageCodec, raw_limits
from .contract import Contract, read_contract
from .e2e_profiles import DataIdMode, p01_protect
from .errors import ContractError
from .records import RECORD_TYPES, FieldKind, bindings
from .schedule import ScheduleTable, period_ticks, schedule_table

__all__ = [
    "BAUDRATE_BPS",
    "REQUIREMENTS",
    "CheckReport",
    "Finding",
    "MessageRequirement",
    "Severity",
    "check_contract",
    "format_report",
    "main_check_dbc",
]

BAUDRATE_BPS = 500_000
"""Bit rate the contract must declare (network attribute ``Baudrate``), bit/s."""
_NODES = ("EMS", "TCU", "VCU", "BMS", "INV", "MCU")


@dataclass(frozen=True)
class MessageRequirement:
    """What the codec expects of one message."""

    name: str
    sender: str
    receivers: tuple[str, ...]
    cycle_time_ms: int
    signals: tuple[str, ...]
    """Bound signals plus the E2E CRC and counter signals."""


def _requirement(
    name: str, sender: str, receivers: tuple[str, ...], cycle_ms: int
) -> MessageRequirement:
    bound = tuple(b.signal for b in bindings(RECORD_TYPES[name]))
    return MessageRequirement(
        name, sender, receivers, cycle_ms, (f"{name}_CRC", f"{name}_Counter", *bound)
    )


REQUIREMENTS: tuple[MessageRequirement, ...] = (
    _requirement("MCU_TorqueCmd", "MCU", ("INV",), 10),
    _requirement("MCU_Status", "MCU", ("EMS", "TCU", "VCU"), 20),
    _requirement("EMS_Engine", "EMS", ("MCU",), 10),
    _requirement("TCU_ClutchGear", "TCU", ("MCU",), 10),
    _requirement("VCU_Vehicle", "VCU", ("MCU",), 20),
    _requirement("INV_Motor", "INV", ("MCU",), 10),
    _requirement("BMS_Status", "BMS", ("MCU",), 20),
)
"""Every message the codec uses, with its expected sender, receivers and period."""


class Severity(Enum):
    """An error makes the contract unusable; a warning does not."""

    ERROR = "error"
    WARNING = "warning"


@dataclass(frozen=True)
class Finding:
    """One problem found in the DBC file."""

    severity: Severity
    where: str
    """``"<network>"``, a message name, or ``"<message>.<signal>"``."""
    text: str


@dataclass(frozen=True)
class CheckReport:
    """Result of :func:`check_contract`."""

    source: str
    base_tick_s: float
    findings: tuple[Finding, ...]
    schedule: ScheduleTable

    @property
    def errors(self) -> tuple[Finding, ...]:
        """Findings of severity ERROR."""
        return tuple(f for f in self.findings if f.severity is Severity.ERROR)

    @property
    def ok(self) -> bool:
        """True if there is no error (warnings allowed)."""
        return not self.errors


def _check_message(
    contract: Contract, req: MessageRequirement, base_tick_s: float
) -> Iterable[Finding]:
    E, W = Severity.ERROR, Severity.WARNING
    name = req.name
    msg = contract.message(name)
    if msg.is_extended_frame or msg.frame_id > 0x7FF:
        yield Finding(E, name, f"must have an 11-bit identifier, has 0x{msg.frame_id:X}")
    if msg.length != FRAME_DLC:
        yield Finding(E, name, f"DLC must be {FRAME_DLC}, is {msg.length}")
    if list(msg.senders) != [req.sender]:
        yield Finding(E, name, f"sender must be {req.sender}, is {list(msg.senders) or 'none'}")
    missing_rx = sorted(set(req.receivers) - set(msg.receivers))
    if missing_rx:
        yield Finding(E, name, f"receivers must include {missing_rx}")
    if not msg.cycle_time:
        yield Finding(E, name, "GenMsgCycleTime is missing")
    else:
        if msg.cycle_time != req.cycle_time_ms:
            yield Finding(
                E, name, f"GenMsgCycleTime must be {req.cycle_time_ms} ms, is {msg.cycle_time} ms"
            )
        if period_ticks(msg.cycle_time / 1000.0, base_tick_s) is None:
            yield Finding(
                E,
                name,
                f"cycle time {msg.cycle_time} ms is not an integer multiple "
                f"of the base tick {base_tick_s * 1000:g} ms",
            )
    profile = contract.e2e_profile(name)
    if profile != SUPPORTED_E2E_PROFILE:
        yield Finding(E, name, f"E2EProfile must be {SUPPORTED_E2E_PROFILE!r}, is {profile!r}")
    try:
        data_id = contract.e2e_data_id(name)
    except ContractError:
        yield Finding(E, name, "E2EDataID attribute is missing")
    else:
        if not 0 <= data_id <= 0xFFFF:
            yield Finding(E, name, f"E2EDataID must be 0..65535, is {data_id}")
    signals = {s.name: s for s in msg.signals}
    for sig_name in req.signals:
        if sig_name not in signals:
            yield Finding(E, f"{name}.{sig_name}", "signal is missing")
    for sig_name, (start, length) in ((f"{name}_CRC", (0, 8)), (f"{name}_Counter", (8, 4))):
        s = signals.get(sig_name)
        layout = None if s is None else (s.start, s.length, s.is_signed, s.scale, s.offset)
        if s is not None and layout != (start, length, False, 1, 0):
            yield Finding(
                E,
                f"{name}.{sig_name}",
                f"must be unsigned {start}|{length} with factor 1, is {s.start}|{s.length}",
            )
    for s in msg.signals:
        if s.byte_order != "little_endian":
            yield Finding(E, f"{name}.{s.name}", "must be little-endian (Intel)")
    for b in bindings(RECORD_TYPES[name]):
        s = signals.get(b.signal)
        if s is None:
            continue
        where = f"{name}.{b.signal}"
        try:
            raw_limits(s, contract.source, name)
        except ContractError as err:
            yield Finding(E, where, str(err).split(": ", 1)[-1])
        if b.kind is FieldKind.BOOL and s.length != 1:
            yield Finding(E, where, f"flag must be 1 bit, is {s.length}")
        if b.kind in (FieldKind.INT, FieldKind.ENUM) and (s.scale, s.offset) != (1, 0):
            yield Finding(E, where, "integer signal must have factor 1, offset 0")
        if b.kind is FieldKind.ENUM and b.enum is not None:
            table = {int(k): str(v) for k, v in (s.choices or {}).items()}
            expected = {int(m): m.name for m in b.enum}
            if table != expected:
                yield Finding(
                    E, where, f"value table {table} differs from {b.enum.__name__} {expected}"
                )
        if b.kind is FieldKind.FLOAT and not s.unit:
            yield Finding(W, where, "physical signal has no unit")


def _p01_crc_of_zeros(data_id: int, mode: DataIdMode, counter: int) -> int:
    buf = bytearray(FRAME_DLC)
    p01_protect(buf, data_id, mode=mode, counter=counter)
    return buf[0]


def _data_id_findings(data_ids: dict[str, int]) -> Iterable[Finding]:
    """Data IDs must be told apart by the CRC, not just be different numbers.

    For equal bytes 1..7 the P01 CRC is a bijection of the CRC-8 register state after
    the Data ID byte(s), so two messages whose states coincide cannot be told apart
    (masquerading goes undetected). Checked with an all-zero payload: in mode BOTH
    (error), and in mode ALT for even (low byte) and odd (high byte) counters
    (warning); also the high byte must change the BOTH CRC at all.
    """
    modes = (
        ("BOTH", DataIdMode.BOTH, 0, Severity.ERROR),
        ("ALT, even counter", DataIdMode.ALT, 0, Severity.WARNING),
        ("ALT, odd counter", DataIdMode.ALT, 1, Severity.WARNING),
    )
    for label, mode, counter, severity in modes:
        seen: dict[int, str] = {}
        for name, data_id in data_ids.items():
            crc = _p01_crc_of_zeros(data_id, mode, counter)
            if crc in seen:
                yield Finding(
                    severity,
                    name,
                    f"E2EDataID 0x{data_id:04X} gives the same CRC as {seen[crc]} in mode {label}",
                )
            seen.setdefault(crc, name)
    for name, data_id in data_ids.items():
        if _p01_crc_of_zeros(data_id, DataIdMode.BOTH, 0) == _p01_crc_of_zeros(
            data_id, DataIdMode.LOW, 0
        ):
            yield Finding(
                Severity.ERROR,
                name,
                f"the high byte of E2EDataID 0x{data_id:04X} does not change the CRC in mode BOTH",
            )


def check_contract(
    path: str | os.PathLike[str] | None = None, base_tick_s: float = 0.001
) -> CheckReport:
    """Check a DBC file against everything the codec and the bench rely on.

    Parameters
    ----------
    path : str or os.PathLike or None
        DBC file; None for the shipped contract. Read afresh (not cached).
    base_tick_s : float
        Scheduler base tick the periods must be integer multiples of, s.

    Returns
    -------
    CheckReport
        Findings (errors make ``ok`` false) and the bus schedule.

    Raises
    ------
    ContractError
        If the file is missing or cantools cannot parse it.
    """
    if not base_tick_s > 0:
        raise ValueError(f"base_tick_s must be > 0, got {base_tick_s}")
    contract = read_contract(path)
    E = Severity.ERROR
    findings: list[Finding] = []
    try:
        rate: int | None = contract.baudrate_bps
    except ContractError:
        rate = None
        findings.append(Finding(E, "<network>", "attribute 'Baudrate' is missing"))
    if rate is not None and rate != BAUDRATE_BPS:
        findings.append(Finding(E, "<network>", f"Baudrate must be {BAUDRATE_BPS}, is {rate}"))
    missing_nodes = [n for n in _NODES if n not in contract.nodes]
    if missing_nodes:
        findings.append(Finding(E, "<network>", f"node(s) {missing_nodes} missing from BU_"))
    data_ids: dict[str, int] = {}
    for req in REQUIREMENTS:
        try:
            contract.message(req.name)
        except ContractError:
            findings.append(
                Finding(
                    E,
                    req.name,
                    f"message is missing (sent by {req.sender}, every {req.cycle_time_ms} ms)",
                )
            )
            continue
        mine = list(_check_message(contract, req, base_tick_s))
        findings.extend(mine)
        if not mine:  # the codec must compile wherever the finer checks pass
            try:
                MessageCodec(contract, req.name)
            except ContractError as err:
                findings.append(Finding(E, req.name, str(err)))
        try:
            data_id = contract.e2e_data_id(req.name)
        except ContractError:
            continue
        if data_id in data_ids.values():
            other = next(n for n, d in data_ids.items() if d == data_id)
            findings.append(
                Finding(E, req.name, f"E2EDataID 0x{data_id:04X} already used by {other}")
            )
        elif 0 <= data_id <= 0xFFFF:
            data_ids[req.name] = data_id
    findings.extend(_data_id_findings(data_ids))
    known = {r.name for r in REQUIREMENTS}
    for name in contract.message_names:
        if name not in known:
            findings.append(Finding(Severity.WARNING, name, "message is not used by the codec"))
    schedule = schedule_table(contract, base_tick_s=base_tick_s, bitrate_bps=rate or BAUDRATE_BPS)
    return CheckReport(contract.source, base_tick_s, tuple(findings), schedule)


def format_report(report: CheckReport) -> str:
    """Printable text of a :class:`CheckReport` (findings, then the schedule)."""
    n_err = len(report.errors)
    n_warn = len(report.findings) - n_err
    verdict = "OK" if report.ok else "FAILED"
    lines = [f"DBC check of {report.source}: {verdict} ({n_err} error(s), {n_warn} warning(s))"]
    lines += [f"  {f.severity.value.upper():7s} {f.where}: {f.text}" for f in report.findings]
    s = report.schedule
    lines.append("")
    lines.append(
        f"Bus schedule at {s.bitrate_bps} bit/s, base tick {s.base_tick_s * 1000:g} ms "
        "(worst-case stuffed frame bits, Davis et al. 2007):"
    )
    lines.append(
        f"  {'ID':6s} {'message':16s} {'sender':6s} {'DLC':>3s} {'cycle_ms':>8s} "
        f"{'ticks':>5s} {'bits':>4s} {'load_%':>7s}"
    )
    for r in s.rows:
        ticks = "-" if r.period_ticks is None else str(r.period_ticks)
        lines.append(
            f"  0x{r.frame_id:03X}  {r.message:16s} {r.sender:6s} {r.dlc:3d} "
            f"{r.cycle_time_s * 1000:8g} {ticks:>5s} {r.frame_bits:4d} {r.load_fraction * 100:7.2f}"
        )
    hyper = "-" if s.hyperperiod_s is None else f"{s.hyperperiod_s * 1000:g} ms"
    lines.append(
        f"  total {s.bits_per_s:.0f} bit/s = {s.load_fraction * 100:.2f} % bus load; "
        f"hyperperiod {hyper}; all frames at once take {s.synchronous_burst_s * 1000:.3f} ms"
    )
    return "\n".join(lines)


def main_check_dbc(path: str | None) -> tuple[int, str]:
    """Body of ``hil check-dbc [FILE]``.

    Parameters
    ----------
    path : str or None
        DBC file, None for the shipped contract.

    Returns
    -------
    tuple of (int, str)
        Exit code (0 OK, 1 contract errors, 2 file missing or unparsable) and the
        text to print.
    """
    try:
        report = check_contract(path)
    except ContractError as err:
        return 2, f"DBC check FAILED: {err}"
    return (0 if report.ok else 1), format_report(report)
