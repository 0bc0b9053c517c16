"""`hil check-dbc [FILE] [--map MAPPING]`: check the contract (or a mapping), print the schedule.

Exit 0: the report on stdout. Exit 1: the file was read and has errors: the report on
stdout, one line on stderr saying so. Exit 2: the file cannot be read or parsed: one line on
stderr (no raw bytes of a binary file, ever).
"""

from __future__ import annotations

import argparse
import sys

from dbc import main_check_dbc
from dbc.mapped.check import main_check_mapping
from hil.env.inputs import check_text_file, printable

__all__ = ["cmd_check_dbc", "register"]


def cmd_check_dbc(args: argparse.Namespace) -> int:
    if args.map is not None:
        check_text_file(args.map, "mapping")
    if args.file is not None:
        check_text_file(args.file, "DBC", "cp1252")
    if args.map is not None:
        code, text = main_check_mapping(args.map, args.file)
    else:
        code, text = main_check_dbc(args.file)
    if code == 2:
        line = " ".join(text.split())
        print(f"hil check-dbc: error: {printable(line, 400)}", file=sys.stderr)
        return 2
    print("\n".join(printable(row, 1000) for row in text.splitlines()))
    if code != 0:
        summary = next((r for r in text.splitlines() if "FAILED" in r), "errors found")
        print(f"hil check-dbc: {printable(summary.strip(), 300)}", file=sys.stderr)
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
