"""`hil report [--out DIR] [--quick]`: the paper's cases as a Markdown report."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from hil.cli._common import stop_exit_code
from hil.errors import ConfigError
from hil.run.closed_loop import StopEvent, stop_on_signals

#: most worker processes accepted (the case set has 12 runs)
MAX_WORKERS = 64

__all__ = ["cmd_report", "register"]


def cmd_report(args: argparse.Namespace) -> int:
    # matplotlib loads with the report: not at every `hil` start-up (node processes, VM tier)
    from hil.report.build import ReportConfig, ReportInterrupted, write_report

    command = ["hil", "report", "--out", args.out]
    if args.quick:
        command.append("--quick")
    if args.vehicle != "reference":
        command += ["--vehicle", args.vehicle]
    if not 1 <= args.workers <= MAX_WORKERS:
        raise ConfigError(f"--workers {args.workers}: must be within 1..{MAX_WORKERS}")
    cfg = ReportConfig(
        out_dir=Path(args.out),
        quick=args.quick,
        vehicle=args.vehicle,
        workers=args.workers,
        command=shlex.join(command),
    )
    stop = StopEvent()
    try:
        with stop_on_signals(stop):
            path = write_report(cfg, stop=stop)
    except ReportInterrupted as err:
        print(f"hil report: stopped by a signal: {err}; no report written", file=sys.stderr)
        return stop_exit_code(stop.signum)
    print(
        f"hil report: wrote {path} (figures in {path.parent / 'figures'}, "
        f"run files in {path.parent / 'runs'})"
    )
    sys.stdout.flush()
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "report",
        help="run the paper's cases for both powertrains and write a report",
        description="Runs 0-100 km/h, the up-shifts 2->5 and the drive cycles artemis-rural "
        "and nedc for the conventional and the mild-hybrid powertrain (plus the "
        "mild hybrid without boost for 0-100), and writes DIR/report.md with PNG "
        "figures (DIR/figures) and the run files (DIR/runs: summaries as JSON, "
        "traces as CSV). The full case set takes several minutes.",
    )
    p.add_argument(
        "--out", default="report", metavar="DIR", help="report directory (default: report)"
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="shortened case set: cycles cut to their first 40 s, 0-100 stopped "
        "0.5 s after 100 km/h, up-shifts complete",
    )
    p.add_argument(
        "--vehicle",
        default="reference",
        metavar="NAME|PATH",
        help="vehicle of the simulations and of the real-car modes "
        "(default: reference); Tables 1-2 always use paper-as-printed",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=2,
        metavar="N",
        help="worker processes for the runs (default: 2)",
    )
    p.set_defaults(func=cmd_report)
