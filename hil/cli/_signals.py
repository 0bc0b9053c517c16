"""Signals outside a run: SIGTERM raises :class:`Terminated` as SIGINT raises KeyboardInterrupt."""

from __future__ import annotations

import importlib
import signal
import sys
from types import ModuleType
from typing import Any

from hil.errors import Terminated

__all__ = [
    "EXIT_SIGINT",
    "EXIT_SIGTERM",
    "Terminated",
    "import_with_signals_held",
    "install_sigterm",
    "signal_behind",
    "signal_exit",
]

EXIT_SIGINT = 130  #: 128 + SIGINT
EXIT_SIGTERM = 143  #: 128 + SIGTERM


def _raise_terminated(signum: int, frame: object) -> None:
    raise Terminated


def _quiet_unraisable(hook: Any) -> Any:
    def quiet(info: Any) -> None:
        # a Ctrl-C inside the import machinery's cleanup: "Exception ignored ... KeyboardInterrupt"
        if isinstance(info.exc_value, (KeyboardInterrupt, Terminated)):
            return
        hook(info)

    return quiet


def install_sigterm() -> None:
    """SIGTERM raises :class:`Terminated` (main thread only), as SIGINT raises
    KeyboardInterrupt, until a run installs its own stop handler."""
    if getattr(sys.unraisablehook, "__name__", "") != "quiet":
        sys.unraisablehook = _quiet_unraisable(sys.unraisablehook)
    try:
        signal.signal(signal.SIGTERM, _raise_terminated)
    except ValueError:  # pragma: no cover - not the main thread (embedded use)
        pass


def import_with_signals_held(name: str) -> ModuleType:
    """Import module *name* with SIGINT and SIGTERM held back until the import is done.

    A signal that lands in the middle of an import can surface as some other exception: in
    Python 3.11 a KeyboardInterrupt raised while a class body's ``__set_name__`` runs (every
    dataclass field) becomes ``RuntimeError: Error calling __set_name__``, a traceback no
    handler for KeyboardInterrupt catches. Blocked, the signal stays pending; it is delivered
    when the mask is restored, as a plain KeyboardInterrupt or :class:`Terminated` after
    the import. Threads started by the import (BLAS pools) inherit the blocked mask and keep
    it, so the signals go to the main thread (a process such a thread started would inherit
    it too; none does). A Ctrl-C is held for the import's length (about 1.5 s here). Where
    ``pthread_sigmask`` does not exist (Windows) the module is imported as usual; imports a
    subcommand makes later run unmasked, and :func:`signal_behind` finds the signal in what
    they raise.
    """
    if not hasattr(signal, "pthread_sigmask"):  # pragma: no cover - Windows
        return importlib.import_module(name)
    held = {signal.SIGINT, signal.SIGTERM}
    before = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        return importlib.import_module(name)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, before)


def signal_behind(err: BaseException) -> BaseException | None:
    """The KeyboardInterrupt or :class:`Terminated` that caused ``err`` (its ``__cause__``
    or ``__context__`` chain), or None: Python 3.11 turns a signal raised inside a class
    definition's ``__set_name__`` (a dataclass field, during an import) into
    ``RuntimeError: Error calling __set_name__``, with the signal as its cause."""
    seen: set[int] = set()
    cur: BaseException | None = err
    while cur is not None and id(cur) not in seen:
        if isinstance(cur, (KeyboardInterrupt, Terminated)):
            return cur
        seen.add(id(cur))
        cur = cur.__cause__ or cur.__context__
    return None


def signal_exit(name: str, sig: BaseException) -> int:
    """One line on stderr for a signal found by :func:`signal_behind`; its exit code."""
    interrupted = isinstance(sig, KeyboardInterrupt)
    print(f"{name}: {'interrupted' if interrupted else 'terminated'}", file=sys.stderr)
    return EXIT_SIGINT if interrupted else EXIT_SIGTERM
