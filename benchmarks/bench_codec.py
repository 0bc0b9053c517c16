"""Per-frame cost of ``Packer.pack`` and ``Parser.parse``, fast path against reference.

For every message of the shipped contract: microseconds per pack and per parse on
the compiled fast path (:mod:`dbc.fastpath`), on the cantools/``autosar-e2e``
reference path of the same classes (what the codec did before the fast path), and a
bare cantools ``encode``/``decode`` of the same message (physical values, no E2E, no
records) for scale. Each figure is the median over `repeat` runs of `number` calls.
The summary weights the messages by their DBC cycle times: codec time per simulated
second with every frame packed once and parsed once.

Run::

    .venv/bin/python benchmarks/bench_codec.py [--repeat 15] [--number 2000]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import can

from dbc import (
    BmsStatus,
    ClutchState,
    EmsEngine,
    Gear,
    InvMotor,
    InvState,
    McuFault,
    McuMode,
    McuStatus,
    Packer,
    Parser,
    Record,
    ShiftPhase,
    TcuClutchGear,
    TorqueCmd,
    VcuVehicle,
    fault_word,
    load_contract,
)

SAMPLES: tuple[Record, ...] = (
    TorqueCmd(-12.34, True, McuMode.TORQUE_FILL),
    McuStatus(fault_word({McuFault.TIMEOUT_EMS}), McuFault.TIMEOUT_EMS, 55.5, True, False, True),
    EmsEngine(850.25, -12.3, 10.0, True, False),
    TcuClutchGear(
        ShiftPhase.SYNCHRONISING, 42.0, Gear.GEAR_2, Gear.GEAR_3, True, ClutchState.SLIPPING
    ),
    VcuVehicle(123.45, 40.0, 0.0, False, True),
    InvMotor(-1500.5, 45.67, InvState.RUNNING, 3),
    BmsStatus(48.2, -123.25, 55.5, 12.5, 8.0),
)
"""One representative record per message (signed and fractional values)."""
_FRAMES_PER_CYCLE = 15  # one full E2E counter cycle, so every parsed frame is consecutive


@dataclass(frozen=True)
class Row:
    """Timings of one message, us per frame."""

    message: str
    rate_hz: float
    pack_us: float
    pack_ref_us: float
    parse_us: float
    parse_ref_us: float
    cantools_encode_us: float
    cantools_decode_us: float


def _medians_us(fns: Sequence[Callable[[], object]], number: int, repeat: int) -> list[float]:
    """Per function, the median over `repeat` runs of the mean time of `number` calls, us.

    The functions take turns within each run, so a shared machine's load shifts
    all of them alike and the ratios stay meaningful.
    """
    runs: list[list[float]] = [[] for _ in fns]
    for _ in range(repeat):
        for fn, times in zip(fns, runs):
            t0 = time.perf_counter_ns()
            for _ in range(number):
                fn()
            times.append((time.perf_counter_ns() - t0) / number / 1e3)
    return [statistics.median(times) for times in runs]


def _packing(packer: Packer, record: Record) -> Callable[[], object]:
    return lambda: packer.pack(record, 0.0)


def _parsing(parser: Parser, frames: Sequence[can.Message]) -> Callable[[], object]:
    """Parse `frames` round-robin (they hold one full counter cycle, so all are accepted)."""
    n, state = len(frames), [0]

    def one() -> object:
        k = state[0]
        state[0] = k + 1
        return parser.parse(frames[k % n])

    return one


def measure(number: int, repeat: int) -> list[Row]:
    """Time every message on both paths; see the module docstring."""
    contract = load_contract()
    fast_packer, ref_packer = Packer(None), Packer(None)
    ref_packer._use_reference_path()
    fast_parser, ref_parser = Parser(None), Parser(None)
    ref_parser._use_reference_path()
    rows = []
    for record in SAMPLES:
        name = record.MESSAGE
        msg = contract.message(name)
        frames = [fast_packer.pack(record, 0.001 * k) for k in range(_FRAMES_PER_CYCLE)]
        for frame in frames:  # the fast path must agree with the reference, and accept
            ref_frame = ref_packer.pack(record, frame.timestamp)
            assert bytes(ref_frame.data) == bytes(frame.data), name
        payload = bytes(frames[0].data)
        physical = msg.decode(payload)
        fns = [
            _packing(fast_packer, record),
            _packing(ref_packer, record),
            _parsing(fast_parser, frames),
            _parsing(ref_parser, frames),
            lambda: msg.encode(physical),
            lambda: msg.decode(payload),
        ]
        rows.append(Row(name, 1.0 / contract.cycle_time_s(name), *_medians_us(fns, number, repeat)))
    stats = fast_parser.stats
    assert stats.total_rejected == 0 and ref_parser.stats.total_rejected == 0, stats.by_reason
    return rows


def report(rows: Sequence[Row]) -> str:
    """The table and the cycle-time-weighted summary as text."""
    head = (
        f"{'message':16s} {'Hz':>5s} | {'pack':>6s} {'ref':>6s} {'x':>5s} | {'parse':>6s} "
        f"{'ref':>6s} {'x':>5s} | {'cantools enc':>12s} {'dec':>6s}"
    )
    lines = [
        "us per frame, median of repeats (ref: cantools + autosar-e2e path)",
        head,
        "-" * len(head),
    ]
    for r in rows:
        lines.append(
            f"{r.message:16s} {r.rate_hz:5.0f} | {r.pack_us:6.2f} {r.pack_ref_us:6.2f} "
            f"{r.pack_ref_us / r.pack_us:5.1f} | {r.parse_us:6.2f} {r.parse_ref_us:6.2f} "
            f"{r.parse_ref_us / r.parse_us:5.1f} | {r.cantools_encode_us:12.2f} {r.cantools_decode_us:6.2f}"
        )
    fps = sum(r.rate_hz for r in rows)
    fast = sum(r.rate_hz * (r.pack_us + r.parse_us) for r in rows) / 1e3
    ref = sum(r.rate_hz * (r.pack_ref_us + r.parse_ref_us) for r in rows) / 1e3
    lines.append("-" * len(head))
    lines.append(
        f"per simulated second ({fps:.0f} frames, each packed and parsed once): "
        f"{fast:.2f} ms fast, {ref:.2f} ms reference ({ref / fast:.1f}x)"
    )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line entry point; prints the report."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--number", type=int, default=2000, help="calls per timing run")
    parser.add_argument("--repeat", type=int, default=15, help="timing runs per figure (median)")
    args = parser.parse_args(argv)
    print(report(measure(args.number, args.repeat)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
