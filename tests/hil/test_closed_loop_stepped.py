"""The closed loop stepped tick by tick by its owner gives what run_closed_loop gives."""

from __future__ import annotations

import pytest

from hil.env.scenarios import get_scenario
from hil.run.closed_loop import ClosedLoop, RunConfig, run_closed_loop
from plant.vehicle import load_vehicle

WALL = ("wall_time_s", "plant_cpu_share")


def _summary(result):
    return {k: v for k, v in result.summary.items() if k not in WALL}


def test_stepping_the_loop_by_hand_equals_run_closed_loop(tmp_path):
    cfg = RunConfig(
        vehicle=load_vehicle("reference"),
        scenario=get_scenario("upshifts-2-5"),
        duration_s=4.0,
        faults=(),
        trace_path=str(tmp_path / "a.csv"),
    )
    whole = run_closed_loop(cfg)
    loop = ClosedLoop(cfg.__class__(**{**cfg.__dict__, "trace_path": str(tmp_path / "b.csv")}))
    ticks = 0
    try:
        while not loop.done():
            loop.tick()
            ticks += 1
    finally:
        loop.close()
    loop.close()  # idempotent
    assert ticks == 4000 and loop.t_s() == pytest.approx(4.0)
    assert _summary(loop.result()) == _summary(whole)
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    assert whole.summary["upshifts"] == 1
