"""Steady 50 km/h, conventional car, closed loop: the drive-shaft torque is steady.

With the paper's dampings alone (tyre element off) the cycle driver and the nearly undamped
shuffle keep the drive-shaft torque ringing at a multiple of its mean; the tyre slip element
of the reference car damps it to below 5 % of the mean (issue 15).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from hil.env.scenarios import read_scenario_document, scenario_from_document
from hil.run.closed_loop import RunConfig, run_closed_loop
from plant.vehicle import load_vehicle

STEADY_50 = """
[scenario]
name = "steady-50"
initial_speed_kmh = 50.0
initial_gear = 3
[trace]
time_s = [0, 20]
speed_kmh = [50, 50]
"""


def _drive_shaft_torque(tyre: bool) -> np.ndarray:
    sc = scenario_from_document(read_scenario_document(STEADY_50), "steady-50")
    v = load_vehicle("reference")
    if not tyre:
        v = replace(v, driveline=replace(v.driveline, tyre_slip_stiffness_n=0.0))
    rec: list[tuple[float, float]] = []

    def tick(t: float, pn, ecu) -> None:
        rec.append((t, pn.readings.drive_shaft_torque_nm))

    run_closed_loop(RunConfig(vehicle=v, scenario=sc, motor=False, on_tick=tick))
    a = np.array(rec)
    return a[a[:, 0] > 8.0, 1]


@pytest.mark.parametrize("tyre", [True, False])
def test_steady_50_kmh_drive_shaft_torque_oscillation(tyre: bool) -> None:
    tq = _drive_shaft_torque(tyre)
    ratio = float(np.std(tq) / np.mean(tq))
    if tyre:
        assert 50.0 < np.mean(tq) < 200.0  # road load at 50 km/h at the wheels
        assert ratio < 0.05
    else:  # the paper's dampings: the finding, kept as the contrast
        assert ratio > 0.5
