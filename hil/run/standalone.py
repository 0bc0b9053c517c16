"""`hil plant` and `hil ecu`: one node per process on any python-can bus, wall clock.

Each process ticks its node at absolute deadlines (scaled by ``--speed``), logs every frame
it sends and receives (python-can writer by suffix), and ends cleanly on SIGINT/SIGTERM or at
the end of the run: logs flushed and closed, bus shut down, summary printed.
"""

from __future__ import annotations

import argparse
import copy
import signal
import sys
import threading
import time
from typing import Any

import can

from hil.errors import BusError, ConfigError, OutputError
from hil.io.mdf import run_metadata
from hil.io.trace import SafeFrameLog, TraceSink, open_frame_log, open_trace
from hil.run.clock import WallClock
from hil.run.closed_loop import StopEvent, stop_on_signals

#: a process late by more than this much simulated time re-anchors its clock rather than
#: catching up in a burst (half the inverter watchdog and the ECU's timeouts)
REANCHOR_SIM_S = 0.01

__all__ = ["TeeBus", "run_ecu_process", "run_plant_process"]


class TeeBus:
    """Wraps a bus: every frame sent or received also goes to a listener (frame log).

    Directions and times are this node's: a received frame is logged as received (Rx) with
    the interface's wall-clock timestamp (kernel receive time on SocketCAN, where python-can
    marks every frame created on the local host, so every frame on vcan, as not received);
    a sent frame as a copy marked transmitted (Tx) and stamped with the wall time of its
    send. So the log has one monotonic time base and the right Rx/Tx directions.
    """

    def __init__(self, bus: Any, listener: can.Listener | None) -> None:
        self.bus = bus
        self.listener = listener

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.bus.send(msg, timeout)
        if self.listener is not None:
            logged = copy.copy(msg)
            logged.timestamp = time.time()
            logged.is_rx = False
            self.listener.on_message_received(logged)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        msg: can.Message | None = self.bus.recv(timeout)
        if msg is not None and self.listener is not None:
            if msg.is_rx:
                self.listener.on_message_received(msg)
            else:
                logged = copy.copy(msg)
                logged.is_rx = True
                self.listener.on_message_received(logged)
        return msg

    def shutdown(self) -> None:
        self.bus.shutdown()


def _run_loop(
    tick: Any, dt_s: float, duration_s: float | None, clock: WallClock, stop: threading.Event
) -> bool:
    """Tick until the duration or a stop; return True if stopped early."""
    k = 0
    n = None if duration_s is None else int(round(duration_s / dt_s))
    clock.start()
    while n is None or k < n:
        if stop.is_set():
            return True
        clock.wait_until(int(k * dt_s * 1e9))
        tick(k)
        k += 1
    return False


def _close_outputs(
    trace: TraceSink | None, log: SafeFrameLog | None, *, commit: bool
) -> OutputError | None:
    """Close trace and frame log, each whatever happens to the other; the first write error."""
    first: OutputError | None = None
    try:
        if trace is not None:
            trace.close(commit=commit)
    except OutputError as err:
        first = err
    try:
        if log is not None:
            log.stop(commit=commit)
    except OutputError as err:
        first = first or err
    return first


def _flush_tx(bus: Any) -> str:
    """Drop frames still queued in the interface (so nothing emulated leaves after a stop)."""
    try:
        bus.flush_tx_buffer()
    except NotImplementedError:
        return "not supported by the interface"
    except (can.CanError, OSError) as err:
        print(f"hil plant: flushing the transmit queue failed: {err}", file=sys.stderr)
        return f"failed: {err}"
    return "flushed"


def _rx_monitor(mapping: Any) -> Any:
    """The receive report of the matrix in use: the mapping's DBC or the contract."""
    import dbc
    from dbc.mapped.codec import MappedParser
    from dbc.mapped.quantities import Direction
    from hil.bus.listen import RxMonitor
    from hil.restbus.plantnode import PLANT_NODES

    if mapping is not None:
        return RxMonitor(
            mapping.contract.database,
            MappedParser(mapping, None).parse,
            mapping.frame_keys(Direction.TX),
        )
    contract = dbc.load_contract()
    owned = {(i, False) for i in contract.frame_ids_owned_by(PLANT_NODES)}
    return RxMonitor(contract.database, dbc.Parser(None, contract=contract).parse, owned)


def run_plant_process(
    bus: Any,
    vehicle: Any,
    scenario: Any,
    args: argparse.Namespace,
    *,
    mapping: Any = None,
    watchdog: Any = None,
    bus_config: Any = None,
    telemetry: Any = None,
) -> dict[str, Any]:
    """The plant node on `bus`, wall clock, until the scenario ends or SIGINT/SIGTERM.

    A stop ends the loop before the next tick, so no emulated frame is sent after the tick in
    progress; then frames still queued in the interface are flushed, the trace and frame log
    closed, the bus shut down, and one line on stderr says so. Every received frame is
    decoded and checked for the ``rx_report`` of the summary (printed on stderr in
    listen-only mode). ``telemetry`` (:class:`hil.live.telemetry.NodeTelemetry`) gets
    ``after_tick(t_s, node, None, clock)`` after every tick.
    """
    from hil.bus.listen import MonitoredBus
    from hil.restbus.inverter import WatchdogParams
    from hil.restbus.plantnode import PlantNode, PlantNodeConfig
    from hil.run.summary import summarise

    cfg = PlantNodeConfig(
        listen_only=args.listen_only,
        motor_enabled=not args.no_motor,
        watchdog=watchdog or WatchdogParams(),
        mapping=mapping,
        realtime=True,
    )
    monitor = _rx_monitor(mapping)
    meta = run_metadata(node="plant", vehicle=vehicle.name, scenario=scenario.name, clock="wall")
    log: SafeFrameLog | None = None
    trace: TraceSink | None = None
    try:
        log = open_frame_log(args.can_log, metadata=meta) if args.can_log else None
        trace = open_trace(args.trace, metadata=meta) if args.trace else None
    except ConfigError:
        if log is not None:
            log.discard()
        bus.shutdown()
        raise
    tee = TeeBus(MonitoredBus(bus, monitor), log)
    clock = WallClock(args.speed, reanchor_sim_s=REANCHOR_SIM_S)
    stop = StopEvent()
    interrupted = False
    node = None
    flushed = "not needed"
    output_error: OutputError | None = None
    failed = True
    # the stop handler from here on: a signal while the node is built (matrix
    # exponentials, a moment) is a stop before the first tick, not an exception
    with stop_on_signals(stop):
        try:
            node = PlantNode(
                vehicle if not args.no_motor else vehicle.without_motor(),
                scenario,
                tee,
                config=cfg,
                trace=trace,
            )
            plant_node = node

            def tick(k: int) -> None:
                plant_node.tick()
                if telemetry is not None:
                    telemetry.after_tick(plant_node.t_s(), plant_node, None, clock)

            interrupted = _run_loop(
                tick,
                cfg.dt_s,
                args.duration or scenario.total_duration_s,
                clock,
                stop,
            )
            failed = False
        except OutputError as err:  # disk full: stop, keep the summary, report it
            output_error, interrupted, failed = err, True, False
        except can.CanError as err:
            failed = False
            raise BusError(f"plant: bus failed: {err}") from err
        finally:
            flushed = _flush_tx(bus)
            output_error = output_error or _close_outputs(trace, log, commit=not failed)
            bus.shutdown()
            if node is not None:
                why = (
                    ("SIGTERM" if stop.signum == signal.SIGTERM else "stop signal")
                    if interrupted
                    else "end of run"
                )
                print(
                    f"hil plant: stopped at t = {node.t_s():.3f} s ({why}): emulated frames "
                    f"ceased, {sum(node.sent.values())} sent; logs closed; bus shut down",
                    file=sys.stderr,
                )
    run_ns = argparse.Namespace(scenario=scenario, motor=not args.no_motor)
    assert node is not None  # an error before the node exists has been raised above
    summary = summarise(node, None, cfg=run_ns, clock=clock, interrupted=interrupted).to_dict()
    summary["terminated"] = stop.signum == signal.SIGTERM
    summary["stop_signal"] = stop.signum
    if output_error is not None:
        summary["output_error"] = str(output_error)
    summary["bus"] = None if bus_config is None else bus_config.as_dict()
    summary["mapping"] = None if mapping is None else mapping.source
    summary["listen_only"] = bool(args.listen_only)
    guard = node.bus
    summary["bench_safety"] = {
        "torque_limit_nm": cfg.watchdog.torque_limit_nm,
        "rate_limit_nm_s": cfg.watchdog.rate_limit_nm_s,
        "implausible_commands": node.watchdog.implausible,
        "refused_frames": getattr(guard, "refused", 0),
        "tx_queue_at_stop": flushed,
    }
    summary["rx_report"] = monitor.report()
    if args.listen_only:
        print(f"hil plant --listen-only: {monitor.format()}", file=sys.stderr)
    return summary


def run_ecu_process(bus: Any, args: argparse.Namespace, *, telemetry: Any = None) -> dict[str, Any]:
    """The ECU emulator on `bus`, wall clock, until ``--duration`` or SIGINT/SIGTERM
    (``telemetry``: as :func:`run_plant_process`, with the ECU node)."""
    import dataclasses

    from ecu_sim.node import EcuNode, EcuNodeConfig
    from ecu_sim.params import ControllerParams
    from ecu_sim.services import ServicesConfig

    params = ControllerParams()
    if args.no_antijerk:
        params = dataclasses.replace(params, antijerk_enabled=False)
    meta = run_metadata(node="ecu", clock="wall", antijerk=not args.no_antijerk)
    try:
        log = open_frame_log(args.can_log, metadata=meta) if args.can_log else None
    except ConfigError:
        bus.shutdown()
        raise
    tee = TeeBus(bus, log)
    dt = 1e-3
    clock = WallClock(args.speed, reanchor_sim_s=REANCHOR_SIM_S)
    stop = StopEvent()
    xcp, uds = bool(getattr(args, "xcp", False)), bool(getattr(args, "uds", False))
    services = ServicesConfig(xcp=xcp, uds=uds) if xcp or uds else None
    node = EcuNode(tee, config=EcuNodeConfig(params=params, services=services))
    interrupted = False
    output_error: OutputError | None = None
    failed = True
    try:
        with stop_on_signals(stop):

            def tick(k: int) -> None:
                node.tick(k * dt)
                if telemetry is not None:
                    telemetry.after_tick(k * dt, None, node, clock)

            interrupted = _run_loop(tick, dt, args.duration, clock, stop)
        failed = False
    except OutputError as err:
        output_error, interrupted, failed = err, True, False
    except can.CanError as err:
        failed = False
        raise BusError(f"ecu: bus failed: {err}") from err
    finally:
        output_error = output_error or _close_outputs(None, log, commit=not failed)
        bus.shutdown()
    o = node.outputs
    extra = {} if node.services is None else {"services": node.services.summary()}
    return {
        **extra,
        "steps": node.steps,
        "sent": dict(node.sent),
        "rejected": {r.value: n for r, n in node.parser.stats.by_reason.items() if n},
        "accepted": dict(node.parser.stats.accepted),
        "final_mode": o.mode.name if o else "OFF",
        "interrupted": interrupted,
        "terminated": stop.signum == signal.SIGTERM,
        "stop_signal": stop.signum,
        **({"output_error": str(output_error)} if output_error is not None else {}),
        "timing": {"tick_lateness_s": clock.stats.summary(), "speed": clock.speed},
    }
