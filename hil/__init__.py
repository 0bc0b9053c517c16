"""mhev-hil: the bench that runs the plant against a CAN bus (clocks, rest-bus, faults, CLI).

Rooms (each a sub-package; imports go downwards, ``tests/test_layers.py`` enforces it):
``hil.env`` driving environment, ``hil.bus`` bus plumbing, ``hil.io`` traces and frame logs,
``hil.restbus`` the plant node and emulated ECUs, ``hil.faults`` fault injection, ``hil.run``
clocks, runs and the batch runner, ``hil.report`` the paper's report, ``hil.campaign`` sweeps
judged by criteria, ``hil.cli`` the commands.
"""

from __future__ import annotations

from importlib import metadata

try:
    __version__ = metadata.version("mhev-hil")
except metadata.PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0+unknown"

__all__ = ["__version__"]
