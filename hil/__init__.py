"""mhev-hil: the bench that runs the plant against a CAN bus (clocks, rest-bus, faults, CLI).

Rooms (each a sub-package; imports go downwards, ``tests/test_layers.py`` enforces it):
``hil.env`` driving environment, ``hil.bus`` bus plumbing, ``hil.io`` traces and frame logs,
``hil.restbus`` the plant node and emulated ECUs, ``hil.faults`` fault injection, ``hil.run``
clocks and runs, ``hil.report`` the paper's report, ``hil.cli`` the commands.
"""

from __future__ import annotations

__all__ = ["__version__"]


def __getattr__(name: str) -> str:
    # lazy: `python -m hil` imports this package before its start-up guard (hil.cli.launch)
    # can catch a Ctrl-C, so this module imports nothing heavy at import time
    if name != "__version__":
        raise AttributeError(f"module 'hil' has no attribute {name!r}")
    from importlib import metadata

    try:
        return metadata.version("mhev-hil")
    except metadata.PackageNotFoundError:  # pragma: no cover - running from a source tree
        return "0+unknown"
