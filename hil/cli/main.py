"""`hil`: the command-line interface (subcommands, cantools style).

Every subcommand lives in its own module of :mod:`hil.cli` with a ``register(sub)`` that adds
its parser; :data:`COMMANDS` is the explicit list, in the order ``hil --help`` shows them.
Errors of the bench's own kind (:class:`hil.errors.HilError`) are printed as one line on
stderr: exit code 2 for a bad configuration (before any frame is sent), 3 for an output that
could not be written; 130 after SIGINT, 143 after SIGTERM, at any moment
(:data:`hil.cli._common.EXIT_CODES`).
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
    monitor,
    nodes,
    replay,
    report,
    simulate,
    xcp,
)
from hil.cli._common import EXIT_CODES, EXIT_CONFIG, EXIT_OUTPUT, EXIT_PIPE
from hil.cli._signals import (
    Terminated,
    install_sigterm,
    signal_behind,
    signal_exit,
)
from hil.errors import HilError, OutputError

__all__ = ["COMMANDS", "EXIT_CODES", "build_parser", "main"]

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
    monitor,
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
    """Run one subcommand; the exit codes are those of :data:`EXIT_CODES` (README table)."""
    install_sigterm()
    name = "hil"
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        name = f"hil {args.command}"
        return int(args.func(args))
    except OutputError as err:
        print(f"{name}: error: {err}", file=sys.stderr)
        return EXIT_OUTPUT
    except HilError as err:
        print(f"{name}: error: {err}", file=sys.stderr)
        return EXIT_CONFIG
    except (KeyboardInterrupt, Terminated) as caught:
        return signal_exit(name, caught)
    except BrokenPipeError:  # `hil ... | head`: the reader left; nothing more to say
        _quiet_stdout()
        return EXIT_PIPE
    except RuntimeError as err:  # a signal during a subcommand's own imports (3.11 wraps it)
        sig = signal_behind(err)
        if sig is None:
            raise
        return signal_exit(name, sig)


def _quiet_stdout() -> None:
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass
