"""What the controller sends: every received frame decoded and checked, for a first connection.

``hil plant --listen-only`` sends nothing and reports, per identifier seen, the message name
and sender from the DBC in use (the contract or the mapping's), frame count and rate, how
many frames passed the E2E / range checks and why the others did not, and the last decoded
values. It also flags frames with identifiers the bench itself would send: another node
already sends them, and starting the bench in normal mode would put two senders on one ID.
The same report is in every ``hil plant`` summary (``rx_report``). Time comes from the frames'
own timestamps; no clock is read.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import can
from cantools.database.can import Database
from cantools.database.errors import DecodeError as _CantoolsDecodeError

from dbc.parser import Rejected

__all__ = ["MonitoredBus", "RxMonitor"]

_MAX_VALUES = 8


@dataclass
class _Row:
    frames: int = 0
    first_s: float | None = None
    last_s: float | None = None
    accepted: int = 0
    rejected: Counter[str] = field(default_factory=Counter)
    decode_errors: int = 0
    last: dict[str, Any] = field(default_factory=dict)


def _id_text(frame_id: int, extended: bool) -> str:
    return f"0x{frame_id:08X}" if extended else f"0x{frame_id:03X}"


class RxMonitor:
    """Decodes and checks every received frame; :meth:`report` / :meth:`format` summarise.

    Parameters
    ----------
    database : cantools Database
        The DBC the bus runs (names, senders, decoding).
    check : callable or None
        ``msg -> result``; a :class:`dbc.parser.Rejected` counts as rejected with its reason,
        anything else as accepted (``dbc.Parser(None).parse``, ``MappedParser(m, None).parse``).
    owned : iterable of (int, bool)
        ``(arbitration ID, is_extended)`` the bench sends in normal mode.
    """

    def __init__(
        self,
        database: Database,
        check: Callable[[can.Message], object] | None = None,
        owned: Iterable[tuple[int, bool]] = (),
    ) -> None:
        self._db = database
        self._check = check
        self._owned = frozenset(owned)
        self._rows: dict[tuple[int, bool], _Row] = {}

    def observe(self, msg: can.Message) -> None:
        """Account for one received frame (never raises on wire data)."""
        key = (int(msg.arbitration_id), bool(msg.is_extended_id))
        row = self._rows.setdefault(key, _Row())
        row.frames += 1
        ts = float(msg.timestamp)
        row.first_s = ts if row.first_s is None else row.first_s
        row.last_s = ts
        dbmsg = self._message(key)
        if dbmsg is not None and not (msg.is_error_frame or msg.is_remote_frame):
            try:
                decoded = dbmsg.decode(bytes(msg.data), decode_choices=True)
            except (_CantoolsDecodeError, ValueError, KeyError, IndexError):
                row.decode_errors += 1
            else:
                row.last = {
                    k: (v if isinstance(v, (int, float)) else str(v)) for k, v in decoded.items()
                }
        if self._check is not None:
            res = self._check(msg)
            if isinstance(res, Rejected):
                row.rejected[res.reason.value] += 1
            else:
                row.accepted += 1

    def _message(self, key: tuple[int, bool]) -> Any:
        fid, ext = key
        try:
            m = self._db.get_message_by_frame_id(fid)
        except KeyError:
            return None
        return m if bool(m.is_extended_frame) == ext else None

    def report(self) -> dict[str, Any]:
        """Per identifier: name, sender, frames, rate, checks, last values; and warnings."""
        ids = []
        warnings = []
        for key in sorted(self._rows):
            row = self._rows[key]
            m = self._message(key)
            span = (row.last_s or 0.0) - (row.first_s or 0.0)
            rate = (row.frames - 1) / span if row.frames > 1 and span > 0 else None
            ident = _id_text(*key)
            entry = {
                "id": ident,
                "message": m.name if m is not None else None,
                "sender": ",".join(m.senders) if m is not None else None,
                "frames": row.frames,
                "rate_hz": None if rate is None else round(rate, 2),
                "accepted": row.accepted if self._check is not None else None,
                "rejected": dict(row.rejected),
                "decode_errors": row.decode_errors,
                "last": dict(list(row.last.items())[:_MAX_VALUES]),
            }
            ids.append(entry)
            if key in self._owned:
                warnings.append(
                    f"{ident} {entry['message']} is sent by another node, and the "
                    "bench would send it too"
                )
            if m is None:
                warnings.append(f"{ident} is not in the DBC")
        return {
            "frames": sum(r.frames for r in self._rows.values()),
            "ids": ids,
            "warnings": warnings,
        }

    def format(self) -> str:
        """The report as text lines for stderr."""
        rep = self.report()
        lines = [f"received {rep['frames']} frame(s) on {len(rep['ids'])} identifier(s):"]
        for e in rep["ids"]:
            rate = "-" if e["rate_hz"] is None else f"{e['rate_hz']:.1f}"
            checks = "" if e["accepted"] is None else f" ok {e['accepted']}"
            if e["rejected"]:
                checks += " rejected " + ", ".join(f"{k} {n}" for k, n in e["rejected"].items())
            values = ", ".join(
                f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in e["last"].items()
            )
            lines.append(
                f"  {e['id']:10s} {e['message'] or '?':18s} {e['sender'] or '?':6s} "
                f"{e['frames']:7d} frames {rate:>7s} Hz{checks}  {values}"
            )
        lines += [f"  WARNING {w}" for w in rep["warnings"]]
        return "\n".join(lines)


class MonitoredBus:
    """Bus wrapper: every received frame is also given to a :class:`RxMonitor`."""

    def __init__(self, bus: Any, monitor: RxMonitor) -> None:
        self.bus = bus
        self.monitor = monitor

    def recv(self, timeout: float | None = None) -> can.Message | None:
        msg = self.bus.recv(timeout)
        if msg is not None:
            self.monitor.observe(msg)
        return msg  # type: ignore[no-any-return]

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.bus.send(msg, timeout)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.bus, name)
