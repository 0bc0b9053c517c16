"""`hil`: the command-line interface (subcommands, cantools style).

Every subcommand lives in its own module of :mod:`hil.cli` with a ``register(sub)`` that adds
its parser; :data:`COMMANDS` is the explicit list, in the order ``hil --help`` shows them.
Errors of the bench's own kind (:class:`hil.errors.HilError`) are printed as one line on
stderr with exit code 2, before any frame is sent.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from types import ModuleType

from hil import __version__
from hil.cli import (
    a2l,
    campaign,
    check_dbc,
    compare,
    demo,
    diag,
    faults,
    modal,
    nodes,
    replay,
    report,
    simulate,
    xcp,
)
from hil.errors import HilError

__all__ = ["COMMANDS", "build_parser", "main"]

#: the subcommand modules, in the order of ``hil --help``
COMMANDS: tuple[ModuleType, ...] = (
    modal,
    check_dbc,
    simulate,
    nodes,
    demo,
    report,
    faults,
    campaign,
    replay,
    compare,
    a2l,
    xcp,
    diag,
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hil",
        description="mhev-hil: CAN hardware-in-the-loop bench for a mild-hybrid powertrain.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module in COMMANDS:
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except HilError as err:
        print(f"hil {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"hil {args.command}: interrupted", file=sys.stderr)
        return 130
