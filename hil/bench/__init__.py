"""Bench tests as users write them: :class:`Bench` (stimulus, observation, checks) and the
pytest plugin (:mod:`hil.bench.pytest_plugin`).

Imports hil.run, hil.restbus, hil.faults, hil.env, hil.bus, hil.io; nothing of the report or
the CLI. The names below load on first use, so the pytest plugin costs nothing at start-up.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "INPUTS",
    "RECORDED_COLUMNS",
    "Bench",
    "BenchAssertionError",
    "BenchTimeout",
    "BusUnavailable",
    "Emulator",
    "ExternalBus",
    "Frame",
    "QuantityError",
    "Stimulus",
    "known_names",
]

_WHERE = {
    "Bench": "bench",
    "BenchAssertionError": "checks",
    "BenchTimeout": "checks",
    "BusUnavailable": "controller",
    "Emulator": "controller",
    "ExternalBus": "controller",
    "Frame": "record",
    "Stimulus": "record",
    "INPUTS": "names",
    "RECORDED_COLUMNS": "names",
    "QuantityError": "names",
    "known_names": "names",
}


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'hil.bench' has no attribute {name!r}")
    return getattr(importlib.import_module(f"hil.bench.{module}"), name)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
