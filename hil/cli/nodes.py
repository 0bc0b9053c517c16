"""`hil plant` and `hil ecu`: each node alone, as its own process, on any python-can bus."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from hil.bus.config import resolve_bus_config
from hil.cli._common import (
    BUS_HELP,
    EXIT_OUTPUT,
    add_bus,
    add_vehicle,
    check_positive,
    describe_bus,
    mapping_or_fail,
    open_bus,
    print_summary,
    stop_exit_code,
    vehicle_overrides,
    watchdog_or_fail,
)
from hil.cli._live import add_live_arguments, run_controlled_plant, telemetry_or_none
from hil.cli.simulate import TRACE_HELP
from hil.env.scenarios import scenario_or_fail
from hil.env.vehicles import vehicle_or_fail
from hil.io.mdf import check_mdf_output
from hil.io.outputs import check_outputs
from hil.io.trace import check_frame_log
from hil.run.standalone import run_ecu_process, run_plant_process
from hil.run.validate import check_duration, check_run, check_speed

__all__ = ["cmd_ecu", "cmd_plant", "register"]


def cmd_plant(args: argparse.Namespace) -> int:
    vehicle = vehicle_or_fail(args.vehicle, vehicle_overrides(args))
    scenario = scenario_or_fail(args.scenario)
    check_positive(args, "duration", "speed")
    check_run(
        vehicle, scenario, duration_s=args.duration, speed=args.speed, vehicle_label=args.vehicle
    )
    check_outputs(
        {"--trace": args.trace, "--can-log": args.can_log},
        {
            "scenario": args.scenario,
            "--vehicle": args.vehicle,
            "--map": args.map,
            "--dbc": args.dbc,
        },
    )
    if args.can_log:
        check_frame_log(args.can_log)
    check_mdf_output(args.trace, "--trace")
    mapping = mapping_or_fail(args.map, args.dbc)
    watchdog = watchdog_or_fail(args)
    if args.control:  # a bench session on the external bus (it opens the bus itself)
        summary = run_controlled_plant(args, vehicle, scenario, watchdog)
        print_summary(summary, args.json)
        return 130 if summary.get("interrupted") else 0
    bus_config = resolve_bus_config(args)
    bus = open_bus(args)
    matrix = f"mapping {args.map}" if mapping is not None else "contract mhev.dbc"
    print(
        f"hil plant: bus {bus_config.describe()} [{describe_bus(bus)}]; {matrix}; scenario "
        f"{scenario.name}; speed {args.speed}; torque limit {watchdog.torque_limit_nm:g} Nm, "
        f"rate {watchdog.rate_limit_nm_s:g} Nm/s" + ("; LISTEN-ONLY" if args.listen_only else ""),
        file=sys.stderr,
    )
    telemetry = telemetry_or_none(args, "plant", wall=True)
    try:
        summary = run_plant_process(
            bus,
            vehicle,
            scenario,
            args,
            mapping=mapping,
            watchdog=watchdog,
            bus_config=bus_config,
            telemetry=telemetry,
        )
    finally:
        if telemetry is not None:
            telemetry.close()
    if telemetry is not None:
        summary["live"] = {"telemetry": telemetry.counters()}
    if vehicle_overrides(args):
        summary["vehicle_set"] = vehicle_overrides(args)
    print_summary(summary, args.json)
    return _exit_code(summary)


def cmd_ecu(args: argparse.Namespace) -> int:
    check_positive(args, "duration", "speed")
    check_duration(args.duration)
    check_speed(args.speed)
    check_outputs({"--can-log": args.can_log})
    if args.can_log:
        check_frame_log(args.can_log)
    bus_config = resolve_bus_config(args)
    bus = open_bus(args)
    services = [n for n in ("xcp", "uds") if getattr(args, n)]
    print(
        f"hil ecu: bus {bus_config.describe()} [{describe_bus(bus)}]; speed {args.speed}"
        + (f"; services {', '.join(services)}" if services else ""),
        file=sys.stderr,
    )
    telemetry = telemetry_or_none(args, "ecu", wall=True)
    try:
        summary = run_ecu_process(bus, args, telemetry=telemetry)
    finally:
        if telemetry is not None:
            telemetry.close()
    if telemetry is not None:
        summary["live"] = {"telemetry": telemetry.counters()}
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        print(
            f"hil ecu: {summary['steps']} controller steps, sent {summary['sent']}, "
            f"rejected {summary['rejected']}, final mode {summary['final_mode']}"
        )
        for line in summary.get("services", {}).get("calibration_writes", []):
            print(f"hil ecu: calibration {line}")
        if "services" in summary:
            print(f"hil ecu: stored DTCs {summary['services']['dtcs'] or 'none'}")
    return _exit_code(summary)


def _exit_code(summary: dict[str, Any]) -> int:
    """3 after a write error (named on stderr), 130/143 after SIGINT/SIGTERM, else 0."""
    if summary.get("output_error"):
        print(f"hil: error: {summary['output_error']}", file=sys.stderr)
        return EXIT_OUTPUT
    return stop_exit_code(summary.get("stop_signal")) if summary.get("interrupted") else 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "plant",
        help="the plant node alone on any python-can bus",
        epilog=BUS_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "scenario",
        nargs="?",
        default="upshifts-2-5",
        help="built-in scenario or scenario TOML file the emulated driver and TCU "
        "follow (default: upshifts-2-5)",
    )
    add_vehicle(p)
    p.add_argument(
        "--speed",
        type=float,
        default=1.0,
        metavar="FACTOR",
        help="simulated seconds per wall second (1.0 real time; give the ECU the same)",
    )
    p.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="stop after S simulated seconds (default: the scenario's length)",
    )
    p.add_argument("--trace", metavar="FILE", help=TRACE_HELP)
    p.add_argument(
        "--can-log",
        metavar="FILE",
        help="log every frame sent and received; format by suffix: .asc .blf .log .mf4",
    )
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument(
        "--listen-only",
        action="store_true",
        help="send nothing; decode, check and report what the ECU sends (first connection)",
    )
    p.add_argument(
        "--no-motor",
        action="store_true",
        help="conventional powertrain: no motor torque is applied",
    )
    p.add_argument(
        "--map",
        metavar="FILE.toml",
        help="signal mapping onto the ECU's own DBC (see hil check-dbc --map)",
    )
    p.add_argument("--dbc", metavar="FILE.dbc", help="the DBC of --map (default: its [bench] dbc)")
    p.add_argument(
        "--torque-limit",
        type=float,
        metavar="NM",
        help="plausibility limit of the torque command: larger commands are "
        "clamped and counted (default 60 Nm)",
    )
    p.add_argument(
        "--torque-rate",
        type=float,
        metavar="NM_S",
        help="rate limit of the applied torque, Nm/s (default 20000)",
    )
    add_live_arguments(p, control=True)
    add_bus(p)
    p.set_defaults(func=cmd_plant)

    p = sub.add_parser(
        "ecu",
        help="the motor-controller ECU emulator on any python-can bus",
        epilog=BUS_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--speed",
        type=float,
        default=1.0,
        metavar="FACTOR",
        help="simulated seconds per wall second (match the plant's)",
    )
    p.add_argument("--duration", type=float, metavar="S", help="stop after S simulated seconds")
    p.add_argument(
        "--can-log",
        metavar="FILE",
        help="log every frame sent and received; format by suffix: .asc .blf .log .mf4",
    )
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--no-antijerk", action="store_true", help="disable active damping")
    p.add_argument(
        "--xcp",
        action="store_true",
        help="XCP on CAN slave: measurement, calibration, DAQ (IDs: docs/contract.md; "
        "A2L: hil a2l)",
    )
    p.add_argument(
        "--uds", action="store_true", help="UDS on CAN diagnostic server (DTCs, DIDs; hil diag)"
    )
    add_live_arguments(p, control=False)
    add_bus(p)
    p.set_defaults(func=cmd_ecu)
