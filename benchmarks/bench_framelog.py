"""Per-frame cost of the frame-log writers: BLF, ASC, candump, MF4 (the bench's and python-can's).

The frames of one closed-loop run (``upshifts-2-5``, virtual clock, recorded in memory) are
written by each writer; reported per writer: microseconds per frame over the whole file
(including closing it), the longest single ``on_message_received`` call (a block handed to
asammdf or a compressed BLF container), and the ratio to BLF measured in the same run.

Run::

    .venv/bin/python benchmarks/bench_framelog.py [--duration 15] [--json]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can

from hil.env.scenarios import get_scenario
from hil.io.mdf import MdfFrameLog
from hil.run.closed_loop import RunConfig, run_closed_loop
from plant.vehicle import load_vehicle


class _Keep(can.Listener):
    def __init__(self) -> None:
        self.frames: list[can.Message] = []

    def on_message_received(self, msg: can.Message) -> None:
        self.frames.append(msg)


def _frames(duration_s: float) -> list[can.Message]:
    keep = _Keep()

    def tee(pb: Any, eb: Any) -> tuple[Any, Any]:
        class Tee:
            def __init__(self, bus: Any) -> None:
                self.bus = bus

            def send(self, msg: can.Message, timeout: float | None = None) -> None:
                self.bus.send(msg, timeout)
                keep.on_message_received(msg)

            def recv(self, timeout: float | None = None) -> Any:
                return self.bus.recv(timeout)

            def shutdown(self) -> None:
                self.bus.shutdown()

        return Tee(pb), Tee(eb)

    run_closed_loop(
        RunConfig(
            vehicle=load_vehicle("reference"),
            scenario=get_scenario("upshifts-2-5"),
            duration_s=duration_s,
            wrap_buses=tee,
        )
    )
    return keep.frames


def _time(make: Callable[[], Any], frames: list[can.Message]) -> dict[str, float]:
    t0 = time.perf_counter()
    w = make()
    worst = 0.0
    for m in frames:
        c0 = time.perf_counter()
        w.on_message_received(m)
        worst = max(worst, time.perf_counter() - c0)
    w.stop()
    total = time.perf_counter() - t0
    return {"us_per_frame": total / len(frames) * 1e6, "worst_call_ms": worst * 1e3}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=15.0, help="simulated seconds (15)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    frames = _frames(args.duration)
    with tempfile.TemporaryDirectory() as d:
        p = Path(d)
        writers: dict[str, Callable[[], Any]] = {
            "blf": lambda: can.BLFWriter(str(p / "f.blf")),
            "asc": lambda: can.ASCWriter(str(p / "f.asc")),
            "candump .log": lambda: can.CanutilsLogWriter(str(p / "f.log")),
            "mf4 (hil.io.mdf)": lambda: MdfFrameLog(p / "f.mf4"),
            "mf4 (can.MF4Writer)": lambda: can.MF4Writer(str(p / "g.mf4")),
        }
        out = {name: _time(make, frames) for name, make in writers.items()}
    base = out["blf"]["us_per_frame"]
    for r in out.values():
        r["ratio_to_blf"] = r["us_per_frame"] / base
    if args.json:
        print(json.dumps({"frames": len(frames), "writers": out}, indent=1))
        return
    print(f"{len(frames)} frames of upshifts-2-5 ({args.duration:g} s)")
    print(f"{'writer':22s} {'us/frame':>9s} {'x BLF':>7s} {'worst call':>11s}")
    for name, r in out.items():
        print(
            f"{name:22s} {r['us_per_frame']:9.1f} {r['ratio_to_blf']:7.1f} "
            f"{r['worst_call_ms']:8.2f} ms"
        )


if __name__ == "__main__":
    main()
