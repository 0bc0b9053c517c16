"""A mapping spec checked against the user's DBC and resolved into message plans.

:class:`Resolver` walks every binding and message of a :class:`dbc.mapped.format.MappingSpec`,
records each problem as a :class:`dbc.check.Finding` naming the mapping entry, fills the
report's tables (:class:`BindingRow`, message lines) and, if nothing is wrong, returns the
:class:`dbc.mapped.codec.ResolvedMapping` the codec runs on. The checks are listed in
:mod:`dbc.mapped.check`; protection (CRC and counter) is resolved by
:func:`dbc.mapped.e2e.resolve_protection`.
"""

from __future__ import annotations

import os
from collections import defaultdict
from dataclasses import dataclass, replace

from cantools.database.can import Message as DbcMessage
from cantools.database.can import Signal as DbcSignal

from ..check import Finding, Severity
from ..codec import raw_limits
from ..contract import Contract
from ..errors import ContractError
from ..records import FieldKind
from ..schedule import period_ticks
from .codec import MessagePlan, ResolvedMapping, SignalBinding
from .e2e import resolve_protection
from .format import UNIT_CONVERSIONS, MappingSpec, MessageOptions, QuantityMap, close_matches
from .quantities import Direction, quantity_catalogue

__all__ = ["BindingRow", "Resolver"]

_E, _W = Severity.ERROR, Severity.WARNING
_DIMENSIONLESS = {"", "1", "-"}


@dataclass(frozen=True)
class BindingRow:
    """One line of the report's quantity table."""

    direction: str
    quantity: str
    unit: str
    where: str
    conversion: str
    resolution: str
    coverage: str


def _g(x: float) -> str:
    return f"{x:.6g}"


def _conversion_text(q: QuantityMap) -> str:
    inner = "q" if q.scale == 1.0 else f"q * {_g(q.scale)}"
    if q.offset:
        inner = f"{inner} {'+' if q.offset > 0 else '-'} {_g(abs(q.offset))}"
    if q.sign < 0:
        return f"v = -({inner})"
    return f"v = {inner}"


def _span(bits: set[int] | tuple[int, ...]) -> str:
    return f"bits {min(bits)}..{max(bits)}"


class Resolver:
    """Checks a :class:`MappingSpec` against its DBC and builds the plans (:meth:`run`)."""

    def __init__(self, spec: MappingSpec, contract: Contract, base_tick_s: float) -> None:
        self.spec = spec
        self.contract = contract
        self.db = contract.database
        self.base_tick_s = base_tick_s
        self.findings: list[Finding] = []
        self.rows: list[BindingRow] = []
        self.message_rows: list[str] = []
        self.plant = set(spec.plant_nodes)
        self.dbc_name = os.path.basename(contract.source)

    def add(self, severity: Severity, where: str, text: str) -> None:
        self.findings.append(Finding(severity, where, text))

    # ---------------------------------------------------------------- nodes
    def nodes(self) -> None:
        spec, known = self.spec, [n.name for n in self.db.nodes]
        if not spec.plant_nodes:
            self.add(_E, "bench", "plant_nodes is empty: name the DBC nodes the bench emulates")
        for n in spec.plant_nodes:
            if n not in known:
                self.add(
                    _E,
                    "bench",
                    f"plant_nodes: {n!r} is not a node of {self.dbc_name}"
                    f"{close_matches(n, known)} (nodes: {', '.join(known)})",
                )
        if spec.ecu_node is not None:
            if spec.ecu_node not in known:
                self.add(
                    _E,
                    "bench",
                    f"ecu_node {spec.ecu_node!r} is not a node of "
                    f"{self.dbc_name}{close_matches(spec.ecu_node, known)}",
                )
            if spec.ecu_node in self.plant:
                self.add(_E, "bench", f"ecu_node {spec.ecu_node!r} is also a plant node")

    # ---------------------------------------------------------------- one binding
    def _message(self, where: str, name: str) -> DbcMessage | None:
        try:
            return self.db.get_message_by_name(name)
        except KeyError:
            names = [m.name for m in self.db.messages]
            self.add(
                _E, where, f"message {name!r} is not in {self.dbc_name}{close_matches(name, names)}"
            )
            return None

    def _signal(self, where: str, msg: DbcMessage, name: str) -> DbcSignal | None:
        sigs = {s.name: s for s in msg.signals}
        if name in sigs:
            return sigs[name]
        elsewhere = [m.name for m in self.db.messages if name in {s.name for s in m.signals}]
        hint = f" (it is in {', '.join(elsewhere)})" if elsewhere else close_matches(name, sigs)
        self.add(_E, where, f"signal {name!r} is not in message {msg.name}{hint}")
        return None

    def bind(self, qmap: QuantityMap) -> SignalBinding | None:
        where, q = qmap.where, qmap.quantity
        msg = self._message(where, qmap.message)
        if msg is None:
            return None
        sig = self._signal(where, msg, qmap.signal)
        if sig is None:
            return None
        senders = list(msg.senders)
        if q.direction is Direction.TX and (not senders or not set(senders) <= self.plant):
            self.add(
                _E,
                where,
                f"{msg.name} is sent by {', '.join(senders) or 'no node'}, not "
                f"by a plant-side node ({', '.join(self.spec.plant_nodes)}): "
                "the bench only sends what the ECUs it emulates send",
            )
        if q.direction is Direction.RX:
            if set(senders) & self.plant:
                self.add(
                    _E,
                    where,
                    f"{msg.name} is sent by plant-side node(s) "
                    f"{', '.join(sorted(set(senders) & self.plant))}: "
                    f"{q.name} must come from the controller",
                )
            elif self.spec.ecu_node and self.spec.ecu_node not in senders:
                self.add(
                    _W,
                    where,
                    f"{msg.name} is sent by {', '.join(senders) or 'no node'}, "
                    f"not by ecu_node {self.spec.ecu_node}",
                )
        if sig.is_multiplexer:
            self.add(
                _E,
                where,
                f"{msg.name}.{sig.name} is the multiplexer selector; bind a signal of a page",
            )
            return None
        pages = None
        if sig.multiplexer_ids:
            assert sig.multiplexer_signal is not None
            selector = msg.get_signal_by_name(sig.multiplexer_signal)
            if selector.multiplexer_ids:
                self.add(_E, where, f"{msg.name}: nested multiplexing is not supported")
                return None
            pages = frozenset(int(p) for p in sig.multiplexer_ids)
        try:
            _, _, raw_min, raw_max = raw_limits(sig, self.contract.source, msg.name)
        except ContractError as err:
            self.add(_E, where, str(err).split(": ", 1)[-1])
            return None
        label = f"{msg.name}.{sig.name}"
        if q.kind in (FieldKind.FLOAT, FieldKind.INT):
            return self._bind_number(qmap, msg, sig, raw_min, raw_max, pages)
        if q.kind is FieldKind.BOOL:
            if not (raw_min <= 0 and raw_max >= 1):
                self.add(_E, where, f"{label}: raw 0 and 1 are not both in its range")
                return None
            if (sig.scale, sig.offset) != (1, 0) or sig.length != 1:
                self.add(
                    _W,
                    where,
                    f"{label}: a flag on a {sig.length}-bit signal with factor "
                    f"{_g(sig.scale)}, offset {_g(sig.offset)} (sent as raw 0/1)",
                )
            self.rows.append(
                BindingRow(
                    q.direction.value,
                    q.name,
                    "",
                    label,
                    "inverted" if qmap.invert else "as is",
                    "-",
                    "0/1",
                )
            )
            return SignalBinding(qmap, sig, raw_min, raw_max, pages)
        return self._bind_enum(qmap, msg, sig, raw_min, raw_max, pages)

    def _bind_number(
        self,
        qmap: QuantityMap,
        msg: DbcMessage,
        sig: DbcSignal,
        raw_min: int,
        raw_max: int,
        pages: frozenset[int] | None,
    ) -> SignalBinding | None:
        where, q = qmap.where, qmap.quantity
        label = f"{msg.name}.{sig.name}"
        dbc_unit = sig.unit or ""
        if not qmap.scale_given and qmap.unit is not None and qmap.unit != q.unit:
            factor = UNIT_CONVERSIONS.get((q.unit, qmap.unit))
            if factor is None:
                known = ", ".join(f"{a} -> {b}" for a, b in UNIT_CONVERSIONS if a == q.unit)
                self.add(
                    _E,
                    where,
                    f"no built-in conversion from {q.unit!r} to "
                    f"{qmap.unit!r} (built-in: {known or 'none'}); give scale",
                )
                return None
            qmap = replace(qmap, scale=factor)
        declared = qmap.unit if qmap.unit is not None else None
        if declared is not None and not (
            {declared, dbc_unit} <= _DIMENSIONLESS or declared == dbc_unit
        ):
            self.add(_W, where, f"unit {declared!r} differs from {label}'s {dbc_unit!r} in the DBC")
        if (
            declared is None
            and not qmap.scale_given
            and dbc_unit != q.unit
            and not {dbc_unit, q.unit} <= _DIMENSIONLESS
        ):
            self.add(
                _W,
                where,
                f"{label} is in {dbc_unit!r}, {q.name} in {q.unit!r}, and "
                "neither scale nor unit is given: sent unconverted",
            )
        lo_v = raw_min * sig.scale + sig.offset
        hi_v = raw_max * sig.scale + sig.offset
        res_q = sig.scale / abs(qmap.scale)
        lo_q, hi_q = qmap.needed_range
        ends = sorted((qmap.to_signal(lo_q), qmap.to_signal(hi_q)))
        unit = f" {dbc_unit}" if dbc_unit else ""
        qunit = f" {q.unit}" if q.unit else ""
        if q.direction is Direction.TX:
            tol = sig.scale / 2
            covered = lo_v - tol <= ends[0] and ends[1] <= hi_v + tol
            if not covered:
                self.add(
                    _E,
                    where,
                    f"{label} covers {_g(lo_v)}..{_g(hi_v)}{unit}, but {q.name} "
                    f"{_g(lo_q)}..{_g(hi_q)}{qunit} needs {_g(ends[0])}.."
                    f"{_g(ends[1])}{unit}: widen the signal, fix scale/offset/"
                    "sign, or declare range = [low, high] (sent saturated "
                    "outside)",
                )
            if res_q > 0.01 * (hi_q - lo_q):
                self.add(
                    _W,
                    where,
                    f"{label}: 1 bit = {_g(res_q)}{qunit}, more than 1 % of {q.name}'s range",
                )
            coverage = (
                f"{_g(lo_q)}..{_g(hi_q)}{qunit} -> {_g(ends[0])}..{_g(ends[1])}{unit} "
                f"of {_g(lo_v)}..{_g(hi_v)} {'ok' if covered else 'NOT COVERED'}"
            )
        else:
            qs = sorted((qmap.to_quantity(lo_v), qmap.to_quantity(hi_v)))
            coverage = f"{_g(lo_v)}..{_g(hi_v)}{unit} -> {_g(qs[0])}..{_g(qs[1])}{qunit}"
        self.rows.append(
            BindingRow(
                q.direction.value,
                q.name,
                q.unit,
                label,
                _conversion_text(qmap),
                f"{_g(res_q)}{qunit}",
                coverage,
            )
        )
        return SignalBinding(qmap, sig, raw_min, raw_max, pages)

    def _bind_enum(
        self,
        qmap: QuantityMap,
        msg: DbcMessage,
        sig: DbcSignal,
        raw_min: int,
        raw_max: int,
        pages: frozenset[int] | None,
    ) -> SignalBinding | None:
        where, q = qmap.where, qmap.quantity
        enum = q.enum
        assert enum is not None
        label = f"{msg.name}.{sig.name}"
        choices = {str(v): int(k) for k, v in (sig.choices or {}).items()}
        to_raw: dict[int, int] = {}
        from_raw: dict[int, int] = {}
        ok = True
        for member_name, raws in qmap.values:
            if member_name not in enum.__members__:
                self.add(
                    _E,
                    where,
                    f"values.{member_name}: {enum.__name__} has no such member"
                    f"{close_matches(member_name, enum.__members__)} "
                    f"(members: {', '.join(enum.__members__)})",
                )
                ok = False
                continue
            member = int(enum[member_name])
            for r in raws:
                if isinstance(r, str):
                    if r not in choices:
                        table = ", ".join(choices) if choices else "none"
                        self.add(
                            _E,
                            where,
                            f"values.{member_name} = {r!r} is not in the value "
                            f"table of {label} ({table})"
                            f"{close_matches(r, choices)}",
                        )
                        ok = False
                        continue
                    raw = choices[r]
                else:
                    raw = r
                    if not raw_min <= raw <= raw_max:
                        self.add(
                            _E,
                            where,
                            f"values.{member_name} = {raw} outside {label}'s "
                            f"raw range {raw_min}..{raw_max}",
                        )
                        ok = False
                        continue
                    if choices and raw not in choices.values():
                        self.add(
                            _W,
                            where,
                            f"values.{member_name} = {raw} is not in the value table of {label}",
                        )
                to_raw.setdefault(member, raw)
                other = from_raw.setdefault(raw, member)
                if other != member and q.direction is Direction.RX:
                    self.add(
                        _E,
                        where,
                        f"raw {raw} is mapped to both {enum(other).name} and "
                        f"{member_name}: a received value must mean one member",
                    )
                    ok = False
        if q.direction is Direction.TX:
            missing = [m.name for m in enum if int(m) in q.emitted and int(m) not in to_raw]
            if missing:
                self.add(
                    _E,
                    where,
                    f"values: {', '.join(missing)} have no raw value; the bench sends them",
                )
                ok = False
        else:
            unmapped = [f"{r} {n!r}" for n, r in choices.items() if r not in from_raw]
            if unmapped:
                self.add(
                    _W,
                    where,
                    f"{label} values {', '.join(unmapped)} are not mapped to "
                    f"{enum.__name__}: such frames are rejected (torque zero)",
                )
        if not ok:
            return None
        text = ", ".join(f"{enum(m).name}={r}" for m, r in sorted(to_raw.items()))
        self.rows.append(
            BindingRow(
                q.direction.value,
                q.name,
                "",
                label,
                f"enum: {text}",
                "-",
                f"{len(to_raw)} of {len(enum)} members",
            )
        )
        return SignalBinding(qmap, sig, raw_min, raw_max, pages, to_raw, from_raw)

    # ---------------------------------------------------------------- one message
    def plan(
        self, name: str, binds: list[SignalBinding], opts: MessageOptions | None
    ) -> MessagePlan | None:
        where = f"messages.{name}"
        msg = self.db.get_message_by_name(name)
        directions = {b.quantity.direction for b in binds}
        if len(directions) > 1:
            self.add(_E, where, f"{name} carries quantities the bench sends and receives")
            return None
        direction = directions.pop()
        ok = True
        if getattr(msg, "is_fd", False) or msg.length > 8:
            self.add(
                _E,
                where,
                f"{name}: CAN FD / DLC {msg.length} is not supported (classic CAN, 0..8 bytes)",
            )
            ok = False
        cycle_s = msg.cycle_time / 1000.0 if msg.cycle_time else None
        if direction is Direction.TX:
            if cycle_s is None:
                self.add(_E, where, f"{name} has no GenMsgCycleTime: the bench cannot schedule it")
                ok = False
            elif period_ticks(cycle_s, self.base_tick_s) is None:
                self.add(
                    _E,
                    where,
                    f"{name}: cycle time {msg.cycle_time} ms is not a multiple "
                    f"of the {self.base_tick_s * 1000:g} ms base tick",
                )
                ok = False
        elif cycle_s is None:
            self.add(
                _W,
                where,
                f"{name} has no GenMsgCycleTime (received: the bench's torque "
                "watchdog times out after 30 ms)",
            )
        prot = resolve_protection(msg, opts, where, self.add)
        bound = {b.signal.name for b in binds}
        if prot is not None:
            for holder in sorted(prot[1] & bound):
                self.add(
                    _E, where, f"{holder} holds the CRC or counter and cannot carry a quantity"
                )
                ok = False
        selectors = [s for s in msg.signals if s.is_multiplexer]
        if len(selectors) > 1:
            self.add(_E, where, f"{name}: more than one multiplexer selector is not supported")
            ok = False
        if prot is None or not ok:
            return None
        protection, holders = prot
        sigs = {s.name: s for s in msg.signals}
        fill: dict[str, int] = {}
        for s in msg.signals:
            try:
                _, _, lo, hi = raw_limits(s, self.contract.source, name)
            except ContractError:
                lo = hi = 0
            start = s.raw_initial
            fill[s.name] = int(start) if start is not None else (0 if lo <= 0 <= hi else lo)
        const_pages: set[int] = set()
        for sig_name, value in opts.constants if opts else ():
            cs = sigs.get(sig_name)
            if cs is None:
                self.add(
                    _E,
                    where,
                    f"constants.{sig_name} is not a signal of {name}"
                    f"{close_matches(sig_name, sigs)}",
                )
                ok = False
                continue
            if sig_name in bound or sig_name in holders or cs.is_multiplexer:
                self.add(
                    _E,
                    where,
                    f"constants.{sig_name}: the signal is bound, holds the "
                    "CRC/counter or selects the page",
                )
                ok = False
                continue
            _, _, lo, hi = raw_limits(cs, self.contract.source, name)
            raw = round((value - cs.offset) / cs.scale)
            if not lo <= raw <= hi:
                self.add(
                    _E,
                    where,
                    f"constants.{sig_name} = {_g(value)} outside "
                    f"{_g(lo * cs.scale + cs.offset)}..{_g(hi * cs.scale + cs.offset)}",
                )
                ok = False
                continue
            fill[sig_name] = raw
            const_pages.update(int(p) for p in cs.multiplexer_ids or ())
        consts = {c for c, _ in (opts.constants if opts else ())}
        if direction is Direction.TX:
            idle = [
                s.name
                for s in msg.signals
                if s.name not in bound | holders | consts and not s.is_multiplexer
            ]
            if idle:
                self.add(
                    _W,
                    where,
                    f"signals not mapped, sent as start value or raw 0: {', '.join(idle)}",
                )
        mux = selectors[0].name if selectors else None
        pages: tuple[int | None, ...] = (None,)
        if mux is not None:
            known = {int(p) for s in msg.signals for p in (s.multiplexer_ids or ())}
            used = {p for b in binds for p in (b.pages or ())} | const_pages
            if opts is not None and opts.pages is not None:
                bad = [p for p in opts.pages if p not in known]
                if bad:
                    self.add(
                        _E,
                        where,
                        f"pages {bad} are not multiplexer values of {name} ({sorted(known)})",
                    )
                    ok = False
                pages = tuple(opts.pages)
            else:
                pages = tuple(sorted(used)) or (min(known),)
        if not ok:
            return None
        cycle_txt = f"{msg.cycle_time:g}" if msg.cycle_time else "-"
        id_txt = f"0x{msg.frame_id:08X}" if msg.is_extended_frame else f"0x{msg.frame_id:03X}"
        page_txt = "-" if mux is None else ",".join(str(p) for p in pages)
        self.message_rows.append(
            f"  {id_txt:10s} {name:18s} {','.join(msg.senders):6s} "
            f"{direction.value:3s} {msg.length:3d} {cycle_txt:>8s} "
            f"{page_txt:>5s}  {protection.describe()}"
        )
        return MessagePlan(
            name=name,
            dbc_message=msg,
            direction=direction,
            cycle_time_s=cycle_s,
            bindings=tuple(binds),
            protection=protection,
            fill=fill,
            pages=pages,
            mux_signal=mux,
        )

    # ---------------------------------------------------------------- all
    def run(self) -> ResolvedMapping | None:
        spec = self.spec
        self.nodes()
        catalogue = quantity_catalogue()
        bound_names = {q.quantity.name for q in spec.quantities}
        for name, q in catalogue.items():
            if q.name in bound_names:
                if q.name in spec.not_mapped:
                    self.add(_W, "bench", f"not_mapped lists {q.name}, which is mapped")
                continue
            if q.required and q.name not in spec.not_mapped:
                self.add(
                    _E,
                    f"quantities.{name}",
                    f"required quantity ({q.describe()}) is not "
                    "mapped; bind it or list it in [bench] "
                    "not_mapped",
                )
        optional_tx = [
            q.name
            for q in catalogue.values()
            if q.direction is Direction.TX and not q.required and q.name not in bound_names
        ]
        if optional_tx:
            self.add(
                _W,
                "quantities",
                f"not mapped, the controller does not get them: {', '.join(optional_tx)}",
            )
        if "torque_enable" not in bound_names:
            self.add(
                _W,
                "quantities.torque_enable",
                "not mapped: every valid torque command counts as enabled",
            )
        if "mcu_mode" not in bound_names:
            self.add(
                _W, "quantities.mcu_mode", "not mapped: the controller's mode is traced as OFF"
            )
        by_message: dict[str, list[SignalBinding]] = defaultdict(list)
        seen: dict[tuple[str, str], str] = {}
        for qmap in spec.quantities:
            b = self.bind(qmap)
            if b is None:
                continue
            key = (qmap.message, qmap.signal)
            if key in seen:
                self.add(
                    _E, qmap.where, f"{qmap.message}.{qmap.signal} already carries {seen[key]}"
                )
                continue
            seen[key] = qmap.quantity.name
            by_message[qmap.message].append(b)
        rx = {
            m: bs
            for m, bs in by_message.items()
            if any(b.quantity.direction is Direction.RX for b in bs)
        }
        if len(rx) > 1:
            parts = "; ".join(f"{m}: {', '.join(b.name for b in bs)}" for m, bs in rx.items())
            self.add(
                _E, "quantities", f"the received quantities must share one message, are in {parts}"
            )
        names = [m.name for m in self.db.messages]
        for name, opts in spec.messages.items():
            if name not in names:
                self.add(
                    _E,
                    opts.where,
                    f"message {name!r} is not in {self.dbc_name}{close_matches(name, names)}",
                )
            elif name not in by_message:
                self.add(_W, opts.where, f"{name} carries no mapped quantity (options unused)")
        plans: dict[str, MessagePlan] = {}
        for name, binds in by_message.items():
            p = self.plan(name, binds, spec.messages.get(name))
            if p is not None:
                plans[name] = p
        data_ids: dict[int, str] = {}
        for p in plans.values():
            if p.protection.kind == "P01":
                other = data_ids.setdefault(p.protection.data_id, p.name)
                if other != p.name:
                    self.add(
                        _E,
                        f"messages.{p.name}",
                        f"data_id 0x{p.protection.data_id:04X} is also used by {other}",
                    )
        for m in self.db.messages:
            if m.name not in by_message and set(m.senders) & self.plant:
                self.add(
                    _W,
                    f"messages.{m.name}",
                    f"sent by {', '.join(m.senders)} in the DBC "
                    "but not mapped: the bench does not send it",
                )
        if any(f.severity is Severity.ERROR for f in self.findings):
            return None
        return ResolvedMapping(
            source=spec.source,
            contract=self.contract,
            plant_nodes=spec.plant_nodes,
            ecu_node=spec.ecu_node,
            messages=plans,
        )
