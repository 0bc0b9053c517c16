"""Driving cycles: speed traces (km/h over s) with optional prescribed gears, as package data.

Shipped cycles (``hil/data/cycles``, provenance in its ``README.md``):

``nedc``
    New European Driving Cycle, 1180 s, built from the regulation's operation tables
    (UNECE R83 / 70/220/EEC Annex III): ECE-15 (``ece15_operations.csv``) four times, then the
    EUDC (``eudc_gears.csv``), with the prescribed gears of a 5-speed manual.
``ece15``, ``eudc``
    The two parts on their own (195 s and 400 s), with gears.
``nedc-1hz``
    The carculator_utils 1 Hz NEDC trace as published (no gears): the cross-check of ``nedc``.
``artemis-rural``, ``wltc-class3`` (alias ``wltc``)
    Artemis Rural Road and WLTC class 3 (1 Hz, no gears: a shift strategy chooses them).

Gear schedule
-------------
``gear[k]`` is the prescribed gear from ``time_s[k]`` to ``time_s[k + 1]``; 0 means no gear
drives: neutral (N), clutch disengaged with a gear selected (K1, K2, K5) and the 2 s gear
change windows (the regulation counts those seconds in no gear, which is why the ECE-15
totals are 1st 24 s, 2nd 53 s, 3rd 41 s). A driver meets a 0 window between two gears as a
gear change to the next gear (see :meth:`DriveCycle.next_gear`).

Decisions on the NEDC (checked in ``tests/hil/test_cycles.py``)
-------------------------------------------------------------
* ``nedc`` takes its speeds from the operation tables, not from ``nedc_1hz.csv``, so that the
  speeds and the gears come from the same source and every gear change falls on its 2 s
  constant-speed window.
* ECE-15 row 23 starts at 32 km/h although row 22 (the 3->2 change) ends at 35 km/h. A step
  cannot be driven, so row 23 ramps from 35 to 10 km/h over its 7 s (-0.99 instead of
  -0.86 m/s^2); the row's end point, duration and gear are kept (+2.9 m per ECE-15).
* The EUDC table lumps each 2 s gear change into the following acceleration segment; the
  regulation (and the 1 Hz trace) hold the speed during the change, so those segments start
  with a 2 s plateau in gear 0 and then ramp (changes into a steady segment, 4->5 at 61 s and
  201 s, have no window).
* ``nedc_1hz.csv`` differs from the tables in three documented ways: each ECE-15 lasts 196 s
  (one extra idle sample, so its EUDC starts 4 s late and its final idle is 16 s); inside the
  ECE-15 composite ramps it drives straight through the gear-change plateaus and row 23 (up
  to 5.8 km/h off at those breakpoints: 9.6 instead of 15 km/h at 122 s, 29.2 instead of
  35 km/h at 178 s); at the ends of every idle and steady phase it agrees within 1 km/h.
  Distances: 11.03 km (tables) vs 10.93 km (trace).
"""

from __future__ import annotations

import csv
import io
import math
import re
from bisect import bisect_right
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "ECE15_DURATION_S",
    "EUDC_DURATION_S",
    "GEAR_CHANGE_WINDOW_S",
    "DriveCycle",
    "ece15_cycle",
    "eudc_cycle",
    "interp_scalar",
    "list_cycles",
    "load_cycle",
    "nedc_cycle",
    "parse_cycle_csv",
    "read_cycle_csv",
]

ECE15_DURATION_S = 195
EUDC_DURATION_S = 400
#: Length of a gear-change window in the NEDC tables (s).
GEAR_CHANGE_WINDOW_S = 2
MAX_GEAR = 5

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def interp_scalar(x: float, xp: list[float], fp: list[float]) -> float:
    """``float(np.interp(x, xp, fp))`` for one ``x`` and strictly increasing ``xp`` (lists),
    with numpy's arithmetic (same slope and order of operations, so the same bits) without
    its per-call overhead: held at both ends, ``fp[j]`` at a sample."""
    if x != x:  # NaN, as numpy
        return x
    j = bisect_right(xp, x) - 1
    if j < 0:
        return fp[0]
    if j >= len(xp) - 1:
        return fp[-1]
    x0 = xp[j]
    if x == x0:
        return fp[j]
    y0 = fp[j]
    slope = (fp[j + 1] - y0) / (xp[j + 1] - x0)
    return slope * (x - x0) + y0


@dataclass(frozen=True, eq=False)
class DriveCycle:
    """A speed trace with an optional prescribed gear schedule.

    Attributes
    ----------
    name:
        Cycle name (``load_cycle`` key or file stem).
    time_s:
        Strictly increasing sample times (s), starting at 0.
    speed_kmh:
        Target vehicle speed at ``time_s`` (km/h, >= 0), linearly interpolated in between.
    gear:
        Optional prescribed gear held from ``time_s[k]`` to ``time_s[k + 1]`` (0..5, 0 = no gear
        drives: neutral, clutch disengaged or gear-change window).
    source:
        Provenance text.
    """

    name: str
    time_s: FloatArray
    speed_kmh: FloatArray
    gear: IntArray | None = None
    source: str = ""
    #: the samples as lists, for the scalar lookups the driver makes every 10 ms (numpy's
    #: per-call overhead would be most of their cost)
    _t: list[float] = field(init=False, repr=False)
    _v: list[float] = field(init=False, repr=False)
    _g: list[int] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        t = np.array(self.time_s, dtype=np.float64)
        v = np.array(self.speed_kmh, dtype=np.float64)
        if t.ndim != 1 or t.shape != v.shape or t.size < 2:
            raise ValueError(
                f"cycle {self.name!r}: time_s and speed_kmh must be 1-D, the same "
                f"length and at least 2 samples (got {t.shape}, {v.shape})"
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
            raise ValueError(f"cycle {self.name!r}: non-finite time or speed")
        if t[0] != 0.0 or np.any(np.diff(t) <= 0.0):
            raise ValueError(f"cycle {self.name!r}: time_s must start at 0 and strictly increase")
        if np.any(v < 0.0):
            raise ValueError(f"cycle {self.name!r}: negative speed at t = {t[np.argmax(v < 0)]} s")
        t.setflags(write=False)
        v.setflags(write=False)
        object.__setattr__(self, "time_s", t)
        object.__setattr__(self, "speed_kmh", v)
        object.__setattr__(self, "_t", t.tolist())
        object.__setattr__(self, "_v", v.tolist())
        object.__setattr__(self, "_g", [])
        if self.gear is not None:
            g_f = np.asarray(self.gear, dtype=np.float64)
            if g_f.shape != t.shape or np.any(g_f != np.round(g_f)):
                raise ValueError(f"cycle {self.name!r}: gear must be integers, one per sample")
            g = g_f.astype(np.int64)
            if np.any((g < 0) | (g > MAX_GEAR)):
                raise ValueError(f"cycle {self.name!r}: gear outside 0..{MAX_GEAR}")
            g.setflags(write=False)
            object.__setattr__(self, "gear", g)
            object.__setattr__(self, "_g", g.tolist())

    # ---------------------------------------------------------------- summary numbers
    @property
    def duration_s(self) -> float:
        """Length of the cycle (s)."""
        return float(self.time_s[-1])

    @property
    def max_speed_kmh(self) -> float:
        return float(self.speed_kmh.max())

    @property
    def distance_km(self) -> float:
        """Distance of the piecewise-linear trace (km), trapezoidal rule (exact for it)."""
        return float(np.trapezoid(self.speed_kmh / 3.6, self.time_s)) / 1000.0

    @property
    def has_gears(self) -> bool:
        return self.gear is not None

    # ---------------------------------------------------------------- lookups
    def speed_at(self, t_s: float) -> float:
        """Target speed (km/h) at ``t_s``: linear interpolation, held at both ends."""
        return interp_scalar(t_s, self._t, self._v)

    def speeds_at(self, t_s: ArrayLike) -> FloatArray:
        """Vectorised :meth:`speed_at` (km/h)."""
        return np.interp(np.asarray(t_s, dtype=np.float64), self.time_s, self.speed_kmh)

    def gear_at(self, t_s: float) -> int:
        """Prescribed gear at ``t_s`` (zero-order hold; 0 before the start and at the end).

        Raises
        ------
        ValueError
            If the cycle has no gear schedule.
        """
        self._gears()
        if t_s < 0.0:
            return 0
        g = self._g
        return g[min(bisect_right(self._t, t_s) - 1, len(g) - 1)]

    def next_gear(self, t_s: float, horizon_s: float) -> int:
        """First non-zero prescribed gear in ``(t_s, t_s + horizon_s]``, or 0 if none.

        Used to read a gear-change window (0 between two gears) as "change to the next gear"
        and the last seconds of an idle (K1) as "select 1st".
        """
        self._gears()
        t = self._t
        for g in self._g[bisect_right(t, t_s) : bisect_right(t, t_s + horizon_s)]:
            if g:
                return g
        return 0

    def time_in_gear_s(self) -> dict[int, float]:
        """Seconds spent with each prescribed gear (0..5) over the cycle."""
        g = self._gears()
        dt = np.diff(self.time_s)
        return {k: float(dt[g[:-1] == k].sum()) for k in range(MAX_GEAR + 1)}

    def _gears(self) -> IntArray:
        if self.gear is None:
            raise ValueError(f"cycle {self.name!r} has no gear schedule")
        return self.gear


# --------------------------------------------------------------------------- package data


def _data_dir() -> Traversable:
    return resources.files("hil").joinpath("data", "cycles")


def _read_table(file: str) -> list[dict[str, str]]:
    text = _data_dir().joinpath(file).read_text(encoding="utf-8")
    return list(csv.DictReader(io.StringIO(text)))


def parse_cycle_csv(text: str, name: str, source: str = "") -> DriveCycle:
    """Parse a cycle CSV: header ``time_s,speed_kmh`` and optionally ``gear``.

    Raises
    ------
    ValueError
        Missing columns, unreadable numbers (naming the line) or an invalid trace.
    """
    reader = csv.DictReader(io.StringIO(text))
    cols = [c.strip() for c in (reader.fieldnames or [])]
    missing = [c for c in ("time_s", "speed_kmh") if c not in cols]
    if missing:
        raise ValueError(f"missing column(s) {', '.join(missing)} (header has {cols})")
    has_gear = "gear" in cols
    t: list[float] = []
    v: list[float] = []
    g: list[float] = []
    for line, row in enumerate(reader, start=2):
        row = {k.strip(): (x or "").strip() for k, x in row.items() if k is not None}
        try:
            t.append(float(row["time_s"]))
            v.append(float(row["speed_kmh"]))
            if has_gear:
                g.append(float(row["gear"]))
        except ValueError as err:
            raise ValueError(f"line {line}: {err}") from err
    return DriveCycle(name, np.array(t), np.array(v), np.array(g) if has_gear else None, source)


def read_cycle_csv(path: str | Path | Traversable, name: str | None = None) -> DriveCycle:
    """Read a cycle CSV file (see :func:`parse_cycle_csv`); the name defaults to the stem."""
    p = path if isinstance(path, Traversable) else Path(path)
    stem = name or Path(str(p.name)).stem
    return parse_cycle_csv(p.read_text(encoding="utf-8"), stem, source=str(p))


_GEAR_RE = re.compile(r"(\d)(?: \(then change (\d)->(\d)\))?")
_UNTIL_RE = re.compile(r"(\d) until (\d+) s then (\d)")


def _gear_seconds(spec: str, t0: int, t1: int, where: str) -> list[int]:
    """Per-second gears of one table row ``[t0, t1)`` from its free-text gear column."""
    spec = spec.strip()
    n = t1 - t0
    if m := _GEAR_RE.fullmatch(spec):
        return [int(m.group(1))] * n
    if m := _UNTIL_RE.fullmatch(spec):
        tc = int(m.group(2))
        return [int(m.group(1)) if t < tc else int(m.group(3)) for t in range(t0, t1)]
    if re.fullmatch(r"\d->\d", spec) or spec.startswith("K") or "N" in spec or "idle" in spec:
        return [0] * n  # gear change, clutch disengaged or neutral: no gear drives
    raise ValueError(f"{where}: cannot read gear {spec!r}")


def _sample(points: list[tuple[int, float]], duration_s: int) -> FloatArray:
    tp = np.array([p[0] for p in points], dtype=np.float64)
    vp = np.array([p[1] for p in points], dtype=np.float64)
    return np.interp(np.arange(duration_s + 1, dtype=np.float64), tp, vp)


def ece15_cycle() -> DriveCycle:
    """One ECE-15 elementary urban cycle (195 s) with gears, from ``ece15_operations.csv``.

    Speed is continuous: each row ramps from the previous row's end speed to its own end
    speed (only row 23 states a different start speed; see the module notes).
    """
    rows = _read_table("ece15_operations.csv")
    points: list[tuple[int, float]] = [(0, 0.0)]
    gears: list[int] = []
    t = 0
    for r in rows:
        dur = int(r["duration_s"])
        if t + dur != int(r["cumulative_s"]):
            raise ValueError(f"ece15_operations.csv row {r['row']}: cumulative time mismatch")
        gears += _gear_seconds(r["gear"], t, t + dur, f"ece15_operations.csv row {r['row']}")
        t += dur
        points.append((t, float(r["speed_end_kmh"])))
    if t != ECE15_DURATION_S:
        raise ValueError(f"ece15_operations.csv: {t} s, expected {ECE15_DURATION_S} s")
    return DriveCycle(
        "ece15",
        np.arange(t + 1.0),
        _sample(points, t),
        np.array(gears + [0]),
        "UNECE R83 ECE-15 operations (ece15_operations.csv)",
    )


def eudc_cycle() -> DriveCycle:
    """The extra-urban cycle (400 s) with gears, from ``eudc_gears.csv``.

    A segment that follows a "then change" note and accelerates starts with the 2 s gear
    change at constant speed in gear 0 (the regulation's separate gear-change operation).
    """
    rows = _read_table("eudc_gears.csv")
    points: list[tuple[int, float]] = [(0, 0.0)]
    gears: list[int] = []
    change_pending = False
    for r in rows:
        t0, t1 = int(r["t_start_s"]), int(r["t_end_s"])
        v0, v1 = float(r["speed_start_kmh"]), float(r["speed_end_kmh"])
        where = f"eudc_gears.csv segment {r['segment']}"
        if t0 != points[-1][0] or not math.isclose(v0, points[-1][1]):
            raise ValueError(f"{where}: does not start where the previous segment ends")
        seg = _gear_seconds(r["gear"], t0, t1, where)
        if change_pending and v1 > v0:
            points.append((t0 + GEAR_CHANGE_WINDOW_S, v0))
            seg[:GEAR_CHANGE_WINDOW_S] = [0] * GEAR_CHANGE_WINDOW_S
        gears += seg
        points.append((t1, v1))
        change_pending = "then change" in r["gear"]
    t_end = points[-1][0]
    if t_end != EUDC_DURATION_S:
        raise ValueError(f"eudc_gears.csv: {t_end} s, expected {EUDC_DURATION_S} s")
    return DriveCycle(
        "eudc",
        np.arange(t_end + 1.0),
        _sample(points, t_end),
        np.array(gears + [0]),
        "NEDC EUDC segments with gears (eudc_gears.csv)",
    )


def _concat(name: str, parts: Sequence[DriveCycle], source: str) -> DriveCycle:
    """Join 1 Hz cycles with gears end to start (a part's last sample is the next's first)."""
    speed = [parts[0].speed_kmh[:1]] + [p.speed_kmh[1:] for p in parts]
    gear = [p._gears()[:-1] for p in parts] + [np.zeros(1, np.int64)]
    v = np.concatenate(speed)
    return DriveCycle(name, np.arange(float(v.size)), v, np.concatenate(gear), source)


def nedc_cycle() -> DriveCycle:
    """NEDC = 4 x ECE-15 + EUDC (1180 s) with the prescribed manual-gearbox gears."""
    ece, eudc = ece15_cycle(), eudc_cycle()
    return _concat(
        "nedc",
        [ece, ece, ece, ece, eudc],
        "UNECE R83 NEDC from ece15_operations.csv (x4) + eudc_gears.csv",
    )


def _csv_cycle(file: str, name: str, source: str, end_s: float | None = None) -> DriveCycle:
    c = parse_cycle_csv(_data_dir().joinpath(file).read_text(encoding="utf-8"), name, source)
    if end_s is not None:
        keep = c.time_s <= end_s
        c = DriveCycle(name, c.time_s[keep], c.speed_kmh[keep], None, source)
    return c


_CARCULATOR = "carculator_utils package data (BSD-3, Paul Scherrer Institut)"
_BUILTIN: dict[str, Callable[[], DriveCycle]] = {
    "nedc": nedc_cycle,
    "ece15": ece15_cycle,
    "eudc": eudc_cycle,
    "nedc-1hz": lambda: _csv_cycle(
        "nedc_1hz.csv", "nedc-1hz", f"NEDC 1 Hz, {_CARCULATOR}", end_s=1180.0
    ),
    "artemis-rural": lambda: _csv_cycle(
        "artemis_rural_road.csv", "artemis-rural", f"Artemis (CADC) Rural Road, {_CARCULATOR}"
    ),
    "wltc-class3": lambda: _csv_cycle(
        "wltc_class3.csv", "wltc-class3", f"WLTC class 3, {_CARCULATOR}"
    ),
}
_ALIASES = {"wltc": "wltc-class3", "artemis-rural-road": "artemis-rural"}
_CACHE: dict[str, DriveCycle] = {}


def list_cycles() -> tuple[str, ...]:
    """Names accepted by :func:`load_cycle` (aliases not included)."""
    return tuple(_BUILTIN)


def load_cycle(name: str) -> DriveCycle:
    """A shipped cycle by name (see the module docstring); cached, cycles are immutable.

    Raises
    ------
    KeyError
        Unknown name (the message lists the known ones).
    """
    key = _ALIASES.get(name, name)
    if key not in _BUILTIN:
        raise KeyError(f"unknown cycle {name!r}; known: {', '.join(list_cycles())}")
    if key not in _CACHE:
        _CACHE[key] = _BUILTIN[key]()
    return _CACHE[key]
