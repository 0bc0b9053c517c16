"""`hil monitor`: the live view (Textual terminal UI) of a running bench, with control keys."""

from __future__ import annotations

import argparse
import os
import shlex
import signal
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

from hil.errors import ConfigError
from hil.live.address import Address, parse_address

__all__ = ["cmd_monitor", "register"]

#: seconds a bench started by --run gets to stop after the stop command, then SIGTERM
STOP_GRACE_S = 5.0


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _app_class() -> type:
    try:
        from hil.live.monitor_app import MonitorApp
    except ImportError as err:
        raise ConfigError(
            f"hil monitor needs Textual: pip install 'mhev-hil[monitor]' ({err})"
        ) from err
    return MonitorApp


def bench_command(scenario: str, telemetry: Address, control: Address, extra: str) -> list[str]:
    """The `hil bench` child of ``--run`` (sending to the monitor, taking its commands)."""
    return [
        sys.executable,
        "-m",
        "hil",
        "bench",
        scenario,
        "--telemetry",
        str(telemetry),
        "--control",
        str(control),
        *shlex.split(extra),
    ]


def _stop_child(child: subprocess.Popen[bytes], control: Address) -> int:
    if child.poll() is None:
        with socket.socket(control.family, socket.SOCK_DGRAM) as s:
            try:
                s.sendto(b'{"cmd": "stop"}', control.sockaddr)
            except OSError:
                pass
        try:
            return child.wait(STOP_GRACE_S)
        except subprocess.TimeoutExpired:
            child.send_signal(signal.SIGTERM)
        try:
            return child.wait(STOP_GRACE_S)
        except subprocess.TimeoutExpired:
            child.kill()
    return child.wait()


def cmd_monitor(args: argparse.Namespace) -> int:
    app_cls = _app_class()
    if args.run and args.control:
        raise ConfigError("--run starts its own bench: --control is chosen for it")
    if args.run:
        connect = args.connect or f"udp://127.0.0.1:{_free_udp_port()}"
        telemetry = parse_address(connect, "--connect")
        if not telemetry.loopback:
            raise ConfigError("--run: the bench it starts sends to loopback only")
        control: Address | None = Address(host="127.0.0.1", port=_free_udp_port())
    else:
        telemetry = parse_address(args.connect or "udp://127.0.0.1:9870", "--connect")
        control = parse_address(args.control, "--control", unix=True) if args.control else None
    for a in (telemetry, control):
        if a is not None and (w := a.warning("hil monitor")):
            print(f"hil monitor: {w}", file=sys.stderr)
    child = None
    log_path = None
    if args.run:
        assert control is not None
        log_dir = Path(tempfile.mkdtemp(prefix="hil-monitor-"))
        log_path = log_dir / "bench.log"
        cmd = bench_command(args.run, telemetry, control, args.bench_args or "")
        with open(log_path, "wb") as log:
            # its own session: a signal of the terminal reaches the monitor only, which
            # then stops the bench with a stop command (what it writes last is its summary)
            child = subprocess.Popen(
                cmd,
                stdout=log,
                stderr=subprocess.STDOUT,
                env=os.environ.copy(),
                start_new_session=True,
            )
    try:
        app = app_cls(telemetry, control, plot=args.plot)
        app.run()
    finally:
        if child is not None:
            assert control is not None
            rc = _stop_child(child, control)
            print(
                f"hil monitor: bench stopped (exit {rc}); its output: {log_path}", file=sys.stderr
            )
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "monitor",
        help="live view of a running bench (terminal UI), with keys to set, ramp, override "
        "and inject faults",
        description="Listen for the telemetry of hil bench / simulate / plant / ecu "
        "(--telemetry) and send commands to a bench's --control address. Needs the "
        "'monitor' extra (Textual). Keys: f fault, s set, r ramp, o override, l release, "
        "space pause, x stop, p plot, ? help, q quit.",
    )
    p.add_argument(
        "--connect",
        metavar="udp://127.0.0.1:PORT",
        help="the telemetry address to listen on (the nodes' --telemetry; default "
        "udp://127.0.0.1:9870, with --run a free port)",
    )
    p.add_argument(
        "--control",
        metavar="ADDRESS",
        help="the bench's --control address (udp://127.0.0.1:PORT or a Unix socket path)",
    )
    p.add_argument(
        "--run",
        metavar="SCENARIO",
        help="start `hil bench SCENARIO` in a child process sending to this monitor, and "
        "stop it on exit",
    )
    p.add_argument(
        "--bench-args",
        metavar="'ARGS'",
        help="more options of the bench --run starts, as one string ('--speed 0.5 --fault ...')",
    )
    p.add_argument(
        "--plot",
        default="plant/state/vehicle_speed_kmh",
        metavar="KEY",
        help="signal plotted at start (node/state/COLUMN or node/signals/MESSAGE/FIELD)",
    )
    p.set_defaults(func=cmd_monitor)
