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


def test_setting_the_plant_state_continues_from_it():
    """``PlantNode.state`` (kept in the stepper's arrays): setting it mid-run puts the plant
    there at once (state and readings), and the run goes on from it, as from the same state
    reached by stepping."""
    cfg = RunConfig(
        vehicle=load_vehicle("reference"), scenario=get_scenario("upshifts-2-5"), duration_s=3.0
    )
    a, b = ClosedLoop(cfg), ClosedLoop(cfg)
    try:
        for _ in range(1500):
            a.tick()
            b.tick()
        pa = a.plant
        s = pa.state
        assert s is pa.state  # built once, then kept until the next step
        poked = s._replace(battery=s.battery.__class__(soc=0.42))
        pa.state = poked
        assert pa.state is poked and pa.readings.soc_pct == pytest.approx(42.0, abs=1e-12)
        assert pa.readings.vehicle_speed_kmh == b.plant.readings.vehicle_speed_kmh
        pa.state = s  # back: both loops go on identically
        for _ in range(500):
            a.tick()
            b.tick()
        assert a.plant.state.x.tolist() == b.plant.state.x.tolist()
        assert a.plant.readings == b.plant.readings
    finally:
        a.close()
        b.close()


def test_the_10_ms_tasks_fall_on_different_ticks():
    """The driver (every 10 ms), the ECU's controller step (every 10 ms) and the plant's
    frames (5 messages at 10 and 20 ms, staggered) are spread over the ticks: the driver and
    the ECU step never share a tick after the first (where both start), and no tick sends
    more than one plant frame (so no tick costs the sum of them: the wall clock's lateness is
    set by the dearest single task)."""
    cfg = RunConfig(
        vehicle=load_vehicle("reference"), scenario=get_scenario("upshifts-2-5"), duration_s=0.2
    )
    loop = ClosedLoop(cfg)
    both = 0
    frames_per_tick = []
    try:
        pn, ecu = loop.plant, loop.ecu
        assert ecu is not None
        for _ in range(200):
            driver = pn.k % pn._driver_every == 0
            steps, sent = ecu.steps, sum(pn.sent.values())
            loop.tick()
            both += driver and ecu.steps > steps and pn.k > 1
            frames_per_tick.append(sum(pn.sent.values()) - sent)
    finally:
        loop.close()
    assert both == 0
    assert max(frames_per_tick) == 1 and sum(frames_per_tick) == pytest.approx(200 * 0.4, abs=2)
