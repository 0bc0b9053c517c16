"""The live options (``--telemetry``, ``--control``) of simulate, bench, plant and ecu, and the
controlled run (a :class:`hil.bench.Bench` served by :class:`hil.live.session.LiveSession`)."""

from __future__ import annotations

import argparse
import sys
import threading
from pathlib import Path
from typing import Any

from hil.errors import ConfigError
from hil.live.address import parse_address
from hil.live.telemetry import DEFAULT_RATE_HZ, NodeTelemetry, TelemetryPublisher

__all__ = ["add_live_arguments", "run_controlled", "run_controlled_plant", "telemetry_or_none"]


def add_live_arguments(p: argparse.ArgumentParser, *, control: bool, paused: bool = False) -> None:
    g = p.add_argument_group("live view and control (hil monitor, PlotJuggler)")
    g.add_argument(
        "--telemetry",
        metavar="udp://127.0.0.1:PORT",
        help="send JSON snapshots (signals, state, rates, rejects, lateness) to this address "
        "(PlotJuggler's UDP JSON server, hil monitor --connect)",
    )
    g.add_argument(
        "--telemetry-rate",
        type=float,
        default=DEFAULT_RATE_HZ,
        metavar="HZ",
        help=f"snapshots per second (simulated time on the virtual clock; default "
        f"{DEFAULT_RATE_HZ:g})",
    )
    if not control:
        return
    g.add_argument(
        "--control",
        metavar="ADDRESS",
        help="take JSON commands (set/ramp/override/release/inject/pause/resume/stop) on "
        "udp://127.0.0.1:PORT or a Unix socket path; the run becomes a bench session "
        "(trace with an event column, stimulus log in the summary)",
    )
    g.add_argument(
        "--allow-remote-control",
        action="store_true",
        help="accept control commands from peers not on loopback (only with a non-loopback "
        "--control address)",
    )
    g.add_argument(
        "--evidence",
        metavar="DIR",
        help="with --control: write trace.csv (with the event column), frames.asc and "
        "summary.json here",
    )
    if paused:
        g.add_argument(
            "--paused",
            action="store_true",
            help="with --control: start paused; the first tick runs after a resume command",
        )


def _warn(msg: str | None) -> None:
    if msg:
        print(f"hil: {msg}", file=sys.stderr)


def telemetry_or_none(args: argparse.Namespace, source: str, *, wall: bool) -> NodeTelemetry | None:
    """The telemetry of ``--telemetry`` (None without), or a one-line ConfigError."""
    text = getattr(args, "telemetry", None)
    if text is None:
        return None
    addr = parse_address(text, "--telemetry")
    if addr.port == 0:
        raise ConfigError(f"--telemetry {text}: give the port the receiver listens on")
    if wall and getattr(args, "paused", False):
        raise ConfigError("--paused: only the virtual clock can be held (hil simulate)")
    _warn(addr.warning("--telemetry"))
    return NodeTelemetry(TelemetryPublisher(addr, rate_hz=args.telemetry_rate, wall=wall), source)


_NOT_WITH_CONTROL = {
    "trace": "--trace (use --evidence DIR: trace.csv with the event column)",
    "can_log": "--can-log (use --evidence DIR: frames.asc)",
    "no_motor": "--no-motor",
    "strict": "--strict",
    "rt_priority": "--rt-priority",
    "cpu": "--cpu",
    "mlock": "--mlock",
    "no_gc": "--no-gc",
}


def _control_server(args: argparse.Namespace) -> Any:
    from hil.live.control import ControlServer

    addr = parse_address(args.control, "--control", unix=True)
    _warn(addr.warning("--control"))
    if args.allow_remote_control and addr.loopback:
        raise ConfigError("--allow-remote-control: the --control address is loopback only")
    return addr, ControlServer


def run_controlled(args: argparse.Namespace, *, wall: bool) -> dict[str, Any]:
    """The run of ``hil simulate/bench --control``: a bench session (summary with ``live``)."""
    from hil.bench.bench import Bench
    from hil.cli.faults import scenario_and_faults

    for key, what in _NOT_WITH_CONTROL.items():
        if getattr(args, key, None):
            raise ConfigError(f"--control: {what} is not available in a controlled run")
    if getattr(args, "paused", False) and wall:
        raise ConfigError("--paused: only the virtual clock can be held (hil simulate)")
    _control_server(args)  # the address checked before anything is built
    scenario, faults = scenario_and_faults(args)
    bench = Bench(
        args.vehicle,
        scenario,
        clock="wall" if wall else "virtual",
        speed=getattr(args, "speed", 1.0),
        seed=getattr(args, "fault_seed", 0),
        evidence_dir=Path(args.evidence) if args.evidence else None,
    )
    return _serve(bench, args, faults, wall=wall, source="bench")


def run_controlled_plant(
    args: argparse.Namespace, vehicle: Any, scenario: Any, watchdog: Any
) -> dict[str, Any]:
    """``hil plant --control``: the plant node as a bench session on the external bus (the
    controller under test on the other side), wall clock, re-anchoring as ``hil plant``."""
    from hil.bench.bench import Bench
    from hil.bench.controller import ExternalBus
    from hil.bus.config import resolve_bus_config

    for key, what in {**_NOT_WITH_CONTROL, "listen_only": "--listen-only"}.items():
        if getattr(args, key, None):
            raise ConfigError(f"--control: {what} is not available in a controlled run")
    _control_server(args)
    cfg = resolve_bus_config(args)
    controller = ExternalBus(
        interface=cfg.interface,
        channel=cfg.channel,
        bitrate=cfg.bitrate,
        mapping=args.map,
        dbc=args.dbc,
        kwargs=dict(cfg.extra),
    )
    bench = Bench(
        vehicle,
        scenario,
        controller,
        clock="wall",
        speed=args.speed,
        watchdog=watchdog,
        evidence_dir=Path(args.evidence) if args.evidence else None,
    )
    return _serve(bench, args, (), wall=True, source="plant")


def _serve(
    bench: Any, args: argparse.Namespace, faults: Any, *, wall: bool, source: str
) -> dict[str, Any]:
    from hil.live.session import LiveSession
    from hil.run.closed_loop import stop_on_signals

    addr, server_cls = _control_server(args)
    telemetry = telemetry_or_none(args, source, wall=wall)
    try:
        control = server_cls(addr, allow_remote=args.allow_remote_control)
    except BaseException:
        if telemetry is not None:
            telemetry.close()
        raise
    print(f"hil: control on {control.bound}", file=sys.stderr)
    stop = threading.Event()
    session = None
    try:
        bench.start()
        for spec in faults:
            bench.inject(spec)
        session = LiveSession(
            bench,
            telemetry=telemetry,
            control=control,
            duration_s=args.duration,
            paused=getattr(args, "paused", False),
            stop=stop,
        )
        with stop_on_signals(stop):
            session.run()
    finally:
        bench.close()
        if session is not None:
            session.close()
        else:
            control.close()
            if telemetry is not None:
                telemetry.close()
    summary: dict[str, Any] = bench.summary
    summary["interrupted"] = session is not None and session.stopped_by == "signal"
    summary["live"] = session.report() if session is not None else {}
    if args.evidence:  # the summary file gets the live section too
        import json

        (Path(args.evidence) / "summary.json").write_text(
            json.dumps(summary, indent=1) + "\n", encoding="utf-8"
        )
    return summary
