"""`hil simulate` (virtual clock, batch) and `hil bench` (wall clock): the closed loop."""

from __future__ import annotations

import argparse
import dataclasses
import sys

from hil.cli._common import (
    EXIT_OUTPUT,
    add_vehicle,
    check_positive,
    print_summary,
    stop_exit_code,
    vehicle_overrides,
)
from hil.cli._live import add_live_arguments, run_controlled, telemetry_or_none
from hil.cli.faults import add_fault_arguments, scenario_and_faults
from hil.env.vehicles import vehicle_or_fail
from hil.errors import ConfigError
from hil.io.mdf import check_mdf_output
from hil.io.outputs import check_outputs
from hil.io.trace import check_frame_log
from hil.run.closed_loop import RunConfig, StopEvent, run_closed_loop, stop_on_signals
from hil.run.realtime import RealtimeOptions
from hil.run.validate import check_run

__all__ = ["CAN_LOG_HELP", "TRACE_HELP", "cmd_bench", "cmd_simulate", "register", "run_config"]

TRACE_HELP = "write the signal trace; .csv (default) or .mf4 (MDF4 channels with units)"
CAN_LOG_HELP = "frame log; format by suffix: .asc .blf .log (candump) .mf4 (MDF4, mdf extra)"
FRAME_LOG_SUFFIXES = {".asc", ".blf", ".log", ".csv", ".trc", ".mf4", ".txt", ".db"}


def run_config(args: argparse.Namespace, *, wall: bool) -> RunConfig:
    """The run the arguments of simulate / bench / demo describe (one-line ConfigError)."""
    vehicle = vehicle_or_fail(args.vehicle, vehicle_overrides(args))
    scenario, faults = scenario_and_faults(args)
    check_positive(args, "duration", "speed")
    check_run(
        vehicle,
        scenario,
        duration_s=args.duration,
        speed=getattr(args, "speed", None),
        faults=faults,
        ecu_present=not args.no_motor,
        vehicle_label=args.vehicle,
    )
    check_outputs(
        {"--trace": args.trace, "--can-log": args.can_log},
        {"scenario": args.scenario, "--vehicle": args.vehicle},
    )
    if args.can_log:
        check_frame_log(args.can_log)
    check_mdf_output(args.trace, "--trace")
    return RunConfig(
        vehicle=vehicle,
        scenario=scenario,
        motor=not args.no_motor,
        wall_clock=wall,
        speed=getattr(args, "speed", 1.0),
        strict=getattr(args, "strict", False),
        duration_s=args.duration,
        trace_path=args.trace,
        can_log_path=args.can_log,
        progress=not args.json and sys.stderr.isatty(),
        faults=faults,
        fault_seed=getattr(args, "fault_seed", 0),
        realtime=_realtime_options(args) if wall else None,
        ecu_services=_fault_memory() if getattr(args, "dtc", False) else None,
    )


def _fault_memory() -> object:
    from ecu_sim.services import ServicesConfig

    return ServicesConfig()  # no XCP, no UDS: the fault memory alone


def _stored_dtcs(ecu: object) -> list[dict[str, object]]:
    """The DTCs the ECU's fault memory holds at the end of the run (``--dtc``)."""
    from hil.bus.diag import status_bits

    services = getattr(ecu, "services", None)
    if services is None:
        return []
    out: list[dict[str, object]] = []
    for rec in services.faults.records.values():
        if rec.status & 0x2F:
            out.append(
                {
                    "code": rec.dtc.sae,
                    "name": rec.dtc.name,
                    "status": f"0x{rec.status:02X}",
                    "bits": status_bits(rec.status),
                    "first_failed_s": None if rec.snapshot is None else rec.snapshot.time_s,
                    "occurrences": rec.occurrences,
                }
            )
    return out


def _realtime_options(args: argparse.Namespace) -> RealtimeOptions:
    prio = getattr(args, "rt_priority", None)
    if prio is not None and not 1 <= prio <= 99:
        raise ConfigError(f"--rt-priority {prio}: outside 1..99")
    return RealtimeOptions(
        fifo_priority=prio,
        cpu=getattr(args, "cpu", None),
        mlock=getattr(args, "mlock", False),
        gc_off=getattr(args, "no_gc", False),
        spin=getattr(args, "spin", False),
    )


def cmd_simulate(args: argparse.Namespace, *, wall: bool = False) -> int:
    if getattr(args, "control", None):
        check_positive(args, "duration", "speed")
        summary = run_controlled(args, wall=wall)
        print_summary(summary, args.json)
        return 130 if summary.get("interrupted") else 0
    cfg = run_config(args, wall=wall)
    telemetry = telemetry_or_none(args, "loop", wall=wall)
    if telemetry is not None:
        cfg = dataclasses.replace(cfg, publisher=telemetry)
    stop = StopEvent()
    try:
        with stop_on_signals(stop):
            result = run_closed_loop(cfg, stop=stop)
    finally:
        if telemetry is not None:
            telemetry.close()
    summary = result.summary
    overrides = vehicle_overrides(args)
    if overrides:  # the vehicle is not the file's as it stands: say so
        summary = dict(summary)
        summary["vehicle_set"] = overrides
    if getattr(args, "dtc", False):
        summary["dtcs"] = _stored_dtcs(result.ecu)
    if telemetry is not None:
        summary = dict(summary)
        summary["live"] = {
            "telemetry": {"address": str(telemetry.publisher.address), **telemetry.counters()}
        }
    print_summary(summary, args.json)
    if getattr(args, "dtc", False) and not args.json:
        for d in summary["dtcs"]:
            print(
                f"DTC {d['code']} {d['name']}: status {d['status']} ({', '.join(d['bits'])}), "
                f"first failed at {d['first_failed_s']} s, {d['occurrences']} occurrence(s)"
            )
    if result.output_error is not None:
        print(
            f"hil {getattr(args, 'command', 'simulate')}: error: {result.output_error}",
            file=sys.stderr,
        )
        return EXIT_OUTPUT
    return stop_exit_code(stop.signum) if result.interrupted else 0


def cmd_bench(args: argparse.Namespace) -> int:
    return cmd_simulate(args, wall=True)


def add_run_arguments(p: argparse.ArgumentParser, *, wall: bool) -> None:
    p.add_argument(
        "scenario",
        nargs="?" if wall else None,
        default="upshifts-2-5",
        help="built-in scenario (accel-0-100, upshifts-2-5, nedc, artemis-rural, "
        "wltc) or a scenario TOML file",
    )
    add_vehicle(p)
    p.add_argument(
        "--no-motor", action="store_true", help="conventional powertrain: no motor, no ECU emulator"
    )
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--trace", metavar="FILE", help=TRACE_HELP)
    p.add_argument("--can-log", metavar="FILE", help=CAN_LOG_HELP)
    p.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="stop after S simulated seconds (default: the scenario's length)",
    )
    add_fault_arguments(p)
    p.add_argument(
        "--dtc",
        action="store_true",
        help="run the ECU's fault memory and report the DTCs it stored (ISO 14229 status)",
    )
    add_live_arguments(p, control=True, paused=not wall)
    if wall:
        p.add_argument(
            "--speed",
            type=float,
            default=1.0,
            metavar="FACTOR",
            help="simulated seconds per wall second (1.0 real time, 0.1 slow motion)",
        )
        p.add_argument(
            "--strict",
            action="store_true",
            help="stop with an error on the first missed tick deadline",
        )
        g = p.add_argument_group("real-time settings (each reported as used or not)")
        g.add_argument(
            "--rt-priority",
            type=int,
            metavar="PRIO",
            help="SCHED_FIFO priority 1..99 (needs CAP_SYS_NICE)",
        )
        g.add_argument("--cpu", type=int, metavar="N", help="pin the process to CPU N")
        g.add_argument("--mlock", action="store_true", help="lock memory (mlockall)")
        g.add_argument(
            "--spin",
            action="store_true",
            help="busy-wait clock pinned to one core (--cpu, else the last one): ticks start "
            "within microseconds of their deadline, frames due are sent first; costs that "
            "core for the run; not with --rt-priority",
        )
        g.add_argument(
            "--no-gc",
            action="store_true",
            help="collect, freeze and disable the garbage collector for the run",
        )


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("simulate", help="closed loop on a virtual bus, virtual clock (batch)")
    add_run_arguments(p, wall=False)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("bench", help="closed loop on a virtual bus on the wall clock")
    add_run_arguments(p, wall=True)
    p.set_defaults(func=cmd_bench)
