"""Replay of a recorded frame log onto a bus with its original timing (``hil replay``).

The log's frames are scheduled at their times since the first selected frame (whole
microseconds, absolute deadlines on the clock seam: the virtual clock for tests, the wall
clock scaled by ``speed`` on the bench). On the virtual clock a frame is stamped with its
log time when the log's times are times since the start of a run (a virtual-clock
recording), so recording and replay share one time axis; on the wall clock with the Unix
time it was sent. By default every frame goes out byte for byte. With
``regenerate_e2e`` each contract message protected by E2E profile 1 gets a fresh alive
counter of its own (0, 1, ... 14, 0 ...) and the CRC of its Data ID (``dbc`` E2E profile,
:func:`dbc.e2e_profiles.p01_protect`); every other bit is left as logged. A log that was
cut, spliced or looped then stays valid for an E2E receiver.

With ``loop`` the log is played again and again; one pass lasts the longest span of any one
message plus that message's median period, so a periodic message keeps its period across
the wrap. The ECU emulator can run in the same process on the same (virtual) bus and the
same clock (``with_ecu``): replay the plant side of a recorded drive to it and record what
it answers (open-loop regression of a controller against a recorded drive).
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np

import dbc
from dbc.e2e_profiles import P01_COUNTER_MODULUS, p01_protect
from hil.errors import BusError, ConfigError
from hil.restbus.plantnode import PLANT_NODES
from hil.run.clock import Clock, VirtualClock, WallClock

__all__ = [
    "ECU_NODES",
    "E2eRegenerator",
    "ReplayConfig",
    "ReplayResult",
    "loop_period_ns",
    "replay",
    "schedule",
    "select_frames",
]

#: the node the ECU emulator is in the contract
ECU_NODES: tuple[str, ...] = ("MCU",)

#: frame times below this (s) are times since the start of a run, not Unix times
_RUN_TIME_LIMIT_S = 1e9

#: ECU emulator base tick in-process (its task periods are multiples of it)
_ECU_TICK_NS = 1_000_000


@dataclass(frozen=True)
class ReplayConfig:
    """How to replay (``hil replay`` options)."""

    speed: float = 1.0
    #: "plant", "ecu" and/or message names; empty: every frame of the log
    only: tuple[str, ...] = ()
    regenerate_e2e: bool = False
    loop: bool = False
    #: stop after this much log time (s); None: the end of the log (of the first pass)
    duration_s: float | None = None
    virtual_clock: bool = False
    #: run the ECU emulator in this process on the same bus (virtual interface)
    with_ecu: bool = False
    #: its calibration (ecu_sim.params.ControllerParams); None: the default one
    ecu_params: Any = None


@dataclass
class ReplayResult:
    """What a replay did (serialised to the JSON summary by :meth:`as_dict`)."""

    log_frames: int
    selected_frames: int
    skipped: dict[str, int]
    sent: Counter[str] = field(default_factory=Counter)
    received: Counter[str] = field(default_factory=Counter)
    regenerated: int = 0
    passes: int = 0
    replayed_s: float = 0.0
    loop_period_s: float | None = None
    interrupted: bool = False
    clock: str = "virtual"
    timing: dict[str, Any] | None = None
    ecu: dict[str, Any] | None = None

    def as_dict(self) -> dict[str, Any]:
        return {
            "log_frames": self.log_frames,
            "selected_frames": self.selected_frames,
            "skipped": dict(self.skipped),
            "sent": dict(sorted(self.sent.items())),
            "sent_total": sum(self.sent.values()),
            "received": dict(sorted(self.received.items())),
            "e2e_regenerated": self.regenerated,
            "passes": self.passes,
            "replayed_s": round(self.replayed_s, 6),
            "loop_period_s": self.loop_period_s,
            "interrupted": self.interrupted,
            "clock": self.clock,
            "timing": self.timing,
            "ecu": self.ecu,
        }


def _name_of(contract: dbc.Contract, frame_id: int) -> str:
    m = contract.message_by_id(frame_id)
    return m.name if m is not None else f"0x{frame_id:03X}"


def selected_ids(only: Iterable[str], contract: dbc.Contract) -> frozenset[int] | None:
    """Frame IDs of ``--only`` (plant, ecu, message names, 0x... IDs); None: all frames."""
    tokens = tuple(only)
    if not tokens:
        return None
    ids: set[int] = set()
    for tok in tokens:
        if tok == "plant":
            ids |= contract.frame_ids_owned_by(PLANT_NODES)
        elif tok == "ecu":
            ids |= contract.frame_ids_owned_by(ECU_NODES)
        elif tok in contract.message_names:
            ids.add(contract.message(tok).frame_id)
        elif tok.lower().startswith("0x"):
            try:
                ids.add(int(tok, 16))
            except ValueError as err:
                raise ConfigError(f"--only {tok}: not a hexadecimal frame ID") from err
        else:
            raise ConfigError(
                f"--only {tok}: not plant, ecu, a 0x... ID or a message of the contract "
                f"({', '.join(contract.message_names)})"
            )
    return frozenset(ids)


def select_frames(
    frames: Sequence[can.Message], only: Iterable[str], contract: dbc.Contract
) -> tuple[list[can.Message], dict[str, int]]:
    """The frames to replay, and how many were left out and why."""
    ids = selected_ids(only, contract)
    out: list[can.Message] = []
    skipped: Counter[str] = Counter()
    for m in frames:
        if m.is_error_frame:
            skipped["error_frames"] += 1
        elif ids is not None and (m.is_extended_id or m.arbitration_id not in ids):
            skipped["not_selected"] += 1
        else:
            out.append(m)
    if not out:
        raise ConfigError(
            f"nothing to replay: none of the {len(frames)} frames is selected by --only "
            f"{' '.join(only)}"
        )
    return out, dict(skipped)


def loop_period_ns(frames: Sequence[can.Message], offsets_ns: np.ndarray) -> int:
    """One pass of ``--loop``: max over messages of (span + median period), >= 1 ms."""
    by_id: dict[tuple[int, bool], list[int]] = {}
    for m, t in zip(frames, offsets_ns):
        by_id.setdefault((m.arbitration_id, m.is_extended_id), []).append(int(t))
    span = int(offsets_ns[-1]) if len(offsets_ns) else 0
    best = 0
    for ts in by_id.values():
        if len(ts) >= 2:
            period = int(np.median(np.diff(ts)))
            best = max(best, ts[-1] - ts[0] + period)
    if best == 0:  # no message twice: the span and one base tick
        best = span + _ECU_TICK_NS
    return max(best, _ECU_TICK_NS)


def schedule(
    frames: Sequence[can.Message], *, loop: bool, duration_s: float | None
) -> tuple[Iterator[tuple[int, can.Message]], int, int]:
    """(ns since the first frame, logged frame) in time order, the loop period (ns), and
    the log time of the first frame (ns) if the log's times are times since the start of a
    run (virtual clock; below 1e9 s), else 0."""
    ts = np.array([m.timestamp for m in frames], dtype=float)
    order = np.argsort(ts, kind="stable")  # a log written in arrival order: time order
    frames = [frames[i] for i in order]
    # whole microseconds: the resolution of the log formats; float times read back from a
    # log are a few ns off the ms grid, which would move a frame past an ECU task time
    off = np.round((ts[order] - ts[order][0]) * 1e6).astype(np.int64) * 1000
    period = loop_period_ns(frames, off)
    end_ns = None if duration_s is None else int(round(duration_s * 1e9))

    def gen() -> Iterator[tuple[int, can.Message]]:
        k = 0
        while True:
            base = k * period
            for t, m in zip(off, frames):
                at = base + int(t)
                if end_ns is not None and at > end_ns:
                    return
                yield at, m
            k += 1
            if not loop:
                return

    t_first = float(ts[order][0])
    base_ns = int(round(t_first * 1e6)) * 1000 if 0.0 <= t_first < _RUN_TIME_LIMIT_S else 0
    return gen(), period, base_ns


class E2eRegenerator:
    """Fresh E2E profile 1 counters and CRCs for the contract's protected messages."""

    def __init__(self, contract: dbc.Contract) -> None:
        self._data_id: dict[int, tuple[str, int]] = {}
        for name in contract.message_names:
            if contract.e2e_profile(name) == "P01":
                msg = contract.message(name)
                self._data_id[msg.frame_id] = (name, contract.e2e_data_id(name))
        self._counter: Counter[str] = Counter()
        self.regenerated = 0
        self.left_alone = 0

    def __call__(self, msg: can.Message) -> can.Message:
        entry = None if msg.is_extended_id else self._data_id.get(msg.arbitration_id)
        if entry is None or len(msg.data) != 8:
            self.left_alone += 1
            return msg
        name, data_id = entry
        data = bytearray(msg.data)
        counter = self._counter[name]
        p01_protect(data, data_id, counter=counter)
        self._counter[name] = (counter + 1) % P01_COUNTER_MODULUS
        self.regenerated += 1
        return _copy(msg, data=data)


def _copy(msg: can.Message, **changes: Any) -> can.Message:
    kw: dict[str, Any] = {
        "timestamp": msg.timestamp,
        "arbitration_id": msg.arbitration_id,
        "is_extended_id": msg.is_extended_id,
        "is_remote_frame": msg.is_remote_frame,
        "dlc": msg.dlc,
        "data": msg.data,
        "is_fd": msg.is_fd,
        "bitrate_switch": msg.bitrate_switch,
        "error_state_indicator": msg.error_state_indicator,
        "is_rx": False,
    }
    kw.update(changes)
    if "data" in changes and not msg.is_remote_frame:
        kw["dlc"] = len(changes["data"]) if not msg.is_fd else msg.dlc
    return can.Message(**kw)


def replay(
    bus: Any,
    log_frames: Sequence[can.Message],
    cfg: ReplayConfig,
    *,
    contract: dbc.Contract | None = None,
    frame_log: can.Listener | None = None,
    ecu_bus: Any = None,
    stop: threading.Event | None = None,
    on_send: Callable[[int, can.Message], None] | None = None,
) -> ReplayResult:
    """Play ``log_frames`` onto ``bus`` with their timing; see the module docstring.

    ``frame_log`` gets every frame sent (Tx) and received (Rx: what the ECU answers), with
    the times they carry (module docstring). ``ecu_bus``
    (with ``cfg.with_ecu``): the bus of an in-process ECU emulator on the same channel,
    ticked every 1 ms of replay time after the frames due by then were sent, until one
    of its task periods after the last frame.
    """
    contract = contract or dbc.load_contract()
    stop = stop or threading.Event()
    frames, skipped = select_frames(log_frames, cfg.only, contract)
    events, period_ns, base_ns = schedule(frames, loop=cfg.loop, duration_s=cfg.duration_s)
    clock: Clock = VirtualClock() if cfg.virtual_clock else WallClock(cfg.speed)
    regen = E2eRegenerator(contract) if cfg.regenerate_e2e else None
    res = ReplayResult(
        log_frames=len(log_frames),
        selected_frames=len(frames),
        skipped=skipped,
        loop_period_s=period_ns * 1e-9 if cfg.loop else None,
        clock="virtual" if cfg.virtual_clock else "wall",
    )
    ecu = None
    if cfg.with_ecu:
        from ecu_sim.node import EcuNode, EcuNodeConfig

        ecu_cfg = EcuNodeConfig(params=cfg.ecu_params) if cfg.ecu_params is not None else None
        ecu = EcuNode(ecu_bus, config=ecu_cfg, contract=contract)
    names: dict[int, str] = {}
    # the in-process ECU runs on the log's time axis (run times: as in the recorded run),
    # ticking at whole ms of it; ns since the first frame below, log time = base + that
    k_tick = -(-base_ns // _ECU_TICK_NS)
    last_ns = 0
    pass_start = -1

    def stamp(t_ns: int) -> float:
        return (base_ns + t_ns) * 1e-9 if cfg.virtual_clock else time.time()

    def drain(t_ns: int) -> None:
        while (m := bus.recv(0.0)) is not None:
            fid = m.arbitration_id
            res.received[names.setdefault(fid, _name_of(contract, fid))] += 1
            if frame_log is not None:
                logged = _copy(m)
                logged.is_rx = True
                frame_log.on_message_received(logged)

    def tick_ecu_until(t_ns: int, inclusive: bool) -> None:
        nonlocal k_tick
        if ecu is None:
            return
        end = base_ns + t_ns
        while k_tick * _ECU_TICK_NS < end or (inclusive and k_tick * _ECU_TICK_NS == end):
            tt = k_tick * _ECU_TICK_NS - base_ns
            clock.wait_until(tt)
            ecu.tick((tt + base_ns) * 1e-9)
            k_tick += 1
            drain(tt)

    clock.start()
    try:
        for t_ns, logged in events:
            if stop.is_set():
                res.interrupted = True
                break
            tick_ecu_until(t_ns, inclusive=False)
            clock.wait_until(t_ns)
            n_pass = t_ns // period_ns if cfg.loop else 0
            if n_pass != pass_start:
                pass_start = n_pass
                res.passes += 1
            msg = _copy(logged, timestamp=stamp(t_ns))
            if regen is not None:
                msg = regen(msg)
            try:
                bus.send(msg)
            except can.CanError as err:
                raise BusError(f"replay: sending 0x{msg.arbitration_id:03X} failed: {err}") from err
            fid = msg.arbitration_id
            res.sent[names.setdefault(fid, _name_of(contract, fid))] += 1
            if frame_log is not None:
                frame_log.on_message_received(msg)
            if on_send is not None:
                on_send(t_ns, msg)
            last_ns = t_ns
            if ecu is None:
                drain(t_ns)
        # the ECU gets one task period after the last frame to take it in and answer
        tail_ns = last_ns + (int(round(ecu.step_s * 1e9)) if ecu is not None else 0)
        tick_ecu_until(tail_ns, inclusive=True)
        drain(tail_ns)
    finally:
        res.replayed_s = last_ns * 1e-9
        res.regenerated = regen.regenerated if regen is not None else 0
        if isinstance(clock, WallClock):
            res.timing = {"lateness_s": clock.stats.summary(), "speed": clock.speed}
    if ecu is not None:
        o = ecu.outputs
        res.ecu = {
            "steps": ecu.steps,
            "sent": dict(ecu.sent),
            "accepted": dict(ecu.parser.stats.accepted),
            "rejected": {r.value: n for r, n in ecu.parser.stats.by_reason.items() if n},
            "final_mode": o.mode.name if o else "OFF",
        }
    return res
