"""Addresses of the telemetry stream and the control channel: ``udp://HOST:PORT`` or a Unix
socket path. Loopback by default; any other host only when given, and then with a warning."""

from __future__ import annotations

import ipaddress
import socket
from dataclasses import dataclass
from urllib.parse import urlsplit

from hil.errors import ConfigError

__all__ = ["Address", "is_loopback", "parse_address"]


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and ``localhost``."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class Address:
    """A datagram endpoint: UDP ``(host, port)`` or a Unix socket ``path``."""

    host: str = ""
    port: int = 0
    path: str = ""

    @property
    def unix(self) -> bool:
        return bool(self.path)

    @property
    def family(self) -> int:
        if self.unix:
            return socket.AF_UNIX
        return socket.AF_INET6 if ":" in self.host else socket.AF_INET

    @property
    def sockaddr(self) -> str | tuple[str, int]:
        return self.path if self.unix else (self.host, self.port)

    @property
    def loopback(self) -> bool:
        return self.unix or is_loopback(self.host)

    def __str__(self) -> str:
        return self.path if self.unix else f"udp://{self.host}:{self.port}"

    def warning(self, what: str) -> str | None:
        """The warning for a non-loopback address (anyone on that network can reach it)."""
        if self.loopback:
            return None
        return (
            f"warning: {what} {self} is not a loopback address: anyone who can reach it "
            "can read or send to it"
        )


def parse_address(text: str, what: str, *, unix: bool = False) -> Address:
    """``udp://HOST:PORT`` (``unix``: also a Unix socket path, ``unix:///path`` or ``/path``).

    Raises
    ------
    ConfigError
        One line naming the option and what is wrong.
    """
    if unix and (text.startswith("/") or text.startswith("./") or text.startswith("unix://")):
        path = text.removeprefix("unix://")
        if not path or len(path.encode()) > 100:
            raise ConfigError(f"{what} {text}: a Unix socket path of 1..100 bytes")
        return Address(path=path)
    parts = urlsplit(text)
    if parts.scheme != "udp" or not parts.hostname:
        hint = " or a Unix socket path" if unix else ""
        raise ConfigError(f"{what} {text!r}: expected udp://127.0.0.1:PORT{hint}")
    try:
        port = parts.port
    except ValueError:
        port = None
    if port is None or not 0 <= port <= 65535:
        raise ConfigError(f"{what} {text!r}: the port must be 0..65535")
    host = parts.hostname
    if host == "localhost":
        host = "127.0.0.1"
    try:
        ipaddress.ip_address(host)
    except ValueError:
        raise ConfigError(f"{what} {text!r}: give a numeric IP address (127.0.0.1)") from None
    return Address(host=host, port=port)
