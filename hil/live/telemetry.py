"""Telemetry: one JSON snapshot per node at a fixed rate, as UDP datagrams.

A datagram is one JSON object PlotJuggler's "UDP Server" (JSON protocol) reads: nested
objects of numbers, with ``timestamp`` (simulated time, s) for its x axis. Strings (units,
mode names) are ignored by PlotJuggler and read by ``hil monitor``; the units, which do not
change, come with the first snapshot and every :data:`UNITS_EVERY` th after it::

    {"timestamp": 1.25, "seq": 25, "source": "bench", "wall_s": ..., "tick": 1250,
     "clock": "virtual", "paused": 0,
     "plant": {"signals": {"VCU_Vehicle": {"vehicle_speed_kmh": 21.3, ...}, ...},
               "units": {"VCU_Vehicle": {"vehicle_speed_kmh": "km/h", ...}, ...},
               "age_s": {"MCU_TorqueCmd": 0.004, ...},
               "state": {"vehicle_speed_kmh": 21.3, ...},   # trace columns
               "node": {"inverter_state": 1, "mcu_mode": 2, ...},
               "watchdog": {"tripped": 0, "trips": 0, "rejects": 0, ...},
               "messages": {"VCU_Vehicle": {"count": 125, "period_ms": 10.0,
                                            "cycle_ms": 10.0, "dir": "tx"}, ...},
               "rejects": {"crc": 0, ...}},
     "ecu": {...same families, "node": {"mode": 2, "mode_name": "DRIVE", "fault_word": 0,
             "safe_state": 0, ...}},
     "lateness_ms": {"p50": 0.0, "p99": 0.0, "max": 0.0, "missed": 0, "n": 0},
     "telemetry": {"sent": 24, "dropped": 0, "errors": 0}}

Publishing never blocks the tick: the socket is non-blocking, a full socket drops the
snapshot and counts it (``dropped``); a snapshot is built only when one is due.
"""

from __future__ import annotations

import json
import math
import socket
import time
from collections.abc import Callable
from dataclasses import fields
from typing import Any

import numpy as np

import dbc
from dbc.parser import RejectReason
from dbc.records import record_type
from hil.io.trace import TRACE_COLUMNS, TRACE_UNITS
from hil.live.address import Address

__all__ = [
    "DEFAULT_RATE_HZ",
    "LATENESS_WINDOW",
    "MAX_DATAGRAM_BYTES",
    "UNITS_EVERY",
    "NodeTelemetry",
    "TelemetryPublisher",
    "ecu_snapshot",
    "lateness_ms",
    "plant_snapshot",
]

DEFAULT_RATE_HZ = 20.0
#: lateness statistics over the last this many ticks (cheap at 20 Hz, follows the load)
LATENESS_WINDOW = 1000
#: the units (constant) go with the first snapshot and every this many after it
UNITS_EVERY = 20
#: a snapshot larger than this is not sent (counted as an error): a UDP datagram's limit
MAX_DATAGRAM_BYTES = 60000

_UNITS: dict[tuple[str, str], str] = {}


def _unit(message: str, field: str, contract: dbc.Contract) -> str:
    key = (message, field)
    u = _UNITS.get(key)
    if u is None:
        from dbc.records import bindings

        b = next((b for b in bindings(record_type(message)) if b.field == field), None)
        u = "-"
        if b is not None:
            try:
                sig = contract.database.get_message_by_name(message).get_signal_by_name(b.signal)
                u = sig.unit or "-"
            except KeyError:
                u = "-"
        _UNITS[key] = u
    return u


def _number(v: Any) -> float | int | None:
    """A JSON number (bools and enums as integers); None (null) for NaN, inf or no value."""
    if type(v) is float:  # the common case first (this runs ~100 times per snapshot)
        return v if math.isfinite(v) else None
    if isinstance(v, bool | int):
        return int(v)
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _record_values(rec: Any) -> dict[str, float | int | None]:
    return {f.name: _number(getattr(rec, f.name)) for f in fields(rec)}


def _signals(
    records: dict[str, Any], contract: dbc.Contract, with_units: bool
) -> tuple[dict[str, Any], dict[str, Any] | None]:
    sig = {m: _record_values(r) for m, r in records.items() if r is not None}
    if not with_units:
        return sig, None
    units = {m: {f: _unit(m, f, contract) for f in vals} for m, vals in sig.items()}
    return sig, units


def _cycle_ms(cycle_time_s: Callable[[str], float], message: str) -> float | None:
    """The DBC cycle time of a message, ms (None: none in the DBC, or not in it)."""
    try:
        return round(cycle_time_s(message) * 1e3, 3)
    except (KeyError, ValueError, dbc.ContractError):
        return None


def _rejects(stats: Any) -> dict[str, int]:
    """Rejected frames by reason, every reason (zeros too), e.g. ``crc_mismatch``."""
    by = stats.by_reason
    return {r.value: int(by.get(r, 0)) for r in RejectReason}


def _last_accepted(supervisor: Any, message: str) -> float | None:
    try:
        return supervisor.last_accepted_s(message)  # type: ignore[no-any-return]
    except KeyError:  # a message the supervisor does not watch
        return None


class _Rates:
    """Message counts between snapshots -> measured period (simulated time)."""

    def __init__(self) -> None:
        self._last: dict[str, tuple[float, int]] = {}
        self.period_ms: dict[str, float | None] = {}
        self.changed_s: dict[str, float] = {}

    def update(self, t_s: float, counts: dict[str, int]) -> None:
        for m, n in counts.items():
            prev = self._last.get(m)
            if prev is None:
                self._last[m] = (t_s, n)
                self.changed_s[m] = t_s
                self.period_ms[m] = None
                continue
            t0, n0 = prev
            if n != n0:
                self.changed_s[m] = t_s
            if t_s - t0 >= 1.0:  # one frame more or less in a window is 1 % at 10 ms
                dn = n - n0
                self.period_ms[m] = round((t_s - t0) / dn * 1e3, 3) if dn > 0 else None
                self._last[m] = (t_s, n)


def plant_snapshot(
    plant: Any,
    rates: _Rates,
    *,
    overrides: dict[str, dict[str, Any]] | None = None,
    with_units: bool = True,
) -> dict[str, Any]:
    """The plant node's part of a snapshot (see the module docstring); the units (constant)
    only ``with_units``."""
    t = plant.t_s()
    contract = plant.contract
    sent = plant.records() if plant.packer is not None else {}
    received = dict(plant.latest)
    sig, units = _signals({**sent, **received}, contract, with_units)
    counts = {m: int(n) for m, n in plant.sent.items()}
    stats = plant.parser.stats
    for m, n in getattr(stats, "accepted", {}).items():
        counts[m] = int(n)
    rates.update(t, counts)
    ages: dict[str, float] = {}
    for m in sig:
        last = _last_accepted(plant.supervisor, m) if m in received else rates.changed_s.get(m)
        ages[m] = round(max(0.0, t - last), 4) if last is not None else -1.0
    row = plant.trace_row()
    w = plant.watchdog
    st = plant.mcu_status
    messages = {}
    for m, n in counts.items():
        own = m in plant.sent
        messages[m] = {
            "count": n,
            "period_ms": rates.period_ms.get(m),
            # the plant's own messages may be a supplier DBC's (a mapping): its schedule
            "cycle_ms": _cycle_ms(plant.cycle_time_s if own else contract.cycle_time_s, m),
            "dir": "tx" if own else "rx",
        }
    out: dict[str, Any] = {
        "signals": sig,
        "age_s": ages,
        "state": {c: _number(v) for c, v in zip(TRACE_COLUMNS, row)},
        "node": {
            "inverter_state": int(plant.inv_state),
            "inverter_state_name": plant.inv_state.name,
            "mcu_mode": int(plant.mcu_mode),
            "mcu_fault_word": int(st.fault_word) if st is not None else 0,
            "mcu_safe_state": int(bool(st.safe_state)) if st is not None else 0,
            "overrides": sorted(f"{m}.{f}" for m, d in (overrides or {}).items() for f in d),
        },
        "watchdog": {
            "tripped": int(w.tripped),
            "trips": int(w.trips),
            "rejects": int(w.rejects),
            "implausible": int(w.implausible),
            "applied_nm": _number(w.applied_nm),
        },
        "messages": messages,
        "rejects": _rejects(stats),
    }
    if units is not None:
        out["units"] = units
        out["state_units"] = {c: TRACE_UNITS.get(c, "-") for c in TRACE_COLUMNS}
    return out


def ecu_snapshot(
    ecu: Any, now_s: float, rates: _Rates, *, with_units: bool = True
) -> dict[str, Any]:
    """The ECU emulator's part of a snapshot: received inputs, outputs, mode, fault word."""
    contract = ecu.contract
    received = {cls.MESSAGE: rec for cls, rec in ecu.latest.items()}
    o = ecu.outputs
    sent: dict[str, Any] = {}
    if o is not None:
        sent[dbc.TorqueCmd.MESSAGE] = dbc.TorqueCmd(
            torque_nm=o.torque_cmd_nm, enable=o.enable, mode=dbc.McuMode(int(o.mode))
        )
        sent[dbc.McuStatus.MESSAGE] = dbc.McuStatus(
            fault_word=o.fault_word,
            active_fault=dbc.McuFault(int(o.active_fault)),
            torque_avail_nm=min(max(o.torque_avail_nm, 0.0), 100.0),
            fill_active=o.fill_active,
            anti_jerk_active=o.antijerk_active,
            safe_state=o.safe_state,
        )
    sig, units = _signals({**received, **sent}, contract, with_units)
    stats = ecu.parser.stats
    counts = {m: int(n) for m, n in ecu.sent.items()}
    for m, n in getattr(stats, "accepted", {}).items():
        counts[m] = int(n)
    rates.update(now_s, counts)
    ages: dict[str, float] = {}
    for m in sig:
        last = _last_accepted(ecu.supervisor, m) if m in received else rates.changed_s.get(m)
        ages[m] = round(max(0.0, now_s - last), 4) if last is not None else -1.0
    messages = {}
    for m, n in counts.items():
        messages[m] = {
            "count": n,
            "period_ms": rates.period_ms.get(m),
            "cycle_ms": _cycle_ms(contract.cycle_time_s, m),
            "dir": "tx" if m in ecu.sent else "rx",
        }
    mode = dbc.McuMode(int(o.mode)) if o is not None else None
    out: dict[str, Any] = {
        "signals": sig,
        "age_s": ages,
        "node": {
            "mode": int(mode) if mode is not None else -1,
            "mode_name": mode.name if mode is not None else "OFF",
            "fault_word": int(o.fault_word) if o is not None else 0,
            "active_fault": int(o.active_fault) if o is not None else 0,
            "active_fault_name": dbc.McuFault(int(o.active_fault)).name if o else "NONE",
            "safe_state": int(bool(o.safe_state)) if o is not None else 0,
            "steps": int(ecu.steps),
        },
        "messages": messages,
        "rejects": _rejects(stats),
    }
    if units is not None:
        out["units"] = units
    return out


def lateness_ms(clock: Any) -> dict[str, float]:
    """Tick lateness over the last :data:`LATENESS_WINDOW` ticks, ms (zeros: virtual clock)."""
    stats = getattr(clock, "stats", None)
    if stats is None or not stats.samples_s:
        return {"p50": 0.0, "p99": 0.0, "max": 0.0, "missed": 0, "n": 0}
    a = np.asarray(stats.samples_s[-LATENESS_WINDOW:], dtype=float) * 1e3
    p50, p99 = np.percentile(a, (50, 99))
    return {
        "p50": round(float(p50), 4),
        "p99": round(float(p99), 4),
        "max": round(float(a.max()), 4),
        "missed": int(stats.missed),
        "n": len(stats.samples_s),
    }


class TelemetryPublisher:
    """Sends snapshots to one address, non-blocking, at ``rate_hz``.

    Parameters
    ----------
    address:
        Where to send (``udp://127.0.0.1:PORT``; a non-loopback host only if given).
    rate_hz:
        Snapshots per second of simulated time (virtual clock) or of wall time (wall clock).
    wall:
        Pace on the wall clock (``time.perf_counter``) instead of simulated time.
    """

    def __init__(self, address: Address, *, rate_hz: float = DEFAULT_RATE_HZ, wall: bool) -> None:
        if not (math.isfinite(rate_hz) and 0.1 <= rate_hz <= 1000.0):
            from hil.errors import ConfigError

            raise ConfigError(f"--telemetry-rate {rate_hz:g}: must be in 0.1..1000 Hz")
        self.address = address
        self.period_s = 1.0 / rate_hz
        self.wall = wall
        self.sock = socket.socket(address.family, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.sent = 0
        self.bytes_sent = 0
        self.dropped = 0
        self.errors = 0
        self.seq = 0
        self._next = -math.inf

    def due(self, t_s: float) -> bool:
        """A snapshot is due at simulated time ``t_s`` (or now, on the wall clock)."""
        now = time.perf_counter() if self.wall else t_s
        if now + 1e-9 < self._next:
            return False
        # the next one on the grid (a late tick does not shift the grid)
        nxt = self._next + self.period_s
        self._next = nxt if nxt > now else now + self.period_s
        return True

    def counters(self) -> dict[str, int]:
        return {"sent": self.sent, "dropped": self.dropped, "errors": self.errors}

    def send(self, snapshot: dict[str, Any]) -> bool:
        """Serialise and send; False if dropped (socket full) or failed (counted)."""
        self.seq += 1
        snapshot["seq"] = self.seq
        snapshot["telemetry"] = self.counters()
        data = json.dumps(snapshot, separators=(",", ":"), allow_nan=False).encode()
        if len(data) > MAX_DATAGRAM_BYTES:
            self.errors += 1
            return False
        try:
            self.sock.sendto(data, self.address.sockaddr)
        except BlockingIOError:
            self.dropped += 1
            return False
        except OSError:  # nobody listening on a Unix path, network unreachable
            self.errors += 1
            return False
        self.sent += 1
        self.bytes_sent += len(data)
        return True

    def close(self) -> None:
        self.sock.close()


class NodeTelemetry:
    """The publisher hooked into a run: ``after_tick(t_s, plant, ecu, clock)`` every tick.

    ``hil.run`` calls it (the closed loop's ``RunConfig.publisher``, the node processes'
    ``telemetry`` argument) without knowing what it does; it builds a snapshot only when one
    is due. ``extra`` adds fields (the control channel's counters, the pause state).
    """

    def __init__(
        self,
        publisher: TelemetryPublisher,
        source: str,
        *,
        extra: Callable[[], dict[str, Any]] | None = None,
        overrides: Callable[[], dict[str, dict[str, Any]]] | None = None,
    ) -> None:
        self.publisher = publisher
        self.source = source
        self.extra = extra
        self.overrides = overrides
        self._plant_rates = _Rates()
        self._ecu_rates = _Rates()
        self.tick = 0

    def snapshot(self, t_s: float, plant: Any, ecu: Any, clock: Any) -> dict[str, Any]:
        snap: dict[str, Any] = {
            "timestamp": round(t_s, 6),
            "seq": 0,
            "source": self.source,
            "wall_s": time.time(),
            "tick": self.tick,
            "clock": "virtual" if getattr(clock, "virtual", True) else "wall",
            "paused": 0,
        }
        units = self.publisher.seq % UNITS_EVERY == 0  # seq: of the previous one
        if plant is not None:
            over = self.overrides() if self.overrides is not None else plant.wire_overrides
            snap["plant"] = plant_snapshot(
                plant, self._plant_rates, overrides=over, with_units=units
            )
        if ecu is not None:
            snap["ecu"] = ecu_snapshot(ecu, t_s, self._ecu_rates, with_units=units)
        snap["lateness_ms"] = lateness_ms(clock)
        if self.extra is not None:
            snap.update(self.extra())
        return snap

    def after_tick(
        self, t_s: float, plant: Any, ecu: Any, clock: Any, *, force: bool = False
    ) -> None:
        """Publish a snapshot if one is due (``force``: now, e.g. while paused)."""
        if not force:
            self.tick += 1
        if force or self.publisher.due(t_s):
            self.publisher.send(self.snapshot(t_s, plant, ecu, clock))

    def close(self) -> None:
        self.publisher.close()

    def counters(self) -> dict[str, int]:
        return self.publisher.counters()
