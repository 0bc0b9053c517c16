"""Whole drive cycles closed loop, each run once per test session (slow tier).

Several slow tests check the same runs (the NEDC's distance and speed error, issue 15's fuel,
SOC and shift quality): they share them through this cache, and they are in one
``xdist_group`` (``make test-slow`` runs ``--dist loadgroup``), so each run happens once, on
one worker. The same runs as ``hil simulate CYCLE [--no-motor] --json``.
"""

from __future__ import annotations

import functools
from typing import Any

from hil.env.scenarios import get_scenario
from hil.run.closed_loop import RunConfig, run_closed_loop
from plant.vehicle import load_vehicle


@functools.cache
def cycle_summary(cycle: str, motor: bool) -> dict[str, Any]:
    """The summary of the whole ``cycle`` with (``motor``) or without the motor."""
    sc = get_scenario(cycle)
    cfg = RunConfig(vehicle=load_vehicle("reference"), scenario=sc, motor=motor)
    return run_closed_loop(cfg).summary
