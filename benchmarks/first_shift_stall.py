"""What the first shift into each gear costs a tick, with and without the real-time preparation
(not a test).

    python benchmarks/first_shift_stall.py [--kernel python|numba] [--json]

Runs the bench of ``examples/test_bench_examples.py::test_torque_fill_on_each_upshift`` (25 km/h
in 2nd, 60 % pedal, 2 -> 3 -> 4 -> 5, built-in ECU emulator, virtual clock) ``--rounds``
times each way (default 2), alternating, each run in a fresh process of its own (so that
neither way starts with the other's warm caches):

- **on first use**: the plant builds the tables a step needs when the step first needs them;
- **prepared**: :meth:`plant.model.Plant.prepare_realtime` first, as the wall-clock runners
  call it (its time is reported).

For each it prints the median tick, the five dearest ticks (simulated time, cost) and how
many ticks cost over 1 ms (the base tick: a wall-clock run at speed 1 misses a deadline
there). Every run's recorded trace and final plant state are compared bit for bit (a
SHA-256 of their bytes). Figures depend on the machine and its load; the two ways' ratio is
what to read.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from typing import Any

WAYS = ("on first use", "prepared")


def _run(kernel: str, prepare: bool) -> dict[str, Any]:
    from hil.bench.bench import Bench
    from plant import tables

    os.environ["MHEV_HIL_KERNEL"] = kernel
    tables._shared_step_model.cache_clear()  # a step model of this run's own
    bench = Bench(initial_speed_kmh=25, initial_gear=2)
    bench.start()
    prepare_s = 0.0
    if prepare:
        t0 = time.perf_counter()
        bench.plant.plant.prepare_realtime()
        prepare_s = time.perf_counter() - t0
    loop = bench.loop
    tick = loop.tick
    costs: list[tuple[float, float]] = []

    def timed() -> None:
        t0 = time.perf_counter()
        tick()
        costs.append((time.perf_counter() - t0, loop.t_s()))

    loop.tick = timed  # type: ignore[method-assign]
    bench.set("accel_pedal_pct", 60.0)
    bench.run_for(0.5)
    for gear in (3, 4, 5):
        bench.set("gear_request", gear)
        bench.run_for(0.9)
    # every recorded column of every tick, and the final plant state, as bytes
    digest = hashlib.sha256()
    for c in bench.rows.columns:
        digest.update(bench.rows.column(c).tobytes())
    digest.update(bench.plant.state.x.tobytes())
    bench.close()
    dearest = sorted(costs, reverse=True)[:5]
    return {
        "prepare_s": prepare_s,
        "median_tick_ms": statistics.median(c for c, _ in costs) * 1e3,
        "dearest": [(round(t, 3), round(c * 1e3, 2)) for c, t in dearest],
        "ticks_over_1ms": sum(1 for c, _ in costs if c > 1e-3),
        "ticks": len(costs),
        "trace_sha256": digest.hexdigest(),
    }


def _child(kernel: str, prepare: bool) -> dict[str, Any]:
    cmd = [sys.executable, __file__, "--kernel", kernel, "--one", "prepared" if prepare else "cold"]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    result: dict[str, Any] = json.loads(out)
    return result


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--kernel", default="python", choices=("python", "numba"))
    ap.add_argument("--rounds", type=int, default=2, help="runs of each way (fresh processes)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--one", choices=("cold", "prepared"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one is not None:  # a child: one run, its JSON on stdout
        print(json.dumps(_run(args.kernel, prepare=args.one == "prepared")))
        return 0
    runs: dict[str, list[dict[str, Any]]] = {w: [] for w in WAYS}
    for i in range(max(1, args.rounds)):
        order = WAYS if i % 2 == 0 else WAYS[::-1]
        for way in order:
            runs[way].append(_child(args.kernel, prepare=way == "prepared"))
    digests = {r["trace_sha256"] for rs in runs.values() for r in rs}
    same = len(digests) == 1
    out = {
        "machine": platform.node(),
        "kernel": args.kernel,
        "runs": runs,
        "traces_identical": same,
    }
    if args.json:
        print(json.dumps(out, indent=1))
        return 0 if same else 1
    n = max(1, args.rounds)
    print(
        f"{platform.node()}, plant kernel {args.kernel}, 2 -> 3 -> 4 -> 5 from 25 km/h, {n} fresh"
    )
    print("processes each way, alternating:")
    for way in WAYS:
        for r in runs[way]:
            extra = f", prepare_realtime {r['prepare_s'] * 1e3:.0f} ms" if way == "prepared" else ""
            print(
                f"  {way:13s} median tick {r['median_tick_ms']:.3f} ms, "
                f"{r['ticks_over_1ms']} of {r['ticks']} ticks over 1 ms{extra}"
            )
            dearest = ", ".join(f"{t:.3f} {c:.2f}" for t, c in r["dearest"])
            print(f"    dearest (t s, ms): {dearest}")
    print(f"  traces identical (all runs): {same}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
