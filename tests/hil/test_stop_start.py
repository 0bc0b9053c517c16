"""Engine stop-start at standstill on the emulated EMS (mild hybrid)."""

from __future__ import annotations

import pytest

from hil.env.scenarios import read_scenario_document, scenario_from_document
from hil.restbus.ems import StopStartParams, StopStartState, stop_start_step
from hil.restbus.plantnode import PlantNodeConfig
from hil.run.closed_loop import RunConfig, run_closed_loop
from plant.vehicle import load_vehicle

P = StopStartParams()


def _step(s, **kw):
    args = dict(
        vehicle_speed_kmh=0.0,
        brake_pct=10.0,
        throttle_pct=0.0,
        gear_demand=0,
        engine_speed_rpm=800.0,
        dt_s=0.01,
    )
    args.update(kw)
    return stop_start_step(s, P, **args)


def test_stops_after_the_delay_and_restarts_with_the_starter():
    s = StopStartState()
    for _ in range(int(P.stop_delay_s / 0.01) - 1):
        s, on, starter = _step(s)
        assert on and starter == 0.0
    s, on, _ = _step(s)
    assert not on and s.stops == 1
    s, on, _ = _step(s, engine_speed_rpm=0.0)
    assert not on and s.engine_off_s == pytest.approx(0.01)
    # the driver wants 1st: restart, the starter cranks below 400 rpm
    s, on, starter = _step(s, gear_demand=1, engine_speed_rpm=0.0)
    assert on and starter == P.starter_torque_nm
    s, on, starter = _step(s, gear_demand=1, engine_speed_rpm=500.0)
    assert on and starter == 0.0


@pytest.mark.parametrize(
    "kw",
    [{"brake_pct": 0.0}, {"throttle_pct": 5.0}, {"gear_demand": 1}, {"vehicle_speed_kmh": 3.0}],
)
def test_no_stop_while_the_driver_wants_to_drive(kw):
    s = StopStartState()
    for _ in range(300):
        s, on, _ = _step(s, **kw)
        assert on
    assert s.stops == 0


STOP = """
[scenario]
name = "stop"
initial_speed_kmh = 0.0
[trace]
time_s = [0, 8, 9, 15, 18, 22]
speed_kmh = [0, 0, 0, 15, 15, 15]
"""


def test_closed_loop_stop_and_restart_saves_idle_fuel_and_launches():
    """8 s standing (engine off after 1 s), then a launch to 15 km/h: the engine restarts
    with the starter, the car follows the trace; less fuel than without stop-start."""
    sc = scenario_from_document(read_scenario_document(STOP), "stop")
    v = load_vehicle("reference")
    out = {}
    for ss in (True, False):
        r = run_closed_loop(
            RunConfig(vehicle=v, scenario=sc, motor=True, plant=PlantNodeConfig(stop_start=ss))
        ).summary
        out[ss] = r
    on, off = out[True], out[False]
    assert on["stop_start"]["stops"] == 1 and off["stop_start"]["stops"] == 0
    assert 3.0 < on["stop_start"]["engine_off_s"] < 8.0
    assert on["fuel_g"] < off["fuel_g"] - 0.5  # idle ~0.2 g/s for several seconds
    assert on["final_speed_kmh"] == pytest.approx(15.0, abs=2.0)
    assert on["speed_error_max_kmh"] < 4.0
