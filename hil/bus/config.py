"""The bench bus as python-can resolves it: checked and described before it is opened.

The bus is python-can's own: the flags of ``can.cli.add_bus_arguments`` (``-i``, ``-c``,
``-b``, ``--bus-kwargs``), then python-can's configuration sources in its order (the
``CAN_INTERFACE`` / ``CAN_CHANNEL`` / ``CAN_BITRATE`` / ``CAN_CONFIG`` environment variables,
then ``~/.canrc``, ``~/.can``, ``/etc/can.conf``), resolved with ``can.util.load_config`` and
opened with ``can.cli.create_bus_from_namespace`` (:func:`hil.cli._common.open_bus`, which calls
:func:`check_bus_config` first). :func:`resolve_bus_config` tells which
source each setting came from, so the bench can print the configuration it runs with and put
it in the summary; :func:`check_bus_config` refuses a real adapter without an explicit bit
rate (only the virtual interfaces and SocketCAN, whose bit rate the kernel holds, need none).
"""

from __future__ import annotations

import argparse
import configparser
import json
import os
from dataclasses import dataclass, field
from typing import Any

import can
import can.util

from hil.errors import ConfigError

__all__ = ["NO_BITRATE_INTERFACES", "BusConfig", "check_bus_config", "resolve_bus_config"]

NO_BITRATE_INTERFACES = frozenset({"virtual", "udp_multicast", "socketcan"})
"""Interfaces that run without a bit rate from us (virtual ones; SocketCAN: ``ip link``)."""

_NAMESPACE_KEYS = (
    "channel",
    "interface",
    "bitrate",
    "fd",
    "data_bitrate",
    "can_filters",
    "timing",
    "bus_kwargs",
)
_ENV = {"interface": "CAN_INTERFACE", "channel": "CAN_CHANNEL", "bitrate": "CAN_BITRATE"}


@dataclass(frozen=True)
class BusConfig:
    """The resolved bus configuration (what ``can.Bus`` will be given)."""

    interface: str | None
    channel: Any
    bitrate: int | None
    timing: str | None
    """``repr`` of a ``can.BitTiming`` if the configuration gives one."""
    sources: dict[str, str] = field(default_factory=dict)
    """``interface``/``channel``/``bitrate`` -> "command line", "environment", "config"."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Further keyword arguments for the interface (``--bus-kwargs``, config file keys)."""

    def describe(self) -> str:
        """One line: ``interface=pcan channel=PCAN_USBBUS1 bitrate=500000 (from ...)``."""
        if self.bitrate is not None:
            rate = str(self.bitrate)
        elif self.timing is not None:
            rate = f"from timing {self.timing}"
        elif self.interface == "socketcan":
            rate = "kernel setting (ip link)"
        else:
            rate = "none (virtual)"
        by_source: dict[str, list[str]] = {}
        for key, src in self.sources.items():
            by_source.setdefault(src, []).append(key)
        origin = "; ".join(f"{', '.join(keys)}: {src}" for src, keys in by_source.items())
        extra = "".join(f" {k}={v}" for k, v in sorted(self.extra.items()))
        return f"interface={self.interface} channel={self.channel} bitrate={rate}{extra}" + (
            f" ({origin})" if origin else ""
        )

    def as_dict(self) -> dict[str, Any]:
        """Plain values for the JSON summary."""
        return {
            "interface": self.interface,
            "channel": None if self.channel is None else str(self.channel),
            "bitrate": self.bitrate,
            "timing": self.timing,
            "sources": dict(self.sources),
            "extra": {k: str(v) for k, v in sorted(self.extra.items())},
        }


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split()) or type(err).__name__


def _given(args: argparse.Namespace) -> dict[str, Any]:
    """The keyword arguments ``create_bus_from_namespace`` passes on (no prefix)."""
    out: dict[str, Any] = {}
    for key in _NAMESPACE_KEYS:
        if key in args:
            value = getattr(args, key)
            if key == "bus_kwargs":
                out.update(value)
            else:
                out[key] = value
    return out


def _from_environment(key: str) -> bool:
    if os.environ.get(_ENV[key]):
        return True
    try:
        return key in json.loads(os.environ.get("CAN_CONFIG", "{}"))
    except ValueError:
        return False


def resolve_bus_config(args: argparse.Namespace) -> BusConfig:
    """The configuration python-can will open the bus with, and where each setting came from.

    Raises
    ------
    ConfigError
        If no interface is configured anywhere, or it is not one python-can knows.
    """
    given = _given(args)
    try:
        resolved = dict(can.util.load_config(config=dict(given)))
    except can.CanInterfaceNotImplementedError as err:
        raise ConfigError(
            f"bus: no usable CAN interface ({err}); give -i/--interface, set "
            "CAN_INTERFACE or write a python-can config file (~/.canrc)"
        ) from err
    except (ValueError, TypeError) as err:
        raise ConfigError(f"bus: bad python-can configuration: {_one_line(err)}") from err
    except configparser.Error as err:  # a malformed ~/.canrc / can.ini
        raise ConfigError(f"bus: python-can configuration file: {_one_line(err)}") from err
    except OSError as err:
        raise ConfigError(f"bus: python-can configuration file: {err.strerror or err}") from err
    sources: dict[str, str] = {}
    for key in ("interface", "channel", "bitrate"):
        if key in given:
            sources[key] = "command line"
        elif resolved.get(key) is not None:
            sources[key] = "environment" if _from_environment(key) else "config"
    timing = resolved.get("timing")
    bitrate = resolved.get("bitrate")
    try:
        bitrate = None if bitrate is None else int(bitrate)
    except (TypeError, ValueError) as err:
        where = sources.get("bitrate", "config")
        raise ConfigError(f"bus: bit rate {bitrate!r} ({where}) is not a whole number") from err
    extra = {
        k: v
        for k, v in resolved.items()
        if k not in ("interface", "channel", "bitrate", "timing") and v is not None
    }
    return BusConfig(
        interface=resolved.get("interface"),
        channel=resolved.get("channel"),
        bitrate=bitrate,
        timing=None if timing is None else repr(timing),
        sources=sources,
        extra=extra,
    )


def check_bus_config(cfg: BusConfig) -> None:
    """Refuse a real adapter without an explicit bit rate.

    Raises
    ------
    ConfigError
        If the interface is not virtual or SocketCAN and neither a bit rate nor a bit
        timing is configured.
    """
    if cfg.interface not in NO_BITRATE_INTERFACES and cfg.bitrate is None and cfg.timing is None:
        raise ConfigError(
            f"bus: interface {cfg.interface} needs an explicit bit rate for a real "
            "adapter: give -b/--bitrate (e.g. -b 500000), CAN_BITRATE, or bitrate "
            "in the python-can config file"
        )
