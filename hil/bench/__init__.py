"""Bench tests as users write them: :class:`Bench` (stimulus, observation, checks) and the
pytest plugin (:mod:`hil.bench.pytest_plugin`).

Imports hil.run, hil.restbus, hil.faults, hil.env, hil.bus, hil.io; nothing of the report or
the CLI.
"""

from hil.bench.bench import Bench
from hil.bench.checks import BenchAssertionError, BenchTimeout
from hil.bench.controller import BusUnavailable, Emulator, ExternalBus
from hil.bench.names import INPUTS, RECORDED_COLUMNS, QuantityError, known_names
from hil.bench.record import Frame, Stimulus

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
