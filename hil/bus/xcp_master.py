"""The bench's XCP master: pyxcp on any python-can bus, names from the ECU's own tables.

``read`` and ``write`` look a name up in the calibration page
(:data:`ecu_sim.calibration.CALIBRATION`) or the measurement RAM
(:data:`ecu_sim.measurements.MEASUREMENTS`), the same tables ``hil a2l`` writes, and move its
bytes with SHORT_UPLOAD / SET_MTA + DOWNLOAD. ``NAME[i]`` is one element of an array.
"""

from __future__ import annotations

import logging
import re
import struct
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from dbc.services import SERVICE_IDS, ServiceIds
from ecu_sim.calibration import CALIBRATION, AsamType
from ecu_sim.measurements import MEASUREMENTS
from hil.errors import BusError, ConfigError, HilError

__all__ = ["Variable", "XcpRefused", "lookup", "read", "write", "xcp_master"]


class XcpRefused(HilError):
    """The slave answered a command with a negative response."""


@dataclass(frozen=True)
class Variable:
    """One addressable value: name, address, type, unit, limits, writable."""

    name: str
    address: int
    asam_type: AsamType
    unit: str
    lower: float
    upper: float
    writable: bool
    is_bool: bool = False


_INDEXED = re.compile(r"^(\w+)\[(\d+)\]$")


def lookup(name: str) -> Variable:
    """The variable called ``name`` (``NAME[i]`` for an array element), or a ConfigError."""
    m = _INDEXED.match(name)
    base, index = (m.group(1), int(m.group(2))) if m else (name, None)
    for p in CALIBRATION:
        if p.name == base:
            if p.count > 1 and index is None:
                raise ConfigError(f"{name}: an array of {p.count}; give {name}[0..{p.count - 1}]")
            k = index or 0
            if k >= p.count:
                raise ConfigError(f"{name}: index out of 0..{p.count - 1}")
            addr = p.address + k * p.asam_type.size
            return Variable(
                name, addr, p.asam_type, p.unit, p.lower, p.upper, True, is_bool=p.is_bool
            )
    for x in MEASUREMENTS:
        if x.name == base and index is None:
            return Variable(name, x.address, x.asam_type, x.unit, x.lower, x.upper, False)
    raise ConfigError(f"{name}: no such characteristic or measurement (see `hil a2l` for the list)")


def _refused(err: Exception, what: str) -> HilError:
    from pyxcp.types import XcpTimeoutError

    if isinstance(err, XcpTimeoutError):
        return BusError(f"XCP: no answer to {what}")
    return XcpRefused(f"XCP {what} refused: {err}")


@contextmanager
def xcp_master(bus: Any, ids: ServiceIds = SERVICE_IDS, timeout_s: float = 2.0) -> Iterator[Any]:
    """A connected pyxcp ``Master`` on ``bus`` (disconnected and closed on exit)."""
    try:
        from pyxcp.config import create_application_from_config
        from pyxcp.master.master import Master
    except ImportError as err:
        raise ConfigError(f"XCP needs the xcp extra (pip install 'mhev-hil[xcp]'): {err}") from err
    app = create_application_from_config(
        {
            "Transport": {"CAN": {"can_id_master": ids.xcp_cro, "can_id_slave": ids.xcp_dto}},
            "General": {"disable_error_handling": True},
        },
        log_level=logging.WARNING,
    )
    app.transport.layer = "CAN"
    app.transport.timeout = timeout_s
    x = Master("can", config=app, transport_layer_interface=bus)
    x.__enter__()  # type: ignore[no-untyped-call]  # starts the transport, not CONNECT
    try:
        try:
            x.connect()
        except Exception as err:  # pyxcp's timeout or negative response
            raise _refused(err, "CONNECT") from err
        yield x
        try:
            x.disconnect()
        except Exception as err:
            raise _refused(err, "DISCONNECT") from err
    finally:
        x.close()


def read(master: Any, var: Variable) -> float:
    """The value of ``var`` now (SHORT_UPLOAD)."""
    try:
        data = bytes(master.shortUpload(var.asam_type.size, var.address))
    except Exception as err:
        raise _refused(err, f"SHORT_UPLOAD {var.name}") from err
    return var.asam_type.unpack(data)


def write(master: Any, var: Variable, value: float) -> None:
    """Write ``value`` to a characteristic (SET_MTA + DOWNLOAD); the ECU checks the range."""
    if not var.writable:
        raise ConfigError(f"{var.name} is a measurement (read-only)")
    try:
        data = var.asam_type.pack(value if var.asam_type is AsamType.FLOAT32_IEEE else int(value))
    except (struct.error, ValueError, OverflowError) as err:
        raise ConfigError(f"{var.name} = {value!r}: not a {var.asam_type.name}: {err}") from err
    try:
        master.setMta(var.address)
        master.download(data)
    except Exception as err:
        raise _refused(err, f"DOWNLOAD {var.name} = {value:g}") from err
