"""Fast scalar look-up tables and the CSV loader for the component maps.

The plant evaluates engine, motor, clutch and battery characteristics every 1 ms, one scalar at
a time. ``scipy.interpolate`` and numpy are far too slow for that (microseconds of call overhead
and an array allocation per call), so the tables here hold their grid as tuples of Python floats
and interpolate with :func:`bisect.bisect_right` and plain arithmetic: a 2-D look-up costs well
under a microsecond. Outside the grid the value is held at the edge (clamped), which is what
ADVISOR and Simulink's 'clip' look-up tables do and what keeps the maps' extrapolation harmless.

Map files are CSV with a header row. A 1-D map has two columns ``x_unit,y_unit``; a 2-D map
has the row axis in the first column and one column per value of the second axis, its value
written in the header as ``<quantity>_at_<value>_<unit>`` (for example
``fuel_g_s_at_19.27_nm``). Shipped maps live in ``plant/data/maps`` (see the README there for
provenance and licence) and are opened with :mod:`importlib.resources`.
"""

from __future__ import annotations

import csv
import io
import math
import re
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path

__all__ = [
    "MapCsv",
    "Table1D",
    "Table2D",
    "builtin_map",
    "list_builtin_maps",
    "parse_map_csv",
    "read_map_csv",
]

MapSource = str | Path | Traversable

_COLUMN_RE = re.compile(
    r"^(?P<quantity>[a-z0-9_]+?)_at_(?P<value>[-+0-9.eE]+)_(?P<unit>[a-z0-9_]+)$"
)


def _axis(values: Sequence[float], name: str) -> tuple[float, ...]:
    axis = tuple(float(v) for v in values)
    if len(axis) < 2:
        raise ValueError(f"{name} axis needs at least 2 points, got {len(axis)}")
    if not all(math.isfinite(v) for v in axis):
        raise ValueError(f"{name} axis has non-finite values")
    if any(b <= a for a, b in zip(axis, axis[1:])):
        raise ValueError(f"{name} axis must be strictly increasing: {axis}")
    return axis


def _values(values: Sequence[float], n: int, name: str) -> tuple[float, ...]:
    out = tuple(float(v) for v in values)
    if len(out) != n:
        raise ValueError(f"{name} has {len(out)} values, axis has {n}")
    if not all(math.isfinite(v) for v in out):
        raise ValueError(f"{name} has non-finite values")
    return out


@dataclass(frozen=True, slots=True)
class Table1D:
    """Piecewise-linear ``y(x)`` on a strictly increasing grid, held constant outside it.

    Parameters
    ----------
    x, y:
        Grid and values (any sequence or 1-D array; stored as tuples of floats).
    """

    x: tuple[float, ...]
    y: tuple[float, ...]

    def __post_init__(self) -> None:
        x = _axis(self.x, "x")
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "y", _values(self.y, len(x), "y"))

    def __call__(self, x: float) -> float:
        """Interpolated value at scalar ``x`` (edge value outside the grid)."""
        xs = self.x
        if x <= xs[0]:
            return self.y[0]
        if x >= xs[-1]:
            return self.y[-1]
        i = bisect_right(xs, x) - 1
        x0 = xs[i]
        y0 = self.y[i]
        return y0 + (x - x0) * (self.y[i + 1] - y0) / (xs[i + 1] - x0)

    def scaled(self, x_scale: float = 1.0, y_scale: float = 1.0) -> Table1D:
        """The same table with both axes multiplied (``x_scale > 0``)."""
        if not x_scale > 0:
            raise ValueError(f"x_scale must be positive, got {x_scale}")
        return Table1D(tuple(v * x_scale for v in self.x), tuple(v * y_scale for v in self.y))


@dataclass(frozen=True, slots=True)
class Table2D:
    """Bilinear ``z(x, y)`` on a rectangular grid, held at the edge outside it.

    Parameters
    ----------
    x:
        Row axis (strictly increasing), e.g. speed.
    y:
        Column axis (strictly increasing), e.g. torque.
    z:
        ``z[i][j]`` is the value at ``(x[i], y[j])`` (nested sequences or a 2-D array).
    """

    x: tuple[float, ...]
    y: tuple[float, ...]
    z: tuple[tuple[float, ...], ...]

    def __post_init__(self) -> None:
        x = _axis(self.x, "x")
        y = _axis(self.y, "y")
        rows = tuple(self.z)
        if len(rows) != len(x):
            raise ValueError(f"z has {len(rows)} rows, x axis has {len(x)}")
        z = tuple(_values(row, len(y), f"z row {i}") for i, row in enumerate(rows))
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "y", y)
        object.__setattr__(self, "z", z)

    def __call__(self, x: float, y: float) -> float:
        """Bilinear value at scalar ``(x, y)``, each coordinate clamped to its axis."""
        xs = self.x
        ys = self.y
        if x <= xs[0]:
            i, tx = 0, 0.0
        elif x >= xs[-1]:
            i, tx = len(xs) - 2, 1.0
        else:
            i = bisect_right(xs, x) - 1
            tx = (x - xs[i]) / (xs[i + 1] - xs[i])
        if y <= ys[0]:
            j, ty = 0, 0.0
        elif y >= ys[-1]:
            j, ty = len(ys) - 2, 1.0
        else:
            j = bisect_right(ys, y) - 1
            ty = (y - ys[j]) / (ys[j + 1] - ys[j])
        r0 = self.z[i]
        r1 = self.z[i + 1]
        a = r0[j] + ty * (r0[j + 1] - r0[j])
        b = r1[j] + ty * (r1[j + 1] - r1[j])
        return a + tx * (b - a)

    def scaled(self, x_scale: float = 1.0, y_scale: float = 1.0, z_scale: float = 1.0) -> Table2D:
        """The same table with its axes and values multiplied (axis scales ``> 0``).

        This is ADVISOR's way of resizing a component map (``fc_trq_scale``,
        ``mc_spd_scale``, ...).
        """
        if not (x_scale > 0 and y_scale > 0):
            raise ValueError(f"axis scales must be positive, got {x_scale}, {y_scale}")
        return Table2D(
            tuple(v * x_scale for v in self.x),
            tuple(v * y_scale for v in self.y),
            tuple(tuple(v * z_scale for v in row) for row in self.z),
        )

    def with_values(self, z: Sequence[Sequence[float]]) -> Table2D:
        """A table on the same grid with new values."""
        return Table2D(self.x, self.y, tuple(tuple(row) for row in z))


@dataclass(frozen=True)
class MapCsv:
    """A parsed map file, axes and values as written (no unit conversion).

    Attributes
    ----------
    row_label:
        Header of the first column, e.g. ``"speed_rpm"``.
    rows:
        First-column values.
    quantity, column_unit:
        For a 2-D map, the tabulated quantity (``"fuel_g_s"``) and the unit of the column
        axis (``"nm"``); for a 1-D map, the second header and ``""``.
    columns:
        Column-axis values of a 2-D map; empty for a 1-D map.
    values:
        One tuple per row (length 1 for a 1-D map).
    """

    row_label: str
    rows: tuple[float, ...]
    quantity: str
    column_unit: str
    columns: tuple[float, ...]
    values: tuple[tuple[float, ...], ...]

    @property
    def is_2d(self) -> bool:
        return bool(self.columns)

    def table1d(self, x_scale: float = 1.0, y_scale: float = 1.0) -> Table1D:
        """The 1-D map as a table, ``x`` and ``y`` multiplied by the scales."""
        if self.is_2d:
            raise ValueError("not a 1-D map")
        return Table1D(self.rows, tuple(v[0] for v in self.values)).scaled(x_scale, y_scale)

    def table2d(self, x_scale: float = 1.0, y_scale: float = 1.0, z_scale: float = 1.0) -> Table2D:
        """The 2-D map as a table (rows = ``x``, columns = ``y``), scaled."""
        if not self.is_2d:
            raise ValueError("not a 2-D map")
        return Table2D(self.rows, self.columns, self.values).scaled(x_scale, y_scale, z_scale)


def parse_map_csv(text: str, name: str = "<map>") -> MapCsv:
    """Parse the text of a map file (format in the module docstring).

    Raises
    ------
    ValueError
        Malformed header, ragged rows or non-numeric cells; the message names ``name``.
    """
    rows = [r for r in csv.reader(io.StringIO(text)) if r and any(c.strip() for c in r)]
    if len(rows) < 3:
        raise ValueError(f"{name}: needs a header and at least 2 data rows")
    header = [c.strip() for c in rows[0]]
    if len(header) < 2:
        raise ValueError(f"{name}: needs at least 2 columns")
    try:
        data = [[float(c) for c in r] for r in rows[1:]]
    except ValueError as err:
        raise ValueError(f"{name}: non-numeric cell ({err})") from None
    for k, r in enumerate(data, start=2):
        if len(r) != len(header):
            raise ValueError(f"{name}: line {k} has {len(r)} cells, header has {len(header)}")
    first = tuple(r[0] for r in data)
    values = tuple(tuple(r[1:]) for r in data)
    if len(header) == 2 and not _COLUMN_RE.match(header[1]):
        return MapCsv(header[0], first, header[1], "", (), values)
    quantities, units, columns = set(), set(), []
    for h in header[1:]:
        m = _COLUMN_RE.match(h)
        if m is None:
            raise ValueError(f"{name}: column header {h!r} is not '<quantity>_at_<value>_<unit>'")
        quantities.add(m["quantity"])
        units.add(m["unit"])
        columns.append(float(m["value"]))
    if len(quantities) != 1 or len(units) != 1:
        raise ValueError(f"{name}: mixed quantities/units in the header: {header[1:]}")
    return MapCsv(header[0], first, quantities.pop(), units.pop(), tuple(columns), values)


def read_map_csv(source: MapSource) -> MapCsv:
    """Read a map file from a path or an :mod:`importlib.resources` traversable."""
    if isinstance(source, str):
        source = Path(source)
    return parse_map_csv(source.read_text(encoding="utf-8"), name=source.name)


def _maps_dir() -> Traversable:
    return resources.files("plant").joinpath("data", "maps")


def builtin_map(name: str) -> Traversable:
    """The shipped map file ``plant/data/maps/<name>`` (raises ``FileNotFoundError``)."""
    item = _maps_dir().joinpath(name)
    if not item.is_file():
        have = ", ".join(list_builtin_maps())
        raise FileNotFoundError(f"no built-in map {name!r} (have: {have})")
    return item


def list_builtin_maps() -> tuple[str, ...]:
    """Names of the shipped ``*.csv`` map files."""
    return tuple(sorted(p.name for p in _maps_dir().iterdir() if p.name.endswith(".csv")))
