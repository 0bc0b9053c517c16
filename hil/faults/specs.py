"""Fault specs: the catalogue of kinds, parsing (CLI, scenario files), random schedules.

A fault is written ``KIND[:TARGET]@START_S[-END_S][,KEY=VALUE...]`` (CLI ``--fault``), or as a
``[[fault]]`` table in a scenario file (keys ``kind``, ``target``, ``start_s``, ``end_s`` and
the kind's parameters). TARGET is a side (``plant``: every message the plant sends, the
default; ``ecu``: every message the ECU sends), a message of the contract, or for ``stuck`` /
``out-of-range`` a ``MESSAGE.SIGNAL``. Message and signal names come from the contract only.
Every error is a :class:`FaultSpecError` (a :class:`~hil.errors.ConfigError`): one line that
names the spec or the file and key, raised before any frame is sent.
"""

from __future__ import annotations

import math
import random
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from enum import Enum, StrEnum
from typing import Any, Union

import msgspec

import dbc
from dbc.codec import FRAME_DLC, raw_limits
from hil.errors import ConfigError
from plant import schema

__all__ = [
    "DEFAULT_TARGET",
    "ECU_NODE",
    "KINDS",
    "SIDES",
    "FaultKind",
    "FaultSpec",
    "FaultSpecError",
    "KindInfo",
    "Mechanism",
    "Param",
    "Side",
    "TargetKind",
    "fault_from_table",
    "parse_fault_spec",
    "parse_fault_specs",
    "random_faults",
    "resolve_signal",
    "side_messages",
    "split_scenario_faults",
    "targets",
]


class FaultKind(StrEnum):
    """The fault kinds of ``--fault KIND...`` (values as written in a spec)."""

    DROP = "drop"
    BURST = "burst"
    DELAY = "delay"
    DUPLICATE = "duplicate"
    REORDER = "reorder"
    CRC = "crc"
    COUNTER_FROZEN = "counter-frozen"
    COUNTER_SKIP = "counter-skip"
    STUCK = "stuck"
    OUT_OF_RANGE = "out-of-range"
    DLC = "dlc"
    BABBLE = "babble"
    SILENT = "silent"
    ERROR_FRAMES = "error-frames"


class TargetKind(StrEnum):
    """What a fault kind takes as its target."""

    FRAME = "frame"  # a side (plant, ecu) or one message
    SIGNAL = "signal"  # a side, a message or MESSAGE.SIGNAL
    SIDE = "side"  # a side only


class Side(StrEnum):
    """The two nodes a fault can hit."""

    PLANT = "plant"
    ECU = "ecu"


SIDES: tuple[str, ...] = (Side.PLANT, Side.ECU)
DEFAULT_TARGET = Side.PLANT.value
#: Node name of the ECU under test in the contract (``ecu_sim.node.EcuNodeConfig.node``).
ECU_NODE = "MCU"


class FaultSpecError(ConfigError):
    """A fault spec (CLI or scenario file) is malformed; the message says what and where."""


class Mechanism(Enum):
    """How the receiver is expected to notice a fault (sets the reaction bound)."""

    REJECT = "reject"  # the affected frame itself fails a check
    REJECT_NEXT = "reject_next"  # the frame after the affected one fails (counter jump)
    TIMEOUT = "timeout"  # no valid new frame: the receiver's timeout
    PLAUSIBILITY = "plausibility"  # valid frames, implausible content
    NONE = "none"  # tolerated by design: no reaction expected


@dataclass(frozen=True)
class Param:
    default: float | None
    lo: float
    hi: float
    integer: bool = False
    help: str = ""


@dataclass(frozen=True)
class KindInfo:
    """One fault kind: what it does, its parameters, the targets it takes."""

    name: FaultKind
    summary: str
    mechanism: Mechanism
    params: Mapping[str, Param] = field(default_factory=dict)
    targets: TargetKind = TargetKind.FRAME


_P = Param(1.0, 1e-6, 1.0, help="probability per frame")
KINDS: dict[str, KindInfo] = {
    k.name: k
    for k in (
        KindInfo(
            FaultKind.DROP,
            "frames lost at random with probability p",
            Mechanism.REJECT_NEXT,
            {"p": Param(0.5, 1e-6, 1.0, help="probability per frame")},
        ),
        KindInfo(
            FaultKind.BURST,
            "n consecutive frames of each target message lost from START_S on",
            Mechanism.REJECT_NEXT,
            {"n": Param(5, 1, 100000, True, "frames per message")},
        ),
        KindInfo(
            FaultKind.DELAY,
            "every frame delivered d_s later, in order",
            Mechanism.TIMEOUT,
            {"d_s": Param(0.2, 0.001, 10.0, help="added latency, s")},
        ),
        KindInfo(
            FaultKind.DUPLICATE, "frames sent twice (with probability p)", Mechanism.NONE, {"p": _P}
        ),
        KindInfo(
            FaultKind.REORDER, "frames of each message swapped in pairs", Mechanism.REJECT_NEXT
        ),
        KindInfo(
            FaultKind.CRC, "E2E CRC corrupted (with probability p)", Mechanism.REJECT, {"p": _P}
        ),
        KindInfo(
            FaultKind.COUNTER_FROZEN,
            "E2E counter stuck (CRC recomputed: a faulty sender)",
            Mechanism.TIMEOUT,
        ),
        KindInfo(
            FaultKind.COUNTER_SKIP, "E2E counter advances by 2 (CRC recomputed)", Mechanism.REJECT
        ),
        KindInfo(
            FaultKind.STUCK,
            "one signal frozen at its value at START_S (or at value), E2E valid",
            Mechanism.PLAUSIBILITY,
            {"value": Param(None, -1e9, 1e9, help="physical value to hold")},
            TargetKind.SIGNAL,
        ),
        KindInfo(
            FaultKind.OUT_OF_RANGE,
            "one signal set to a raw value outside its DBC range, E2E valid",
            Mechanism.REJECT,
            targets=TargetKind.SIGNAL,
        ),
        KindInfo(
            FaultKind.DLC,
            "frames truncated to dlc data bytes",
            Mechanism.REJECT,
            {"dlc": Param(4, 0, FRAME_DLC - 1, True, "data bytes")},
        ),
        KindInfo(
            FaultKind.BABBLE,
            "babbling node: unknown-ID flood at top priority taking load of the bus",
            Mechanism.TIMEOUT,
            {
                "load": Param(1.0, 0.01, 1.0, help="share of the bus bit rate"),
                "id": Param(None, 0, 0x7FF, True, "11-bit ID (default: lowest not in the DBC)"),
            },
            TargetKind.SIDE,
        ),
        KindInfo(
            FaultKind.SILENT,
            "the sender stops (ECU silent, plant silent, or one message)",
            Mechanism.TIMEOUT,
        ),
        KindInfo(
            FaultKind.ERROR_FRAMES,
            "transmissions destroyed by error frames with probability p; "
            "error counter -> bus-off, restart after restart_s",
            Mechanism.TIMEOUT,
            {"p": _P, "restart_s": Param(0.1, 0.001, 10.0, help="bus-off restart delay, s")},
            TargetKind.SIDE,
        ),
    )
}

_KIND_VALUES = frozenset(k.value for k in FaultKind)


# ------------------------------------------------------------------ specs
@dataclass(frozen=True)
class FaultSpec:
    """One fault as written: kind, target, window [start_s, end_s) and parameters."""

    kind: FaultKind | str  # text becomes the enum; an unknown kind fails the checks
    target: str = DEFAULT_TARGET
    start_s: float = 0.0
    end_s: float | None = None
    params: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        # a kind given as text becomes the enum; an unknown one is reported by _check_spec
        if not isinstance(self.kind, FaultKind) and self.kind in _KIND_VALUES:
            object.__setattr__(self, "kind", FaultKind(self.kind))

    def param(self, name: str) -> float | None:
        given = dict(self.params)
        return given[name] if name in given else KINDS[self.kind].params[name].default

    def text(self) -> str:
        """The spec in CLI form (parses back to an equal spec)."""
        end = "" if self.end_s is None else f"-{_num(self.end_s)}"
        extra = "".join(f",{k}={_num(v)}" for k, v in self.params)
        return f"{self.kind}:{self.target}@{_num(self.start_s)}{end}{extra}"


def _num(x: float) -> str:
    """Shortest text that parses back to ``x`` (``2.0`` -> ``2``)."""
    s = repr(float(x))
    return s[:-2] if s.endswith(".0") else s


_NUM = r"[0-9]+(?:\.[0-9]*)?(?:[eE][-+]?[0-9]+)?|\.[0-9]+(?:[eE][-+]?[0-9]+)?"
_SPEC = re.compile(
    rf"^(?P<kind>[a-z-]+)(?::(?P<target>[A-Za-z0-9_.]+))?"
    rf"@(?P<start>{_NUM})(?:-(?P<end>{_NUM})?)?(?P<params>(?:,[^,]*)*)$"
)


def targets(contract: dbc.Contract | None = None) -> dict[str, str]:
    """Valid targets -> one-line description (sides first, then messages by ID)."""
    c = contract or dbc.load_contract()
    out = {
        side: f"every message the {side.replace('ecu', 'ECU')} sends: "
        f"{', '.join(side_messages(c, side))}"
        for side in SIDES
    }
    for name in c.message_names:
        m = c.message(name)
        sigs = ", ".join(s.name for s in m.signals)
        out[name] = (
            f"0x{m.frame_id:03X} {c.sender(name)} -> {','.join(c.receivers(name))}, "
            f"{c.cycle_time_s(name) * 1e3:g} ms; signals: {sigs}"
        )
    return out


def side_messages(c: dbc.Contract, side: str) -> tuple[str, ...]:
    from hil.restbus.plantnode import PLANT_NODES

    return c.messages_sent_by(ECU_NODE if side == "ecu" else PLANT_NODES)


def _check_spec(spec: FaultSpec, where: str, c: dbc.Contract) -> FaultSpec:
    def fail(msg: str) -> FaultSpecError:
        return FaultSpecError(f"{where}: {msg}")

    info = KINDS.get(spec.kind)
    if info is None:
        raise fail(
            f"unknown fault kind {spec.kind!r}; kinds: {', '.join(KINDS)} (see `hil faults`)"
        )
    for name, value in spec.params:
        p = info.params.get(name)
        if p is None:
            allowed = ", ".join(info.params) or "none"
            raise fail(f"{spec.kind} has no parameter {name!r} (parameters: {allowed})")
        if (
            not math.isfinite(value)
            or not p.lo <= value <= p.hi
            or (p.integer and value != int(value))
        ):
            kind = "an integer" if p.integer else "a number"
            raise fail(f"{spec.kind} {name} = {value:g}: must be {kind} in {p.lo:g}..{p.hi:g}")
    if not math.isfinite(spec.start_s) or spec.start_s < 0:
        raise fail(f"start {spec.start_s} s must be >= 0")
    if spec.end_s is not None and not spec.end_s > spec.start_s:
        raise fail(f"end {spec.end_s:g} s must be after start {spec.start_s:g} s")
    msg_name, _, signal = spec.target.partition(".")
    if spec.target in SIDES:
        pass
    elif info.targets == "side":
        raise fail(f"{spec.kind} takes a side as target (plant or ecu), not {spec.target!r}")
    elif msg_name not in c.message_names:
        raise fail(
            f"unknown target {spec.target!r}; targets: plant, ecu, "
            f"{', '.join(c.message_names)} (see `hil faults`)"
        )
    elif signal and info.targets != "signal":
        raise fail(f"{spec.kind} acts on whole frames: target a message, not {spec.target!r}")
    elif signal and signal not in {s.name for s in c.message(msg_name).signals}:
        raise fail(
            f"message {msg_name} has no signal {signal!r}; signals: "
            f"{', '.join(s.name for s in c.message(msg_name).signals)}"
        )
    if info.targets == "signal":
        resolve_signal(c, spec, fail)  # raises when the signal cannot take this fault
    if (
        spec.kind == "babble"
        and spec.param("id") is not None
        and c.message_by_id(int(spec.param("id") or 0)) is not None
    ):
        raise fail(
            f"babble id 0x{int(spec.param('id') or 0):03X} is in the contract; "
            "a babbling node sends an unknown ID"
        )
    return spec


def parse_fault_spec(
    text: str, contract: dbc.Contract | None = None, *, where: str = "--fault"
) -> FaultSpec:
    """Parse ``KIND[:TARGET]@START_S[-END_S][,KEY=VALUE...]``.

    Raises
    ------
    FaultSpecError
        One line naming the spec and what is wrong with it.
    """
    c = contract or dbc.load_contract()
    where = f"{where} {text!r}"
    m = _SPEC.match(text.strip())
    if m is None:
        raise FaultSpecError(
            f"{where}: expected KIND[:TARGET]@START_S[-END_S][,KEY=VALUE...], "
            "e.g. crc:MCU_TorqueCmd@2-2.5 or drop:plant@1-3,p=0.2"
        )
    params = []
    for item in filter(None, m["params"].split(",")):
        key, eq, value = item.partition("=")
        try:
            number = (
                float(int(value, 0)) if re.fullmatch(r"0[xX][0-9a-fA-F]+", value) else float(value)
            )
        except ValueError:
            number = math.nan
        if not eq or not key or not math.isfinite(number):
            raise FaultSpecError(f"{where}: parameter {item!r} is not KEY=NUMBER")
        params.append((key, number))
    spec = FaultSpec(
        kind=m["kind"],
        target=m["target"] or DEFAULT_TARGET,
        start_s=float(m["start"]),
        end_s=float(m["end"]) if m["end"] else None,
        params=tuple(params),
    )
    return _check_spec(spec, where, c)


def parse_fault_specs(
    texts: Iterable[str] | None, contract: dbc.Contract | None = None
) -> tuple[FaultSpec, ...]:
    return tuple(parse_fault_spec(t, contract) for t in (texts or ()))


def _table_type(info: KindInfo) -> Any:
    """The ``[[fault]]`` table of one kind: a msgspec struct tagged by ``kind``, its keys the
    window and the kind's parameters (integers where the parameter is one)."""
    keys: list[tuple[Any, ...]] = [
        ("target", str, DEFAULT_TARGET),
        ("start_s", float),
        ("end_s", float | None, None),
    ]
    keys += [(n, (int if p.integer else float) | None, None) for n, p in info.params.items()]
    return msgspec.defstruct(
        f"{info.name.name.title().replace('_', '')}Fault",
        keys,
        tag=info.name.value,
        tag_field="kind",
        kw_only=True,
        forbid_unknown_fields=True,
        frozen=True,
    )


#: One ``[[fault]]`` table: the union of the kinds' tables, told apart by ``kind``.
_FAULT_TABLE: Any = Union[tuple(_table_type(k) for k in KINDS.values())]  # noqa: UP007


def _spec_from_table(table: Any) -> FaultSpec:
    """The spec of a converted table, its numbers checked in the :mod:`plant.schema` form."""
    kind = KINDS[type(table).__struct_config__.tag]
    values = msgspec.structs.asdict(table)
    schema.check_range("start_s", values["start_s"], 0.0, math.inf, "s")
    end = values["end_s"]
    if end is not None and not end > values["start_s"]:
        raise schema.SchemaError("end_s", f"{end!r} must be after start_s = {values['start_s']!r}")
    params = []
    for name, p in kind.params.items():
        if values[name] is not None:
            schema.check_range(name, values[name], p.lo, p.hi)
            params.append((name, float(values[name])))
    return FaultSpec(kind.name, values["target"], values["start_s"], end, tuple(params))


def fault_from_table(table: Any, where: str, contract: dbc.Contract | None = None) -> FaultSpec:
    """A fault from a TOML table: kind, target, start_s, end_s and the kind's parameters.

    Raises
    ------
    FaultSpecError
        ``WHERE.key: message`` in the form of every TOML file (:mod:`plant.schema`).
    """
    c = contract or dbc.load_contract()
    try:
        spec = _spec_from_table(schema.convert(table, _FAULT_TABLE))
    except schema.SchemaError as err:
        key = f"{where}.{err.key}" if err.key else where
        raise FaultSpecError(f"{key}: {err.message}") from None
    return _check_spec(spec, where, c)


def split_scenario_faults(
    doc: Mapping[str, Any], file: str, contract: dbc.Contract | None = None
) -> tuple[dict[str, Any], tuple[FaultSpec, ...]]:
    """Take the ``[[fault]]`` tables out of a parsed scenario document.

    Returns the document without them (for the scenario parser) and the faults, each
    checked against the contract; errors read ``FILE: fault[i].key: message``.
    """
    rest = dict(doc)
    tables = rest.pop("fault", None)
    if tables is None:
        return rest, ()
    try:
        schema.convert(tables, list[Mapping[str, Any]], at="fault")
    except schema.SchemaError as err:
        raise FaultSpecError(f"{file}: {err} (one [[fault]] table per fault)") from None
    c = contract or dbc.load_contract()
    faults = tuple(fault_from_table(t, f"{file}: fault[{i}]", c) for i, t in enumerate(tables))
    return rest, faults


# ------------------------------------------------------------------ resolution
def _default_signal(c: dbc.Contract, spec: FaultSpec) -> tuple[str, str]:
    """(message, signal) of a signal fault: the one named, or the side's or message's
    default (records name the field; the DBC names the signal)."""
    msg, _, sig = spec.target.partition(".")
    if spec.target in SIDES:
        cls, fld = (
            (dbc.TorqueCmd, "torque_nm")
            if spec.target == "ecu"
            else (dbc.VcuVehicle, "vehicle_speed_kmh")
        )
        from dbc.records import bindings

        return cls.MESSAGE, next(b.signal for b in bindings(cls) if b.field == fld)
    if sig:
        return msg, sig
    e2e = {c.crc_signal(msg), c.counter_signal(msg)}
    cands = [s for s in c.message(msg).signals if s.name not in e2e]
    ranged = [s for s in cands if _out_of_range_raw(c, msg, s) is not None]
    return msg, (ranged or cands)[0].name


def _out_of_range_raw(c: dbc.Contract, msg: str, sig: Any) -> int | None:
    bits_lo = -(1 << (sig.length - 1)) if sig.is_signed else 0
    bits_hi = (1 << (sig.length - 1)) - 1 if sig.is_signed else (1 << sig.length) - 1
    _, _, raw_min, raw_max = raw_limits(sig, c.source, msg)
    if sig.choices:  # a raw value that is in range but not in the value table also fails
        holes = [r for r in range(raw_min, raw_max + 1) if r not in sig.choices]
        if holes:
            return int(holes[0])
    if raw_max < bits_hi:
        return int(bits_hi)
    if raw_min > bits_lo:
        return int(bits_lo)
    return None


def resolve_signal(c: dbc.Contract, spec: FaultSpec, fail: Any) -> tuple[str, str, int | None]:
    msg, sig_name = _default_signal(c, spec)
    sig = c.message(msg).get_signal_by_name(sig_name)
    if sig_name in (c.crc_signal(msg), c.counter_signal(msg)):
        raise fail(f"{sig_name} is an E2E signal; use the crc / counter-* kinds")
    raw: int | None = None
    if spec.kind == "out-of-range":
        raw = _out_of_range_raw(c, msg, sig)
        if raw is None:
            raise fail(f"{msg}.{sig_name} has no raw value outside its DBC range")
    elif spec.param("value") is not None:
        value = float(spec.param("value") or 0.0)
        raw = round((value - float(sig.offset)) / float(sig.scale))
        _, _, raw_min, raw_max = raw_limits(sig, c.source, msg)
        if not raw_min <= raw <= raw_max:
            raise fail(f"stuck value {value:g} is outside {msg}.{sig_name}'s range")
    return msg, sig_name, raw


# ------------------------------------------------------------------ random schedules
def random_faults(
    seed: int,
    duration_s: float,
    *,
    first_s: float = 5.0,
    gap_s: tuple[float, float] = (4.0, 12.0),
    length_s: tuple[float, float] = (0.1, 2.0),
    kinds: Iterable[str] | None = None,
    contract: dbc.Contract | None = None,
) -> tuple[FaultSpec, ...]:
    """A seeded schedule of non-overlapping faults over ``[first_s, duration_s)``.

    Each fault picks a kind, a target (a side or a message it applies to) and, where the kind
    has them, parameters in the ranges that exercise it; the gap to the next fault leaves
    time for the recovery.
    """
    c = contract or dbc.load_contract()
    rng = random.Random(seed)
    names = tuple(kinds or KINDS)
    out: list[FaultSpec] = []
    t = first_s
    while True:
        length = rng.uniform(*length_s)
        if t + length >= duration_s - 1.0:
            return tuple(out)
        kind = rng.choice(names)
        info = KINDS[kind]
        tgts = list(SIDES) if info.targets == "side" else [*SIDES, *c.message_names]
        params: list[tuple[str, float]] = []
        if kind == "drop":
            params.append(("p", round(rng.uniform(0.05, 1.0), 3)))
        elif kind == "delay":
            params.append(("d_s", round(rng.uniform(0.005, 0.5), 3)))
        elif kind == "babble":
            params.append(("load", round(rng.uniform(0.3, 1.0), 3)))
        elif kind == "error-frames":
            params.append(("p", round(rng.uniform(0.05, 1.0), 3)))
        elif kind == "burst":
            params.append(("n", float(rng.randint(1, 20))))
        spec = FaultSpec(kind, rng.choice(tgts), round(t, 3), round(t + length, 3), tuple(params))
        try:
            out.append(_check_spec(spec, "random fault", c))
        except FaultSpecError:  # e.g. a message without an out-of-range value: skip
            pass
        t += length + rng.uniform(*gap_s)
