"""Real-time settings are applied where allowed and always reported."""

from __future__ import annotations

import gc

import pytest

from hil.run.realtime import RealtimeOptions, apply_realtime, restore


def test_nothing_requested_all_reported_unused():
    rep = apply_realtime(RealtimeOptions())
    assert set(rep) == {"sched_fifo", "cpu_affinity", "spin", "mlockall", "gc"}
    assert not any(r["used"] for r in rep.values())


def test_gc_off_and_restored():
    opts = RealtimeOptions(gc_off=True)
    rep = apply_realtime(opts)
    try:
        assert rep["gc"]["used"] and not gc.isenabled()
    finally:
        restore(opts)
    assert gc.isenabled()


def test_impossible_cpu_reported_not_used():
    rep = apply_realtime(RealtimeOptions(cpu=10_000))
    assert rep["cpu_affinity"]["used"] is False
    assert "not allowed" in rep["cpu_affinity"]["detail"]


def test_wall_clock_reanchors_after_a_stall():
    """A stall longer than the re-anchor limit moves time zero instead of a catch-up burst."""
    import time

    from hil.run.clock import WallClock

    clock = WallClock(1.0, reanchor_sim_s=0.005)
    clock.start()
    clock.wait_until(0)
    time.sleep(0.05)  # the process stalls for 50 ms
    before_ns = time.perf_counter_ns()
    late = clock.wait_until(1_000_000)  # the tick due at 1 ms is ~49 ms late
    assert late > 0.005
    assert clock.stats.reanchors == 1
    # time zero moved by the lateness: the late tick's deadline is now "now", not 49 ms ago
    assert clock.stats.reanchored_s == pytest.approx(late)
    # (against the instant before the call, not a 10 ms window: no bound on the machine's speed)
    assert clock.deadline_ns(1_000_000) >= before_ns


def test_spin_excludes_sched_fifo():
    from hil.errors import ConfigError

    with pytest.raises(ConfigError, match="--spin with --rt-priority: .*RT throttling"):
        RealtimeOptions(spin=True, fifo_priority=10)


def test_spin_pins_to_one_allowed_core_and_says_so():
    import os

    before = os.sched_getaffinity(0)
    try:
        rep = apply_realtime(RealtimeOptions(spin=True))
        assert rep["spin"]["used"] is True and "one core 100 % busy" in rep["spin"]["detail"]
        assert rep["cpu_affinity"]["used"] is True
        assert rep["cpu_affinity"]["requested"] == max(before)
        assert os.sched_getaffinity(0) == {max(before)}
        restore(RealtimeOptions(spin=True))
        assert os.sched_getaffinity(0) == before  # the run's end gives the cores back
    finally:
        os.sched_setaffinity(0, before)


def test_busy_wait_clock_never_sleeps(monkeypatch):
    import time

    from hil.run.clock import WallClock

    def no_sleep(s: float) -> None:
        raise AssertionError(f"slept {s} s")

    clock = WallClock(1.0, busy_wait=True)
    clock.start()
    monkeypatch.setattr(time, "sleep", no_sleep)
    for k in range(1, 6):
        late = clock.wait_until(k * 1_000_000)
        assert late >= 0.0
    assert clock.wall_elapsed_s() >= 0.005


def test_send_first_frames_leave_at_the_start_of_the_next_tick():
    """With --spin the frames packed at the end of tick k are sent when tick k+1 begins
    (right after its deadline), before any computation of that tick."""
    import os

    from hil.env.scenarios import get_scenario
    from hil.run.closed_loop import ClosedLoop, RunConfig
    from plant.vehicle import load_vehicle

    before = os.sched_getaffinity(0)
    cfg = RunConfig(
        vehicle=load_vehicle("reference"),
        scenario=get_scenario("upshifts-2-5"),
        wall_clock=True,
        speed=0.5,
        duration_s=0.05,
        realtime=RealtimeOptions(spin=True),
    )
    loop = ClosedLoop(cfg)
    try:
        assert loop.plant.send_first
        loop.tick()
        packed = len(loop.plant._pending)
        assert packed >= 1 and sum(loop.plant.sent.values()) == 0
        loop.tick()
        assert sum(loop.plant.sent.values()) == packed
        assert loop.rt_report["spin"]["used"] is True
    finally:
        loop.close()
        os.sched_setaffinity(0, before)


def test_without_spin_frames_leave_in_their_own_tick():
    from hil.env.scenarios import get_scenario
    from hil.run.closed_loop import ClosedLoop, RunConfig
    from plant.vehicle import load_vehicle

    cfg = RunConfig(
        vehicle=load_vehicle("reference"),
        scenario=get_scenario("upshifts-2-5"),
        wall_clock=True,
        duration_s=0.05,
    )
    loop = ClosedLoop(cfg)
    try:
        assert not loop.plant.send_first
        loop.tick()
        assert sum(loop.plant.sent.values()) >= 1 and not loop.plant._pending
    finally:
        loop.close()


def test_wall_clock_runners_prepare_the_plant_before_the_first_tick(monkeypatch):
    """ClosedLoop on the wall clock and `hil plant` call Plant.prepare_realtime once, on the
    plant they step, before its first tick; the virtual clock leaves the tables to first
    use."""
    import argparse
    import uuid

    import can

    from hil.cli.main import build_parser
    from hil.env.scenarios import get_scenario
    from hil.restbus.plantnode import PlantNode
    from hil.run.closed_loop import ClosedLoop, RunConfig
    from hil.run.standalone import run_plant_process
    from plant.model import Plant
    from plant.vehicle import load_vehicle

    events: list[tuple[str, object]] = []
    # a lambda, not events.append: a builtin method would not bind the plant as self
    monkeypatch.setattr(Plant, "prepare_realtime", lambda self: events.append(("prepare", self)))
    tick = PlantNode.tick

    def logged_tick(node: PlantNode) -> None:
        events.append(("tick", node.plant))
        tick(node)

    monkeypatch.setattr(PlantNode, "tick", logged_tick)
    vehicle, scenario = load_vehicle("reference"), get_scenario("upshifts-2-5")
    for wall in (False, True):
        events.clear()
        loop = ClosedLoop(RunConfig(vehicle=vehicle, scenario=scenario, wall_clock=wall, speed=5.0))
        try:
            assert loop.plant.cfg.realtime is wall
            loop.tick()
            p = loop.plant.plant
            assert events == ([("prepare", p)] if wall else []) + [("tick", p)]
        finally:
            loop.close()
    events.clear()
    args: argparse.Namespace = build_parser().parse_args(
        ["plant", "--duration", "0.002", "--speed", "5", "-i", "virtual", "-c", "x"]
    )
    bus = can.Bus(interface="virtual", channel=f"prepare-{uuid.uuid4().hex}")
    summary = run_plant_process(bus, vehicle, scenario, args)
    assert [e[0] for e in events] == ["prepare", "tick", "tick"]
    assert len({id(e[1]) for e in events}) == 1  # the plant it prepared is the one it ticked
    assert sum(summary["frames"]["plant_sent"].values()) == 2
