"""Closed-loop runs: plant node and (optionally) the ECU emulator on one bus, one clock.

In one process on python-can's ``virtual`` interface both nodes are ticked by one loop in a
fixed order (plant, then ECU), so a run on the virtual clock is deterministic. A third bus
object on the same channel records every frame into the frame log, so the log holds exactly
what crossed the bus.
"""

from __future__ import annotations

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
from hil.env.scenarios import Scenario
from hil.errors import (
    BusError,
    ConfigError,
    DeadlineMissed,
    HilError,
    OutputError,
    Terminated,
)
from hil.io.trace import SafeFrameLog, TraceWriter, open_frame_log
from hil.restbus.plantnode import PLANT_NODES, PlantNode, PlantNodeConfig
from hil.run.clock import Clock, VirtualClock, WallClock
from hil.run.results import RunSummary
from hil.run.summary import summarise
from plant.vehicle import Vehicle

__all__ = ["RunConfig", "RunResult", "StopEvent", "run_closed_loop", "stop_on_signals"]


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


def _virtual_bus(channel: str) -> can.BusABC:
    try:
        return can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    except (can.CanError, OSError) as err:  # pragma: no cover - virtual never fails
        raise BusError(f"virtual bus {channel}: {err}") from err


def run_closed_loop(cfg: RunConfig, *, stop: threading.Event | None = None) -> RunResult:
    """Run plant and ECU emulator closed-loop over a fresh virtual bus.

    Everything written so far (trace, frame log) is flushed and closed whatever ends the run
    (the scenario's end, ``stop``, an exception); the summary covers what was simulated.
    """
    from ecu_sim.node import EcuNode, EcuNodeConfig

    stop = stop or threading.Event()
    vehicle = cfg.vehicle if cfg.motor else cfg.vehicle.without_motor()
    plant_cfg = (
        cfg.plant
        if cfg.motor
        else PlantNodeConfig(**{**cfg.plant.__dict__, "motor_enabled": False})
    )
    # no trailing digits: python-can's log writers read them as the channel number (BLF
    # fails on one above 65535)
    channel = f"hil-{uuid.uuid4().hex}-bus"
    buses: list[can.BusABC] = []
    trace: TraceWriter | None = None
    frame_log: SafeFrameLog | None = None
    plant_ids: frozenset[int] = frozenset()
    log_bus: can.BusABC | None = None
    plant_node: PlantNode | None = None
    ecu_node = None
    clock: Clock = WallClock(cfg.speed) if cfg.wall_clock else VirtualClock()
    interrupted = False
    output_error: OutputError | None = None
    error: BaseException | None = None
    try:
        # outputs first: a file that cannot be created is refused before any bus exists
        if cfg.can_log_path:
            frame_log = open_frame_log(cfg.can_log_path)
            plant_ids = dbc.load_contract().frame_ids_owned_by(PLANT_NODES)
        if cfg.trace_path:
            trace = TraceWriter(cfg.trace_path)
        plant_bus = _virtual_bus(channel)
        buses.append(plant_bus)
        ecu_bus = _virtual_bus(channel) if cfg.ecu and cfg.motor else None
        if ecu_bus is not None:
            buses.append(ecu_bus)
        if frame_log is not None:
            log_bus = _virtual_bus(channel)
            buses.append(log_bus)
        pb, eb = plant_bus, ecu_bus
        injector = None
        if cfg.faults:
            from hil.faults.injector import FaultInjector

            injector = FaultInjector(cfg.faults, dt_s=plant_cfg.dt_s, seed=cfg.fault_seed)
            pb, eb = injector.wrap(pb, eb)
        if cfg.wrap_buses is not None:
            pb, eb = cfg.wrap_buses(pb, eb)
        wall_ns = time.perf_counter_ns if cfg.wall_clock else None
        plant_node = PlantNode(
            vehicle, cfg.scenario, pb, config=plant_cfg, trace=trace, wall_ns=wall_ns
        )
        if eb is not None:
            ecu_cfg = EcuNodeConfig(params=cfg.ecu_params) if cfg.ecu_params else None
            ecu_node = EcuNode(eb, config=ecu_cfg)
        dt = plant_cfg.dt_s
        duration = cfg.duration_s if cfg.duration_s is not None else cfg.scenario.total_duration_s
        n_ticks = int(round(duration / dt))
        progress = _progress(n_ticks, dt, cfg.progress)
        rt_report = None
        if cfg.realtime is not None and cfg.wall_clock:
            from hil.run.realtime import apply_realtime

            rt_report = apply_realtime(cfg.realtime)
        clock.start()
        busy_ns = 0
        try:
            for k in range(n_ticks):
                if stop.is_set():
                    interrupted = True
                    break
                late = clock.wait_until(int(k * dt * 1e9))
                if (
                    cfg.strict
                    and isinstance(clock, WallClock)
                    and late > clock.stats.missed_limit_s
                ):
                    raise DeadlineMissed(
                        f"tick {k} (t = {k * dt:.3f} s) started {late * 1e3:.3f} ms late "
                        "(strict mode)"
                    )
                if injector is not None:  # bus time of the frames sent in this tick
                    injector.advance((k + 1) * dt)
                c0 = time.perf_counter_ns()
                plant_node.tick()
                busy_ns += time.perf_counter_ns() - c0
                t = plant_node.t_s()
                if ecu_node is not None:
                    ecu_node.tick(t)
                if injector is not None:
                    injector.observe(t, plant_node, ecu_node)
                if (
                    log_bus is not None
                    and frame_log is not None
                    and (k % 10 == 9 or k == n_ticks - 1)
                ):
                    _drain(log_bus, frame_log, plant_ids)
                if cfg.on_tick is not None:
                    cfg.on_tick(t, plant_node, ecu_node)
                if cfg.duration_s is None and plant_node.scenario_done():
                    break
                if progress is not None and k % 1000 == 0:
                    progress.update(1000 if k else 0)
        except OutputError as err:  # disk full: stop here, keep the summary, report it
            output_error = err
            interrupted = True
        if progress is not None:
            progress.close()
    except BaseException as err:  # keep what was simulated, then re-raise
        error = err
        raise
    finally:
        if cfg.realtime is not None and cfg.wall_clock:
            from hil.run.realtime import restore

            restore(cfg.realtime)
        # a clean, interrupted or bench-stopped end (HilError: strict deadline, bus failure,
        # disk full) keeps the outputs under their names; anything else leaves NAME.partial
        if isinstance(error, ConfigError):  # refused before the first tick: nothing to keep
            _discard_outputs(trace, frame_log)
            trace = frame_log = None
        commit = error is None or isinstance(error, (HilError, KeyboardInterrupt, Terminated))
        out_error = _close_outputs(trace, frame_log, log_bus, plant_ids, commit)
        for b in buses:
            try:
                b.shutdown()
            except (can.CanError, OSError):  # pragma: no cover - virtual never fails
                pass
        output_error = output_error or out_error
    assert plant_node is not None
    summary = summarise(
        plant_node,
        ecu_node,
        cfg=cfg,
        clock=clock,
        interrupted=interrupted,
        faults=injector.report() if injector is not None else [],
    )
    wall = clock.wall_elapsed_s()
    extra: dict[str, Any] = {
        "plant_cpu_share": round(busy_ns * 1e-9 / wall, 4) if wall > 0 else None
    }
    if rt_report is not None:
        extra["realtime"] = rt_report
    summary = replace(summary, extra=summary.extra | extra)
    del error
    return RunResult(
        outcome=summary,
        plant=plant_node,
        ecu=ecu_node,
        interrupted=interrupted,
        output_error=output_error,
    )


def _drain(log_bus: can.BusABC, frame_log: SafeFrameLog, plant_ids: frozenset[int]) -> None:
    """Frames that crossed the bus into the frame log, marked as the plant node sees them:
    the plant's own frames transmitted (Tx), the ECU's received (Rx), as ``hil plant`` logs."""
    while (m := log_bus.recv(0.0)) is not None:
        m.is_rx = m.arbitration_id not in plant_ids
        frame_log.on_message_received(m)


def _discard_outputs(trace: TraceWriter | None, frame_log: SafeFrameLog | None) -> None:
    for out in (trace, frame_log):
        if out is not None:
            out.discard()


def _close_outputs(
    trace: TraceWriter | None,
    frame_log: SafeFrameLog | None,
    log_bus: can.BusABC | None,
    plant_ids: frozenset[int],
    commit: bool,
) -> OutputError | None:
    """Close trace and frame log whatever happens to either; the first write error."""
    first: OutputError | None = None
    if trace is not None:
        try:
            trace.close(commit=commit)
        except OutputError as err:
            first = err
    if frame_log is not None:
        try:
            if log_bus is not None and frame_log.failed is None:  # since the last drain
                _drain(log_bus, frame_log, plant_ids)
            frame_log.stop(commit=commit)
        except OutputError as err:
            first = first or err
            frame_log.stop(commit=False)
    return first


def _progress(n_ticks: int, dt: float, enabled: bool) -> Any:
    if not enabled or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(
        total=n_ticks, unit="tick", unit_scale=True, leave=False, desc="simulating", mininterval=0.5
    )
