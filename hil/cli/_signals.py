"""Signals outside a run: SIGTERM raises :class:`Terminated` as SIGINT raises KeyboardInterrupt."""

from __future__ import annotations

import signal
import sys
from typing import Any

from hil.errors import Terminated

__all__ = ["EXIT_SIGINT", "EXIT_SIGTERM", "Terminated", "install_sigterm"]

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
