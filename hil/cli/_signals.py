"""Signals outside a run: SIGTERM raises :class:`Terminated` as SIGINT raises KeyboardInterrupt."""

from __future__ import annotations

import signal

__all__ = ["EXIT_SIGINT", "EXIT_SIGTERM", "Terminated", "install_sigterm"]

EXIT_SIGINT = 130  #: 128 + SIGINT
EXIT_SIGTERM = 143  #: 128 + SIGTERM


class Terminated(BaseException):
    """SIGTERM outside a run (a run turns it into a clean stop instead)."""


def _raise_terminated(signum: int, frame: object) -> None:
    raise Terminated


def install_sigterm() -> None:
    """SIGTERM raises :class:`Terminated` (main thread only), as SIGINT raises
    KeyboardInterrupt, until a run installs its own stop handler."""
    try:
        signal.signal(signal.SIGTERM, _raise_terminated)
    except ValueError:  # pragma: no cover - not the main thread (embedded use)
        pass
