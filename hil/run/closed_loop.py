"""Closed-loop runs: plant node and (optionally) the ECU emulator on one bus, one clock.

In one process both nodes are ticked by one loop in a fixed order (plant, then ECU), so a run
on the virtual clock is deterministic. Their bus is the in-process channel of
:mod:`hil.bus.local` on the virtual clock (python-can's ``virtual`` semantics without its
locks and copies; :attr:`RunConfig.in_process_bus` chooses) and python-can's ``virtual``
interface on the wall clock. A third bus
object on the same channel records every frame into the frame log, so the log holds exactly
what crossed the bus.
"""

from __future__ import annotations

import copy
import functools
import signal
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from typing import Any

import can

import dbc
from hil.bus.local import LocalChannel
from hil.env.scenarios import Scenario
from hil.errors import (
    BusError,
    ConfigError,
    DeadlineMissed,
    HilError,
    OutputError,
    Terminated,
)
from hil.io.mdf import changed_fields, run_metadata
from hil.io.trace import SafeFrameLog, TraceSink, open_frame_log, open_trace
from hil.restbus.plantnode import PLANT_NODES, PlantNode, PlantNodeConfig
from hil.run.clock import Clock, VirtualClock, WallClock
from hil.run.results import RunSummary
from hil.run.summary import summarise
from plant.vehicle import Vehicle

__all__ = [
    "ClosedLoop",
    "RunConfig",
    "RunResult",
    "StopEvent",
    "run_closed_loop",
    "stop_on_signals",
]


@dataclass(frozen=True)
class RunConfig:
    """What to run and how."""

    vehicle: Vehicle
    scenario: Scenario
    motor: bool = True
    ecu: bool = True
    ecu_params: Any = None
    wall_clock: bool = False
    speed: float = 1.0
    strict: bool = False
    duration_s: float | None = None
    trace_path: str | None = None
    can_log_path: str | None = None
    progress: bool = False
    plant: PlantNodeConfig = field(default_factory=PlantNodeConfig)
    #: fault-injection hook: wraps the plant's and the ECU's bus (see hil.faults.injector)
    wrap_buses: Callable[[Any, Any], tuple[Any, Any]] | None = None
    #: wall clock only: SCHED_FIFO, affinity, mlockall, GC (hil.run.realtime.RealtimeOptions)
    realtime: Any = None
    #: called every tick with (t_s, plant_node, ecu_node); for tests and fault scripts
    on_tick: Callable[[float, PlantNode, Any], None] | None = None
    #: faults to inject (hil.faults.injector.FaultSpec), on simulated time, seeded
    faults: tuple[Any, ...] = ()
    fault_seed: int = 0
    #: the ECU's XCP slave / UDS server (ecu_sim.services.ServicesConfig); none by default
    ecu_services: Any = None
    #: telemetry: ``after_tick(t_s, plant, ecu, clock)`` after every tick (hil.live.telemetry
    #: .NodeTelemetry); it decides itself when a snapshot is due and never blocks
    publisher: Any = None
    #: the bus between the nodes of a run without an external bus: ``True`` the in-process
    #: channel (:mod:`hil.bus.local`), ``False`` python-can's ``virtual`` interface, ``None``
    #: (default) in-process on the virtual clock and ``virtual`` on the wall clock
    in_process_bus: bool | None = None


@dataclass
class RunResult:
    #: the typed summary (:class:`hil.run.results.RunSummary`)
    outcome: RunSummary
    plant: PlantNode
    ecu: Any
    interrupted: bool = False
    #: a write error of the trace or frame log that ended the run (what was kept is named)
    output_error: OutputError | None = None

    @functools.cached_property
    def summary(self) -> dict[str, Any]:
        """The summary as the documented JSON (``hil simulate --json``)."""
        return self.outcome.to_dict()


class StopEvent(threading.Event):
    """A stop request; :attr:`signum` is the signal that asked for it first (None: none)."""

    def __init__(self) -> None:
        super().__init__()
        self.signum: int | None = None


@contextmanager
def stop_on_signals(stop: threading.Event) -> Iterator[None]:
    """Turn SIGINT/SIGTERM into ``stop.set()`` for the duration (main thread only); a
    :class:`StopEvent` also records which signal it was."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {}

    def handler(signum: int, frame: Any) -> None:
        if isinstance(stop, StopEvent) and stop.signum is None:
            stop.signum = signum
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        old[sig] = signal.signal(sig, handler)
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


#: lateness (simulated s) after which a --spin run re-anchors its clock instead of bursting
REANCHOR_SIM_S = 0.01


def _virtual_bus(channel: str) -> can.BusABC:
    try:
        return can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    except (can.CanError, OSError) as err:  # pragma: no cover - virtual never fails
        raise BusError(f"virtual bus {channel}: {err}") from err


class ClosedLoop:
    """One closed-loop run, stepped by its owner: :meth:`tick` once per base tick, then
    :meth:`close` (idempotent) and :meth:`result`.

    :func:`run_closed_loop` drives it to the scenario's end; :class:`hil.bench.Bench` drives
    it tick by tick from a test. One tick, in a fixed order: wait for the clock, open/close
    faults for the tick's bus time, plant tick, ECU tick, reactions, frame log, ``on_tick``.

    Parameters
    ----------
    cfg:
        What to run and how.
    bus:
        An external bus for the plant (the controller under test is on the other side; no
        ECU emulator runs here). Owned: shut down by :meth:`close`. ``None``: a fresh
        ``virtual`` channel with the ECU emulator in this process (``cfg.ecu``).
    injector:
        The fault injector to use (one that takes faults while running); default: one
        built from ``cfg.faults`` if there are any.
    tap:
        Called with ``(t_s, message)`` for every frame on the wire, at the tick it was seen.
    """

    def __init__(
        self,
        cfg: RunConfig,
        *,
        bus: can.BusABC | None = None,
        injector: Any = None,
        tap: Callable[[float, can.Message], None] | None = None,
    ) -> None:
        from ecu_sim.node import EcuNode, EcuNodeConfig

        self.cfg = cfg
        self.vehicle = cfg.vehicle if cfg.motor else cfg.vehicle.without_motor()
        self.plant_cfg = (
            cfg.plant
            if cfg.motor
            else PlantNodeConfig(**{**cfg.plant.__dict__, "motor_enabled": False})
        )
        if cfg.wall_clock and not self.plant_cfg.realtime:
            self.plant_cfg = replace(self.plant_cfg, realtime=True)
        self.dt_s = self.plant_cfg.dt_s
        duration = cfg.duration_s if cfg.duration_s is not None else cfg.scenario.total_duration_s
        #: ticks of the whole run (the owner may stop earlier or, unbounded, go on)
        self.n_ticks = int(round(duration / self.dt_s))
        self.k = 0
        self.busy_ns = 0
        self.interrupted = False
        spin = bool(cfg.wall_clock and cfg.realtime is not None and cfg.realtime.spin)
        # with --spin a stall (the machine busy elsewhere) is followed by a re-anchor, never
        # by a burst of late ticks back to back: ticks later than REANCHOR_SIM_S move the
        # clock's time zero (counted in the lateness stats as reanchors)
        self.clock: Clock = (
            WallClock(cfg.speed, reanchor_sim_s=REANCHOR_SIM_S if spin else None, busy_wait=spin)
            if cfg.wall_clock
            else VirtualClock()
        )
        self._tap = tap
        self._buses: list[Any] = []
        self._trace: TraceSink | None = None
        self._frame_log: SafeFrameLog | None = None
        self._log_bus: Any = None
        #: IDs the plant sends: the frame log marks them Tx, the ECU's Rx (as hil plant does)
        self._plant_ids: frozenset[int] = frozenset()
        #: a write error of the trace or frame log (the run stops; what was kept is named)
        self.output_error: OutputError | None = None
        self._started = False
        self._closed = False
        self.rt_report: Any = None
        self.plant: PlantNode
        self.ecu: Any = None
        self.injector = injector
        try:
            # outputs first: a file that cannot be created is refused before any bus exists
            meta = _metadata(cfg) if cfg.can_log_path or cfg.trace_path else None
            if cfg.can_log_path:
                self._frame_log = open_frame_log(cfg.can_log_path, metadata=meta)
                self._plant_ids = dbc.load_contract().frame_ids_owned_by(PLANT_NODES)
            if cfg.trace_path:
                self._trace = open_trace(cfg.trace_path, metadata=meta)
            if bus is None:
                # no trailing digits: python-can's log writers read them as the channel
                # number (BLF fails on one above 65535)
                channel = f"hil-{uuid.uuid4().hex}-bus"
                local = cfg.in_process_bus
                if local is None:
                    local = not cfg.wall_clock
                new_bus: Callable[[], Any] = (
                    LocalChannel(channel).bus if local else functools.partial(_virtual_bus, channel)
                )
                plant_bus: Any = self._own(new_bus())
                ecu_bus = self._own(new_bus()) if cfg.ecu and cfg.motor else None
                if self._frame_log is not None or tap is not None:
                    self._log_bus = self._own(new_bus())
            else:
                self._own(bus)
                plant_bus = _Tap(bus, self) if (self._frame_log or tap) else bus
                ecu_bus = None
            pb, eb = plant_bus, ecu_bus
            if self.injector is None and cfg.faults:
                from hil.faults.injector import FaultInjector

                self.injector = FaultInjector(cfg.faults, dt_s=self.dt_s, seed=cfg.fault_seed)
            if self.injector is not None:
                pb, eb = self.injector.wrap(pb, eb)
            if cfg.wrap_buses is not None:
                pb, eb = cfg.wrap_buses(pb, eb)
            wall_ns = time.perf_counter_ns if cfg.wall_clock else None
            self.plant = PlantNode(
                self.vehicle,
                cfg.scenario,
                pb,
                config=self.plant_cfg,
                trace=self._trace,
                wall_ns=wall_ns,
            )
            self.plant.send_first = spin
            if eb is not None:
                ecu_cfg = EcuNodeConfig(
                    params=cfg.ecu_params or EcuNodeConfig().params, services=cfg.ecu_services
                )
                self.ecu = EcuNode(eb, config=ecu_cfg)
        except BaseException as err:
            self.close(error=err)
            raise

    def _own(self, bus: Any) -> Any:
        self._buses.append(bus)
        return bus

    def t_s(self) -> float:
        """Simulated time after the ticks so far, s."""
        return self.k * self.dt_s

    def start(self) -> None:
        """Real-time settings (wall clock) and the clock's start; the first tick calls it."""
        if self._started:
            return
        self._started = True
        if self.cfg.realtime is not None and self.cfg.wall_clock:
            from hil.run.realtime import apply_realtime

            self.rt_report = apply_realtime(self.cfg.realtime)
        self.clock.start()

    def tick(self) -> float:
        """One base tick (simulated time ``k * dt``); returns the time after it, s."""
        cfg, k, dt = self.cfg, self.k, self.dt_s
        if not self._started:
            self.start()
        late = self.clock.wait_until(int(k * dt * 1e9))
        if (
            cfg.strict
            and isinstance(self.clock, WallClock)
            and late > self.clock.stats.missed_limit_s
        ):
            raise DeadlineMissed(
                f"tick {k} (t = {k * dt:.3f} s) started {late * 1e3:.3f} ms late (strict mode)"
            )
        plant = self.plant
        if plant.send_first:  # the frames of the tick before leave at this deadline
            plant.send_pending()
        injector = self.injector
        if injector is not None:  # bus time of the frames sent in this tick
            injector.advance((k + 1) * dt)
        c0 = time.perf_counter_ns()
        self.plant.tick()
        self.busy_ns += time.perf_counter_ns() - c0
        t = self.plant.t_s()
        if self.ecu is not None:
            self.ecu.tick(t)
        if injector is not None:
            injector.observe(t, self.plant, self.ecu)
        if self._log_bus is not None and (
            self._tap is not None or k % 10 == 9 or k == self.n_ticks - 1
        ):
            self._drain_log(t)
        if cfg.on_tick is not None:
            cfg.on_tick(t, self.plant, self.ecu)
        if cfg.publisher is not None:
            cfg.publisher.after_tick(t, self.plant, self.ecu, self.clock)
        self.k = k + 1
        return t

    def _drain_log(self, t_s: float) -> None:
        assert self._log_bus is not None
        while (m := self._log_bus.recv(0.0)) is not None:
            m.is_rx = m.arbitration_id not in self._plant_ids
            self._seen(t_s, m)

    def _seen(self, t_s: float, msg: can.Message) -> None:
        if self._frame_log is not None:
            self._frame_log.on_message_received(msg)
        if self._tap is not None:
            self._tap(t_s, msg)

    def done(self) -> bool:
        """The run's duration reached, or (no duration given) the scenario's end."""
        if self.k >= self.n_ticks:
            return True
        return self.cfg.duration_s is None and self.plant.scenario_done()

    def close(self, error: BaseException | None = None) -> None:
        """Flush and close the trace and frame log, shut the buses down (idempotent).

        A clean, interrupted or bench-stopped end (``error`` None, a :class:`HilError` such
        as a strict deadline, a bus failure or a full disk, Ctrl-C, SIGTERM) keeps the
        outputs under their names; anything else leaves ``NAME.partial``; a run refused
        before its first tick (:class:`ConfigError`) keeps nothing.
        """
        if self._closed:
            return
        self._closed = True
        try:
            if self._started and self.cfg.realtime is not None and self.cfg.wall_clock:
                from hil.run.realtime import restore

                restore(self.cfg.realtime)
        finally:
            try:
                if isinstance(error, ConfigError):
                    for out in (self._trace, self._frame_log):
                        if out is not None:
                            out.discard()
                else:
                    commit = error is None or isinstance(
                        error, (HilError, KeyboardInterrupt, Terminated)
                    )
                    self.output_error = self.output_error or self._close_outputs(commit)
            finally:
                for b in self._buses:
                    try:
                        b.shutdown()
                    except (can.CanError, OSError):  # pragma: no cover - virtual never fails
                        pass

    def _close_outputs(self, commit: bool) -> OutputError | None:
        """Close trace and frame log whatever happens to either; the first write error."""
        first: OutputError | None = None
        if self._trace is not None:
            try:
                self._trace.close(commit=commit)
            except OutputError as err:
                first = err
        log = self._frame_log
        if log is not None:
            try:
                if self._log_bus is not None and log.failed is None:  # since the last drain
                    self._drain_log(self.t_s())
                log.stop(commit=commit)
            except OutputError as err:
                first = first or err
                log.stop(commit=False)
        elif self._log_bus is not None and self._tap is not None:
            self._drain_log(self.t_s())
        return first

    def result(self) -> RunResult:
        """The typed summary of what was simulated so far (after :meth:`close`)."""
        summary = summarise(
            self.plant,
            self.ecu,
            cfg=self.cfg,
            clock=self.clock,
            interrupted=self.interrupted,
            faults=self.injector.report() if self.injector is not None else [],
        )
        wall = self.clock.wall_elapsed_s()
        extra: dict[str, Any] = {
            "plant_cpu_share": round(self.busy_ns * 1e-9 / wall, 4) if wall > 0 else None
        }
        if self.rt_report is not None:
            extra["realtime"] = self.rt_report
        summary = replace(summary, extra=summary.extra | extra)
        return RunResult(
            outcome=summary,
            plant=self.plant,
            ecu=self.ecu,
            interrupted=self.interrupted,
            output_error=self.output_error,
        )


class _Tap:
    """An external bus seen by the run: frames sent and received also go to the frame log
    and the tap (sent ones as copies marked transmitted and stamped with the wall time of
    the send, as ``hil plant`` logs them; received ones keep the interface's timestamp).
    The tap gets the simulated time of the tick as well."""

    def __init__(self, bus: Any, loop: ClosedLoop) -> None:
        self.bus = bus
        self._loop = loop

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.bus.send(msg, timeout)
        logged = copy.copy(msg)
        logged.is_rx = False
        logged.timestamp = time.time()
        self._loop._seen(self._loop.plant.t_s(), logged)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        msg = self.bus.recv(timeout)
        if msg is not None:
            if not msg.is_rx:
                msg = copy.copy(msg)
                msg.is_rx = True
            self._loop._seen(self._loop.plant.t_s(), msg)
        return msg  # type: ignore[no-any-return]

    def shutdown(self) -> None:
        self.bus.shutdown()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.bus, name)


def run_closed_loop(cfg: RunConfig, *, stop: threading.Event | None = None) -> RunResult:
    """Run plant and ECU emulator closed-loop over a fresh virtual bus.

    Everything written so far (trace, frame log) is flushed and closed whatever ends the run
    (the scenario's end, ``stop``, an exception); the summary covers what was simulated.
    """
    stop = stop or threading.Event()
    loop = ClosedLoop(cfg)
    error: BaseException | None = None
    try:
        progress = _progress(loop.n_ticks, loop.dt_s, cfg.progress)
        loop.start()
        try:
            for k in range(loop.n_ticks):
                if stop.is_set():
                    loop.interrupted = True
                    break
                loop.tick()
                if cfg.duration_s is None and loop.plant.scenario_done():
                    break
                if progress is not None and k % 1000 == 0:
                    progress.update(1000 if k else 0)
        except OutputError as err:  # disk full: stop here, keep the summary, report it
            loop.output_error = err
            loop.interrupted = True
        if progress is not None:
            progress.close()
    except BaseException as err:  # keep what was simulated, then re-raise
        error = err
        raise
    finally:
        loop.close(error=error)
    return loop.result()


def _metadata(cfg: RunConfig) -> dict[str, str]:
    """The run as header properties of an MDF4 output (hil.io.mdf)."""
    from ecu_sim.params import ControllerParams

    return run_metadata(
        vehicle=cfg.vehicle.name,
        scenario=cfg.scenario.name,
        scenario_source=cfg.scenario.source,
        motor=cfg.motor,
        ecu=cfg.ecu,
        ecu_calibration=changed_fields(cfg.ecu_params, ControllerParams()),
        clock="wall" if cfg.wall_clock else "virtual",
        fault_seed=cfg.fault_seed,
        faults=len(cfg.faults),
    )


def _progress(n_ticks: int, dt: float, enabled: bool) -> Any:
    if not enabled or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(
        total=n_ticks, unit="tick", unit_scale=True, leave=False, desc="simulating", mininterval=0.5
    )
