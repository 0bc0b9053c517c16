"""`hil simulate` with the cycle driver's tuning or shift strategy changed: how the README's
"tried and not taken" driver variants were measured.

    python benchmarks/driver_variants.py wltc --tuning kp_1_s=1.6 ki_1_s2=0.3 [--no-motor]
    python benchmarks/driver_variants.py artemis-rural --strategy onset_s=0
    python benchmarks/driver_variants.py wltc --shift upshift_torque_control=False
    python benchmarks/driver_variants.py wltc --ecu fill_holds_motor_torque=False
    python benchmarks/driver_variants.py wltc --no-motor --tuning stop_declutch_rpm=None \
        --trace T.csv

Prints the summary JSON (as `hil simulate --json`) with a `driver_variant` key naming the
changes. Values are Python literals; names are fields of `hil.env.driver.DriverTuning`,
`ShiftStrategy`, (`--shift`) the TCU's `hil.restbus.tcu.ShiftTiming` and (`--ecu`) the
ECU emulator's calibration `ecu_sim.params.ControllerParams`.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import json
import sys

from ecu_sim.params import ControllerParams
from hil.env.scenarios import get_scenario
from hil.env.vehicles import vehicle_or_fail
from hil.restbus.plantnode import PlantNodeConfig
from hil.restbus.tcu import ShiftTiming
from hil.run.closed_loop import RunConfig, run_closed_loop


def _pairs(items: list[str]) -> dict[str, object]:
    out: dict[str, object] = {}
    for item in items:
        name, _, value = item.partition("=")
        out[name] = ast.literal_eval(value)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", help="a built-in trace scenario (nedc, wltc, artemis-rural)")
    ap.add_argument("--tuning", nargs="*", default=[], metavar="NAME=VALUE")
    ap.add_argument("--strategy", nargs="*", default=[], metavar="NAME=VALUE")
    ap.add_argument("--shift", nargs="*", default=[], metavar="NAME=VALUE")
    ap.add_argument("--ecu", nargs="*", default=[], metavar="NAME=VALUE")
    ap.add_argument("--no-motor", action="store_true", help="the conventional car")
    ap.add_argument("--trace", metavar="PATH", help="write the run's trace (as hil simulate)")
    args = ap.parse_args(argv)
    tuning, strategy, shift = _pairs(args.tuning), _pairs(args.strategy), _pairs(args.shift)
    ecu = _pairs(args.ecu)
    sc = get_scenario(args.scenario)
    sc = dataclasses.replace(
        sc,
        tuning=dataclasses.replace(sc.tuning, **tuning),
        strategy=dataclasses.replace(sc.strategy, **strategy),
    )
    cfg = RunConfig(
        vehicle=vehicle_or_fail("reference"),
        scenario=sc,
        motor=not args.no_motor,
        plant=PlantNodeConfig(shift=dataclasses.replace(ShiftTiming(), **shift)),
        trace_path=args.trace,
        ecu_params=dataclasses.replace(ControllerParams(), **ecu) if ecu else None,
    )
    summary = dict(run_closed_loop(cfg).summary)
    summary["driver_variant"] = {
        "tuning": tuning,
        "strategy": strategy,
        "shift": shift,
        "ecu": ecu,
    }
    json.dump(summary, sys.stdout, indent=1, default=str)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
