"""One exception tree for the bench, named by phase (python-can style)."""

from __future__ import annotations

__all__ = [
    "BusError",
    "ConfigError",
    "DeadlineMissed",
    "ForeignFrameError",
    "HilError",
    "OutputError",
    "RunError",
    "Terminated",
]


class Terminated(BaseException):
    """SIGTERM outside a run's own stop handler (as SIGINT raises KeyboardInterrupt)."""


class HilError(Exception):
    """Base of every error the bench raises on purpose."""


class ConfigError(HilError):
    """Bad configuration: vehicle file, scenario file, DBC, mapping, arguments.

    Raised before any frame is sent; the CLI prints it as one line and exits with code 2.
    """


class BusError(HilError):
    """The CAN bus cannot be opened or fails while running."""


class ForeignFrameError(BusError):
    """The bench tried to send a frame it does not own (or anything in listen-only mode)."""


class RunError(HilError):
    """A run had to stop (the results so far are kept and written)."""


class DeadlineMissed(RunError):
    """Strict real-time mode: a tick started later than the allowed lateness."""


class OutputError(HilError):
    """An output file could not be written (disk full, I/O error) while running.

    The message names the file and what was kept where; the CLI prints it as one line and
    exits with code 3 (distinct from a bad configuration, 2).
    """
