"""The ``hil`` executable: start-up that no Ctrl-C or SIGTERM can turn into a traceback.

The subcommand modules import numpy, scipy, python-can and cantools, which takes a moment;
a signal in that moment ends the process with the documented exit code (130 for SIGINT,
143 for SIGTERM) and one line, like a signal at any later moment. The signals are held back
until the import is done (:func:`hil.cli._signals.import_with_signals_held`): a
KeyboardInterrupt inside a class definition is otherwise a RuntimeError. A subcommand's
own later imports run with the signals live; a RuntimeError a signal caused there is
reported as that signal (:func:`hil.cli._signals.signal_behind`, here and in
:func:`hil.cli.main.main`).
"""

from __future__ import annotations

from collections.abc import Sequence

from hil.cli._signals import (
    Terminated,
    import_with_signals_held,
    install_sigterm,
    signal_behind,
    signal_exit,
)

__all__ = ["run"]

#: the module whose ``main(argv)`` runs the subcommands (a name, for the start-up test)
_MAIN_MODULE = "hil.cli.main"


def run(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``hil`` command and of ``python -m hil``."""
    install_sigterm()
    try:
        main = import_with_signals_held(_MAIN_MODULE).main
        return int(main(argv))
    except (KeyboardInterrupt, Terminated) as caught:
        return signal_exit("hil", caught)
    except RuntimeError as err:  # a signal wrapped by Python (where it could not be held)
        sig = signal_behind(err)
        if sig is None:
            raise
        return signal_exit("hil", sig)
