"""`hil check-dbc [FILE] [--map MAPPING]`: check the contract (or a mapping), print the schedule."""

from __future__ import annotations

import argparse

from dbc import main_check_dbc
from dbc.mapped.check import main_check_mapping

__all__ = ["cmd_check_dbc", "register"]


def cmd_check_dbc(args: argparse.Namespace) -> int:
    if args.map is not None:
        code, text = main_check_mapping(args.map, args.file)
    else:
        code, text = main_check_dbc(args.file)
    print(text)
    return code


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("check-dbc", help="validate the CAN contract and print the schedule")
    p.add_argument(
        "file",
        nargs="?",
        help="DBC file (default: the shipped contract; with --map: the mapping's [bench] dbc)",
    )
    p.add_argument(
        "--map",
        metavar="FILE.toml",
        help="check a signal mapping (bring-your-own DBC) against the DBC instead",
    )
    p.set_defaults(func=cmd_check_dbc)
