"""The controller's calibration page: every :class:`ControllerParams` field, described once.

One :class:`CalParam` per field (name, ASAM data type, unit, limits, address) is derived from
:class:`~ecu_sim.params.ControllerParams` itself (its fields, defaults and ``_RANGES``), so the
XCP slave (:mod:`ecu_sim.xcp`), the A2L generator (:mod:`ecu_sim.a2l`) and the validation
of a write all read the same table. The page is little-endian (Intel, ``BYTE_ORDER
MSB_LAST``), every value at its natural alignment from :data:`CAL_BASE`.

A write (:meth:`CalibrationPage.write`) patches a copy of the page image, decodes every
parameter it touches, checks each against its range *and* rebuilds ``ControllerParams``
(whose ``__post_init__`` checks the cross-field rules); only then is the new calibration
kept. It takes effect at the next controller step (the node reads :attr:`params` every
step), and each accepted or refused write is appended to :attr:`log` with its time.

Floats are IEEE-754 single precision, as in an ECU (an XCP on CAN DOWNLOAD carries at most 6
bytes). The range check compares in single precision (the float32 nearest to each limit);
the value kept is the shortest decimal with the same float32 (0.02, not 0.0199999995), so a
limit written is the limit.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable
from dataclasses import dataclass, field, fields, replace
from enum import Enum

from ecu_sim.params import _INTEGER_FIELDS, _RANGES, ControllerParams

__all__ = [
    "CALIBRATION",
    "CAL_BASE",
    "AsamType",
    "CalParam",
    "CalWrite",
    "CalibrationPage",
    "WriteError",
    "unit_of",
]

#: Start address of the calibration page in the ECU's address space.
CAL_BASE = 0x0001_0000


class AsamType(Enum):
    """ASAM MCD-2 MC data types used here: ``(struct code, size in bytes)``."""

    UBYTE = ("B", 1)
    UWORD = ("H", 2)
    ULONG = ("I", 4)
    SLONG = ("i", 4)
    FLOAT32_IEEE = ("f", 4)

    @property
    def code(self) -> str:
        return self.value[0]

    @property
    def size(self) -> int:
        return self.value[1]

    def pack(self, value: float) -> bytes:
        return struct.pack("<" + self.code, value)

    def unpack(self, data: bytes) -> float:
        value: float = struct.unpack("<" + self.code, data)[0]
        return value


#: Unit suffixes of the field names (longest first) and their A2L unit strings.
_UNITS: tuple[tuple[str, str], ...] = (
    ("_nms_rad", "Nm s/rad"),
    ("_nm_s", "Nm/s"),
    ("_rad_s", "rad/s"),
    ("_rpm", "rpm"),
    ("_kmh", "km/h"),
    ("_pct", "%"),
    ("_kw", "kW"),
    ("_nm", "Nm"),
    ("_w", "W"),
    ("_v", "V"),
    ("_a", "A"),
    ("_m", "m"),
    ("_s", "s"),
)


def unit_of(name: str) -> str:
    """Physical unit of a quantity from the suffix of its name (``""`` when unitless)."""
    for suffix, unit in _UNITS:
        if name.endswith(suffix):
            return unit
    return ""


@dataclass(frozen=True)
class CalParam:
    """One calibration parameter of the page.

    Attributes
    ----------
    name:
        Field of :class:`ControllerParams` (the A2L CHARACTERISTIC name).
    asam_type:
        Data type in the page.
    unit:
        Physical unit (from the field's suffix).
    lower, upper:
        Allowed closed range (physical value; conversion is the identity).
    address:
        Address of the first element.
    count:
        Number of elements (1 for a value, 5 for the per-gear arrays).
    is_bool:
        A function switch (0 or 1).
    """

    name: str
    asam_type: AsamType
    unit: str
    lower: float
    upper: float
    address: int
    count: int = 1
    is_bool: bool = False

    @property
    def size(self) -> int:
        """Bytes occupied in the page."""
        return self.asam_type.size * self.count

    @property
    def end(self) -> int:
        """First address after the parameter."""
        return self.address + self.size

    def encode(self, value: object) -> bytes:
        """Bytes of a value (a tuple for an array) in the page."""
        items = value if isinstance(value, tuple) else (value,)
        return b"".join(self.asam_type.pack(_as_number(v, self.asam_type)) for v in items)

    def decode(self, data: bytes) -> tuple[float, ...]:
        """Elements of the parameter from its bytes."""
        n = self.asam_type.size
        return tuple(self.asam_type.unpack(data[i * n : (i + 1) * n]) for i in range(self.count))

    def check(self, values: tuple[float, ...]) -> tuple[object, str | None]:
        """The field value of decoded elements, or an error saying why they are refused."""
        out: list[float | int | bool] = []
        for v in values:
            if self.is_bool:
                if v not in (0, 1):
                    return None, f"{self.name} = {v!r}: must be 0 or 1"
                out.append(bool(v))
                continue
            if not math.isfinite(v):
                return None, f"{self.name} = {v!r}: not a finite number"
            lo, hi = self.lower, self.upper
            if self.asam_type is AsamType.FLOAT32_IEEE:
                lo32, hi32 = _f32(lo), _f32(hi)
                if not lo32 <= v <= hi32:
                    return None, f"{self.name} = {v:g}: outside [{lo:g}, {hi:g}] {self.unit}"
                out.append(min(max(_shortest_f32(v), lo), hi))
            else:
                if not lo <= v <= hi:
                    return None, f"{self.name} = {v:g}: outside [{lo:g}, {hi:g}] {self.unit}"
                out.append(int(v))
        return (tuple(out) if self.count > 1 else out[0]), None


def _shortest_f32(x: float) -> float:
    """The shortest decimal that is the same float32 (what a calibration tool shows)."""
    bits = struct.pack("<f", x)
    for digits in range(1, 10):
        candidate = float(f"{x:.{digits}g}")
        if struct.pack("<f", candidate) == bits:
            return candidate
    return x


def _f32(x: float) -> float:
    value: float = struct.unpack("<f", struct.pack("<f", x))[0]
    return value


def _as_number(v: object, t: AsamType) -> float:
    if isinstance(v, bool):
        return int(v)
    if t is AsamType.FLOAT32_IEEE:
        return float(v)  # type: ignore[arg-type]
    return int(v)  # type: ignore[call-overload, no-any-return]


#: Limits of the per-gear arrays (as checked in ``ControllerParams.__post_init__``).
_ARRAY_RANGES = {"gear_ratios": (0.2, 10.0), "antijerk_gain_nms_rad": (0.0, 1000.0)}


def _layout() -> tuple[CalParam, ...]:
    params: list[CalParam] = []
    address = CAL_BASE
    defaults = ControllerParams()
    for f in fields(ControllerParams):
        value = getattr(defaults, f.name)
        if isinstance(value, bool):
            t, lo, hi, count, is_bool = AsamType.UBYTE, 0.0, 1.0, 1, True
        elif isinstance(value, tuple):
            lo, hi = _ARRAY_RANGES[f.name]
            t, count, is_bool = AsamType.FLOAT32_IEEE, len(value), False
        elif f.name in _INTEGER_FIELDS:
            lo, hi = _RANGES[f.name]
            t = AsamType.UWORD if hi <= 0xFFFF else AsamType.ULONG
            count, is_bool = 1, False
        else:
            lo, hi = _RANGES[f.name]
            t, count, is_bool = AsamType.FLOAT32_IEEE, 1, False
        address += -address % t.size  # natural alignment
        params.append(CalParam(f.name, t, unit_of(f.name), lo, hi, address, count, is_bool))
        address += t.size * count
    return tuple(params)


#: Every calibration parameter, in field order, with its address.
CALIBRATION: tuple[CalParam, ...] = _layout()
_BY_NAME = {p.name: p for p in CALIBRATION}
#: Size of the page in bytes.
CAL_SIZE = CALIBRATION[-1].end - CAL_BASE


class WriteError(Enum):
    """Why a write was refused."""

    OUT_OF_PAGE = "outside the calibration page"
    PADDING = "touches no parameter (alignment padding)"
    OUT_OF_RANGE = "value out of range"


@dataclass(frozen=True)
class CalWrite:
    """One write to the page, accepted or refused (the calibration log).

    Attributes
    ----------
    t_s:
        Time of the write (the node's time).
    address, data:
        What was written.
    changes:
        ``(name, old, new)`` of each parameter the write changed (empty when refused).
    error:
        Why it was refused (None when accepted).
    """

    t_s: float
    address: int
    data: bytes
    changes: tuple[tuple[str, object, object], ...] = ()
    error: str | None = None

    def describe(self) -> str:
        """One line for the log."""
        head = f"t={self.t_s:.3f}s write 0x{self.address:08X}"
        if self.error is not None:
            return f"{head} {self.data.hex()} refused: {self.error}"
        what = ", ".join(f"{n} {o!r} -> {v!r}" for n, o, v in self.changes) or "no change"
        return f"{head}: {what}"


@dataclass
class CalibrationPage:
    """The working page: the calibration the controller uses from its next step on.

    Attributes
    ----------
    params:
        The current calibration.
    log:
        Every write, accepted or refused, in order.
    """

    params: ControllerParams = field(default_factory=ControllerParams)
    log: list[CalWrite] = field(default_factory=list)
    _cache: tuple[ControllerParams, bytes] | None = field(default=None, repr=False, compare=False)

    @property
    def base(self) -> int:
        return CAL_BASE

    @property
    def size(self) -> int:
        return CAL_SIZE

    def image(self) -> bytes:
        """The page as bytes (padding zero); rebuilt only when the calibration changed."""
        if self._cache is not None and self._cache[0] is self.params:
            return self._cache[1]
        buf = bytearray(CAL_SIZE)
        for p in CALIBRATION:
            off = p.address - CAL_BASE
            buf[off : off + p.size] = p.encode(getattr(self.params, p.name))
        self._cache = (self.params, bytes(buf))
        return self._cache[1]

    def read(self, address: int, n: int) -> bytes | None:
        """``n`` bytes from ``address``, or None outside the page."""
        off = address - CAL_BASE
        if off < 0 or n < 0 or off + n > CAL_SIZE:
            return None
        return self.image()[off : off + n]

    def contains(self, address: int, n: int) -> bool:
        off = address - CAL_BASE
        return off >= 0 and off + n <= CAL_SIZE

    def write(self, address: int, data: bytes, t_s: float) -> tuple[WriteError, str] | None:
        """Write bytes to the page; None when accepted, else why it was refused.

        Parameters
        ----------
        address:
            First byte written.
        data:
            Bytes written (any length within the page; several parameters at once are fine).
        t_s:
            The node's time, for the log.
        """
        data = bytes(data)
        if not self.contains(address, len(data)) or not data:
            return self._refuse(t_s, address, data, WriteError.OUT_OF_PAGE, "")
        touched = [p for p in CALIBRATION if p.address < address + len(data) and address < p.end]
        covered = sum(min(p.end, address + len(data)) - max(p.address, address) for p in touched)
        if covered != len(data):
            return self._refuse(t_s, address, data, WriteError.PADDING, "")
        buf = bytearray(self.image())
        off = address - CAL_BASE
        buf[off : off + len(data)] = data
        updates: dict[str, object] = {}
        for p in touched:
            o = p.address - CAL_BASE
            value, why = p.check(p.decode(bytes(buf[o : o + p.size])))
            if why is not None:
                return self._refuse(t_s, address, data, WriteError.OUT_OF_RANGE, why)
            updates[p.name] = value
        try:
            new = replace(self.params, **updates)  # type: ignore[arg-type]
        except ValueError as err:  # a cross-field rule of ControllerParams
            return self._refuse(t_s, address, data, WriteError.OUT_OF_RANGE, str(err))
        changes = tuple(
            (n, getattr(self.params, n), v)
            for n, v in updates.items()
            if getattr(self.params, n) != v
        )
        self.params = new
        self.log.append(CalWrite(t_s, address, data, changes))
        return None

    def set(self, name: str, value: object, t_s: float) -> tuple[WriteError, str] | None:
        """Write one parameter by name (the same checks and log as :meth:`write`)."""
        p = parameter(name)
        return self.write(p.address, p.encode(value), t_s)

    def _refuse(
        self, t_s: float, address: int, data: bytes, err: WriteError, why: str
    ) -> tuple[WriteError, str]:
        text = why or err.value
        self.log.append(CalWrite(t_s, address, data, error=text))
        return err, text


def parameter(name: str) -> CalParam:
    """The calibration parameter called ``name``.

    Raises
    ------
    KeyError
        With the known names, when there is none of that name.
    """
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(f"no calibration parameter {name!r}") from None


def names() -> Iterable[str]:
    """Names of all calibration parameters, in page order."""
    return (p.name for p in CALIBRATION)
