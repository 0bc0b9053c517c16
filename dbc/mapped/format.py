"""Bring-your-own DBC: a mapping file binds the bench's quantities to a user's CAN matrix.

A real motor controller speaks its supplier's CAN matrix. The mapping file (TOML) says, for
every plant-side quantity the bench produces (engine speed, clutch position, gear, battery
state, ...) and for the torque command it receives, which message and signal of the user's
DBC carries it and how::

    value_signal = sign * (quantity * scale + offset)

``value_signal`` is the signal's physical value in its DBC unit (the DBC's own factor and
offset then give the raw bits); enums map the bench's members to raw values or to names of
the signal's value table; flags may be inverted. Counters and CRCs are configured per message
(AUTOSAR E2E profile 1 or 2 at any byte, a plain alive counter, or nothing).

This module reads the file into a :class:`MappingSpec`, collecting every structural problem
as a :class:`dbc.check.Finding`; the quantities it may bind are
:func:`dbc.mapped.quantities.quantity_catalogue`. :mod:`dbc.mapped.check` checks the spec
against the DBC and resolves it for :mod:`dbc.mapped.codec`. File format:
``dbc/examples/acme_edrive.toml``.
"""

from __future__ import annotations

import difflib
import math
import os
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from importlib import resources
from typing import Any

from ..check import Finding, Severity
from ..errors import ContractError
from ..records import FieldKind
from .quantities import QuantitySpec, quantity_catalogue

__all__ = [
    "FORMAT_VERSION",
    "PROTECTIONS",
    "UNIT_CONVERSIONS",
    "MappingError",
    "MappingSpec",
    "MessageOptions",
    "QuantityMap",
    "close_matches",
    "example_paths",
    "parse_mapping",
]

FORMAT_VERSION = 1
"""The mapping file format this module reads (top-level key ``format``)."""
PROTECTIONS = ("none", "counter", "P01", "P02")
"""Values of a message's ``protection`` key."""

UNIT_CONVERSIONS: dict[tuple[str, str], float] = {
    ("rpm", "rad/s"): math.pi / 30.0,
    ("rpm", "1/min"): 1.0,
    ("rpm", "rps"): 1.0 / 60.0,
    ("km/h", "m/s"): 1.0 / 3.6,
    ("km/h", "kph"): 1.0,
    ("km/h", "mph"): 1.0 / 1.609344,
    ("kW", "W"): 1000.0,
    ("V", "mV"): 1000.0,
    ("A", "mA"): 1000.0,
    ("%", "1"): 0.01,
}
"""Built-in ``scale`` for ``unit = "..."``: (quantity unit, signal unit) -> factor."""


def example_paths() -> tuple[str, str]:
    """The shipped example: ``(mapping TOML, DBC)`` paths (``dbc/examples/acme_edrive.*``)."""
    folder = resources.files("dbc").joinpath("examples")
    return str(folder.joinpath("acme_edrive.toml")), str(folder.joinpath("acme_edrive.dbc"))


class MappingError(ContractError):
    """A mapping file that cannot be read or does not fit its DBC."""


def close_matches(word: str, choices: Iterable[str]) -> str:
    """``"; did you mean X?"`` for the nearest of `choices`, or ``""``."""
    near = difflib.get_close_matches(word, list(choices), n=2, cutoff=0.6)
    return f"; did you mean {' or '.join(near)}?" if near else ""


# -- the file -------------------------------------------------------------------------
@dataclass(frozen=True)
class QuantityMap:
    """One ``[quantities.NAME]`` entry as written (checked against the DBC later)."""

    quantity: QuantitySpec
    message: str
    signal: str
    scale: float = 1.0
    offset: float = 0.0
    sign: int = 1
    unit: str | None = None
    """Unit the user declares for the signal (compared with the DBC's)."""
    scale_given: bool = False
    """``scale`` (or ``percent_of``) was written, so ``unit`` does not pick a conversion."""
    range: tuple[float, float] | None = None
    """Physical range the bench needs, in the quantity's unit (default: the contract's)."""
    invert: bool = False
    values: tuple[tuple[str, tuple[int | str, ...]], ...] = ()
    """Enum member name -> raw values or value-table names (first one is sent)."""

    @property
    def where(self) -> str:
        return f"quantities.{self.quantity.name}"

    def to_signal(self, q: float) -> float:
        """Signal physical value of quantity value `q`: ``sign * (q * scale + offset)``."""
        return self.sign * (q * self.scale + self.offset)

    def to_quantity(self, v: float) -> float:
        """Inverse of :meth:`to_signal`: ``(sign * v - offset) / scale``."""
        return (self.sign * v - self.offset) / self.scale

    @property
    def needed_range(self) -> tuple[float, float]:
        return (
            self.range if self.range is not None else (self.quantity.minimum, self.quantity.maximum)
        )


@dataclass(frozen=True)
class MessageOptions:
    """One ``[messages.NAME]`` entry: protection and fixed signals."""

    name: str
    protection: str = "none"
    data_id: int | None = None
    data_id_mode: str = "BOTH"
    data_id_list: tuple[int, ...] | None = None
    crc_byte: int | None = None
    crc_signal: str | None = None
    counter_bit: int | None = None
    counter_bits: int | None = None
    counter_signal: str | None = None
    counter_modulus: int | None = None
    constants: tuple[tuple[str, float], ...] = ()
    pages: tuple[int, ...] | None = None

    @property
    def where(self) -> str:
        return f"messages.{self.name}"


@dataclass(frozen=True, eq=False)
class MappingSpec:
    """A mapping file as read; see :func:`dbc.mapped.check.check_mapping` for the check."""

    source: str
    dbc_path: str | None
    """``[bench] dbc`` resolved against the file's directory, or None."""
    plant_nodes: tuple[str, ...]
    ecu_node: str | None
    not_mapped: frozenset[str]
    quantities: tuple[QuantityMap, ...]
    messages: Mapping[str, MessageOptions]


_QUANTITY_KEYS = (
    "message",
    "signal",
    "scale",
    "offset",
    "sign",
    "unit",
    "percent_of",
    "range",
    "invert",
    "values",
)
_MESSAGE_KEYS = (
    "protection",
    "data_id",
    "data_id_mode",
    "data_id_list",
    "crc_byte",
    "crc_signal",
    "counter_bit",
    "counter_bits",
    "counter_signal",
    "counter_modulus",
    "constants",
    "pages",
)
_BENCH_KEYS = ("dbc", "plant_nodes", "ecu_node", "not_mapped")


class _Reader:
    """Typed access to TOML tables that records problems instead of raising."""

    def __init__(self) -> None:
        self.findings: list[Finding] = []

    def error(self, where: str, text: str) -> None:
        self.findings.append(Finding(Severity.ERROR, where, text))

    def keys(self, where: str, table: Mapping[str, Any], known: tuple[str, ...]) -> None:
        for key in table:
            if key not in known:
                self.error(
                    where,
                    f"unknown key {key!r}{close_matches(key, known)} (known: {', '.join(known)})",
                )

    def get(
        self,
        where: str,
        table: Mapping[str, Any],
        key: str,
        kind: type | tuple[type, ...],
        what: str,
    ) -> Any:
        if key not in table:
            return None
        value = table[key]
        kinds = kind if isinstance(kind, tuple) else (kind,)
        if isinstance(value, bool) and bool not in kinds:
            value = None
        if value is None or not isinstance(value, kinds):
            self.error(where, f"{key} must be {what}, is {table[key]!r}")
            return None
        return value

    def number(self, where: str, table: Mapping[str, Any], key: str) -> float | None:
        v = self.get(where, table, key, (int, float), "a number")
        if v is not None and not math.isfinite(v):
            self.error(where, f"{key} must be finite, is {v!r}")
            return None
        return None if v is None else float(v)

    def integer(
        self, where: str, table: Mapping[str, Any], key: str, lo: int, hi: int
    ) -> int | None:
        v = self.get(where, table, key, int, f"an integer {lo}..{hi}")
        if v is not None and not lo <= v <= hi:
            self.error(where, f"{key} must be {lo}..{hi}, is {v}")
            return None
        return v  # type: ignore[no-any-return]

    def strings(self, where: str, table: Mapping[str, Any], key: str) -> tuple[str, ...] | None:
        v = self.get(where, table, key, list, "a list of names")
        if v is None:
            return None
        if not all(isinstance(s, str) for s in v):
            self.error(where, f"{key} must be a list of names, is {v!r}")
            return None
        return tuple(v)


def _read_quantity(r: _Reader, q: QuantitySpec, table: Mapping[str, Any]) -> QuantityMap | None:
    where = f"quantities.{q.name}"
    r.keys(where, table, _QUANTITY_KEYS)
    message = r.get(where, table, "message", str, "a message name")
    signal = r.get(where, table, "signal", str, "a signal name")
    for key, name in (("message", message), ("signal", signal)):
        if name is None and key not in table:
            r.error(where, f"{key} is missing")
    numeric = q.kind in (FieldKind.FLOAT, FieldKind.INT)
    allowed = {
        FieldKind.FLOAT: ("scale", "offset", "sign", "unit", "percent_of", "range"),
        FieldKind.INT: ("scale", "offset", "sign", "unit", "percent_of", "range"),
        FieldKind.BOOL: ("invert",),
        FieldKind.ENUM: ("values",),
    }[q.kind]
    for key in _QUANTITY_KEYS[2:]:
        if key in table and key not in allowed:
            r.error(
                where,
                f"{key} does not apply to a {q.kind.value} quantity "
                f"(it takes {', '.join(allowed)})",
            )
    scale = r.number(where, table, "scale") if numeric else None
    offset = r.number(where, table, "offset") if numeric else None
    sign = r.integer(where, table, "sign", -1, 1) if numeric else None
    if sign == 0:
        r.error(where, "sign must be 1 or -1, is 0")
    unit = r.get(where, table, "unit", str, "a unit string") if numeric else None
    percent_of = r.number(where, table, "percent_of") if numeric else None
    rng = None
    if numeric and "range" in table:
        raw = table["range"]
        if (
            isinstance(raw, list)
            and len(raw) == 2
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in raw)
            and raw[0] < raw[1]
        ):
            rng = (float(raw[0]), float(raw[1]))
        else:
            r.error(where, f"range must be [low, high] with low < high, is {raw!r}")
    if scale is not None and scale == 0.0:
        r.error(where, "scale must not be 0")
        scale = None
    if percent_of is not None:
        if scale is not None:
            r.error(where, "give scale or percent_of, not both")
        elif percent_of <= 0:
            r.error(where, f"percent_of must be > 0, is {percent_of:g}")
        else:
            scale = 100.0 / percent_of
            if unit not in (None, "%"):
                r.error(where, f"percent_of means unit '%', not {unit!r}")
            unit = "%"
    invert = (
        bool(r.get(where, table, "invert", bool, "true or false"))
        if q.kind is FieldKind.BOOL
        else False
    )
    values: list[tuple[str, tuple[int | str, ...]]] = []
    if q.kind is FieldKind.ENUM:
        raw_values = r.get(where, table, "values", dict, "a table MEMBER = raw value or name")
        if raw_values is None and "values" not in table:
            r.error(where, "values is missing (a table MEMBER = raw value or value-table name)")
        for member, v in (raw_values or {}).items():
            items = v if isinstance(v, list) else [v]
            if not items or not all(
                isinstance(x, (int, str)) and not isinstance(x, bool) for x in items
            ):
                r.error(
                    where,
                    f"values.{member} must be a raw integer, a value-table name "
                    f"or a list of them, is {v!r}",
                )
                continue
            values.append((member, tuple(items)))
    if message is None or signal is None:
        return None
    return QuantityMap(
        quantity=q,
        message=message,
        signal=signal,
        scale=1.0 if scale is None else scale,
        offset=0.0 if offset is None else offset,
        sign=1 if sign in (None, 0) else int(sign),
        unit=unit,
        scale_given=scale is not None,
        range=rng,
        invert=invert,
        values=tuple(values),
    )


def _read_message(r: _Reader, name: str, table: Mapping[str, Any]) -> MessageOptions:
    where = f"messages.{name}"
    r.keys(where, table, _MESSAGE_KEYS)
    protection = r.get(where, table, "protection", str, f"one of {PROTECTIONS}") or "none"
    if protection not in PROTECTIONS:
        r.error(where, f"protection must be one of {', '.join(PROTECTIONS)}, is {protection!r}")
        protection = "none"
    data_id_list = None
    if "data_id_list" in table:
        v = table["data_id_list"]
        if (
            isinstance(v, list)
            and len(v) == 16
            and all(isinstance(x, int) and not isinstance(x, bool) and 0 <= x <= 255 for x in v)
        ):
            data_id_list = tuple(v)
        else:
            r.error(where, f"data_id_list must be 16 integers 0..255, is {v!r}")
    constants: list[tuple[str, float]] = []
    raw_constants = r.get(where, table, "constants", dict, "a table SIGNAL = value") or {}
    for sig, v in raw_constants.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            r.error(where, f"constants.{sig} must be a number, is {v!r}")
        else:
            constants.append((sig, float(v)))
    pages = None
    if "pages" in table:
        v = table["pages"]
        if (
            isinstance(v, list)
            and v
            and all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in v)
        ):
            pages = tuple(v)
        else:
            r.error(where, f"pages must be a non-empty list of multiplexer values, is {v!r}")
    return MessageOptions(
        name=name,
        protection=protection,
        data_id=r.integer(where, table, "data_id", 0, 0xFFFF),
        data_id_mode=r.get(where, table, "data_id_mode", str, "BOTH, ALT or LOW") or "BOTH",
        data_id_list=data_id_list,
        crc_byte=r.integer(where, table, "crc_byte", 0, 63),
        crc_signal=r.get(where, table, "crc_signal", str, "a signal name"),
        counter_bit=r.integer(where, table, "counter_bit", 0, 511),
        counter_bits=r.integer(where, table, "counter_bits", 1, 16),
        counter_signal=r.get(where, table, "counter_signal", str, "a signal name"),
        counter_modulus=r.integer(where, table, "counter_modulus", 2, 65536),
        constants=tuple(constants),
        pages=pages,
    )


def parse_mapping(path: str | os.PathLike[str]) -> tuple[MappingSpec, list[Finding]]:
    """Read a mapping file; structural problems become findings, not exceptions.

    Parameters
    ----------
    path : str or os.PathLike
        The TOML mapping file.

    Returns
    -------
    tuple of (MappingSpec, list of Finding)
        What could be read, and every problem found in the file itself (unknown keys and
        quantities, wrong types, missing keys). Checks against the DBC come later.

    Raises
    ------
    MappingError
        If the file is missing or is not valid TOML.
    """
    source = os.fspath(path)
    try:
        with open(source, "rb") as fh:
            doc = tomllib.load(fh)
    except FileNotFoundError:
        raise MappingError(f"{source}: no such mapping file") from None
    except OSError as err:
        raise MappingError(f"{source}: cannot read: {err.strerror}") from err
    except tomllib.TOMLDecodeError as err:
        raise MappingError(f"{source}: not valid TOML: {err}") from err
    r = _Reader()
    r.keys("<file>", doc, ("format", "bench", "messages", "quantities"))
    fmt = doc.get("format", FORMAT_VERSION)
    if fmt != FORMAT_VERSION:
        r.error("<file>", f"format must be {FORMAT_VERSION}, is {fmt!r}")
    bench = r.get("bench", doc, "bench", dict, "a table") or {}
    if "bench" not in doc:
        r.error("bench", "the [bench] table is missing (dbc, plant_nodes, ecu_node)")
    r.keys("bench", bench, _BENCH_KEYS)
    dbc_name = r.get("bench", bench, "dbc", str, "a file name")
    dbc_path = None
    if dbc_name is not None:
        dbc_path = os.path.normpath(
            os.path.join(os.path.dirname(os.path.abspath(source)), dbc_name)
        )
    plant_nodes = r.strings("bench", bench, "plant_nodes")
    if plant_nodes is None and "plant_nodes" not in bench:
        r.error("bench", "plant_nodes is missing (the DBC nodes the bench emulates)")
    ecu_node = r.get("bench", bench, "ecu_node", str, "a node name")
    catalogue = quantity_catalogue()
    not_mapped = r.strings("bench", bench, "not_mapped") or ()
    for name in not_mapped:
        if name not in catalogue:
            r.error(
                "bench", f"not_mapped: unknown quantity {name!r}{close_matches(name, catalogue)}"
            )
    quantities: list[QuantityMap] = []
    for name, table in (r.get("quantities", doc, "quantities", dict, "a table") or {}).items():
        spec = catalogue.get(name)
        if spec is None:
            r.error(
                f"quantities.{name}",
                f"unknown quantity{close_matches(name, catalogue)} (known: {', '.join(catalogue)})",
            )
            continue
        if not isinstance(table, dict):
            r.error(f"quantities.{name}", "must be a table (message = ..., signal = ...)")
            continue
        qmap = _read_quantity(r, spec, table)
        if qmap is not None:
            quantities.append(qmap)
    messages: dict[str, MessageOptions] = {}
    for name, table in (r.get("messages", doc, "messages", dict, "a table") or {}).items():
        if not isinstance(table, dict):
            r.error(f"messages.{name}", "must be a table (protection = ..., ...)")
            continue
        messages[name] = _read_message(r, name, table)
    spec_out = MappingSpec(
        source=source,
        dbc_path=dbc_path,
        plant_nodes=plant_nodes or (),
        ecu_node=ecu_node,
        not_mapped=frozenset(not_mapped),
        quantities=tuple(quantities),
        messages=messages,
    )
    return spec_out, r.findings
