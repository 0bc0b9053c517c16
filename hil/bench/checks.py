"""Waiting and checking on the bench: ``run_until`` and the usual bench assertions.

A predicate is a function of the bench (``lambda b: b.read("gear") == 3``). The quantities
it reads are recorded while it runs, so a timeout or a failed check names the predicate
(its source text) and the last value of everything it looked at.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from hil.errors import RunError

if TYPE_CHECKING:
    import numpy as np

    from hil.bench.record import Rows, Stimulus

__all__ = ["BenchAssertionError", "BenchTimeout", "Checks", "describe_predicate"]


class BenchTimeout(RunError):
    """``run_until`` ran out of time.

    Attributes
    ----------
    predicate:
        The predicate's text.
    timeout_s, started_s, ended_s:
        The time allowed and the simulated times the wait began and gave up, s.
    last_values:
        What the predicate read at its last evaluation, by name.
    """

    def __init__(
        self,
        predicate: str,
        timeout_s: float,
        started_s: float,
        ended_s: float,
        last_values: dict[str, Any],
    ) -> None:
        self.predicate = predicate
        self.timeout_s = timeout_s
        self.started_s = started_s
        self.ended_s = ended_s
        self.last_values = dict(last_values)
        super().__init__(
            f"run_until({predicate}) still false after {timeout_s:g} s "
            f"(t = {started_s:.3f} .. {ended_s:.3f} s); last values: {_values(last_values)}"
        )


class BenchAssertionError(AssertionError):
    """A bench check failed (bounds left, reaction late); the message says when and what."""


def _values(values: dict[str, Any]) -> str:
    if not values:
        return "(the predicate read no quantity)"
    return ", ".join(f"{k}={_fmt(v)}" for k, v in values.items())


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return repr(v) if isinstance(v, str) else str(v)


def describe_predicate(predicate: Callable[..., Any]) -> str:
    """The predicate's source (the ``lambda ...`` expression) or its qualified name."""
    try:
        src = inspect.getsource(predicate).strip()
    except (OSError, TypeError):
        src = ""
    i = src.find("lambda")
    if getattr(predicate, "__name__", "") == "<lambda>" and i >= 0:
        depth, out = 0, []
        for ch in src[i:]:
            if ch in "([{":
                depth += 1
            elif ch in ")]}":
                if depth == 0:
                    break
                depth -= 1
            elif ch == "," and depth == 0:
                break
            out.append(ch)
        return "".join(out).strip()
    return getattr(predicate, "__qualname__", repr(predicate))


class Checks:
    """The waiting and checking half of :class:`hil.bench.Bench`."""

    rows: Rows
    events: list[Stimulus]

    if TYPE_CHECKING:

        @property
        def t_s(self) -> float: ...

        @property
        def dt_s(self) -> float: ...

        def step(self, n: int = 1) -> float: ...

        def read(self, name: str) -> Any: ...

        def history(self, name: str) -> np.ndarray: ...

        def _evaluate(self, predicate: Callable[[Any], Any]) -> tuple[bool, dict[str, Any]]: ...

    def run_until(
        self,
        predicate: Callable[[Any], Any],
        timeout_s: float,
        *,
        what: str | None = None,
    ) -> float:
        """Run until ``predicate(bench)`` is true (checked now and after every tick).

        Returns
        -------
        float
            The simulated time at which it first held, s.

        Raises
        ------
        BenchTimeout
            Not true within ``timeout_s`` of simulated time: names the predicate and the
            last values it read.
        """
        __tracebackhide__ = True  # pytest: the failure shows the test's line
        if not (math.isfinite(timeout_s) and timeout_s >= 0):
            raise RunError(f"run_until: timeout_s = {timeout_s!r} must be >= 0")
        t0 = self.t_s
        n = int(round(timeout_s / self.dt_s))
        reads: dict[str, Any] = {}
        if self.rows.last() is not None:
            ok, reads = self._evaluate(predicate)
            if ok:
                return t0
        for _ in range(n):
            self.step()
            ok, reads = self._evaluate(predicate)
            if ok:
                return self.t_s
        raise BenchTimeout(what or describe_predicate(predicate), timeout_s, t0, self.t_s, reads)

    def stays_within(
        self,
        name: str,
        lo: float | None = None,
        hi: float | None = None,
        *,
        for_s: float,
    ) -> tuple[float, float]:
        """Run ``for_s`` and check ``lo <= read(name) <= hi`` after every tick.

        Returns the (min, max) seen; raises :class:`BenchAssertionError` at the first tick
        outside, naming the time, the value and the bounds.
        """
        __tracebackhide__ = True  # pytest: the failure shows the test's line
        t0 = self.t_s
        seen_lo, seen_hi = math.inf, -math.inf
        for _ in range(int(round(for_s / self.dt_s))):
            self.step()
            v = float(self.read(name))
            seen_lo, seen_hi = min(seen_lo, v), max(seen_hi, v)
            if (lo is not None and v < lo) or (hi is not None and v > hi) or v != v:
                raise BenchAssertionError(
                    f"{name} = {v:.6g} at t = {self.t_s:.3f} s, outside {_bounds(lo, hi)} "
                    f"(held from t = {t0:.3f} s for {self.t_s - t0:.3f} of {for_s:g} s)"
                )
        return seen_lo, seen_hi

    def check_within(
        self,
        name: str,
        lo: float | None = None,
        hi: float | None = None,
        *,
        start_s: float = 0.0,
        end_s: float | None = None,
    ) -> tuple[float, float]:
        """Check the recorded ``name`` stayed in ``[lo, hi]`` over ``[start_s, end_s]`` (past
        ticks; ``end_s`` default now). Returns (min, max); raises at the first tick outside."""
        __tracebackhide__ = True  # pytest: the failure shows the test's line
        t = self.history("time_s")
        v = self.history(name)
        sel = (t >= start_s - 1e-9) & (t <= (self.t_s if end_s is None else end_s) + 1e-9)
        if not sel.any():
            raise BenchAssertionError(
                f"check_within {name}: no tick recorded in [{start_s:g}, {end_s}] s"
            )
        tv, vv = t[sel], v[sel]
        bad = (
            (vv != vv)
            | ((vv < lo) if lo is not None else False)
            | ((vv > hi) if hi is not None else False)
        )
        if bad.any():
            i = int(bad.argmax())
            raise BenchAssertionError(
                f"{name} = {vv[i]:.6g} at t = {tv[i]:.3f} s, outside {_bounds(lo, hi)} "
                f"(window {tv[0]:.3f} .. {tv[-1]:.3f} s)"
            )
        return float(vv.min()), float(vv.max())

    def reacts_within(
        self,
        predicate: Callable[[Any], Any],
        within_s: float,
        *,
        after: Stimulus | float | None = None,
        what: str | None = None,
    ) -> float:
        """Check a reaction: ``predicate`` becomes true within ``within_s`` of an event.

        ``after`` is a stimulus (default: the last one given) or a time, s. Runs the bench
        until the predicate holds or the bound has passed. Returns the reaction time
        (predicate true minus event time, s); raises :class:`BenchAssertionError` naming
        the predicate, the event, the bound and the last values read.
        """
        __tracebackhide__ = True  # pytest: the failure shows the test's line
        if after is None:
            if not self.events:
                raise RunError("reacts_within: no stimulus given yet (pass after=)")
            after = self.events[-1]
        if not isinstance(after, int | float):
            while not after.applied:
                self.step()
            label = f"{after.text()} at t = {after.t_s:.3f} s"
            t_ev = float(after.t_s or 0.0)
        else:
            t_ev, label = float(after), f"t = {float(after):.3f} s"
        deadline = t_ev + within_s
        text = what or describe_predicate(predicate)
        ok, reads = self._evaluate(predicate)
        while not ok and self.t_s < deadline - 1e-9:
            self.step()
            ok, reads = self._evaluate(predicate)
        if ok and self.t_s - t_ev > within_s + 1e-9:
            raise BenchAssertionError(
                f"{text} holds at t = {self.t_s:.3f} s, but was first checked "
                f"{(self.t_s - t_ev) * 1e3:g} ms after {label}, beyond {within_s * 1e3:g} ms: "
                "call reacts_within right after the stimulus"
            )
        if not ok:
            raise BenchAssertionError(
                f"no reaction {text} within {within_s * 1e3:g} ms of {label} "
                f"(checked until t = {self.t_s:.3f} s); last values: {_values(reads)}"
            )
        return self.t_s - t_ev


def _bounds(lo: float | None, hi: float | None) -> str:
    return f"[{'-inf' if lo is None else f'{lo:g}'}, {'inf' if hi is None else f'{hi:g}'}]"
