"""The clock seam: a virtual clock for tests and batch runs, a wall clock for the bench.

Both count simulated time in integer nanoseconds. ``wait_until(t_ns)`` returns when simulated
time ``t_ns`` is due: at once for the virtual clock; for the wall clock at the absolute wall
deadline ``t0 + t_ns / speed`` (never an accumulated sleep), with the lateness recorded.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Clock", "LatenessStats", "VirtualClock", "WallClock", "percentiles"]


def percentiles(values_s: list[float] | np.ndarray) -> dict[str, float]:
    """p50/p99/max of a sample (s); zeros for an empty sample."""
    if len(values_s) == 0:
        return {"p50": 0.0, "p99": 0.0, "max": 0.0, "n": 0}
    a = np.asarray(values_s, dtype=float)
    return {
        "p50": float(np.percentile(a, 50)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
        "n": int(a.size),
    }


@dataclass
class LatenessStats:
    """Lateness of each tick against its absolute deadline (wall clock only)."""

    missed_limit_s: float
    samples_s: list[float] = field(default_factory=list)
    missed: int = 0
    reanchors: int = 0
    reanchored_s: float = 0.0

    def add(self, lateness_s: float) -> None:
        self.samples_s.append(lateness_s)
        if lateness_s > self.missed_limit_s:
            self.missed += 1

    def summary(self) -> dict[str, float]:
        out = percentiles(self.samples_s)
        out["missed"] = self.missed
        out["missed_limit_s"] = self.missed_limit_s
        out["reanchors"] = self.reanchors
        out["reanchored_s"] = self.reanchored_s
        return out


class Clock:
    """Interface of the two clocks."""

    virtual: bool = True

    def start(self) -> None:
        """Mark simulated time zero."""

    def wait_until(self, t_ns: int) -> float:
        """Block until simulated time ``t_ns`` is due; return the lateness (s)."""
        raise NotImplementedError

    def wall_elapsed_s(self) -> float:
        raise NotImplementedError


class VirtualClock(Clock):
    """As fast as the CPU allows, deterministic: time advances only when asked."""

    virtual = True

    def __init__(self) -> None:
        self._t0 = time.perf_counter()

    def start(self) -> None:
        self._t0 = time.perf_counter()

    def wait_until(self, t_ns: int) -> float:
        return 0.0

    def wall_elapsed_s(self) -> float:
        return time.perf_counter() - self._t0


class WallClock(Clock):
    """Absolute deadlines on ``perf_counter_ns``, scaled by ``speed``.

    Parameters
    ----------
    speed:
        Simulated seconds per wall second (1.0 real time, 0.1 slow motion).
    spin_s:
        Sleep until this long before the deadline, then spin: sleep alone wakes up late by
        the scheduler's granularity.
    busy_wait:
        Never sleep: poll the clock until the deadline (``hil bench --spin``; one core busy).
    missed_limit_s:
        Lateness above which a tick counts as a missed deadline (wall seconds).
    reanchor_sim_s:
        If a tick is later than this much *simulated* time, the clock re-anchors (moves its
        time zero by the lateness) instead of running the late ticks back to back. Two nodes
        in separate processes then stay in step: a catch-up burst in one of them would run
        its simulated time ahead of the frames the other one sends (false timeouts). Counted
        in ``stats.reanchors``; ``None`` (default, one process) never re-anchors.
    """

    virtual = False

    def __init__(
        self,
        speed: float = 1.0,
        *,
        spin_s: float = 2e-4,
        missed_limit_s: float = 1e-3,
        reanchor_sim_s: float | None = None,
        busy_wait: bool = False,
    ) -> None:
        if not speed > 0:
            raise ValueError(f"speed must be > 0, got {speed}")
        self.speed = speed
        self._reanchor_ns = None if reanchor_sim_s is None else int(reanchor_sim_s / speed * 1e9)
        self.spin_ns = int(spin_s * 1e9)
        self.busy_wait = busy_wait
        self.stats = LatenessStats(missed_limit_s)
        self._t0_ns = time.perf_counter_ns()

    def start(self) -> None:
        self._t0_ns = time.perf_counter_ns()

    def deadline_ns(self, t_ns: int) -> int:
        return self._t0_ns + int(t_ns / self.speed)

    def wait_until(self, t_ns: int) -> float:
        deadline = self.deadline_ns(t_ns)
        now = time.perf_counter_ns()
        gap = deadline - now - self.spin_ns
        if gap > 0 and not self.busy_wait:
            time.sleep(gap * 1e-9)
        while (now := time.perf_counter_ns()) < deadline:
            pass
        late_ns = now - deadline
        late_s = late_ns * 1e-9
        self.stats.add(late_s)
        if self._reanchor_ns is not None and late_ns > self._reanchor_ns:
            self._t0_ns += late_ns
            self.stats.reanchors += 1
            self.stats.reanchored_s += late_s
        return late_s

    def wall_elapsed_s(self) -> float:
        return (time.perf_counter_ns() - self._t0_ns) * 1e-9
