"""A live bench session: a :class:`hil.bench.Bench` stepped tick by tick, with telemetry out
and commands in.

Per tick, in order: take the waiting commands (validated by the bench's own ``set`` /
``ramp`` / ``override`` / ``release`` / ``inject``: the same names, ranges and "did you
mean"), run the tick (the bench applies what was queued at its start and writes it in the
trace's ``event`` column), acknowledge each applied command with that tick, publish a
snapshot if one is due. Pause holds the virtual clock (the wall clock cannot be held: its
deadlines are absolute); stop ends the run cleanly at the tick boundary.
"""

from __future__ import annotations

import threading
import time
from typing import Any

from hil.bench.bench import Bench
from hil.bench.record import Stimulus
from hil.errors import HilError
from hil.live.control import Command, ControlServer
from hil.live.telemetry import NodeTelemetry

__all__ = ["LiveSession"]

#: wall seconds between polls while paused
PAUSE_POLL_S = 0.01
#: commands kept in the summary's log at most (the counters count them all)
MAX_LOG = 10000


class LiveSession:
    """Run ``bench`` (started) until ``duration_s``, the scenario's end or a stop.

    Parameters
    ----------
    bench:
        A started bench.
    telemetry, control:
        Where snapshots go / commands come from (either may be ``None``).
    duration_s:
        Stop after this much simulated time; ``None``: at the scenario's end.
    paused:
        Start paused (virtual clock only): the first tick runs after a ``resume``.
    stop:
        Set from outside (signals) to end the run at the next tick boundary.
    """

    def __init__(
        self,
        bench: Bench,
        *,
        telemetry: NodeTelemetry | None = None,
        control: ControlServer | None = None,
        duration_s: float | None = None,
        paused: bool = False,
        stop: threading.Event | None = None,
    ) -> None:
        if paused and bench.clock != "virtual":
            raise HilError("--paused: only the virtual clock can be held (hil simulate)")
        self.bench = bench
        self.telemetry = telemetry
        self.control = control
        self.duration_s = duration_s
        self.paused = paused
        self.stop = stop or threading.Event()
        self.stopped_by: str | None = None
        self._waiting: list[tuple[Stimulus, Command, Any]] = []
        #: accepted commands as they took effect: (tick, text), for the summary
        self.log: list[tuple[int, str]] = []
        if telemetry is not None:
            telemetry.extra = self._extra
            telemetry.overrides = lambda: bench.plant.wire_overrides

    def _extra(self) -> dict[str, Any]:
        out: dict[str, Any] = {"paused": int(self.paused)}
        if self.control is not None:
            out["control"] = self.control.stats.to_dict()
        return out

    # ------------------------------------------------------------------ commands
    def _apply(self, cmd: Command, peer: Any) -> None:
        b, ctl = self.bench, self.control
        assert ctl is not None
        loop = b.loop
        now = {"tick": loop.k, "t_s": round(loop.t_s(), 6)}
        c = cmd.cmd
        if c == "status":
            ctl.accept(peer, cmd, paused=self.paused, **now)
            return
        if c in ("pause", "resume"):
            if b.clock != "virtual":
                ctl.refuse(peer, cmd, f"{c}: only the virtual clock can be held (hil simulate)")
                return
            self.paused = c == "pause"
            self._note(loop.k, c)
            ctl.accept(peer, cmd, text=c, **now)
            return
        if c == "stop":
            self.stopped_by = "control"
            self.stop.set()
            self._note(loop.k, "stop")
            ctl.accept(peer, cmd, text="stop", **now)
            return
        try:
            if c == "set":
                s = b.set(cmd["name"], cmd["value"])
            elif c == "ramp":
                s = b.ramp(cmd["name"], cmd["to"], cmd["over_s"])
            elif c == "override":
                s = b.override(cmd["name"], cmd["value"])
            elif c == "release":
                s = b.release(cmd["name"])
            else:
                s = b.inject(cmd["fault"])
        except HilError as err:  # the bench's one-line reason (name, range, "did you mean")
            ctl.refuse(peer, cmd, str(err))
            return
        self._waiting.append((s, cmd, peer))

    def _note(self, tick: int, text: str) -> None:
        if len(self.log) < MAX_LOG:
            self.log.append((tick, text))

    def _acknowledge(self) -> None:
        ctl = self.control
        assert ctl is not None
        still = []
        for s, cmd, peer in self._waiting:
            if s.applied:
                assert s.tick is not None
                self._note(s.tick, s.text())
                ctl.accept(peer, cmd, text=s.text(), tick=s.tick, t_s=round(s.t_s or 0.0, 6))
            else:
                still.append((s, cmd, peer))
        self._waiting = still

    def serve(self) -> None:
        """Take and apply the waiting commands (between ticks)."""
        if self.control is None:
            return
        for cmd, peer in self.control.poll():
            self._apply(cmd, peer)

    # ------------------------------------------------------------------ running
    def done(self) -> bool:
        loop = self.bench.loop
        if self.duration_s is not None:
            return loop.t_s() >= self.duration_s - 1e-9
        return loop.plant.scenario_done() or loop.k >= loop.n_ticks

    def step(self) -> None:
        """One tick, with the commands before it and the acknowledgements after it."""
        b = self.bench
        b.step(1)
        if self._waiting:
            self._acknowledge()
        if self.telemetry is not None:
            self.telemetry.after_tick(b.t_s, b.plant, b.ecu, b.loop.clock)

    def run(self) -> None:
        """Until the duration, the scenario's end, a ``stop`` command or the stop event."""
        b = self.bench
        last_pub = 0.0
        while not self.stop.is_set():
            self.serve()
            if self.stop.is_set():
                break
            if self.paused:
                now = time.perf_counter()
                if (
                    self.telemetry is not None
                    and now - last_pub >= self.telemetry.publisher.period_s
                ):
                    last_pub = now
                    self.telemetry.after_tick(b.t_s, b.plant, b.ecu, b.loop.clock, force=True)
                time.sleep(PAUSE_POLL_S)
                continue
            if self.done():
                break
            self.step()
        if self.stop.is_set() and self.stopped_by is None:
            self.stopped_by = "signal"

    def report(self) -> dict[str, Any]:
        """The ``live`` section of the run summary."""
        out: dict[str, Any] = {"stopped_by": self.stopped_by or "end of run"}
        if self.telemetry is not None:
            out["telemetry"] = {
                "address": str(self.telemetry.publisher.address),
                "rate_hz": round(1.0 / self.telemetry.publisher.period_s, 3),
                **self.telemetry.counters(),
            }
        if self.control is not None:
            out["control"] = {
                "address": str(self.control.bound),
                **self.control.stats.to_dict(),
                "log": [{"tick": k, "command": t} for k, t in self.log],
            }
        return out

    def close(self) -> None:
        if self.telemetry is not None:
            self.telemetry.close()
        if self.control is not None:
            self.control.close()
