"""`hil demo`: the make-demo job, a short wall-clock closed loop of the up-shift scenario."""

from __future__ import annotations

import argparse

from hil.cli.simulate import cmd_simulate

__all__ = ["cmd_demo", "register"]


def cmd_demo(args: argparse.Namespace) -> int:
    """Short wall-clock closed loop of the up-shift scenario, then its summary."""
    ns = argparse.Namespace(
        vehicle="reference",
        scenario="upshifts-2-5",
        no_motor=False,
        json=False,
        trace=None,
        can_log=None,
        duration=args.duration,
        speed=args.speed,
        strict=False,
    )
    print(
        f"mhev-hil demo: plant + motor-controller ECU closed loop on a virtual CAN bus, "
        f"wall clock, scenario upshifts-2-5 ({args.duration:g} s at speed {args.speed:g})"
    )
    return cmd_simulate(ns, wall=True)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("demo", help="the make-demo job: a short wall-clock closed loop")
    p.add_argument(
        "--duration",
        type=float,
        default=8.0,
        metavar="S",
        help="simulated seconds to run (default 8)",
    )
    p.add_argument(
        "--speed",
        type=float,
        default=1.0,
        metavar="FACTOR",
        help="simulated seconds per wall second (default 1.0)",
    )
    p.set_defaults(func=cmd_demo)
