"""Bus load of the contract's cyclic messages at its bit rate.

Worst-case length of a bit-stuffed classic CAN data frame with ``n`` data bytes
(R. I. Davis, A. Burns, R. J. Bril, J. J. Lukkien, "Controller Area Network (CAN)
schedulability analysis: Refuted, revisited and revised", Real-Time Systems 35(3),
2007, transmission time C_m): with g = 34 bits exposed to stuffing for an 11-bit
identifier (54 for 29-bit) and 13 bits that are not (CRC delimiter, ACK, EOF and the
3-bit interframe space),

    bits(n) = g + 13 + 8 n + floor((g + 8 n - 1) / 4)

i.e. ``47 + 8 n + floor((34 + 8 n - 1) / 4)`` for standard frames: 135 bits at DLC 8.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .contract import Contract

__all__ = [
    "ScheduleRow",
    "ScheduleTable",
    "frame_bits_worst_case",
    "period_ticks",
    "schedule_table",
]

_TICK_EPS = 1e-9


@dataclass(frozen=True)
class ScheduleRow:
    """Bus load of one cyclic message."""

    message: str
    frame_id: int
    sender: str
    dlc: int
    cycle_time_s: float
    period_ticks: int | None
    """Cycle time in base ticks, None if not an integer multiple."""
    frame_bits: int
    load_fraction: float


@dataclass(frozen=True)
class ScheduleTable:
    """Bus load of the contract's cyclic messages."""

    bitrate_bps: int
    base_tick_s: float
    rows: tuple[ScheduleRow, ...]
    bits_per_s: float
    load_fraction: float
    hyperperiod_s: float | None
    """Least common multiple of the periods, None if a period is not on the tick."""
    synchronous_burst_s: float
    """Time to send one frame of every message back to back (all released at once)."""


def frame_bits_worst_case(dlc: int, extended: bool = False) -> int:
    """Worst-case bits on the wire of one classic CAN data frame (Davis et al. 2007).

    Parameters
    ----------
    dlc : int
        Data bytes, 0..8.
    extended : bool
        29-bit identifier (g = 54) instead of 11-bit (g = 34).

    Returns
    -------
    int
        ``g + 13 + 8 dlc + floor((g + 8 dlc - 1) / 4)`` bits, including stuff bits
        and the 3-bit interframe space.
    """
    if not 0 <= dlc <= 8:
        raise ValueError(f"classic CAN DLC must be 0..8, got {dlc}")
    g = 54 if extended else 34
    return g + 13 + 8 * dlc + (g + 8 * dlc - 1) // 4


def period_ticks(cycle_s: float, base_tick_s: float) -> int | None:
    """`cycle_s` in whole base ticks, or None if it is not an integer multiple (>= 1)."""
    k = round(cycle_s / base_tick_s)
    return k if k >= 1 and abs(k * base_tick_s - cycle_s) <= _TICK_EPS else None


def schedule_table(
    contract: Contract, *, base_tick_s: float = 0.001, bitrate_bps: int | None = None
) -> ScheduleTable:
    """Bus load of every message with a cycle time.

    Parameters
    ----------
    contract : Contract
        The loaded contract.
    base_tick_s : float
        Scheduler base tick, s.
    bitrate_bps : int or None
        Bit rate, bit/s; the contract's ``Baudrate`` if None.

    Returns
    -------
    ScheduleTable
        Per message ``frame_bits / (cycle_time_s * bitrate_bps)`` and the total.
    """
    rate = contract.baudrate_bps if bitrate_bps is None else bitrate_bps
    rows = []
    for name in contract.message_names:
        msg = contract.message(name)
        if not msg.cycle_time:
            continue
        cycle_s = msg.cycle_time / 1000.0
        bits = frame_bits_worst_case(min(msg.length, 8), msg.is_extended_frame)
        rows.append(
            ScheduleRow(
                name,
                msg.frame_id,
                ",".join(msg.senders),
                msg.length,
                cycle_s,
                period_ticks(cycle_s, base_tick_s),
                bits,
                bits / (cycle_s * rate),
            )
        )
    bits_per_s = sum(r.frame_bits / r.cycle_time_s for r in rows)
    ticks = [r.period_ticks for r in rows]
    hyper = None
    if rows and all(t is not None for t in ticks):
        hyper = math.lcm(*(t for t in ticks if t is not None)) * base_tick_s
    return ScheduleTable(
        rate,
        base_tick_s,
        tuple(rows),
        bits_per_s,
        bits_per_s / rate,
        hyper,
        sum(r.frame_bits for r in rows) / rate,
    )
