"""Real-time settings are applied where allowed and always reported."""

from __future__ import annotations

import gc

import pytest

from hil.run.realtime import RealtimeOptions, apply_realtime, restore


def test_nothing_requested_all_reported_unused():
    rep = apply_realtime(RealtimeOptions())
    assert set(rep) == {"sched_fifo", "cpu_affinity", "mlockall", "gc"}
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
