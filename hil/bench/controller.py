"""The controller under test: the built-in emulator, or an external one on a python-can bus.

``Emulator()`` runs :mod:`ecu_sim` in the bench's process on a fresh ``virtual`` channel (one
loop, deterministic on the virtual clock). ``ExternalBus(...)`` opens any python-can bus
(arguments as ``can.Bus``; what is not given comes from python-can's own configuration:
``CAN_INTERFACE``/``CAN_CHANNEL``/``CAN_BITRATE``, ``~/.canrc``); with ``mapping`` the bench
talks the user's CAN matrix through a mapping file (``hil check-dbc --map``).
"""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from hil.bus.config import BusConfig, check_bus_config, resolve_bus_config
from hil.errors import BusError, ConfigError

__all__ = ["BusUnavailable", "Controller", "Emulator", "ExternalBus", "as_controller"]


class BusUnavailable(BusError):
    """The controller's bus cannot be opened here (the pytest plugin skips with the reason)."""


@dataclass(frozen=True)
class Emulator:
    """The built-in motor-controller emulator (:mod:`ecu_sim`) in the bench's process.

    Attributes
    ----------
    antijerk:
        Active driveline damping on (the shipped calibration) or off.
    params:
        A full :class:`ecu_sim.params.ControllerParams` (wins over ``antijerk``).
    """

    antijerk: bool = True
    params: Any = None

    def controller_params(self) -> Any:
        import dataclasses

        from ecu_sim.params import ControllerParams

        if self.params is not None:
            return self.params
        if self.antijerk:
            return None
        return dataclasses.replace(ControllerParams(), antijerk_enabled=False)

    def describe(self) -> str:
        return "emulator" + ("" if self.antijerk and self.params is None else " (custom)")


@dataclass(frozen=True)
class ExternalBus:
    """An external controller on a python-can bus.

    Attributes
    ----------
    interface, channel, bitrate:
        As ``can.Bus``; ``None`` takes python-can's configuration. A real adapter (not
        virtual, not SocketCAN) needs a bit rate.
    mapping, dbc:
        A mapping file binding the bench's quantities to the controller's DBC (and that DBC,
        if the mapping does not name it); ``None``: the contract ``mhev.dbc``.
    kwargs:
        Further keyword arguments for the interface.
    """

    interface: str | None = None
    channel: Any = None
    bitrate: int | None = None
    mapping: str | os.PathLike[str] | None = None
    dbc: str | os.PathLike[str] | None = None
    kwargs: dict[str, Any] = field(default_factory=dict)

    def namespace(self) -> argparse.Namespace:
        ns = argparse.Namespace(bus_kwargs=dict(self.kwargs))
        for key in ("interface", "channel", "bitrate"):
            value = getattr(self, key)
            if value is not None:
                setattr(ns, key, value)
        return ns

    def resolve(self) -> BusConfig:
        """The configuration python-can will use; ConfigError if it is incomplete."""
        cfg = resolve_bus_config(self.namespace())
        check_bus_config(cfg)
        return cfg

    def open(self) -> can.BusABC:
        """Open the bus.

        Raises
        ------
        BusUnavailable
            The interface, its driver or the channel is not there (one line, the cause).
        ConfigError
            The configuration is incomplete (no interface, real adapter without bit rate).
        """
        cfg = self.resolve()
        kwargs: dict[str, Any] = dict(cfg.extra) | dict(self.kwargs)
        if cfg.bitrate is not None:
            kwargs["bitrate"] = cfg.bitrate
        try:
            return can.Bus(interface=cfg.interface, channel=cfg.channel, **kwargs)
        except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as err:
            why = " ".join(str(err).split()) or type(err).__name__
            raise BusUnavailable(
                f"cannot open bus interface={cfg.interface} channel={cfg.channel}: {why}"
            ) from err

    def describe(self) -> str:
        where = f"{self.interface or '(config)'}:{self.channel if self.channel is not None else ''}"
        return where + (f" via mapping {self.mapping}" if self.mapping else "")


Controller = Emulator | ExternalBus


def as_controller(value: Any) -> Controller:
    """``"emulator"``, an :class:`Emulator`, an :class:`ExternalBus`, or a mapping file path
    (an external controller on python-can's configured bus behind that mapping)."""
    if value is None or value == "emulator":
        return Emulator()
    if isinstance(value, Emulator | ExternalBus):
        return value
    if isinstance(value, str | os.PathLike):
        path = Path(value)
        if path.suffix == ".toml":
            return ExternalBus(mapping=path)
    raise ConfigError(
        f"controller: {value!r} is not 'emulator', hil.Emulator(...), hil.ExternalBus(...) "
        "or a mapping file (.toml)"
    )
