"""The bench's XCP master: pyxcp on any python-can bus, names from the ECU's own tables.

``read`` and ``write`` look a name up in the calibration page
(:data:`ecu_sim.calibration.CALIBRATION`) or the measurement RAM
(:data:`ecu_sim.measurements.MEASUREMENTS`), the same tables ``hil a2l`` writes, or in any
ECU's A2L (:func:`load_a2l`, parsed by pya2l: address, type, byte order, LINEAR conversion,
XCP on CAN IDs), and move its bytes with SHORT_UPLOAD / SET_MTA + DOWNLOAD. ``NAME[i]`` is
one element of an array.
"""

from __future__ import annotations

import logging
import re
import struct
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from dbc.services import SERVICE_IDS, ServiceIds
from ecu_sim.calibration import CALIBRATION
from ecu_sim.measurements import MEASUREMENTS
from hil.errors import BusError, ConfigError, HilError

__all__ = ["Variable", "XcpRefused", "load_a2l", "lookup", "read", "write", "xcp_master"]


class XcpRefused(HilError):
    """The slave answered a command with a negative response."""


#: ASAM data types: struct code (size follows)
_STRUCT = {
    "UBYTE": "B",
    "SBYTE": "b",
    "UWORD": "H",
    "SWORD": "h",
    "ULONG": "I",
    "SLONG": "i",
    "A_UINT64": "Q",
    "A_INT64": "q",
    "FLOAT32_IEEE": "f",
    "FLOAT64_IEEE": "d",
}


@dataclass(frozen=True)
class Variable:
    """One addressable value: name, address, type, unit, limits, writable.

    ``phys = factor * raw + offset`` (an A2L LINEAR conversion; identity otherwise);
    ``big_endian`` for an ECU with BYTE_ORDER MSB_FIRST.
    """

    name: str
    address: int
    type_name: str
    unit: str
    lower: float
    upper: float
    writable: bool
    is_bool: bool = False
    big_endian: bool = False
    factor: float = 1.0
    offset: float = 0.0

    @property
    def code(self) -> str:
        return (">" if self.big_endian else "<") + _STRUCT[self.type_name]

    @property
    def size(self) -> int:
        return struct.calcsize(self.code)

    @property
    def is_float(self) -> bool:
        return self.type_name.startswith("FLOAT")


_INDEXED = re.compile(r"^(\w+)\[(\d+)\]$")


def lookup(name: str, table: dict[str, Any] | None = None) -> Variable:
    """The variable called ``name`` (``NAME[i]`` for an array element), or a ConfigError.

    ``table`` is an A2L's (:func:`load_a2l`); without it, the emulator's own tables.
    """
    m = _INDEXED.match(name)
    base, index = (m.group(1), int(m.group(2))) if m else (name, None)
    if table is not None:
        return _from_table(name, base, index, table)
    for p in CALIBRATION:
        if p.name == base:
            if p.count > 1 and index is None:
                raise ConfigError(f"{name}: an array of {p.count}; give {name}[0..{p.count - 1}]")
            k = index or 0
            if k >= p.count:
                raise ConfigError(f"{name}: index out of 0..{p.count - 1}")
            addr = p.address + k * p.asam_type.size
            return Variable(
                name, addr, p.asam_type.name, p.unit, p.lower, p.upper, True, is_bool=p.is_bool
            )
    for x in MEASUREMENTS:
        if x.name == base and index is None:
            return Variable(name, x.address, x.asam_type.name, x.unit, x.lower, x.upper, False)
    raise ConfigError(f"{name}: no such characteristic or measurement (see `hil a2l` for the list)")


def _from_table(name: str, base: str, index: int | None, table: dict[str, Any]) -> Variable:
    entry = table["vars"].get(base)
    if entry is None:
        raise ConfigError(f"{name}: not in {table['source']}")
    var: Variable = entry[0]
    count: int = entry[1]
    if count > 1 and index is None:
        raise ConfigError(f"{name}: an array of {count}; give {name}[0..{count - 1}]")
    if index is None:
        return var
    if index >= count or count == 1:
        raise ConfigError(f"{name}: index out of 0..{count - 1}")
    return replace(var, name=name, address=var.address + index * var.size)


def load_a2l(path: str) -> dict[str, Any]:
    """Characteristics, measurements and the XCP on CAN IDs of an A2L (parsed by pya2l).

    Returns ``{"source": path, "vars": {name: (Variable, count)}, "ids": ServiceIds | None}``.
    Conversions: IDENTICAL and LINEAR; any other is read and written raw (unit "raw").
    """
    try:
        from google.protobuf.json_format import MessageToDict
        from pya2l.parser import A2lError, A2lParser
    except ImportError as err:
        raise ConfigError(
            f"--a2l needs the a2l extra (pip install 'mhev-hil[a2l]'): {err}"
        ) from err
    try:
        data = Path(path).read_bytes()
    except OSError as err:
        raise ConfigError(f"--a2l {path}: {err.strerror or err}") from err
    try:
        with A2lParser() as parser:
            tree = parser.tree_from_a2l(data)
    except A2lError as err:
        raise ConfigError(f"--a2l {path}: not a valid A2L: {err}") from err
    if not tree.PROJECT.MODULE:
        raise ConfigError(f"--a2l {path}: no MODULE")
    mod = tree.PROJECT.MODULE[0]
    big = (not mod.MOD_COMMON.is_none) and mod.MOD_COMMON.BYTE_ORDER.ByteOrder in (
        "MSB_FIRST",
        "BIG_ENDIAN",
    )
    methods = {c.Name.Value: c for c in mod.COMPU_METHOD}
    layouts = {r.Name.Value: r.FNC_VALUES.DataType.Value for r in mod.RECORD_LAYOUT}

    def conversion(name: str) -> tuple[float, float, str]:
        cm = methods.get(name)
        if cm is None or cm.ConversionType == "IDENTICAL":
            return 1.0, 0.0, cm.Unit.Value if cm is not None else ""
        if cm.ConversionType == "LINEAR" and not cm.COEFFS_LINEAR.is_none:
            return cm.COEFFS_LINEAR.A.Value, cm.COEFFS_LINEAR.B.Value, cm.Unit.Value
        return 1.0, 0.0, "raw"

    out: dict[str, tuple[Variable, int]] = {}
    for c in mod.CHARACTERISTIC:
        t = layouts.get(c.Deposit.Value)
        if t not in _STRUCT or c.Type not in ("VALUE", "VAL_BLK"):
            continue  # curves, maps, strings: not by name here
        n = c.MATRIX_DIM.XDim.Value if not c.MATRIX_DIM.is_none else 1
        if not c.NUMBER.is_none:
            n = c.NUMBER.Number.Value
        a, b, unit = conversion(c.Conversion.Value)
        out[c.Name.Value] = (
            Variable(
                c.Name.Value,
                c.Address.Value,
                t,
                unit,
                c.LowerLimit.Value,
                c.UpperLimit.Value,
                c.READ_ONLY.is_none,
                big_endian=big,
                factor=a,
                offset=b,
            ),
            max(1, n),
        )
    for x in mod.MEASUREMENT:
        if x.ECU_ADDRESS.is_none or x.DataType.Value not in _STRUCT:
            continue
        a, b, unit = conversion(x.Conversion.Value)
        out[x.Name.Value] = (
            Variable(
                x.Name.Value,
                x.ECU_ADDRESS.Address.Value,
                x.DataType.Value,
                unit,
                x.LowerLimit.Value,
                x.UpperLimit.Value,
                False,
                big_endian=big,
                factor=a,
                offset=b,
            ),
            1,
        )
    ids = None
    for d in mod.IF_DATA:
        if d.Name.Value not in ("XCP", "XCPplus"):
            continue
        text = MessageToDict(d)
        can = _generic(text, "XCP_ON_CAN")
        if can is not None:
            vals = _values(can)
            if "CAN_ID_MASTER" in vals and "CAN_ID_SLAVE" in vals:
                master = int(vals[vals.index("CAN_ID_MASTER") + 1])
                slave = int(vals[vals.index("CAN_ID_SLAVE") + 1])
                ids = replace(SERVICE_IDS, xcp_cro=master, xcp_dto=slave)
    return {"source": path, "vars": out, "ids": ids}


def _generic(node: Any, name: str) -> Any:
    if isinstance(node, dict):
        if node.get("Name", {}).get("Value") == name:
            return node
        for v in node.values():
            if (got := _generic(v, name)) is not None:
                return got
    elif isinstance(node, list):
        for v in node:
            if (got := _generic(v, name)) is not None:
                return got
    return None


def _values(block: dict[str, Any]) -> list[Any]:
    out = []
    for e in block.get("Element", []):
        for kind in ("Long", "Identifier", "String", "Float"):
            if kind in e:
                out.append(e[kind].get("Value"))
    return out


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
    """The physical value of ``var`` now (SHORT_UPLOAD)."""
    try:
        data = bytes(master.shortUpload(var.size, var.address))
    except Exception as err:
        raise _refused(err, f"SHORT_UPLOAD {var.name}") from err
    raw: float = struct.unpack(var.code, data)[0]
    return var.factor * raw + var.offset


def write(master: Any, var: Variable, value: float) -> None:
    """Write a physical ``value`` to a characteristic (SET_MTA + DOWNLOAD, 6 bytes a frame);
    the ECU checks the range."""
    if not var.writable:
        raise ConfigError(f"{var.name} is a measurement (read-only)")
    raw = (value - var.offset) / var.factor if var.factor else value
    try:
        data = struct.pack(var.code, raw if var.is_float else round(raw))
    except (struct.error, ValueError, OverflowError) as err:
        raise ConfigError(f"{var.name} = {value!r}: not a {var.type_name}: {err}") from err
    try:
        master.setMta(var.address)
        for k in range(0, len(data), 6):  # MAX_CTO 8 on CAN: 6 data bytes per DOWNLOAD
            master.download(data[k : k + 6])
    except Exception as err:
        raise _refused(err, f"DOWNLOAD {var.name} = {value:g}") from err
