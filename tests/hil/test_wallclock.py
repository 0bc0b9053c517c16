"""Wall-clock tier: a short real-time run produces its statistics (no timing assertions)."""

from __future__ import annotations

import pytest

from hil.env.scenarios import get_scenario
from hil.run.closed_loop import RunConfig, run_closed_loop
from plant.vehicle import load_vehicle


@pytest.mark.wallclock
def test_wall_clock_run_reports_statistics():
    res = run_closed_loop(
        RunConfig(
            vehicle=load_vehicle("reference"),
            scenario=get_scenario("upshifts-2-5"),
            wall_clock=True,
            speed=1.0,
            duration_s=2.0,
        )
    )
    t = res.summary["timing"]
    lat = t["tick_lateness_s"]
    assert lat["n"] == 2000
    assert 0.0 <= lat["p50"] <= lat["p99"] <= lat["max"]
    periods = t["message_periods"]
    assert set(periods) == {
        "EMS_Engine",
        "TCU_ClutchGear",
        "VCU_Vehicle",
        "INV_Motor",
        "BMS_Status",
    }
    for name, p in periods.items():
        assert p["nominal_s"] == pytest.approx(0.01 if p["nominal_s"] < 0.015 else 0.02), name
        assert 0.0 < p["p50_s"] <= p["max_s"], name
    assert 0.0 < res.summary["plant_cpu_share"] < 1.5
    # paced by absolute deadlines: the last tick (t = 1.999 s) is not started early
    assert res.summary["wall_time_s"] >= 1.99
