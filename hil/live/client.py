"""The monitor's side of the sockets: a telemetry receiver and a control client (non-blocking).

Snapshots of several nodes (``hil plant`` and ``hil ecu`` in two processes, or one bench)
arrive on one port and are merged by node (``plant``, ``ecu``), each with the wall time it
arrived, so the monitor can show how old every value is.
"""

from __future__ import annotations

import json
import os
import socket
import tempfile
import time
from dataclasses import dataclass, field
from typing import Any

from hil.live.address import Address

__all__ = ["ControlClient", "LiveView", "TelemetryReceiver"]

NODES = ("plant", "ecu")


@dataclass
class LiveView:
    """The latest snapshot part of each node and when it arrived (``time.monotonic``)."""

    nodes: dict[str, dict[str, Any]] = field(default_factory=dict)
    arrived: dict[str, float] = field(default_factory=dict)
    common: dict[str, Any] = field(default_factory=dict)
    received: int = 0
    malformed: int = 0

    units: dict[str, dict[str, Any]] = field(default_factory=dict)

    def take(self, snap: dict[str, Any], now: float) -> None:
        for node in NODES:
            part = snap.get(node)
            if isinstance(part, dict):
                u = self.units.setdefault(node, {})
                for key in ("units", "state_units"):  # sent now and then: kept
                    if isinstance(part.get(key), dict):
                        u[key] = part[key]
                self.nodes[node] = part | u
                self.arrived[node] = now
        self.common = {k: v for k, v in snap.items() if k not in NODES} | {"arrived": now}


class TelemetryReceiver:
    """Binds the telemetry address and drains it without blocking."""

    def __init__(self, address: Address) -> None:
        self.sock = socket.socket(address.family, socket.SOCK_DGRAM)
        self.sock.bind(address.sockaddr)
        self.sock.setblocking(False)
        self.address = address
        self.view = LiveView()

    @property
    def port(self) -> int:
        return int(self.sock.getsockname()[1])

    def drain(self, max_n: int = 200) -> int:
        """Read what is waiting; return how many snapshots were taken."""
        n = 0
        now = time.monotonic()
        for _ in range(max_n):
            try:
                data = self.sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            try:
                snap = json.loads(data)
            except ValueError:
                self.view.malformed += 1
                continue
            if not isinstance(snap, dict):
                self.view.malformed += 1
                continue
            self.view.take(snap, now)
            self.view.received += 1
            n += 1
        return n

    def close(self) -> None:
        self.sock.close()


class ControlClient:
    """Sends commands to a bench's ``--control`` address; replies come back on its own socket."""

    def __init__(self, address: Address) -> None:
        self.address = address
        self.sock = socket.socket(address.family, socket.SOCK_DGRAM)
        self._path: str | None = None
        if address.unix:  # a Unix peer needs a bound path to be answered
            self._path = os.path.join(tempfile.mkdtemp(prefix="hil-monitor-"), "reply.sock")
            self.sock.bind(self._path)
        else:
            self.sock.bind(("127.0.0.1" if address.family == socket.AF_INET else "::1", 0))
        self.sock.setblocking(False)
        self._id = 0
        self.replies: list[dict[str, Any]] = []
        self.errors = 0

    def send(self, cmd: str, **fields: Any) -> int:
        """Send one command; returns its id (the reply carries it)."""
        self._id += 1
        data = json.dumps({"cmd": cmd, "id": self._id, **fields}).encode()
        try:
            self.sock.sendto(data, self.address.sockaddr)
        except OSError:
            self.errors += 1
        return self._id

    def drain(self) -> list[dict[str, Any]]:
        out = []
        while True:
            try:
                data = self.sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self.errors += 1
                break
            try:
                obj = json.loads(data)
            except ValueError:
                continue
            if isinstance(obj, dict):
                out.append(obj)
        self.replies.extend(out)
        return out

    def close(self) -> None:
        self.sock.close()
        if self._path is not None:
            try:
                os.unlink(self._path)
                os.rmdir(os.path.dirname(self._path))
            except OSError:
                pass
