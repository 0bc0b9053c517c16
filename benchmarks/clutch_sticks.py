"""How often the slipping clutch sticks for a moment during each shift (1 ms resolution).

    python benchmarks/clutch_sticks.py [SCENARIO] [--no-motor] [--json]

Runs SCENARIO (default ``upshifts-2-5``) closed loop on the virtual clock and reads the
plant's clutch lock flag at every 1 ms tick (the trace samples every 10 ms and would miss
most of them). For each shift (the TCU's shift-in-progress flag) it counts the clutch's
lock and unlock events: a clean shift unlocks once when the clutch opens and locks once when
it has closed; every further pair is a moment in which the slipping clutch stuck (the
gearbox input ringing against the mesh, or the plate at the engine's speed). How the
README's remark on the gearbox input's ringing after the synchroniser was measured, before
and after the pair-selection fix (``PYTHONPATH=<a checkout of another revision>`` runs it on
that revision's code).
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from hil.env.scenarios import get_scenario
from hil.run.closed_loop import RunConfig, run_closed_loop
from plant.vehicle import load_vehicle


def shift_clutch_events(samples: list[tuple[float, bool, bool]]) -> list[dict[str, Any]]:
    """``(t_s, clutch_locked, shift_in_progress)`` per tick -> one dict per shift: its start
    and end, the lock and unlock events in it and the momentary sticks (every lock but the
    final one of a shift that ends with the clutch locked; a shift still running at the
    end of the samples has ``end_s`` None)."""
    shifts: list[dict[str, Any]] = []
    cur: dict[str, Any] | None = None
    last_locked: bool | None = None
    for t_s, locked, in_shift in samples:
        if in_shift and cur is None:
            cur = {"start_s": t_s, "end_s": None, "locks": 0, "unlocks": 0}
        if cur is not None and last_locked is not None and locked != last_locked:
            cur["locks" if locked else "unlocks"] += 1
        if cur is not None and not in_shift:
            cur["end_s"] = t_s
            cur["sticks"] = cur["locks"] - 1 if locked else cur["locks"]
            shifts.append(cur)
            cur = None
        last_locked = locked
    if cur is not None:  # still shifting when the run ended
        cur["sticks"] = cur["locks"] - 1 if last_locked else cur["locks"]
        shifts.append(cur)
    return shifts


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scenario", nargs="?", default="upshifts-2-5")
    ap.add_argument("--no-motor", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    samples: list[tuple[float, bool, bool]] = []

    def on_tick(t_s: float, pn: Any, ecu: Any) -> None:
        out = pn.tcu_out
        samples.append((t_s, pn.readings.clutch_locked, bool(out and out.shift_in_progress)))

    run_closed_loop(
        RunConfig(
            vehicle=load_vehicle("reference"),
            scenario=get_scenario(args.scenario),
            motor=not args.no_motor,
            on_tick=on_tick,
        )
    )
    shifts = shift_clutch_events(samples)
    if args.json:
        print(json.dumps({"scenario": args.scenario, "motor": not args.no_motor, "shifts": shifts}))
        return 0
    car = "conventional" if args.no_motor else "mild hybrid"
    print(f"{args.scenario}, {car}: clutch events per shift (1 ms)")
    for s in shifts:
        end = f"{s['end_s']:8.3f}" if s["end_s"] is not None else "     end"
        print(
            f"  {s['start_s']:8.3f}-{end} s: {s['unlocks']} unlock(s), "
            f"{s['locks']} lock(s), {s['sticks']} momentary stick(s)"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
