"""Fault injection between the nodes and the bus, on simulated time.

A :class:`FaultyBus` sits between a node (plant or ECU) and its python-can bus and passes
what the node sends through the :class:`FaultInjector`, which drops, delays, duplicates,
reorders or corrupts frames, floods the bus or silences a sender while a fault's window is
open (kinds and specs: :mod:`hil.faults.specs`). Faults act on the *sending* side, so every
other node and the frame log see the same faulty traffic, as on a real wire. Time is data:
the runner calls :meth:`FaultInjector.advance` with the simulated bus time of each tick; no
clock is read. Random choices come from one seeded generator per fault.

Two bus-level models: a babbling node takes ``load`` of the bit rate every tick and the rest
is arbitrated by ID with one transmit mailbox per (node, ID), a newer frame overwriting a
queued one; error frames raise the sender's transmit error counter by 8 per destroyed
attempt (-1 per success) and at 256 the sender goes bus-off until ``restart_s`` later
(SocketCAN ``restart-ms``).

The injector also watches the reaction (:meth:`FaultInjector.observe`, after every tick): the
ECU's fault word and safe state, what MCU_Status carried on the bus, the inverter watchdog and
the motor torque, and reports per fault when it was detected, when the safe reaction held and
when both sides were healthy again (:meth:`FaultInjector.report`).
"""

from __future__ import annotations

import heapq
import math
import random
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import can

import dbc
from dbc.codec import FRAME_DLC
from dbc.e2e_profiles import P01_COUNTER_MODULUS, p01_counter, p01_protect
from hil.faults.specs import (
    DEFAULT_TARGET,
    ECU_NODE,
    KINDS,
    SIDES,
    FaultSpec,
    FaultSpecError,
    KindInfo,
    Mechanism,
    fault_from_table,
    parse_fault_spec,
    parse_fault_specs,
    random_faults,
    resolve_signal,
    side_messages,
    split_scenario_faults,
    targets,
)

__all__ = [
    "DEFAULT_TARGET",
    "KINDS",
    "RECOVERY_HOLD_S",
    "SIDES",
    "TORQUE_ZERO_NM",
    "FaultInjector",
    "FaultSpec",
    "FaultSpecError",
    "FaultyBus",
    "KindInfo",
    "Mechanism",
    "fault_from_table",
    "parse_fault_spec",
    "parse_fault_specs",
    "random_faults",
    "split_scenario_faults",
    "targets",
]

_EPS_S = 1e-9
#: |motor torque| below which the torque counts as gone, Nm
TORQUE_ZERO_NM = 0.5
#: healthy this long after a fault ended = recovered; later reactions are not the fault's
RECOVERY_HOLD_S = 0.5


# ------------------------------------------------------------------ the bus wrapper
class FaultyBus:
    """A node's bus seen through the injector: ``send`` goes through the active faults,
    ``recv`` and ``shutdown`` pass through. Anything else is the wrapped bus's."""

    def __init__(self, bus: Any, side: str, injector: FaultInjector) -> None:
        self.bus = bus
        self.side = side
        self._injector = injector

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._injector._send(self.side, msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self.bus.recv(timeout)  # type: ignore[no-any-return]

    def shutdown(self) -> None:
        self.bus.shutdown()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.bus, name)


#: arbitration ID of the error frames (SocketCAN error class CAN_ERR_PROT, not a message ID)
ERROR_FRAME_ID = 0x008
#: kinds that rewrite the payload of a full contract frame
_PAYLOAD_KINDS = frozenset({"crc", "counter-frozen", "counter-skip", "stuck", "out-of-range"})


def _copy(msg: can.Message, data: bytes | bytearray | None = None) -> can.Message:
    d = bytearray(msg.data if data is None else data)
    return can.Message(
        timestamp=msg.timestamp,
        arbitration_id=msg.arbitration_id,
        is_extended_id=msg.is_extended_id,
        data=d,
        dlc=len(d),
    )


class _Fault:
    """One fault with its resolved target and run-time state."""

    def __init__(self, index: int, spec: FaultSpec, c: dbc.Contract, seed: int) -> None:
        self.index = index
        self.spec = spec
        self.info = KINDS[spec.kind]
        self.rng = random.Random(seed * 1_000_003 + index)
        self.start_s = spec.start_s
        self.end_s = math.inf if spec.end_s is None else spec.end_s
        msg_name = spec.target.partition(".")[0]
        self.signal: str | None = None
        self.raw: int | None = None
        if self.info.targets == "signal":
            msg_name, self.signal, self.raw = resolve_signal(c, spec, FaultSpecError)
            names: tuple[str, ...] = (msg_name,)
        elif spec.target in SIDES:
            names = side_messages(c, spec.target)
        else:
            names = (msg_name,)
        self.sides: set[str] = {"ecu" if c.sender(n) == ECU_NODE else "plant" for n in names}
        if spec.target in SIDES:
            self.sides = {spec.target}
        self.ids = frozenset(c.message(n).frame_id for n in names)
        self.data_ids = {c.message(n).frame_id: dbc.message_codec(c, n).data_id for n in names}
        self.dbc_msgs = {c.message(n).frame_id: c.message(n) for n in names}
        self.state: dict[int, Any] = {}
        self.held: list[tuple[float, int, str, can.Message]] = []
        self.ended_at_s: float | None = None
        self.first_hit_s: float | None = None
        self.affected = 0
        self.dropped = 0
        self.added = 0

    def hit(self, t_s: float) -> None:
        self.affected += 1
        if self.first_hit_s is None:
            self.first_hit_s = t_s

    def done(self, t_s: float) -> bool:
        if self.info.name == "burst":
            n = int(self.spec.param("n") or 0)
            if len(self.state) == len(self.ids) and all(v >= n for v in self.state.values()):
                return True
        return t_s >= self.end_s - _EPS_S

    # -- per-frame actions: return the frames that go on (none, one or two)
    def apply(self, msg: can.Message, side: str, inj: FaultInjector) -> list[can.Message]:
        fid = msg.arbitration_id
        if fid not in self.ids or (self.info.name in _PAYLOAD_KINDS and len(msg.data) != FRAME_DLC):
            return [msg]  # not a target, or already cut short by an overlapping fault
        kind, t = self.info.name, inj.t_s
        p = self.spec.param("p") if "p" in self.info.params else None
        if p is not None and p < 1.0 and self.rng.random() >= p:
            return [msg]
        if kind in ("drop", "silent"):
            self.hit(t)
            self.dropped += 1
            return []
        if kind == "burst":
            n = self.state.get(fid, 0)
            if n >= int(self.spec.param("n") or 0):
                return [msg]
            self.state[fid] = n + 1
            self.hit(t)
            self.dropped += 1
            return []
        self.hit(t)
        if kind == "delay":
            self._hold(t + float(self.spec.param("d_s") or 0.0), side, msg)
            return []
        if kind == "reorder":
            first = self.state.pop(fid, None)
            if first is None:
                self.state[fid] = msg
                return []
            return [msg, first]
        if kind == "duplicate":
            self.added += 1
            return [msg, _copy(msg)]
        data = bytearray(msg.data)
        if kind == "crc":
            data[0] ^= 0xFF
        elif kind in ("counter-frozen", "counter-skip"):
            c = p01_counter(bytes(data))
            if kind == "counter-frozen":
                c = self.state.setdefault(fid, c)
            else:
                k = self.state[fid] = self.state.get(fid, 0) + 1
                c = (c + k) % P01_COUNTER_MODULUS
            p01_protect(data, self.data_ids[fid], counter=c)
        elif kind in ("stuck", "out-of-range"):
            m = self.dbc_msgs[fid]
            raw = m.decode_simple(bytes(data), decode_choices=False, scaling=False)
            assert self.signal is not None
            value = (
                self.raw if self.raw is not None else self.state.setdefault(fid, raw[self.signal])
            )
            raw[self.signal] = value
            data = bytearray(m.encode(raw, scaling=False, padding=False, strict=False))
            p01_protect(data, self.data_ids[fid])
        elif kind == "dlc":
            return [_copy(msg, data[: int(self.spec.param("dlc") or 0)])]
        return [_copy(msg, data)]

    def _hold(self, due_s: float, side: str, msg: can.Message) -> None:
        heapq.heappush(self.held, (due_s, self.affected, side, msg))

    def release(self, t_s: float, everything: bool) -> list[tuple[str, can.Message]]:
        out = []
        while self.held and (everything or self.held[0][0] <= t_s + _EPS_S):
            _, _, side, msg = heapq.heappop(self.held)
            out.append((side, msg))
        if everything and self.info.name == "reorder":
            side = next(iter(self.sides))
            out += [(side, m) for m in self.state.values()]
            self.state.clear()
        return out


@dataclass
class _Reaction:
    """What was seen of one fault's reaction (times in s; None = not seen)."""

    detected_at_s: float | None = None
    detected_by: str | None = None
    ecu_fault: str | None = None
    ecu_fault_word: int = 0
    ecu_safe_at_s: float | None = None
    reported_at_s: float | None = None
    inverter_zero_at_s: float | None = None
    torque_zero_at_s: float | None = None
    last_unhealthy_s: float | None = None
    healthy_since_s: float | None = None
    closed_at_s: float | None = None


class FaultInjector:
    """Applies :class:`FaultSpec` s to the frames of the plant and the ECU side.

    Parameters
    ----------
    specs:
        The faults (any order; windows may overlap).
    dt_s:
        Base tick of the run, s (the bus-load model's time slice).
    seed:
        Seed of the random choices (one generator per fault).
    contract:
        The CAN contract (default: the shipped one).
    """

    def __init__(
        self,
        specs: Sequence[FaultSpec],
        *,
        dt_s: float = 1e-3,
        seed: int = 0,
        contract: dbc.Contract | None = None,
    ) -> None:
        c = contract or dbc.load_contract()
        self.contract = c
        self.dt_s = dt_s
        self._seed = seed
        self.faults = [_Fault(i, s, c, seed) for i, s in enumerate(specs)]
        self._order = sorted(self.faults, key=lambda f: (f.start_s, f.index))
        self._next = 0
        self._on: list[_Fault] = []
        self._on_side: dict[str, list[_Fault]] = {s: [] for s in SIDES}
        self.buses: dict[str, Any] = {}
        self.no_ecu = False
        self.t_s = 0.0
        self.sent_in: Counter[str] = Counter()  # frames the nodes handed over
        self.on_bus: Counter[str] = Counter()  # frames put on the wire (faulty ones included)
        self.reactions = {f.index: _Reaction() for f in self.faults}
        self._open: list[_Fault] = []
        #: onsets of reactions while no fault was being watched (false alarms of the SUT)
        self.spurious_s: list[float] = []
        self._was_healthy = True
        # bus-load model (babble): per-tick bit budget and one mailbox per (side, ID)
        self._bits_per_tick = c.baudrate_bps * dt_s
        self._budget = math.inf
        self._mailbox: dict[tuple[int, str], tuple[can.Message, _Fault]] = {}
        self._babble_acc = 0.0
        # error counters (error-frames): per side
        self._tec: Counter[str] = Counter()
        self._bus_off: dict[str, tuple[float, _Fault]] = {}
        used = {c.message(n).frame_id for n in c.message_names}
        self.babble_id_default = next(i for i in range(0x800) if i not in used)

    # ---------------------------------------------------------------- wiring
    def wrap(self, plant_bus: Any, ecu_bus: Any) -> tuple[Any, Any]:
        """The runner's ``wrap_buses`` hook: wrap both nodes' buses."""
        self.buses = {"plant": plant_bus, "ecu": ecu_bus}
        self.no_ecu = ecu_bus is None  # nothing to react: reactions are not observed
        return (
            FaultyBus(plant_bus, "plant", self),
            FaultyBus(ecu_bus, "ecu", self) if ecu_bus is not None else None,
        )

    def add(self, spec: FaultSpec) -> None:
        """Schedule one more fault while running (a bench test's ``inject``).

        Its window must not start before the bus time already reached (:attr:`t_s`); it
        opens at the next :meth:`advance` at or after its start. The seed of its random
        choices follows from the run's seed and its position, as for the faults given first.
        """
        if spec.start_s < self.t_s - _EPS_S:
            raise FaultSpecError(
                f"fault {spec.text()}: starts at {spec.start_s:g} s, before the bus time "
                f"{self.t_s:g} s already reached"
            )
        f = _Fault(len(self.faults), spec, self.contract, self._seed)
        self.faults.append(f)
        self.reactions[f.index] = _Reaction()
        later = self._order[self._next :]
        later.append(f)
        later.sort(key=lambda g: (g.start_s, g.index))
        self._order[self._next :] = later

    def _kinds_on(self, kind: str) -> list[_Fault]:
        return [f for f in self._on if f.info.name == kind]

    # ---------------------------------------------------------------- per tick
    def advance(self, t_s: float) -> None:
        """Start of a tick: ``t_s`` is the bus time of the frames sent in it."""
        self.t_s = t = t_s
        changed = False
        while self._next < len(self._order) and self._order[self._next].start_s <= t + _EPS_S:
            f = self._order[self._next]
            self._next += 1
            for o in list(self._open):  # a new fault after an earlier one ended: close it
                if o.ended_at_s is not None and o.ended_at_s <= t + _EPS_S:
                    self._close(o, t)
            self._on.append(f)
            self._open.append(f)
            changed = True
        for f in list(self._on):
            if f.done(t):
                self._on.remove(f)
                f.ended_at_s = t
                changed = True
                for side, m in f.release(t, everything=True):
                    self._transmit(side, m, t)
        if changed:
            self._on_side = {
                s: [
                    f
                    for f in self._on
                    if s in f.sides and f.info.name not in ("babble", "error-frames")
                ]
                for s in SIDES
            }
        for f in self._on:
            if f.held:
                for side, m in f.release(t, everything=False):
                    self._transmit(side, m, t)
        self._babble_tick(t)

    def _babble_tick(self, t: float) -> None:
        babble = self._kinds_on("babble")
        if not babble and not self._mailbox:
            self._budget = math.inf
            return
        load = min(1.0, sum(float(f.spec.param("load") or 0.0) for f in babble))
        self._budget = (1.0 - load) * self._bits_per_tick
        for key in sorted(self._mailbox):  # lower ID wins arbitration
            m = self._mailbox[key][0]
            bits = dbc.frame_bits_worst_case(m.dlc, m.is_extended_id)
            if bits > self._budget and babble:
                break
            del self._mailbox[key]
            self._budget -= bits
            m.timestamp = t
            self._wire(key[1], m)
        for f in babble:
            given = f.spec.param("id")
            fid = int(given) if given is not None else self.babble_id_default
            side = next(iter(f.sides))
            if self.buses.get(side) is None:
                continue  # no node on that side (a run without the ECU): no babbler
            bits = dbc.frame_bits_worst_case(FRAME_DLC)
            self._babble_acc += float(f.spec.param("load") or 0.0) * self._bits_per_tick / bits
            while self._babble_acc >= 1.0:
                self._babble_acc -= 1.0
                f.hit(t)
                f.added += 1
                self._wire(
                    side,
                    can.Message(
                        timestamp=t,
                        arbitration_id=fid,
                        is_extended_id=False,
                        data=b"\xff" * FRAME_DLC,
                    ),
                )
        if not babble:
            self._budget = math.inf

    # ---------------------------------------------------------------- send path
    def _send(self, side: str, msg: can.Message) -> None:
        self.sent_in[side] += 1
        frames = [msg]
        for f in self._on_side[side]:
            frames = [out for m in frames for out in f.apply(m, side, self)]
        for m in frames:
            self._transmit(side, m, self.t_s)

    def _transmit(self, side: str, msg: can.Message, t: float) -> None:
        """Arbitration and error handling of one frame that leaves a node's controller."""
        msg.timestamp = t
        off = self._bus_off.get(side)
        if off is not None:  # bus-off lasts until the restart, even after the fault ended
            until, cause = off
            if t < until - _EPS_S:
                cause.hit(t)
                cause.dropped += 1
                return
            del self._bus_off[side]  # restart (restart-ms): error counter cleared
            self._tec[side] = 0
        for f in self._kinds_on("error-frames"):
            if side not in f.sides:
                continue
            p = float(f.spec.param("p") or 0.0)
            while f.rng.random() < p:  # each attempt destroyed: error frame, TEC += 8
                f.hit(t)
                f.added += 1
                self._wire(
                    side,
                    can.Message(
                        timestamp=t,
                        arbitration_id=ERROR_FRAME_ID,
                        is_extended_id=False,
                        is_error_frame=True,
                        dlc=0,
                    ),
                )
                self._tec[side] += 8
                if self._tec[side] > 255:  # bus-off: this frame and the next are lost
                    self._bus_off[side] = (t + float(f.spec.param("restart_s") or 0.0), f)
                    f.dropped += 1
                    return
            self._tec[side] = max(0, self._tec[side] - 1)
        bits = dbc.frame_bits_worst_case(msg.dlc, msg.is_extended_id)
        key = (msg.arbitration_id, side)
        if self._budget < math.inf and (self._mailbox or bits > self._budget):
            babble = self._kinds_on("babble")
            cause = babble[0] if babble else self._mailbox[next(iter(self._mailbox))][1]
            if key in self._mailbox:  # the newer frame overwrites the queued one
                cause.dropped += 1
            cause.hit(t)
            self._mailbox[key] = (msg, cause)
            return
        self._budget -= bits
        self._wire(side, msg)

    def _wire(self, side: str, msg: can.Message) -> None:
        self.buses[side].send(msg)
        self.on_bus[side] += 1

    # ---------------------------------------------------------------- reactions
    def observe(self, t_s: float, plant_node: Any, ecu_node: Any) -> None:
        """After a tick: record the reactions of the ECU and the inverter at ``t_s``."""
        if ecu_node is None:
            return
        out = getattr(ecu_node, "outputs", None)
        word = out.fault_word if out is not None else 0
        ecu_safe = bool(out.safe_state) if out is not None else False
        wd_zero = bool(plant_node.watchdog.tripped)
        st = plant_node.mcu_status
        reported = st is not None and (st.fault_word != 0 or st.safe_state)
        torque_zero = abs(plant_node.readings.motor_torque_nm) <= TORQUE_ZERO_NM
        healthy = word == 0 and not ecu_safe and not wd_zero
        onset, self._was_healthy = self._was_healthy and not healthy, healthy
        if not self._open:
            if onset and out is not None:
                self.spurious_s.append(t_s)
            return
        for f in list(self._open):
            r = self.reactions[f.index]
            if not healthy:
                if r.detected_at_s is None:
                    r.detected_at_s = t_s
                    r.detected_by = "ecu" if (word or ecu_safe) else "inverter"
                r.last_unhealthy_s = t_s
                r.healthy_since_s = None
            elif r.last_unhealthy_s is not None and r.healthy_since_s is None:
                r.healthy_since_s = t_s
            if healthy and f.ended_at_s is not None:
                since = max(f.ended_at_s, r.healthy_since_s or f.ended_at_s)
                if t_s - since >= RECOVERY_HOLD_S - _EPS_S:
                    self._close(f, t_s)
            if r.detected_at_s is None:
                continue
            if word and r.ecu_fault is None and out is not None:
                r.ecu_fault = dbc.McuFault(int(out.active_fault)).name
            r.ecu_fault_word |= word
            if ecu_safe and r.ecu_safe_at_s is None:
                r.ecu_safe_at_s = t_s
            if wd_zero and r.inverter_zero_at_s is None:
                r.inverter_zero_at_s = t_s
            if reported and r.reported_at_s is None:
                r.reported_at_s = t_s
            if torque_zero and r.torque_zero_at_s is None and (ecu_safe or wd_zero):
                r.torque_zero_at_s = t_s

    def _close(self, f: _Fault, t_s: float) -> None:
        self._open.remove(f)
        self.reactions[f.index].closed_at_s = t_s

    def report(self) -> list[dict[str, Any]]:
        """Per fault, in spec order: what was injected and how the system reacted.

        A fault is watched from its start until both sides have been healthy (no ECU fault,
        no safe state, watchdog clear) for :data:`RECOVERY_HOLD_S` after its end, the next
        fault starts after its end, or the run ends. ``detected_at_s``: first tick the ECU
        had a fault or the watchdog was tripped; ``safe_state_at_s``: first tick the ECU was
        in SAFE_RAMP/SAFE or the watchdog held the torque at zero; ``recovered_at_s``: start
        of the healthy stretch that closed the watch (None: never unhealthy, or still
        unhealthy at the end). Reactions while no fault is watched are in
        :attr:`spurious_s`.
        ``outcome``: ``recovered``; ``not_detected`` (frames were hit, nothing reacted);
        ``not_recovered`` / ``active_at_end`` (still unhealthy when the next fault began or
        the run ended, after / before the fault's end); ``not_injected`` (no frame was hit);
        ``no_ecu`` (a run without the ECU: nothing to react). ``frames_dropped`` counts the
        frames that never reached the wire (lost, overwritten, still held at the end),
        ``frames_added`` the duplicates, flood and error frames it put there.
        """
        out = []
        for f in self.faults:
            r = self.reactions[f.index]
            pending = len(f.held) + (len(f.state) if f.info.name == "reorder" else 0)
            pending += sum(1 for _, cause in self._mailbox.values() if cause is f)
            safe = [x for x in (r.ecu_safe_at_s, r.inverter_zero_at_s) if x is not None]
            if f.first_hit_s is None:
                outcome = "not_injected"
            elif self.no_ecu:
                outcome = "no_ecu"
            elif r.detected_at_s is None:
                outcome = "not_detected"
            elif r.healthy_since_s is not None:
                outcome = "recovered"
            else:
                outcome = "active_at_end" if f.ended_at_s is None else "not_recovered"
            out.append(
                {
                    "kind": f.spec.kind,
                    "target": f.spec.target,
                    "spec": f.spec.text(),
                    "start_s": round(f.start_s, 6),
                    "end_s": None if f.ended_at_s is None else round(f.ended_at_s, 6),
                    "detected_at_s": _r(r.detected_at_s),
                    "safe_state_at_s": _r(min(safe) if safe else None),
                    "recovered_at_s": _r(r.healthy_since_s),
                    "outcome": outcome,
                    "expected": f.info.mechanism.value,
                    "detected_by": r.detected_by,
                    "ecu_fault": r.ecu_fault,
                    "ecu_fault_word": r.ecu_fault_word,
                    "ecu_safe_at_s": _r(r.ecu_safe_at_s),
                    "reported_at_s": _r(r.reported_at_s),
                    "inverter_zero_at_s": _r(r.inverter_zero_at_s),
                    "torque_zero_at_s": _r(r.torque_zero_at_s),
                    "first_hit_s": _r(f.first_hit_s),
                    "frames_affected": f.affected,
                    "frames_dropped": f.dropped + pending,
                    "frames_added": f.added,
                    "frames_pending_at_end": pending,
                }
            )
        return out


def _r(x: float | None) -> float | None:
    return None if x is None else round(x, 6)
