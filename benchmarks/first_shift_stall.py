"""What the first shift into each gear costs a tick, with and without the real-time preparation
(not a test).

    python benchmarks/first_shift_stall.py [--kernel python|numba] [--json]

Runs the bench of ``examples/test_bench_examples.py::test_torque_fill_on_each_upshift`` (25 km/h
in 2nd, 60 % pedal, 2 -> 3 -> 4 -> 5, built-in ECU emulator, virtual clock) twice in one
process, each on a step model of its own (the shared cache cleared before each):

- **on first use**: the plant builds the tables a step needs when the step first needs them;
- **prepared**: :meth:`plant.model.Plant.prepare_realtime` first, as the wall-clock runners
  call it (its time is reported).

For each it prints the median tick, the five dearest ticks (simulated time, cost) and how
many ticks cost over 1 ms (the base tick: a wall-clock run at speed 1 misses a deadline
there). The two runs' traces are compared bit for bit. Figures depend on the machine and
its load; the ratio of the two runs is what to read.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from typing import Any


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
    rows = b"".join(bench.rows.column(c).tobytes() for c in bench.rows.columns)
    state = bench.plant.state.x.tobytes()
    bench.close()
    dearest = sorted(costs, reverse=True)[:5]
    return {
        "prepare_s": prepare_s,
        "median_tick_ms": statistics.median(c for c, _ in costs) * 1e3,
        "dearest": [(round(t, 3), round(c * 1e3, 2)) for c, t in dearest],
        "ticks_over_1ms": sum(1 for c, _ in costs if c > 1e-3),
        "ticks": len(costs),
        "_trace": (rows, state),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--kernel", default="python", choices=("python", "numba"))
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    cold = _run(args.kernel, prepare=False)
    warm = _run(args.kernel, prepare=True)
    same = cold.pop("_trace") == warm.pop("_trace")
    out = {
        "machine": platform.node(),
        "kernel": args.kernel,
        "on_first_use": cold,
        "prepared": warm,
        "traces_identical": same,
    }
    if args.json:
        print(json.dumps(out, indent=1))
        return 0 if same else 1
    print(f"{platform.node()}, plant kernel {args.kernel}, 2 -> 3 -> 4 -> 5 from 25 km/h:")
    for name, r in (("on first use", cold), ("prepared", warm)):
        extra = f", prepare_realtime {r['prepare_s'] * 1e3:.0f} ms" if name == "prepared" else ""
        print(
            f"  {name:13s} median tick {r['median_tick_ms']:.3f} ms, "
            f"{r['ticks_over_1ms']} of {r['ticks']} ticks over 1 ms{extra}"
        )
        print("    dearest (t s, ms): " + ", ".join(f"{t:.3f} {c:.2f}" for t, c in r["dearest"]))
    print(f"  traces identical: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
