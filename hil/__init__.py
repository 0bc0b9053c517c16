"""mhev-hil: the bench that runs the plant against a CAN bus (clocks, rest-bus, faults, CLI).

Rooms (each a sub-package; imports go downwards, ``tests/test_layers.py`` enforces it):
``hil.env`` driving environment, ``hil.bus`` bus plumbing, ``hil.io`` traces and frame logs,
``hil.restbus`` the plant node and emulated ECUs, ``hil.faults`` fault injection, ``hil.run``
clocks, runs and the batch runner, ``hil.bench`` bench tests (:class:`Bench`, the pytest
plugin), ``hil.report`` the paper's report, ``hil.campaign`` sweeps judged by criteria,
``hil.cli`` the commands.

``hil.Bench`` and its companions load on first use (a module ``__getattr__``), so ``import
hil`` and the CLI stay fast.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "Bench",
    "BenchAssertionError",
    "BenchTimeout",
    "BusUnavailable",
    "Emulator",
    "ExternalBus",
    "Frame",
    "QuantityError",
    "Stimulus",
    "__version__",
]


#: public names loaded from hil.bench on first use
_BENCH = frozenset(__all__) - {"__version__"}


def __getattr__(name: str) -> Any:
    # lazy: `python -m hil` imports this package before its start-up guard (hil.cli.launch)
    # can catch a Ctrl-C, so this module imports nothing heavy at import time
    if name == "__version__":
        from importlib import metadata

        try:
            return metadata.version("mhev-hil")
        except metadata.PackageNotFoundError:  # pragma: no cover - a source tree
            return "0+unknown"
    if name in _BENCH or name == "bench":
        import hil.bench

        return hil.bench if name == "bench" else getattr(hil.bench, name)
    raise AttributeError(f"module 'hil' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_BENCH))
