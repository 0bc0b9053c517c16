"""Real-time and batch figures of the closed loop (issue 4 benchmark; not a test).

1. A wall-clock run (default 60 s of `nedc`, plant + ECU emulator on the virtual bus): tick
   lateness p50/p99/max, per-message period p99 and its error, missed deadlines, CPU share
   of the plant node.
2. Batch speed of the full `nedc` on the virtual clock: simulated seconds per wall second.
3. Telemetry on vs off (``--telemetry-s``, default 40 s): wall-clock runs alternating
   without and with 20 Hz snapshots to a receiving process; tick lateness and CPU share.

Usage: python benchmarks/bench_realtime.py [--wall-s 60] [--batch-s 1180] [--telemetry-s 40]
       [--only-telemetry] [--rt | --spin] [--json]
"""

from __future__ import annotations

import argparse
import json
import platform
import time

from hil.env.scenarios import get_scenario
from hil.run.closed_loop import RunConfig, run_closed_loop
from plant.vehicle import load_vehicle


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--wall-s", type=float, default=60.0, help="wall-clock run length (s)")
    ap.add_argument(
        "--batch-s",
        type=float,
        default=None,
        help="simulated length of the batch nedc run (default: the whole cycle)",
    )
    ap.add_argument("--scenario", default="nedc")
    ap.add_argument("--json", action="store_true")
    ap.add_argument(
        "--rt",
        action="store_true",
        help="wall run with SCHED_FIFO 50, CPU 1, mlockall and the GC off "
        "(each reported as used or not)",
    )
    ap.add_argument(
        "--spin",
        action="store_true",
        help="wall run with the busy-wait clock (hil bench --spin: pinned to one core, frames "
        "due sent first)",
    )
    ap.add_argument(
        "--telemetry-s",
        type=float,
        default=40.0,
        help="wall-clock time of the telemetry on/off comparison (0: skip)",
    )
    ap.add_argument(
        "--only-telemetry", action="store_true", help="only the telemetry on/off comparison"
    )
    args = ap.parse_args()
    vehicle = load_vehicle("reference")
    sc = get_scenario(args.scenario)
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from _telemetry_cost import print_cost, telemetry_cost

    cost = telemetry_cost(vehicle, sc, args.telemetry_s) if args.telemetry_s > 0 else None
    if args.only_telemetry:
        if cost is None:
            ap.error("--only-telemetry needs --telemetry-s > 0")
        if args.json:
            print(json.dumps({"telemetry": cost}, indent=1))
        else:
            print_cost(cost)
        return 0

    rt = None
    if args.rt:
        from hil.run.realtime import RealtimeOptions

        rt = RealtimeOptions(fifo_priority=50, cpu=1, mlock=True, gc_off=True)
    if args.spin:
        from hil.run.realtime import RealtimeOptions

        if args.rt:
            ap.error("--spin and --rt exclude each other (SCHED_FIFO + busy wait: RT throttling)")
        rt = RealtimeOptions(spin=True)
    wall = run_closed_loop(
        RunConfig(
            vehicle=vehicle, scenario=sc, wall_clock=True, duration_s=args.wall_s, realtime=rt
        )
    ).summary
    t0 = time.perf_counter()
    batch = run_closed_loop(
        RunConfig(vehicle=vehicle, scenario=sc, duration_s=args.batch_s)
    ).summary
    batch_wall = time.perf_counter() - t0
    timing = wall["timing"]
    lat = timing["tick_lateness_s"]
    out = {
        "machine": f"{platform.machine()} {platform.python_implementation()} "
        f"{platform.python_version()}",
        "wall_run": {
            "scenario": args.scenario,
            "duration_s": wall["duration_s"],
            "realtime": {k: v["used"] for k, v in wall.get("realtime", {}).items()},
            "tick_lateness_ms": {k: lat[k] * 1e3 for k in ("p50", "p99", "max")},
            "missed_ticks_over_1ms": lat["missed"],
            "reanchors": lat.get("reanchors", 0),
            "ticks": lat["n"],
            "missed_frame_deadlines": timing["missed_frame_deadlines"],
            "plant_cpu_share": wall["plant_cpu_share"],
            "message_period_p99_ms": {
                m: p["p99_s"] * 1e3 for m, p in timing["message_periods"].items()
            },
            "message_period_p99_abs_error_ms": {
                m: p["p99_abs_error_s"] * 1e3 for m, p in timing["message_periods"].items()
            },
        },
        "batch_run": {
            "scenario": args.scenario,
            "simulated_s": batch["duration_s"],
            "wall_s": round(batch_wall, 3),
            "realtime_factor": round(batch["duration_s"] / batch_wall, 2),
        },
    }
    if cost is not None:
        out["telemetry"] = cost
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    w = out["wall_run"]
    print(
        f"wall-clock run: {args.scenario}, {w['duration_s']} s, {w['ticks']} ticks of 1 ms; "
        f"real-time settings used: {[k for k, u in w['realtime'].items() if u] or 'none'}"
    )
    lm = w["tick_lateness_ms"]
    print(
        f"  tick lateness  p50 {lm['p50']:.3f} ms  p99 {lm['p99']:.3f} ms  max {lm['max']:.3f} ms"
        f"  (goal p99 <= {0.1 if args.spin else 0.2} ms)"
    )
    print(
        f"  ticks later than 1 ms: {w['missed_ticks_over_1ms']}; missed frame deadlines "
        f"(period off by more than one period): {w['missed_frame_deadlines']}; clock "
        f"re-anchored after a stall: {w['reanchors']} times"
    )
    print(f"  plant node CPU share of wall time: {w['plant_cpu_share'] * 100:.1f} %")
    for m, p99 in w["message_period_p99_ms"].items():
        print(
            f"  {m:<16} period p99 {p99:7.3f} ms, |error| p99 "
            f"{w['message_period_p99_abs_error_ms'][m]:.3f} ms"
        )
    b = out["batch_run"]
    print(
        f"batch run: {args.scenario} {b['simulated_s']} s simulated in {b['wall_s']} s wall = "
        f"{b['realtime_factor']}x real time (goal >= 50x)"
    )
    if cost is not None:
        print_cost(cost)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
