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
import re
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from importlib import resources
from typing import Any, Final, Literal, TypeVar, overload

import msgspec

from .. import schema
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

FORMAT_VERSION: Final = 1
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


# -- the file's schema: types by msgspec (dbc.schema), then the value rules ---------------
class _QuantityTable(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    message: str
    signal: str
    scale: float | None = None
    offset: float | None = None
    sign: int | None = None
    unit: str | None = None
    percent_of: float | None = None
    range: tuple[float, float] | None = None
    invert: bool | None = None
    values: dict[str, Any] | None = None  # MEMBER -> _RAW, each checked with its name


class _MessageTable(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    protection: Literal["none", "counter", "P01", "P02"] = "none"
    data_id: int | None = None
    data_id_mode: str = "BOTH"  # the E2E check names the supported ones
    data_id_list: tuple[int, ...] | None = None
    crc_byte: int | None = None
    crc_signal: str | None = None
    counter_bit: int | None = None
    counter_bits: int | None = None
    counter_signal: str | None = None
    counter_modulus: int | None = None
    constants: dict[str, Any] | None = None  # SIGNAL -> number, each checked with its name
    pages: tuple[int, ...] | None = None


class _BenchTable(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    dbc: str | None = None
    plant_nodes: tuple[str, ...] | None = None  # required; reported without losing the rest
    ecu_node: str | None = None
    not_mapped: tuple[str, ...] = ()


class _MappingFile(msgspec.Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    format: Literal[1] = FORMAT_VERSION
    bench: dict[str, Any] | None = None  # required; each table converted on its own
    messages: dict[str, Any] = {}
    quantities: dict[str, Any] = {}


_RAW = int | str | list[int | str]
"""An enum member's raw value(s): raw integers or names of the signal's value table."""

R = schema.Range
_QUANTITY_RANGES = {"sign": R(-1, 1)}
_MESSAGE_RANGES = {
    "data_id": R(0, 0xFFFF),
    "data_id_list": R(0, 255, min_len=16, max_len=16),
    "crc_byte": R(0, 63),
    "counter_bit": R(0, 511),
    "counter_bits": R(1, 16),
    "counter_modulus": R(2, 65536),
    "pages": R(0, math.inf),
}
_KEYS_OF_KIND = {
    FieldKind.FLOAT: ("scale", "offset", "sign", "unit", "percent_of", "range"),
    FieldKind.INT: ("scale", "offset", "sign", "unit", "percent_of", "range"),
    FieldKind.BOOL: ("invert",),
    FieldKind.ENUM: ("values",),
}
_T = TypeVar("_T")


class _Reader:
    """Converts the file's tables, recording every problem as a finding instead of raising."""

    def __init__(self) -> None:
        self.findings: list[Finding] = []

    def error(self, where: str, text: str) -> None:
        self.findings.append(Finding(Severity.ERROR, where, text))

    @overload
    def convert(self, data: Any, type_: type[_T], at: str) -> _T | None: ...
    @overload
    def convert(self, data: Any, type_: Any, at: str) -> Any: ...
    def convert(self, data: Any, type_: Any, at: str) -> Any:
        """``data`` as ``type_`` (:func:`dbc.schema.convert`), or None. A key with a problem
        becomes a finding and is left out, and the rest is tried again, so one table reports
        each of its bad keys; a required key missing ends the table."""
        dropped: set[str] = set()
        while True:
            try:
                return schema.convert(data, type_, at=at)
            except schema.SchemaError as err:
                name = re.split(r"[.\[]", err.key[len(at) + 1 :] if at else err.key, maxsplit=1)[0]
                if name in dropped:
                    return None  # a required key that had a problem: reported already
                self.error(err.key, err.message)
                if not isinstance(data, Mapping) or name not in data or name == "":
                    return None
                data = {k: v for k, v in data.items() if k != name}
                dropped.add(name)

    def ranges(self, at: str, values: dict[str, Any], ranges: Mapping[str, schema.Range]) -> None:
        """:func:`dbc.schema.check_ranges` key by key: a bad value is a finding and None."""
        for key, value in values.items():
            try:
                schema.check_ranges(at, {key: value}, ranges)
            except schema.SchemaError as err:
                self.error(err.key, err.message)
                values[key] = None


def _read_quantity(r: _Reader, q: QuantitySpec, raw: Any) -> QuantityMap | None:
    where = f"quantities.{q.name}"
    table = r.convert(raw, _QuantityTable, where)
    if table is None:
        return None
    t = msgspec.structs.asdict(table)
    allowed = _KEYS_OF_KIND[q.kind]
    for key in _KEYS_OF_KIND[FieldKind.FLOAT] + ("invert", "values"):
        if t[key] is not None and key not in allowed:
            r.error(
                schema.join(where, key),
                f"does not apply to a {q.kind.value} quantity (it takes {', '.join(allowed)})",
            )
            t[key] = None
    r.ranges(where, t, _QUANTITY_RANGES)
    scale, unit, percent_of, rng = t["scale"], t["unit"], t["percent_of"], t["range"]
    if t["sign"] == 0:
        r.error(schema.join(where, "sign"), "0 is neither 1 nor -1")
    if rng is not None and not rng[0] < rng[1]:
        r.error(schema.join(where, "range"), f"{list(rng)!r}: low must be below high")
        rng = None
    if scale is not None and scale == 0.0:
        r.error(schema.join(where, "scale"), "must not be 0")
        scale = None
    if percent_of is not None:
        if scale is not None:
            r.error(schema.join(where, "percent_of"), "give scale or percent_of, not both")
        elif percent_of <= 0:
            r.error(schema.join(where, "percent_of"), f"{percent_of!r} must be > 0")
        else:
            scale = 100.0 / percent_of
            if unit not in (None, "%"):
                r.error(schema.join(where, "unit"), f"percent_of means unit '%', not {unit!r}")
            unit = "%"
    values: list[tuple[str, tuple[int | str, ...]]] = []
    if q.kind is FieldKind.ENUM and t["values"] is None and "values" not in raw:
        r.error(
            schema.join(where, "values"),
            "missing, expected table (MEMBER = raw value or value-table name)",
        )
    for member, v in (t["values"] or {}).items():
        items = r.convert(v, _RAW, f"{where}.values.{member}")
        if items is not None:
            values.append((member, tuple(items) if isinstance(items, list) else (items,)))
    return QuantityMap(
        quantity=q,
        message=table.message,
        signal=table.signal,
        scale=1.0 if scale is None else scale,
        offset=0.0 if t["offset"] is None else t["offset"],
        sign=1 if t["sign"] in (None, 0) else int(t["sign"]),
        unit=unit,
        scale_given=scale is not None,
        range=rng,
        invert=bool(t["invert"]),
        values=tuple(values),
    )


def _read_message(r: _Reader, name: str, raw: Any) -> MessageOptions | None:
    where = f"messages.{name}"
    table = r.convert(raw, _MessageTable, where)
    if table is None:
        return None
    t = msgspec.structs.asdict(table)
    r.ranges(where, t, _MESSAGE_RANGES)
    constants: list[tuple[str, float]] = []
    for sig, v in (t["constants"] or {}).items():
        value = {sig: r.convert(v, float, f"{where}.constants.{sig}")}
        r.ranges(f"{where}.constants", value, {})  # finite
        if (number := value[sig]) is not None:
            constants.append((sig, number))
    return MessageOptions(
        name=name,
        protection=t["protection"],
        data_id=t["data_id"],
        data_id_mode=t["data_id_mode"],
        data_id_list=t["data_id_list"],
        crc_byte=t["crc_byte"],
        crc_signal=t["crc_signal"],
        counter_bit=t["counter_bit"],
        counter_bits=t["counter_bits"],
        counter_signal=t["counter_signal"],
        counter_modulus=t["counter_modulus"],
        constants=tuple(constants),
        pages=t["pages"],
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
        quantities, wrong types, missing keys, values out of range), each ``where`` the key's
        dotted path and ``text`` in the form of every TOML file of the project
        (:mod:`dbc.schema`). Checks against the DBC come later.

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
    top = r.convert(doc, _MappingFile, "")
    if "bench" not in doc:
        r.error("bench", "missing, expected table (dbc, plant_nodes, ecu_node)")
    raw_bench = top.bench if top is not None and top.bench is not None else {}
    bench = r.convert(raw_bench, _BenchTable, "bench") or _BenchTable()
    dbc_path = None
    if bench.dbc is not None:
        dbc_path = os.path.normpath(
            os.path.join(os.path.dirname(os.path.abspath(source)), bench.dbc)
        )
    if raw_bench and bench.plant_nodes is None and "plant_nodes" not in raw_bench:
        r.error(
            "bench.plant_nodes",
            "missing, expected array of strings (the DBC nodes the bench emulates)",
        )
    catalogue = quantity_catalogue()
    for k, name in enumerate(bench.not_mapped):
        if name not in catalogue:
            r.error(
                f"bench.not_mapped[{k}]",
                f"unknown quantity {name!r}{close_matches(name, catalogue)}",
            )
    quantities: list[QuantityMap] = []
    for name, table in (top.quantities if top else {}).items():
        spec = catalogue.get(name)
        if spec is None:
            r.error(
                f"quantities.{name}",
                f"unknown quantity{close_matches(name, catalogue)} (known: {', '.join(catalogue)})",
            )
            continue
        qmap = _read_quantity(r, spec, table)
        if qmap is not None:
            quantities.append(qmap)
    messages: dict[str, MessageOptions] = {}
    for name, table in (top.messages if top else {}).items():
        if (options := _read_message(r, name, table)) is not None:
            messages[name] = options
    spec_out = MappingSpec(
        source=source,
        dbc_path=dbc_path,
        plant_nodes=bench.plant_nodes or (),
        ecu_node=bench.ecu_node,
        not_mapped=frozenset(bench.not_mapped),
        quantities=tuple(quantities),
        messages=messages,
    )
    return spec_out, r.findings
