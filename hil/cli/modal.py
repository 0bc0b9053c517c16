"""`hil modal [--vehicle V] [--json]`: free-vibration modes beside the paper's Tables 1-2."""

from __future__ import annotations

import argparse
import json

from hil.cli._common import add_vehicle, vehicle_overrides
from hil.env.vehicles import vehicle_or_fail
from hil.report.modal_table import format_modal_table, modal_records

__all__ = ["cmd_modal", "register"]


def cmd_modal(args: argparse.Namespace) -> int:
    vehicle = vehicle_or_fail(args.vehicle, vehicle_overrides(args))
    records = modal_records(vehicle)
    if args.json:
        print(json.dumps([r.as_dict() for r in records], indent=1))
    else:
        print(format_modal_table(vehicle, records))
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("modal", help="free-vibration modes beside the paper's Tables 1-2")
    add_vehicle(p, default="paper-as-printed")
    p.add_argument("--json", action="store_true", help="print one JSON list of mode records")
    p.set_defaults(func=cmd_modal)
