"""The control channel: small JSON commands on a local datagram socket.

One command per datagram, a JSON object (never evaluated: :func:`json.loads` and a fixed
schema per command)::

    {"cmd": "set", "name": "accel_pedal_pct", "value": 40, "id": 7}
    {"cmd": "ramp", "name": "road_grade_pct", "to": 8, "over_s": 2}
    {"cmd": "override", "name": "vehicle_speed_kmh", "value": 120}
    {"cmd": "release", "name": "vehicle_speed_kmh"}
    {"cmd": "inject", "fault": "crc:MCU_TorqueCmd@0-0.5"}
    {"cmd": "pause"}  {"cmd": "resume"}  {"cmd": "stop"}  {"cmd": "status"}

``node`` (optional) is ``"plant"`` (the default, the bench's side); ``id`` (optional, an
integer) is echoed in the reply. The reply goes back to the sender: ``{"ok": true, "id": 7,
"cmd": "set", "text": "set accel_pedal_pct=40", "tick": 1250, "t_s": 1.251}`` once the
command took effect, ``{"ok": false, "id": 7, "error": "..."}`` if refused.

Datagrams larger than :data:`MAX_COMMAND_BYTES`, not JSON, not an object or not matching a
schema are counted (``malformed``) and answered with the reason where there is a sender to
answer; peers not on loopback are refused (``foreign``) unless allowed; more than
``rate_hz`` commands per second are dropped (``rate_limited``). Nothing a peer sends can
raise out of :meth:`ControlServer.poll`.
"""

from __future__ import annotations

import json
import math
import os
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from hil.bench.names import did_you_mean
from hil.errors import ConfigError
from hil.live.address import Address, is_loopback

__all__ = [
    "COMMANDS",
    "MAX_COMMAND_BYTES",
    "Command",
    "ControlServer",
    "ControlStats",
    "parse_command",
]

MAX_COMMAND_BYTES = 1024
#: commands per poll at most (the rest wait for the next tick)
MAX_PER_POLL = 16

_NAME = str
_NUM = (int, float)

#: fields of each command: name -> (type(s), required)
COMMANDS: dict[str, dict[str, tuple[Any, bool]]] = {
    "set": {"name": (_NAME, True), "value": (_NUM, True)},
    "ramp": {"name": (_NAME, True), "to": (_NUM, True), "over_s": (_NUM, True)},
    "override": {"name": (_NAME, True), "value": (_NUM, True)},
    "release": {"name": (_NAME, True)},
    "inject": {"fault": (_NAME, True)},
    "pause": {},
    "resume": {},
    "stop": {},
    "status": {},
}
_COMMON = {"cmd", "id", "node"}
NODES = ("plant",)


@dataclass(frozen=True)
class Command:
    """One well-formed command (its values type-checked, not yet validated by the bench)."""

    cmd: str
    args: dict[str, Any]
    id: int | None = None

    def __getitem__(self, key: str) -> Any:
        return self.args[key]


class CommandError(ValueError):
    """A datagram that is not a command (the message says why; ``id`` if it had one)."""

    def __init__(self, message: str, id: int | None = None) -> None:
        super().__init__(message)
        self.id = id


def parse_command(data: bytes) -> Command:
    """A :class:`Command` from one datagram, or :class:`CommandError` with the reason."""
    if len(data) > MAX_COMMAND_BYTES:
        raise CommandError(f"datagram of {len(data)} bytes, at most {MAX_COMMAND_BYTES}")
    try:
        obj = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as err:
        raise CommandError(f"not JSON: {type(err).__name__}") from None
    if not isinstance(obj, dict):
        raise CommandError("a command is a JSON object")
    try:
        return _command(obj)
    except CommandError as err:
        cid = obj.get("id")
        if isinstance(cid, int) and not isinstance(cid, bool):
            err.id = cid
        raise


def _command(obj: dict[str, Any]) -> Command:
    cmd = obj.get("cmd")
    if not isinstance(cmd, str):
        raise CommandError('no "cmd" (one of ' + ", ".join(COMMANDS) + ")")
    schema = COMMANDS.get(cmd)
    if schema is None:
        raise CommandError(f"unknown cmd {cmd[:40]!r}{did_you_mean(cmd, COMMANDS)}")
    cid = obj.get("id")
    if cid is not None and (isinstance(cid, bool) or not isinstance(cid, int)):
        raise CommandError('"id" must be an integer')
    node = obj.get("node", "plant")
    if node not in NODES:
        raise CommandError(
            f"node {str(node)[:40]!r}: commands act on the bench side ('plant'); the "
            "controller under test is disturbed by injecting a fault"
        )
    extra = set(obj) - set(schema) - _COMMON
    if extra:
        raise CommandError(f"{cmd}: unexpected field(s) {', '.join(sorted(map(str, extra)))[:80]}")
    args: dict[str, Any] = {}
    for key, (types, required) in schema.items():
        if key not in obj:
            if required:
                raise CommandError(f"{cmd}: missing {key!r}")
            continue
        v = obj[key]
        if isinstance(v, bool) or not isinstance(v, types):
            want = "a string" if types is _NAME else "a number"
            raise CommandError(f"{cmd}: {key!r} must be {want}")
        if isinstance(v, float) and not math.isfinite(v):
            raise CommandError(f"{cmd}: {key!r} must be finite")
        if isinstance(v, str) and not 0 < len(v) <= 200:
            raise CommandError(f"{cmd}: {key!r} must be 1..200 characters")
        args[key] = v
    return Command(cmd, args, cid)


@dataclass
class ControlStats:
    """What the control channel has seen."""

    received: int = 0
    accepted: int = 0
    refused: int = 0
    malformed: int = 0
    foreign: int = 0
    rate_limited: int = 0
    reply_errors: int = 0
    refusals: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {
            "received": self.received,
            "accepted": self.accepted,
            "refused": self.refused,
            "malformed": self.malformed,
            "foreign": self.foreign,
            "rate_limited": self.rate_limited,
            "reply_errors": self.reply_errors,
            "last_refusals": self.refusals[-5:],
        }


class ControlServer:
    """A non-blocking datagram socket taking commands (see the module docstring).

    Parameters
    ----------
    address:
        ``udp://127.0.0.1:PORT`` or a Unix socket path (created; removed on close).
    allow_remote:
        Accept UDP peers that are not on loopback.
    rate_hz:
        Commands per second accepted at most (a token bucket of ``rate_hz`` commands).
    clock:
        Monotonic time source for the rate limit (a test passes its own).
    """

    def __init__(
        self,
        address: Address,
        *,
        allow_remote: bool = False,
        rate_hz: float = 50.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.address = address
        self.allow_remote = allow_remote
        self.stats = ControlStats()
        self.rate_hz = rate_hz
        self._tokens = rate_hz
        self._clock = clock
        self._t_last = clock()
        self.sock = socket.socket(address.family, socket.SOCK_DGRAM)
        try:
            if address.unix and os.path.exists(address.path):
                raise ConfigError(f"--control {address.path}: exists (another bench running?)")
            self.sock.bind(address.sockaddr)
        except OSError as err:
            self.sock.close()
            raise ConfigError(f"--control {address}: cannot bind: {err.strerror or err}") from err
        except ConfigError:
            self.sock.close()
            raise
        self.sock.setblocking(False)
        if address.unix:
            self.bound = address
        else:  # the port chosen for port 0
            host, port = self.sock.getsockname()[:2]
            self.bound = Address(host=host, port=port)

    def _allow_rate(self) -> bool:
        now = self._clock()
        self._tokens = min(self.rate_hz, self._tokens + (now - self._t_last) * self.rate_hz)
        self._t_last = now
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            return True
        return False

    def _peer_ok(self, peer: Any) -> bool:
        if self.address.unix or self.allow_remote:
            return True
        return isinstance(peer, tuple) and is_loopback(str(peer[0]))

    def handle(self, data: bytes, peer: Any) -> Command | None:
        """One datagram: the command, or None (counted, and answered if refused)."""
        self.stats.received += 1
        if not self._peer_ok(peer):
            self.stats.foreign += 1  # no reply: do not talk to strangers
            return None
        if not self._allow_rate():
            self.stats.rate_limited += 1
            return None
        try:
            return parse_command(data)
        except CommandError as err:
            self.stats.malformed += 1
            self.reply(peer, {"ok": False, "id": err.id, "error": str(err)})
            return None

    def poll(self) -> list[tuple[Command, Any]]:
        """The commands waiting now (at most :data:`MAX_PER_POLL`), never blocking."""
        out: list[tuple[Command, Any]] = []
        for _ in range(MAX_PER_POLL):
            try:
                data, peer = self.sock.recvfrom(MAX_COMMAND_BYTES + 1)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # an ICMP error surfacing on the socket: ignore it
                self.stats.reply_errors += 1
                continue
            cmd = self.handle(data, peer)
            if cmd is not None:
                out.append((cmd, peer))
        return out

    def refuse(self, peer: Any, cmd: Command, reason: str) -> None:
        self.stats.refused += 1
        self.stats.refusals.append(reason)
        self.reply(peer, {"ok": False, "id": cmd.id, "cmd": cmd.cmd, "error": reason})

    def accept(self, peer: Any, cmd: Command, **fields: Any) -> None:
        self.stats.accepted += 1
        self.reply(peer, {"ok": True, "id": cmd.id, "cmd": cmd.cmd, **fields})

    def reply(self, peer: Any, obj: dict[str, Any]) -> None:
        """Send a reply without blocking (a Unix peer without a bound path gets none)."""
        if not peer:
            return
        try:
            self.sock.sendto(json.dumps(obj, allow_nan=False).encode(), peer)
        except (OSError, ValueError):
            self.stats.reply_errors += 1

    def close(self) -> None:
        self.sock.close()
        if self.address.unix:
            try:
                os.unlink(self.address.path)
            except FileNotFoundError:
                pass
