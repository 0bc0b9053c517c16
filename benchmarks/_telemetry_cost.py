"""Telemetry on vs off in one run of bench_realtime.py: tick lateness and CPU share.

Wall-clock runs of the closed loop alternate off, on, off, on (so a change of the machine's
load during the run hits both alike); "on" publishes 20 Hz snapshots to a receiver in its
own process that drains them (as hil monitor or PlotJuggler would). The clock re-anchors
after a tick more than 10 ms late (as ``hil plant`` and ``hil.Bench`` on an external bus), so
on a starved machine the lateness is that of each tick, not a drift summed over the run. The
time spent in the publisher itself (building and sending snapshots) is timed too: its share
of the wall time is what telemetry costs, whatever else the machine does.
"""

from __future__ import annotations

import subprocess
import sys
import time
from typing import Any

import numpy as np

from hil.live.address import Address
from hil.live.telemetry import NodeTelemetry, TelemetryPublisher
from hil.run.clock import WallClock
from hil.run.closed_loop import ClosedLoop, RunConfig


class _Timed(NodeTelemetry):
    """NodeTelemetry that times each call that sent a snapshot (CPU time of the thread: on
    a starved machine the wall time of a call includes the waits for a CPU)."""

    def __init__(self, publisher: TelemetryPublisher) -> None:
        super().__init__(publisher, "loop")
        self.busy_ns: list[int] = []
        self.idle_ns = 0

    def after_tick(
        self, t_s: float, plant: Any, ecu: Any, clock: Any, *, force: bool = False
    ) -> None:
        n = self.publisher.seq
        t0 = time.thread_time_ns()
        super().after_tick(t_s, plant, ecu, clock, force=force)
        dt = time.thread_time_ns() - t0
        if self.publisher.seq != n:
            self.busy_ns.append(dt)
        else:
            self.idle_ns += dt


__all__ = ["telemetry_cost"]

_DRAIN = """
import socket, sys
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", 0))
print(s.getsockname()[1], flush=True)
n = 0
s.settimeout(60)
try:
    while True:
        s.recv(65536)
        n += 1
except (TimeoutError, KeyboardInterrupt):
    pass
"""


def _segment(vehicle: Any, scenario: Any, seconds: float, telemetry: NodeTelemetry | None) -> dict:
    cfg = RunConfig(
        vehicle=vehicle,
        scenario=scenario,
        wall_clock=True,
        duration_s=seconds,
        publisher=telemetry,
    )
    loop = ClosedLoop(cfg)
    loop.clock = WallClock(1.0, reanchor_sim_s=0.01)
    cpu0, wall0 = time.process_time(), time.perf_counter()
    try:
        loop.start()
        for _ in range(loop.n_ticks):
            loop.tick()
    finally:
        loop.close()
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    st = loop.clock.stats  # type: ignore[attr-defined]
    return {
        "lateness_s": list(st.samples_s),
        "cpu_s": cpu,
        "wall_s": wall,
        "reanchors": st.reanchors,
    }


def telemetry_cost(vehicle: Any, scenario: Any, seconds: float, rate_hz: float = 20.0) -> dict:
    """Off/on/off/on segments of ``seconds / 4`` each; lateness and CPU share per setting."""
    drain = subprocess.Popen([sys.executable, "-c", _DRAIN], stdout=subprocess.PIPE, text=True)
    try:
        assert drain.stdout is not None
        port = int(drain.stdout.readline())
        runs: dict[str, list[dict]] = {"off": [], "on": []}
        sent = dropped = nbytes = 0
        busy: list[int] = []
        idle_ns = 0
        on_wall = 0.0
        for setting in ("off", "on", "off", "on"):
            tel = None
            if setting == "on":
                pub = TelemetryPublisher(
                    Address(host="127.0.0.1", port=port), rate_hz=rate_hz, wall=True
                )
                tel = _Timed(pub)
            runs[setting].append(_segment(vehicle, scenario, seconds / 4, tel))
            if tel is not None:
                busy += tel.busy_ns
                idle_ns += tel.idle_ns
                on_wall += runs[setting][-1]["wall_s"]
                sent += tel.publisher.sent
                nbytes += tel.publisher.bytes_sent
                dropped += tel.publisher.dropped + tel.publisher.errors
                tel.close()
    finally:
        drain.terminate()
        drain.wait()
    out: dict[str, Any] = {"segment_s": seconds / 4, "rate_hz": rate_hz}
    for setting, segs in runs.items():
        lat = np.concatenate([np.asarray(s["lateness_s"]) for s in segs]) * 1e3
        cpu = sum(s["cpu_s"] for s in segs)
        wall = sum(s["wall_s"] for s in segs)
        out[setting] = {
            "tick_lateness_ms": {
                "p50": round(float(np.percentile(lat, 50)), 4),
                "p99": round(float(np.percentile(lat, 99)), 4),
                "max": round(float(lat.max()), 4),
            },
            "ticks": int(lat.size),
            "reanchors": sum(s["reanchors"] for s in segs),
            "process_cpu_share": round(cpu / wall, 4),
        }
    out["on"]["snapshots_sent"] = sent
    out["on"]["snapshots_dropped"] = dropped
    out["on"]["bytes_per_snapshot"] = round(nbytes / sent) if sent else None
    b = np.asarray(busy, dtype=float) * 1e-3
    out["on"]["publisher_us_per_snapshot"] = {
        "mean": round(float(b.mean()), 1),
        "p99": round(float(np.percentile(b, 99)), 1),
    }
    out["on"]["publisher_cpu_share"] = round((b.sum() * 1e-6 + idle_ns * 1e-9) / on_wall, 5)
    out["p99_difference_ms"] = round(
        out["on"]["tick_lateness_ms"]["p99"] - out["off"]["tick_lateness_ms"]["p99"], 4
    )
    out["cpu_share_difference"] = round(
        out["on"]["process_cpu_share"] - out["off"]["process_cpu_share"], 4
    )
    return out


def print_cost(c: dict) -> None:
    print(
        f"telemetry on vs off ({c['rate_hz']:g} Hz snapshots, 2 x {c['segment_s']:g} s each, "
        "alternating; lateness re-anchored above 10 ms):"
    )
    for s in ("off", "on"):
        lm = c[s]["tick_lateness_ms"]
        print(
            f"  {s:>3}: tick lateness p50 {lm['p50']:.3f} ms  p99 {lm['p99']:.3f} ms  max "
            f"{lm['max']:.3f} ms; process CPU share {c[s]['process_cpu_share'] * 100:.1f} %; "
            f"{c[s]['reanchors']} re-anchors"
        )
    print(
        f"  difference: p99 {c['p99_difference_ms']:+.3f} ms, CPU share "
        f"{c['cpu_share_difference'] * 100:+.1f} points; {c['on']['snapshots_sent']} snapshots "
        f"sent ({c['on']['bytes_per_snapshot']} bytes each on average, the units in one "
        f"of 20), {c['on']['snapshots_dropped']} dropped"
    )
    p = c["on"]["publisher_us_per_snapshot"]
    print(
        f"  publisher itself: {p['mean']:.0f} us CPU per snapshot (p99 {p['p99']:.0f} us), "
        f"{c['on']['publisher_cpu_share'] * 100:.2f} % of a CPU over the wall time"
    )
