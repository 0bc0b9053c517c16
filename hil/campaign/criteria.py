"""Pass/fail criteria on a run's summary: a small declarative language, checked at load time.

A criterion is a TOML table, never code::

    [[criterion]]
    name = "fill"                       # unique
    metric = "shifts[].fill_ratio"      # a path into the summary JSON (whitelisted)
    op = ">="                           # <  <=  >  >=  ==  !=  in
    value = 0.8                         # a number (a string / bool for == and !=, a list for in)
    reduce = "all"                      # all (default) | any | min | max | mean | sum | count
    minus = "faults[].start_s"          # optional: metric - minus, element by element
    if_empty = "fail"                   # fail (default) | pass: when the path holds no value

A metric path is a chain of field names joined by dots; ``name[]`` takes every element of a
list, ``name[N]`` one element. The names come from the typed summary itself
(:class:`hil.run.results.RunSummary`, :class:`hil.restbus.metrics.ShiftMetrics`,
:class:`hil.run.results.FaultOutcome`, :class:`hil.run.results.FrameCounts`), plus
``derived.watchdog_trips_outside_faults`` (watchdog trips not within a fault's window or
:data:`TRIP_GRACE_S` after its end). Wall-clock fields are not metrics (they differ run to run).

``reduce = "all"`` passes when every value passes; the value reported is the worst one (the
smallest margin to the bound). ``any`` passes when one does (the best one is reported); the
aggregates compare one number. A missing value (``null``, e.g. a fault never detected) fails.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from typing import Any

from hil.errors import ConfigError
from hil.restbus.metrics import ShiftMetrics
from hil.run.results import FaultOutcome, FrameCounts, RunSummary

__all__ = [
    "OPS",
    "REDUCERS",
    "TRIP_GRACE_S",
    "Criterion",
    "CriterionResult",
    "derived_metrics",
    "evaluate",
    "metric_values",
    "parse_criterion",
    "parse_path",
]

OPS = ("<", "<=", ">", ">=", "==", "!=", "in")
REDUCERS = ("all", "any", "min", "max", "mean", "sum", "count")
#: a watchdog trip this long after a fault's end still counts as the fault's
TRIP_GRACE_S = 1.0

#: summary fields that depend on the machine, not on the simulation
WALL_FIELDS = ("wall_time_s", "plant_cpu_share", "timing", "realtime")

_SEGMENT = re.compile(r"^(?P<name>[A-Za-z_][A-Za-z0-9_]*)(?P<index>\[(?P<n>[0-9]*)\])?$")
_LISTS = {"shifts", "faults", "watchdog_trips_s"}


def _names(cls: type) -> tuple[str, ...]:
    return tuple(f.name for f in fields(cls) if f.name != "extra")


#: the grammar's whitelist: what may follow each container (None: a free key, e.g. a message)
_SCHEMA: dict[str, Any] = {
    **{n: "scalar" for n in _names(RunSummary) if n not in WALL_FIELDS},
    "shifts": {n: "scalar" for n in _names(ShiftMetrics)},
    "faults": {n: "scalar" for n in _names(FaultOutcome)},
    "watchdog_trips_s": "scalar",
    "frames": {n: None for n in _names(FrameCounts)},
    "derived": {"watchdog_trips_outside_faults": "scalar"},
}


@dataclass(frozen=True)
class Segment:
    name: str
    each: bool = False  # name[]
    index: int | None = None  # name[N]


def parse_path(text: str, where: str) -> tuple[Segment, ...]:
    """A metric path checked against the summary's fields.

    Raises
    ------
    ConfigError
        One line naming ``where``, the path and what is wrong.
    """
    if not isinstance(text, str) or not text:
        raise ConfigError(f"{where}: metric must be a path such as shifts[].fill_ratio")
    segs: list[Segment] = []
    node: Any = _SCHEMA
    for part in text.split("."):
        m = _SEGMENT.match(part)
        if m is None:
            raise ConfigError(
                f"{where}: {text!r}: bad path segment {part!r} (NAME, NAME[], NAME[N])"
            )
        name = m["name"]
        if node == "scalar":
            raise ConfigError(f"{where}: {text!r}: {segs[-1].name} has no field {name!r}")
        if node is not None and name not in node:
            known = ", ".join(sorted(node))
            raise ConfigError(f"{where}: {text!r}: unknown field {name!r} (known: {known})")
        is_list = node is _SCHEMA and name in _LISTS
        if m["index"] and not is_list:
            raise ConfigError(f"{where}: {text!r}: {name} is not a list")
        if is_list and not m["index"]:
            raise ConfigError(f"{where}: {text!r}: {name} is a list: write {name}[] or {name}[N]")
        n = m["n"]
        segs.append(Segment(name, each=m["index"] == "[]", index=int(n) if n else None))
        node = node.get(name, "scalar") if isinstance(node, dict) else "scalar"
    if node != "scalar":
        raise ConfigError(f"{where}: {text!r} is a table, not a value (add .FIELD)")
    return tuple(segs)


def metric_values(doc: Mapping[str, Any], path: tuple[Segment, ...]) -> list[tuple[str, Any]]:
    """The values at ``path`` as (concrete path, value) pairs; missing counts become 0."""
    out: list[tuple[str, Any]] = []

    def walk(node: Any, k: int, where: str) -> None:
        if k == len(path):
            out.append((where, node))
            return
        seg = path[k]
        dot = "." if where else ""
        if not isinstance(node, Mapping):
            return
        child = node.get(seg.name)
        if seg.each or seg.index is not None:
            items = list(child or [])
            picks = range(len(items)) if seg.each else [seg.index]
            for i in picks:
                if i is not None and i < len(items):
                    walk(items[i], k + 1, f"{where}{dot}{seg.name}[{i}]")
            return
        if child is None and k >= 1 and path[0].name == "frames":
            child = 0  # a message never counted
        walk(child, k + 1, f"{where}{dot}{seg.name}")

    walk(doc, 0, "")
    return out


def derived_metrics(summary: Mapping[str, Any]) -> dict[str, Any]:
    """The ``derived`` block: what the summary implies but does not state."""
    windows = [
        (f["start_s"], (f["end_s"] if f["end_s"] is not None else math.inf) + TRIP_GRACE_S)
        for f in summary.get("faults") or []
    ]
    trips = summary.get("watchdog_trips_s") or []
    outside = [t for t in trips if not any(a <= t <= b for a, b in windows)]
    return {"watchdog_trips_outside_faults": len(outside)}


@dataclass(frozen=True)
class Criterion:
    """One checked criterion (see the module docstring for the table's keys)."""

    name: str
    metric: str
    op: str
    value: Any
    reduce: str = "all"
    minus: str | None = None
    if_empty: str = "fail"
    path: tuple[Segment, ...] = ()
    minus_path: tuple[Segment, ...] | None = None

    def text(self) -> str:
        m = self.metric if self.minus is None else f"{self.metric} - {self.minus}"
        r = "" if self.reduce == "all" else f"{self.reduce}("
        return f"{r}{m}{')' if r else ''} {self.op} {self.value!r}"

    @property
    def numeric(self) -> bool:
        return self.op in ("<", "<=", ">", ">=")


_KEYS = ("name", "metric", "op", "value", "reduce", "minus", "if_empty", "description")


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def parse_criterion(table: Any, where: str) -> Criterion:
    """A criterion from its TOML table, every key checked (one-line ConfigError)."""
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where}: must be a table with name, metric, op, value")
    for key in table:
        if key not in _KEYS:
            raise ConfigError(f"{where}: unknown key {key!r} (keys: {', '.join(_KEYS)})")
    for key in ("name", "metric", "op", "value"):
        if key not in table:
            raise ConfigError(f"{where}: missing key {key!r}")
    name = table["name"]
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
        raise ConfigError(f"{where}.name: {name!r} must be letters, digits, _ . -")
    where = f"{where} ({name})"
    op, value = table["op"], table["value"]
    if op not in OPS:
        raise ConfigError(f"{where}: op {op!r} is not one of {' '.join(OPS)}")
    reduce = table.get("reduce", "all")
    if reduce not in REDUCERS:
        raise ConfigError(f"{where}: reduce {reduce!r} is not one of {', '.join(REDUCERS)}")
    if_empty = table.get("if_empty", "fail")
    if if_empty not in ("fail", "pass"):
        raise ConfigError(f"{where}: if_empty {if_empty!r} must be 'fail' or 'pass'")
    aggregate = reduce not in ("all", "any")
    if op == "in":
        if not isinstance(value, list) or not value:
            raise ConfigError(f"{where}: op 'in' needs a non-empty list as value")
    elif op in ("<", "<=", ">", ">=") or aggregate:
        if not _is_number(value):
            raise ConfigError(f"{where}: op {op!r} needs a number as value, got {value!r}")
    elif not isinstance(value, (str, bool, int, float)):
        raise ConfigError(f"{where}: value {value!r} must be a number, string or bool")
    path = parse_path(table["metric"], f"{where} metric")
    minus, minus_path = table.get("minus"), None
    if minus is not None:
        minus_path = parse_path(minus, f"{where} minus")
        if [s.each for s in minus_path] != [s.each for s in path] or any(
            a.name != b.name for a, b in zip(path, minus_path) if a.each
        ):
            raise ConfigError(
                f"{where}: minus {minus!r} must walk the same lists as metric {table['metric']!r}"
            )
        if not (op in ("<", "<=", ">", ">=") or aggregate):
            raise ConfigError(f"{where}: minus needs a numeric comparison (< <= > >=)")
    return Criterion(name, table["metric"], op, value, reduce, minus, if_empty, path, minus_path)


@dataclass(frozen=True)
class CriterionResult:
    """How one run fared on one criterion.

    ``value`` is the deciding value (the worst element for ``all``), ``at`` its concrete
    path, ``margin`` the distance to the bound (negative: failed; None for non-numeric ops).
    """

    name: str
    passed: bool
    value: Any
    at: str | None
    margin: float | None
    reason: str

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "passed": self.passed,
            "value": self.value,
            "at": self.at,
            "margin": self.margin,
            "reason": self.reason,
        }


def _margin(c: Criterion, v: Any) -> float:
    """Distance of ``v`` to the bound, positive when ``v`` passes; -inf for a missing value."""
    if c.numeric:
        if not _is_number(v) or not math.isfinite(v):
            return -math.inf
        d = float(v) - float(c.value) if c.op in (">", ">=") else float(c.value) - float(v)
        strict_fail = d == 0 and c.op in ("<", ">")
        return -0.0 if strict_fail else d
    if c.op == "in":
        ok = v in c.value
    elif c.op == "==":
        ok = v == c.value
    else:
        ok = v is not None and v != c.value
    return 0.0 if ok else -math.inf


def _passes(c: Criterion, margin: float) -> bool:
    if c.numeric and c.op in ("<", ">"):
        return margin > 0
    return margin >= 0 and margin != -math.inf


def _pairs(c: Criterion, doc: Mapping[str, Any]) -> list[tuple[str, Any]]:
    vals = metric_values(doc, c.path)
    if c.minus_path is None:
        return vals
    subs = metric_values(doc, c.minus_path)
    out = []
    for (at, a), (at_b, b) in zip(vals, subs):
        ok = _is_number(a) and _is_number(b)
        out.append((f"{at} - {at_b}", round(a - b, 9) if ok else None))
    return out


def evaluate(c: Criterion, summary: Mapping[str, Any]) -> CriterionResult:
    """Check ``c`` on one run's summary (the JSON of ``hil simulate --json``)."""
    doc = {**summary, "derived": derived_metrics(summary)}
    pairs = _pairs(c, doc)
    if not pairs:
        ok = c.if_empty == "pass"
        why = f"no value at {c.metric}" + (" (passes: if_empty = pass)" if ok else "")
        return CriterionResult(c.name, ok, None, None, None, why)
    if c.reduce in ("all", "any"):
        scored = [(_margin(c, v), at, v) for at, v in pairs]
        pick = min if c.reduce == "all" else max
        m, at, v = pick(scored, key=lambda s: s[0])
        ok = _passes(c, m)
    else:
        nums = [v for _, v in pairs if _is_number(v)]
        at = f"{c.reduce}({c.metric})"
        if c.reduce == "count":
            v = len(pairs)
        elif len(nums) < len(pairs):
            v = None
        else:
            agg: dict[str, Callable[[list[float]], float]] = {
                "min": min,
                "max": max,
                "sum": sum,
                "mean": lambda x: sum(x) / len(x),
            }
            v = round(float(agg[c.reduce](nums)), 9)
        m = _margin(c, v)
        ok = _passes(c, m)
    margin = None if not c.numeric or m == -math.inf else round(m, 9)
    shown = "null" if v is None else (f"{v:g}" if _is_number(v) else repr(v))
    verdict = "ok" if ok else "fails"
    reason = f"{at} = {shown} {verdict}: {c.op} {c.value!r}"
    return CriterionResult(c.name, ok, v, at, margin, reason)
