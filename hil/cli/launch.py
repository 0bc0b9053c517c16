"""The ``hil`` executable: start-up that no Ctrl-C or SIGTERM can turn into a traceback.

The subcommand modules import numpy, scipy, python-can and cantools, which takes a moment;
a signal in that moment ends the process with the documented exit code (130 for SIGINT,
143 for SIGTERM) and one line, like a signal at any later moment. The signals are held back
until the import is done (:func:`hil.cli._signals.import_with_signals_held`): a
KeyboardInterrupt inside a class definition is otherwise a RuntimeError.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from hil.cli._signals import (
    EXIT_SIGINT,
    EXIT_SIGTERM,
    Terminated,
    import_with_signals_held,
    install_sigterm,
)

__all__ = ["run"]


def run(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``hil`` command and of ``python -m hil``."""
    install_sigterm()
    try:
        main = import_with_signals_held("hil.cli.main").main
        return int(main(argv))
    except KeyboardInterrupt:
        print("hil: interrupted", file=sys.stderr)
        return EXIT_SIGINT
    except Terminated:
        print("hil: terminated", file=sys.stderr)
        return EXIT_SIGTERM
