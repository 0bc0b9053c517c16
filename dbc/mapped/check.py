"""``hil check-dbc --map FILE [DBC]``: a mapping file checked against the user's DBC.

:func:`check_mapping` reads the mapping (:func:`dbc.mapped.format.parse_mapping`), loads the DBC
(strict cantools), and checks everything the bench relies on, each problem a
:class:`dbc.check.Finding` that names the mapping entry and says what is wrong:

* nodes: the plant-side nodes and the controller exist, and differ;
* every required quantity is bound (or listed in ``[bench] not_mapped``); names are known;
* every binding: the message and signal exist (with a "did you mean"), a sent message has a
  plant-side sender and a received one does not, the signal is not the multiplexer selector,
  one signal carries one quantity, units and conversions agree, and for what the bench sends
  the scaled range covers the quantity's physical range (or the declared ``range``); enum
  maps name real members and value-table entries and cover what the bench sends;
* every message: a cycle time on the base tick for what the bench sends, classic CAN, the
  protection complete and consistent (Data ID, CRC byte, counter nibble for P01, the fixed
  P02 header, a counter width for a plain counter), CRC and counter inside the frame and
  overlapping no signal, constants in range, all received quantities in one message.

The result also holds the bus schedule (:func:`dbc.schedule.schedule_table`) and, when there
is no error, the :class:`dbc.mapped.codec.ResolvedMapping` the codec runs on
(:func:`load_mapping`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from ..check import Finding, Severity
from ..contract import read_contract
from ..errors import ContractError
from ..schedule import ScheduleTable, schedule_table
from .codec import ResolvedMapping
from .format import MappingError, parse_mapping
from .resolve import BindingRow, Resolver

__all__ = [
    "BindingRow",
    "MappingReport",
    "check_mapping",
    "format_mapping_report",
    "load_mapping",
    "main_check_mapping",
]

_W = Severity.WARNING
_DEFAULT_BITRATE = 500_000


@dataclass(frozen=True)
class MappingReport:
    """Result of :func:`check_mapping`."""

    source: str
    dbc_source: str
    findings: tuple[Finding, ...]
    rows: tuple[BindingRow, ...]
    message_rows: tuple[str, ...]
    schedule: ScheduleTable | None
    resolved: ResolvedMapping | None
    """The mapping ready for the codec; None if there is an error."""

    @property
    def errors(self) -> tuple[Finding, ...]:
        return tuple(f for f in self.findings if f.severity is Severity.ERROR)

    @property
    def ok(self) -> bool:
        return not self.errors


def check_mapping(
    map_path: str | os.PathLike[str],
    dbc_path: str | os.PathLike[str] | None = None,
    *,
    base_tick_s: float = 0.001,
) -> MappingReport:
    """Check a mapping file against its DBC.

    Parameters
    ----------
    map_path : str or os.PathLike
        The TOML mapping file.
    dbc_path : str or os.PathLike or None
        The user's DBC; None for the mapping's ``[bench] dbc``.
    base_tick_s : float
        The bench's base tick; periods of sent messages must be multiples of it, s.

    Returns
    -------
    MappingReport
        Findings, the quantity and message tables, the bus schedule, and the resolved
        mapping if there is no error.

    Raises
    ------
    MappingError
        If the mapping file is missing or not TOML, or no DBC is given at all.
    ContractError
        If the DBC is missing or cantools cannot parse it.
    """
    spec, findings = parse_mapping(map_path)
    dbc_file = os.fspath(dbc_path) if dbc_path is not None else spec.dbc_path
    if dbc_file is None:
        raise MappingError(f"{spec.source}: no DBC: set [bench] dbc or give the DBC file")
    contract = read_contract(dbc_file)
    resolver = Resolver(spec, contract, base_tick_s)
    resolved = resolver.run()
    all_findings = tuple(findings) + tuple(resolver.findings)
    try:
        rate = contract.baudrate_bps
    except ContractError:
        rate = _DEFAULT_BITRATE
        all_findings += (
            Finding(_W, "<network>", f"the DBC has no Baudrate; bus load computed at {rate} bit/s"),
        )
    schedule = schedule_table(contract, base_tick_s=base_tick_s, bitrate_bps=rate)
    if any(f.severity is Severity.ERROR for f in all_findings):
        resolved = None
    return MappingReport(
        spec.source,
        contract.source,
        all_findings,
        tuple(resolver.rows),
        tuple(resolver.message_rows),
        schedule,
        resolved,
    )


def format_mapping_report(report: MappingReport) -> str:
    """Printable text of a :class:`MappingReport`."""
    n_err = len(report.errors)
    n_warn = len(report.findings) - n_err
    verdict = "OK" if report.ok else "FAILED"
    lines = [
        f"Mapping check of {report.source} against {report.dbc_source}: {verdict} "
        f"({n_err} error(s), {n_warn} warning(s))"
    ]
    lines += [f"  {f.severity.value.upper():7s} {f.where}: {f.text}" for f in report.findings]
    if report.rows:
        lines += [
            "",
            "Quantities (q: the bench's value, v: the signal's physical value):",
            f"  {'dir':3s} {'quantity':22s} {'unit':5s} {'message.signal':34s} "
            f"{'conversion':24s} {'1 bit':>12s}  range",
        ]
        for r in report.rows:
            conv = r.conversion if len(r.conversion) <= 24 else r.conversion[:21] + "..."
            lines.append(
                f"  {r.direction:3s} {r.quantity:22s} {r.unit:5s} {r.where:34s} "
                f"{conv:24s} {r.resolution:>12s}  {r.coverage}"
            )
        enums = [
            r for r in report.rows if r.conversion.startswith("enum") and len(r.conversion) > 24
        ]
        for r in enums:
            lines.append(f"      {r.quantity}: {r.conversion}")
    if report.message_rows:
        lines += [
            "",
            "Messages:",
            f"  {'ID':10s} {'message':18s} {'sender':6s} {'dir':3s} {'DLC':>3s} "
            f"{'cycle_ms':>8s} {'pages':>5s}  protection",
        ]
        lines += list(report.message_rows)
    s = report.schedule
    if s is not None:
        lines += [
            "",
            f"Bus load of the DBC's cyclic messages at {s.bitrate_bps} bit/s: "
            f"{s.bits_per_s:.0f} bit/s = {s.load_fraction * 100:.2f} % "
            "(worst-case stuffed frames)",
        ]
    return "\n".join(lines)


def main_check_mapping(map_path: str, dbc_path: str | None) -> tuple[int, str]:
    """Body of ``hil check-dbc --map FILE [DBC]``: exit code (0 OK, 1 errors, 2 unreadable)."""
    try:
        report = check_mapping(map_path, dbc_path)
    except ContractError as err:
        return 2, f"mapping check FAILED: {err}"
    return (0 if report.ok else 1), format_mapping_report(report)


def load_mapping(
    map_path: str | os.PathLike[str],
    dbc_path: str | os.PathLike[str] | None = None,
    *,
    base_tick_s: float = 0.001,
) -> ResolvedMapping:
    """The resolved mapping for the bench, or an error naming the first problem.

    Raises
    ------
    MappingError
        If the mapping has errors (the text names the first and the count) or cannot be
        read; ``hil check-dbc --map`` prints them all.
    ContractError
        If the DBC is missing or cannot be parsed.
    """
    report = check_mapping(map_path, dbc_path, base_tick_s=base_tick_s)
    if report.resolved is None:
        errs = report.errors
        first = errs[0]
        more = f" (and {len(errs) - 1} more)" if len(errs) > 1 else ""
        raise MappingError(
            f"{report.source}: {first.where}: {first.text}{more}; "
            f"`hil check-dbc --map {report.source}` lists everything"
        )
    return report.resolved
