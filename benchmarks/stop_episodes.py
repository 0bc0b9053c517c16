"""What a cycle run's trace and summary say about its stops and shifts (not a test).

    python benchmarks/stop_episodes.py TRACE.csv [TRACE.csv ...] [--rpm 850] [--json]
    python benchmarks/stop_episodes.py --summary RUN.json [--excess 1.0]

TRACE.csv is a run's ``--trace`` (``hil simulate wltc|artemis-rural [--no-motor] --trace
T.csv``, 10 ms samples). For each trace it lists:

- **low-rpm episodes**: runs of samples in 2nd or a higher gear, the clutch closed (position
  below 1 %), outside a shift and above 1 km/h, with the engine below ``--rpm``: start,
  length, lowest engine speed, brake, and the time to the next standstill;
- **declutch before each stop**: the last time the clutch opened (position through 50 %)
  outside a shift in the 10 s before each standstill, with the speed then, and the 2 -> 1
  gear changes (1st engaged after 2nd, through neutral) in the 8 s before it.

``--summary RUN.json`` (``hil simulate ... --json``) lists instead the up-shifts that went
more than ``--excess`` m/s^2 beyond the trace (the summary's ``shifts``): gears, start,
output-shaft torque before the shift, ``fill_ratio`` (what the motor gave of its envelope
through the hole) and the excess. How the README's figures on the stop declutch in 2nd and on
the hybrid's up-shifts were taken.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path
from typing import Any

#: below this speed the car stands (the driver's ``standstill_kmh``)
STANDSTILL_KMH = 0.5


def _rows(path: Path) -> list[dict[str, float]]:
    with path.open(newline="") as f:
        return [{k: float(v) for k, v in r.items() if v != ""} for r in csv.DictReader(f)]


def low_rpm_episodes(rows: list[dict[str, float]], rpm: float) -> list[dict[str, Any]]:
    """Runs of samples in gear >= 2, clutch closed, no shift, moving, engine below ``rpm``."""
    stops = [r["time_s"] for r in rows if r["vehicle_speed_kmh"] < STANDSTILL_KMH]
    out: list[dict[str, Any]] = []
    cur: dict[str, Any] | None = None
    for r in rows:
        low = (
            r["gear"] >= 2
            and r["clutch_position_pct"] < 1.0
            and r["shift_phase"] == 0
            and r["vehicle_speed_kmh"] > 1.0
            and r["engine_speed_rpm"] < rpm
        )
        if low:
            if cur is None:
                cur = {"start_s": r["time_s"], "end_s": r["time_s"], "gear": int(r["gear"])}
                cur.update(min_rpm=r["engine_speed_rpm"], speed_kmh=r["vehicle_speed_kmh"])
                cur["brake_pct"] = r["brake_pct"]
            cur["end_s"] = r["time_s"]
            cur["min_rpm"] = min(cur["min_rpm"], r["engine_speed_rpm"])
        elif cur is not None:
            out.append(cur)
            cur = None
    if cur is not None:
        out.append(cur)
    for e in out:
        nxt = [t for t in stops if t > e["end_s"]]
        e["next_stop_in_s"] = nxt[0] - e["end_s"] if nxt else None
    return out


def stop_declutches(rows: list[dict[str, float]]) -> list[dict[str, Any]]:
    """Per standstill: the last clutch opening outside a shift in the 10 s before it, and the
    2 -> 1 gear changes in the 8 s before it."""
    opens: list[tuple[float, float]] = []
    down21: list[tuple[float, float]] = []
    stops: list[float] = []
    prev: dict[str, float] | None = None
    gear = 0.0  # the last gear engaged (a shift goes through neutral, 0)
    for r in rows:
        if r["gear"] != 0:
            if gear == 2 and r["gear"] == 1:
                down21.append((r["time_s"], r["vehicle_speed_kmh"]))
            gear = r["gear"]
        if prev is not None:
            if (
                prev["clutch_position_pct"] < 50.0 <= r["clutch_position_pct"]
                and r["shift_phase"] == 0
            ):
                opens.append((r["time_s"], r["vehicle_speed_kmh"]))
            if (
                prev["vehicle_speed_kmh"] >= STANDSTILL_KMH
                and r["vehicle_speed_kmh"] < STANDSTILL_KMH
            ):
                stops.append(r["time_s"])
        prev = r
    out = []
    for s in stops:
        before = [o for o in opens if s - 10.0 < o[0] <= s]
        out.append(
            {
                "stop_s": s,
                "declutch_s": before[-1][0] if before else None,
                "declutch_kmh": before[-1][1] if before else None,
                "two_to_one": [d for d in down21 if s - 8.0 < d[0] <= s],
            }
        )
    return out


def upshifts_beyond(summary: dict[str, Any], excess: float) -> list[dict[str, Any]]:
    """The summary's up-shifts more than ``excess`` m/s^2 beyond the trace."""
    return [
        s
        for s in summary["shifts"]
        if s["to_gear"] > s["from_gear"] > 0 and (s["peak_excess_decel_m_s2"] or 0.0) > excess
    ]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("traces", nargs="*", type=Path)
    ap.add_argument("--rpm", type=float, default=850.0)
    ap.add_argument("--summary", type=Path, help="a run's --json summary: its up-shifts")
    ap.add_argument("--excess", type=float, default=1.0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.summary is not None:
        ups = upshifts_beyond(json.loads(args.summary.read_text()), args.excess)
        if args.json:
            print(json.dumps(ups, indent=1))
            return 0
        print(f"{args.summary}: {len(ups)} up-shift(s) > {args.excess} m/s^2 beyond the trace")
        for s in ups:
            print(
                f"  {s['from_gear']} -> {s['to_gear']} at {s['start_s']:.2f} s: "
                f"{s['reference_torque_nm']:.1f} Nm before, fill_ratio {s['fill_ratio']:.4f}, "
                f"{s['peak_excess_decel_m_s2']:.2f} m/s^2"
            )
        return 0
    if not args.traces:
        ap.error("give one or more traces, or --summary RUN.json")
    result = {}
    for path in args.traces:
        rows = _rows(path)
        result[str(path)] = {
            "low_rpm": low_rpm_episodes(rows, args.rpm),
            "stops": stop_declutches(rows),
        }
    if args.json:
        print(json.dumps(result, indent=1))
        return 0
    for path, r in result.items():
        print(f"{path}: engine below {args.rpm:.0f} rpm in gear >= 2, clutch closed, moving")
        for e in r["low_rpm"]:
            nxt = e["next_stop_in_s"]
            print(
                f"  {e['start_s']:.2f}-{e['end_s']:.2f} s in {e['gear']}: "
                f"{e['min_rpm']:.0f} rpm lowest, {e['speed_kmh']:.1f} km/h, "
                f"brake {e['brake_pct']:.0f} %, next stop "
                + ("none" if nxt is None else f"in {nxt:.1f} s")
            )
        print("  stops: last declutch in the 10 s before; 2 -> 1 in the 8 s before")
        for s in r["stops"]:
            dec = (
                "none"
                if s["declutch_s"] is None
                else f"{s['declutch_s']:.2f} s at {s['declutch_kmh']:.1f} km/h"
            )
            d21 = ", ".join(f"{t:.2f} s at {v:.1f} km/h" for t, v in s["two_to_one"]) or "none"
            print(f"  {s['stop_s']:8.2f} s: declutch {dec}; 2 -> 1 {d21}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
