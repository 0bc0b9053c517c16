#!/usr/bin/env python3
"""Check a frame log of the bench bus against the CAN contract: decode, E2E, periods.

    python tools/vcan/candump_check.py candump.log [--speed F] [--json]

Meant for a log recorded by an independent peer (``candump -L vcan0 > candump.log``; any
format python-can's ``can.LogReader`` opens works). Every frame is

* parsed with the contract's parser for all nodes (``dbc.Parser(node=None)``): identifier,
  DLC, E2E profile 1 CRC, counter supervision per message, signal ranges; and
* decoded with cantools (``Database.decode_message``, strict ranges off so that a bad
  frame is reported by the parser, not raised here);

and, per message, the interval between consecutive accepted frames is compared with the
DBC cycle time divided by ``--speed`` (the bench's simulated seconds per wall second).
Exit status 1 if a frame was rejected or did not decode, 0 otherwise.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np

import dbc

__all__ = [
    "FrameCheck",
    "PeriodStats",
    "RejectedFrame",
    "check_frames",
    "main",
    "period_stats",
    "read_log",
]


@dataclass(frozen=True)
class RejectedFrame:
    """One frame the contract's parser rejected."""

    index: int
    timestamp_s: float
    frame_id: int
    data_hex: str
    reason: str
    message: str | None
    detail: str


@dataclass
class FrameCheck:
    """What :func:`check_frames` found.

    Attributes
    ----------
    frames:
        Frames read.
    accepted:
        Accepted frames per message name.
    rejected:
        The rejected frames, in log order.
    undecodable:
        Accepted frames cantools could not decode (index, message, error); always empty
        unless the parser and cantools disagree.
    accepted_frames:
        ``(message name, frame, typed record)`` of every accepted frame, in log order.
    """

    frames: int = 0
    accepted: Counter[str] = field(default_factory=Counter)
    rejected: list[RejectedFrame] = field(default_factory=list)
    undecodable: list[tuple[int, str, str]] = field(default_factory=list)
    accepted_frames: list[tuple[str, can.Message, dbc.Record]] = field(
        default_factory=list, repr=False
    )

    @property
    def ok(self) -> bool:
        return not self.rejected and not self.undecodable

    def as_dict(self) -> dict[str, Any]:
        return {
            "frames": self.frames,
            "accepted": dict(sorted(self.accepted.items())),
            "rejected": [asdict(r) for r in self.rejected],
            "undecodable": [list(u) for u in self.undecodable],
        }


@dataclass(frozen=True)
class PeriodStats:
    """Intervals between consecutive accepted frames of one message (wall seconds)."""

    message: str
    n_intervals: int
    nominal_s: float
    median_s: float
    p50_abs_error_s: float
    p99_abs_error_s: float
    max_abs_error_s: float

    @property
    def p99_rel_error(self) -> float:
        return self.p99_abs_error_s / self.nominal_s

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["p99_rel_error"] = self.p99_rel_error
        return d


def read_log(path: str | Path) -> list[can.Message]:
    """All frames of a log, through python-can's reader chosen by the suffix."""
    with can.LogReader(str(path)) as reader:
        return list(reader)


def check_frames(frames: Iterable[can.Message], contract: dbc.Contract | None = None) -> FrameCheck:
    """Parse every frame with ``dbc.Parser(node=None)`` and decode it with cantools."""
    contract = contract or dbc.load_contract()
    parser = dbc.Parser(None, contract=contract)
    db = contract.database
    out = FrameCheck()
    for i, msg in enumerate(frames):
        out.frames += 1
        res = parser.parse(msg)
        if isinstance(res, dbc.Rejected):
            out.rejected.append(
                RejectedFrame(
                    index=i,
                    timestamp_s=float(msg.timestamp),
                    frame_id=msg.arbitration_id,
                    data_hex=bytes(msg.data).hex(),
                    reason=res.reason.value,
                    message=res.message,
                    detail=res.detail,
                )
            )
            continue
        try:
            db.decode_message(
                msg.arbitration_id, bytes(msg.data), decode_choices=False, scaling=True
            )
        except Exception as err:
            out.undecodable.append((i, res.message, f"{type(err).__name__}: {err}"))
            continue
        out.accepted[res.message] += 1
        out.accepted_frames.append((res.message, msg, res.record))
    return out


def period_stats(
    accepted_frames: Sequence[tuple[str, can.Message, Any]],
    speed: float,
    contract: dbc.Contract | None = None,
) -> dict[str, PeriodStats]:
    """Per message: intervals of the timestamps against ``cycle time / speed``.

    Parameters
    ----------
    accepted_frames:
        ``(message name, frame, record)`` in log order (:attr:`FrameCheck.accepted_frames`).
    speed:
        Simulated seconds per wall second of the run that produced the log.
    """
    if not speed > 0:
        raise ValueError(f"speed must be > 0, got {speed}")
    contract = contract or dbc.load_contract()
    stamps: dict[str, list[float]] = {}
    for name, msg, _ in accepted_frames:
        stamps.setdefault(name, []).append(float(msg.timestamp))
    out = {}
    for name, ts in sorted(stamps.items()):
        if len(ts) < 3:
            continue
        iv = np.diff(np.asarray(ts))
        nominal = contract.cycle_time_s(name) / speed
        err = np.abs(iv - nominal)
        out[name] = PeriodStats(
            message=name,
            n_intervals=int(iv.size),
            nominal_s=nominal,
            median_s=float(np.median(iv)),
            p50_abs_error_s=float(np.percentile(err, 50)),
            p99_abs_error_s=float(np.percentile(err, 99)),
            max_abs_error_s=float(err.max()),
        )
    return out


def _format(check: FrameCheck, periods: dict[str, PeriodStats], speed: float) -> str:
    lines = [
        f"{check.frames} frames: {sum(check.accepted.values())} accepted, "
        f"{len(check.rejected)} rejected, {len(check.undecodable)} not decodable"
    ]
    for r in check.rejected:
        lines.append(
            f"  rejected #{r.index} t={r.timestamp_s:.6f} 0x{r.frame_id:03X} "
            f"{r.data_hex}: {r.reason} ({r.detail})"
        )
    for i, name, err in check.undecodable:
        lines.append(f"  not decodable #{i} {name}: {err}")
    lines.append(f"periods (DBC cycle time / speed {speed:g}):")
    lines.append(
        f"  {'message':<16} {'n':>6} {'nominal ms':>11} {'median ms':>10} "
        f"{'p50 |err| ms':>13} {'p99 |err| ms':>13} {'p99 % nom':>10} "
        f"{'max |err| ms':>13}"
    )
    for p in periods.values():
        lines.append(
            f"  {p.message:<16} {p.n_intervals:>6} {p.nominal_s * 1e3:>11.2f} "
            f"{p.median_s * 1e3:>10.2f} {p.p50_abs_error_s * 1e3:>13.2f} "
            f"{p.p99_abs_error_s * 1e3:>13.2f} {p.p99_rel_error * 100:>10.1f} "
            f"{p.max_abs_error_s * 1e3:>13.2f}"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("log", help="frame log (candump -L .log, .asc, .blf, ...)")
    ap.add_argument(
        "--speed",
        type=float,
        default=1.0,
        help="simulated seconds per wall second of the run (hil ... --speed)",
    )
    ap.add_argument("--json", action="store_true", help="print the result as JSON")
    args = ap.parse_args(argv)
    check = check_frames(read_log(args.log))
    periods = period_stats(check.accepted_frames, args.speed)
    if args.json:
        print(
            json.dumps(
                {
                    "frames": check.as_dict(),
                    "periods": {n: p.as_dict() for n, p in periods.items()},
                },
                indent=1,
            )
        )
    else:
        print(_format(check, periods, args.speed))
    return 0 if check.ok else 1


if __name__ == "__main__":
    sys.exit(main())
