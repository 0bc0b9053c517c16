"""The one way a TOML document is checked: msgspec types, problems as ``(key, message)``.

Every TOML file of the project (vehicle, scenario, fault tables, bring-your-own-DBC mapping)
is converted by :func:`msgspec.convert` (``strict=True``) to a typed schema (dataclasses or
:class:`msgspec.Struct` types with ``forbid_unknown_fields``); :func:`convert` turns msgspec's
error into one :class:`SchemaError` whose ``key`` is the dotted path of the offending key
(``"engine.fuel_map_file"``, ``"profile.gear[1]"``) and whose ``message`` has the same form
for every file kind:

- unknown key: ``unknown key; did you mean scale? (allowed: message, signal, scale)``
- missing key: ``missing, expected number``
- wrong type: ``expected integer, got 2.5``
- bad value (:func:`check_range`, :func:`check_length` and the rules across keys, checked
  after the types): ``2.0 outside 0.05..0.25 m``, ``has 2 values, expected 3``

Type names are TOML's (string, integer, number, boolean, array, table). Each layer wraps the
error in its own class, prefixed with the file name, reading ``FILE: KEY: MESSAGE``
(:class:`plant.errors.VehicleFileError`, ``hil.env.scenarios.ScenarioError``,
``hil.faults.specs.FaultSpecError``, the findings of ``dbc.mapped.format``). ``plant/schema.py``
and ``dbc/schema.py`` are the same file (the contract layer does not import ``plant``); a test
keeps them equal.
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar, overload

import msgspec
import msgspec.inspect as mi

__all__ = [
    "Range",
    "SchemaError",
    "check_length",
    "check_range",
    "check_ranges",
    "convert",
    "join",
    "type_name",
]

T = TypeVar("T")

_AT = re.compile(r"^(?P<what>.*?)(?: - at `\$(?P<path>[^`]*)`)?$", re.S)
_SEGMENT = re.compile(r"\.([^.\[]+)|\[(\d+|\.\.\.)\]")
_FIELD = re.compile(r"^Object (?P<how>missing required|contains unknown) field `(?P<name>[^`]*)`$")
_LENGTH = re.compile(r"^Expected `array` of length (?P<want>\d+), got (?P<got>\d+)$")


class SchemaError(ValueError):
    """One problem in a TOML document.

    Parameters
    ----------
    key:
        Dotted path of the key (``"clutch.outer_radius_m"``, ``"gear[1]"``); ``""`` for the
        document itself.
    message:
        What is wrong, in the forms of the module docstring.
    """

    def __init__(self, key: str, message: str) -> None:
        super().__init__(key, message)
        self.key, self.message = key, message

    def __str__(self) -> str:
        return f"{self.key}: {self.message}" if self.key else self.message


def join(base: str, key: str | int) -> str:
    """``base`` extended by a table key (``a.b``) or an array index (``a[0]``)."""
    if isinstance(key, int):
        return f"{base}[{key}]"
    return f"{base}.{key}" if base else key


@overload
def convert(data: Any, type_: type[T], *, at: str = "") -> T: ...
@overload
def convert(data: Any, type_: Any, *, at: str = "") -> Any: ...
def convert(data: Any, type_: Any, *, at: str = "") -> Any:
    """``data`` (a parsed TOML value) as an instance of ``type_``, or :class:`SchemaError`.

    ``at`` is the path of ``data`` inside its document (prefixed to the error's key).
    """
    try:
        return msgspec.convert(data, type_, strict=True)
    except msgspec.ValidationError as err:
        raise _problem(str(err), data, type_, at) from None


@dataclass(frozen=True)
class Range:
    """Allowed values of a numeric key (each entry of an array of numbers) and, for an array,
    its entry count ``min_len..max_len`` (``None``: unbounded)."""

    lo: float
    hi: float
    unit: str = ""
    min_len: int = 1
    max_len: int | None = None


def check_range(key: str, value: Any, lo: float, hi: float, unit: str = "") -> None:
    """Raise :class:`SchemaError` unless ``value`` (a number, or each number of a sequence,
    keyed ``key[i]``) is finite and within ``lo..hi``."""
    if isinstance(value, Sequence) and not isinstance(value, str):
        for k, v in enumerate(value):
            check_range(join(key, k), v, lo, hi, unit)
        return
    if not math.isfinite(value):
        raise SchemaError(key, f"{value!r} is not a finite number")
    if not lo <= value <= hi:
        raise SchemaError(key, f"{value!r} outside {lo:g}..{hi:g}{' ' + unit if unit else ''}")


def check_length(
    key: str, value: Sequence[Any], lo: int, hi: int | None = None, why: str = ""
) -> None:
    """Raise :class:`SchemaError` unless ``lo <= len(value) <= hi`` (``hi=None``: no bound)."""
    if lo <= len(value) and (hi is None or len(value) <= hi):
        return
    want = f"{lo}" if lo == hi else f"at least {lo}" if hi is None else f"{lo}..{hi}"
    raise SchemaError(key, f"has {len(value)} values, expected {want}{why}")


def check_ranges(at: str, values: Mapping[str, Any], ranges: Mapping[str, Range]) -> None:
    """Every number of a converted table finite, every key of ``ranges`` within its range.

    ``values``: field name -> value (``msgspec.structs.asdict`` of a converted table); keys
    are reported as ``at.key`` / ``at.key[i]``.
    """
    for key, value in values.items():
        where = join(at, key)
        r = ranges.get(key)
        numbers = _is_number(value) or (
            isinstance(value, (tuple, list)) and all(_is_number(v) for v in value)
        )
        if r is not None and isinstance(value, (tuple, list)):
            check_length(where, value, r.min_len, r.max_len)
        if r is not None and numbers:
            check_range(where, value, r.lo, r.hi, r.unit)
        elif numbers:
            check_range(where, value, -math.inf, math.inf)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


# ------------------------------------------------------------------ msgspec's error, in TOML words
def _problem(text: str, data: Any, type_: Any, at: str) -> SchemaError:
    m = _AT.match(text)
    what, path = (m["what"], m["path"] or "") if m else (text, "")
    keys: list[str | int] = [
        name if name else (int(i) if i.isdigit() else "...") for name, i in _SEGMENT.findall(path)
    ]
    info, value = _walk(mi.type_info(type_), data, keys)
    info = _variant(info, value)
    key = at
    for k in keys:
        key = join(key, k) if k != "..." else f"{key}[...]"
    if f := _FIELD.match(what):
        name = f["name"]
        if f["how"] == "missing required":
            return SchemaError(
                join(key, name), f"missing, expected {type_name(_field(info, name))}"
            )
        allowed = _field_names(info)
        near = difflib.get_close_matches(name, allowed, n=2, cutoff=0.6)
        hint = f"; did you mean {' or '.join(near)}?" if near else ""
        return SchemaError(join(key, name), f"unknown key{hint} (allowed: {', '.join(allowed)})")
    if n := _LENGTH.match(what):
        return SchemaError(key, f"has {n['got']} values, expected {n['want']}")
    if what.startswith(("Expected `", "Invalid")):
        return SchemaError(key, f"expected {type_name(info)}, got {_show(value)}")
    return SchemaError(key, what[:1].lower() + what[1:])


def _variant(info: Any, value: Any) -> Any:
    """The tagged struct a table selects in a union of tagged structs (else ``info``)."""
    if isinstance(info, mi.UnionType) and isinstance(value, Mapping):
        for t in info.types:
            if isinstance(t, mi.StructType) and t.tag_field and value.get(t.tag_field) == t.tag:
                return t
    return info


def _walk(info: Any, value: Any, keys: Iterable[str | int]) -> tuple[Any, Any]:
    """Type info and document value at ``keys`` below ``(info, value)``."""
    for k in keys:
        info = _variant(_without_none(info), value)
        found = (isinstance(value, Mapping) and k in value) or (
            isinstance(value, list) and isinstance(k, int) and k < len(value)
        )
        value = value[k] if found else None
        info = _field(info, k) if isinstance(k, str) and k != "..." else _item(info)
    return _without_none(info), value


def _without_none(info: Any) -> Any:
    if isinstance(info, mi.UnionType):
        types = tuple(t for t in info.types if not isinstance(t, mi.NoneType))
        return types[0] if len(types) == 1 else mi.UnionType(types)
    return info


def _tagged(info: Any) -> list[mi.StructType]:
    if isinstance(info, mi.UnionType):
        return [t for t in info.types if isinstance(t, mi.StructType) and t.tag_field]
    return []


def _field(info: Any, name: str) -> Any:
    info = _without_none(info)
    tagged = _tagged(info)
    if tagged and name == tagged[0].tag_field:
        return mi.LiteralType(tuple(t.tag for t in tagged))
    if isinstance(info, (mi.StructType, mi.DataclassType)):
        if isinstance(info, mi.StructType) and info.tag_field and name == info.tag_field:
            return mi.LiteralType((info.tag,))
        for f in info.fields:
            if f.encode_name == name:
                return f.type
    if isinstance(info, mi.DictType):
        return info.value_type
    return mi.AnyType()


def _field_names(info: Any) -> list[str]:
    tagged = _tagged(info)
    if tagged:
        return [str(tagged[0].tag_field)]
    tag = getattr(info, "tag_field", None)
    return ([tag] if tag else []) + [f.encode_name for f in getattr(info, "fields", ())]


def _item(info: Any) -> Any:
    info = _without_none(info)
    if isinstance(info, (mi.ListType, mi.VarTupleType, mi.SetType, mi.FrozenSetType)):
        return info.item_type
    if isinstance(info, mi.TupleType):
        return info.item_types[0] if info.item_types else mi.AnyType()
    if isinstance(info, mi.DictType):
        return info.value_type
    return mi.AnyType()


_SCALAR = {
    mi.FloatType: "number",
    mi.IntType: "integer",
    mi.BoolType: "boolean",
    mi.StrType: "string",
    mi.AnyType: "any value",
}


def type_name(info: Any, plural: bool = False) -> str:
    """TOML's words for a type: ``number``, ``array of integers``, ``one of 'a', 'b'``..."""
    info = _without_none(info if isinstance(info, mi.Type) else mi.type_info(info))
    s = "s" if plural else ""
    for cls, name in _SCALAR.items():
        if isinstance(info, cls):
            return name + s if name != "any value" else name
    if isinstance(info, (mi.ListType, mi.VarTupleType, mi.SetType, mi.FrozenSetType)):
        return f"array{s} of {type_name(info.item_type, plural=True)}"
    if isinstance(info, mi.TupleType):
        items = {type_name(t, plural=True) for t in info.item_types}
        each = items.pop() if len(items) == 1 else "values"
        return f"array{s} of {len(info.item_types)} {each}"
    if isinstance(info, mi.LiteralType):
        return "one of " + ", ".join(repr(v) for v in info.values)
    if isinstance(info, mi.EnumType):
        return "one of " + ", ".join(repr(m.value) for m in info.cls)
    if isinstance(info, mi.UnionType) and not _tagged(info):
        return " or ".join(type_name(t, plural) for t in info.types)
    return "table" + s


def _show(value: Any) -> str:
    """A document value as written in TOML (shortened)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, Mapping):
        return "a table"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
