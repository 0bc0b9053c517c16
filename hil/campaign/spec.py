"""The campaign file: base case, factors, design, criteria -> a checked plan of runs.

A campaign file is TOML (``examples/campaigns/fill-calibration.toml`` is the commented
example)::

    [campaign]                 name (letters, digits, _ . -), description
    [base]                     vehicle, scenario, duration_s, seed, faults = [SPEC, ...]
    [base.controller]          ControllerParams fields (the calibration)
    [base.set]                 any factor path -> value, for every run
    [base.random_faults]       a seeded fault schedule per run from its seed: kinds, first_s,
                               gap_s = [lo, hi], length_s = [lo, hi] (hil.faults.random_faults)
    [design]                   kind = "grid" (default) | "random"; samples, seed (random)
    [[factor]]                 name, path, values = [...] (grid or random choice) or
                               range = [lo, hi] (random, uniform; integers if both are)
    [[criterion]]              see hil.campaign.criteria

Factor paths: ``vehicle`` (name or file), ``vehicle.SECTION.KEY`` (any vehicle-file field,
e.g. ``vehicle.vehicle.mass_kg``), ``controller.FIELD`` (any ControllerParams field),
``scenario`` (name or file), ``duration_s``, ``faults`` (a list of fault specs), ``seed``.

Everything is resolved and checked when the file is loaded -- every run's vehicle and
calibration built, every fault spec parsed, every criterion parsed -- so a bad file stops
with one line (:class:`~hil.errors.ConfigError`, exit code 2) before any run starts.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import random
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from ecu_sim.params import ControllerParams
from hil.campaign.criteria import Criterion, parse_criterion
from hil.campaign.resolve import RunSpec, controller_params, dbc_sha, resolve_runs
from hil.errors import ConfigError
from plant.vehicle import vehicle_field_paths

__all__ = [
    "Campaign",
    "Factor",
    "RunSpec",
    "controller_params",
    "dbc_sha",
    "load_campaign",
    "parse_campaign",
]

_SIMPLE_PATHS = ("vehicle", "scenario", "duration_s", "faults", "seed")
_CONTROLLER = {f.name: f for f in fields(ControllerParams)}
_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")


@dataclass(frozen=True)
class Factor:
    """One swept quantity: ``values`` (grid levels, random choices) or a ``range``."""

    name: str
    path: str
    values: tuple[Any, ...] = ()
    range: tuple[float, float] | None = None
    integer: bool = False


@dataclass(frozen=True)
class Campaign:
    """A loaded, checked campaign."""

    name: str
    description: str
    file: str
    file_sha: str
    design: str
    factors: tuple[Factor, ...]
    criteria: tuple[Criterion, ...]
    runs: tuple[RunSpec, ...]
    dropped_duplicates: int = 0


# --------------------------------------------------------------------------- the file


def load_campaign(path: str | Path) -> Campaign:
    """Read, check and expand a campaign file (one-line ConfigError on any problem)."""
    file = str(path)
    try:
        data = Path(path).read_bytes()
    except OSError as err:
        raise ConfigError(f"campaign {file}: cannot read: {err.strerror or err}") from err
    try:
        doc = tomllib.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise ConfigError(f"campaign {file}: not valid TOML: {err}") from err
    sha = hashlib.sha256(data).hexdigest()
    return parse_campaign(doc, file, base_dir=Path(path).parent, file_sha=sha)


def _keys(table: Any, where: str, allowed: tuple[str, ...]) -> Mapping[str, Any]:
    if table is None:
        return {}
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where}: must be a table")
    for k in table:
        if k not in allowed:
            raise ConfigError(f"{where}: unknown key {k!r} (keys: {', '.join(allowed)})")
    return table


def _check_path(path: Any, where: str) -> str:
    if not isinstance(path, str):
        raise ConfigError(f"{where}: path must be a string")
    if path in _SIMPLE_PATHS:
        return path
    head, _, rest = path.partition(".")
    if head == "controller" and rest in _CONTROLLER:
        return path
    if head == "vehicle" and rest in vehicle_field_paths():
        return path
    hint = (
        f"controller fields: {', '.join(list(_CONTROLLER)[:6])}, ..."
        if head == "controller"
        else "vehicle-file fields are vehicle.SECTION.KEY, e.g. vehicle.vehicle.mass_kg"
        if head == "vehicle"
        else f"paths: {', '.join(_SIMPLE_PATHS)}, vehicle.SECTION.KEY, controller.FIELD"
    )
    raise ConfigError(f"{where}: unknown factor path {path!r} ({hint})")


def _factor(t: Any, where: str, design: str) -> Factor:
    t = _keys(t, where, ("name", "path", "values", "range", "description"))
    name = t.get("name")
    if not isinstance(name, str) or not _NAME.match(name):
        raise ConfigError(f"{where}.name: {name!r} must be letters, digits, _ . -")
    where = f"{where} ({name})"
    path = _check_path(t.get("path"), where)
    values, rng = t.get("values"), t.get("range")
    if (values is None) == (rng is None):
        raise ConfigError(f"{where}: give exactly one of values = [...] or range = [lo, hi]")
    if rng is not None:
        if design != "random":
            raise ConfigError(f'{where}: range needs [design] kind = "random"; a grid takes values')
        ok = (
            isinstance(rng, list)
            and len(rng) == 2
            and all(isinstance(x, int | float) and not isinstance(x, bool) for x in rng)
        )
        if not ok or not rng[0] < rng[1]:
            raise ConfigError(f"{where}: range must be [lo, hi] with lo < hi, got {rng!r}")
        integer = all(isinstance(x, int) for x in rng)
        return Factor(name, path, (), (float(rng[0]), float(rng[1])), integer)
    if not isinstance(values, list):
        raise ConfigError(f"{where}: values must be a list")
    if not values:
        raise ConfigError(f"{where}: values is empty: the grid has no runs")
    seen = [json.dumps(v, sort_keys=True) for v in values]
    dup = next((v for v in seen if seen.count(v) > 1), None)
    if dup is not None:
        raise ConfigError(f"{where}: value {dup} appears twice")
    return Factor(name, path, tuple(values))


def parse_campaign(
    doc: Mapping[str, Any], file: str, *, base_dir: Path, file_sha: str = ""
) -> Campaign:
    """Check a parsed campaign document and expand it into runs."""
    for section in doc:
        if section not in ("campaign", "base", "design", "factor", "criterion"):
            raise ConfigError(
                f"campaign {file}: unknown section [{section}] "
                "(sections: campaign, base, design, [[factor]], [[criterion]])"
            )
    head = _keys(doc.get("campaign"), f"{file}: [campaign]", ("name", "description"))
    name = head.get("name")
    if not isinstance(name, str) or not _NAME.match(name):
        raise ConfigError(f"{file}: [campaign] name = {name!r} must be letters, digits, _ . -")
    design_t = _keys(doc.get("design"), f"{file}: [design]", ("kind", "samples", "seed"))
    design = design_t.get("kind", "grid")
    if design not in ("grid", "random"):
        raise ConfigError(f'{file}: [design] kind = {design!r}: use "grid" or "random"')
    factors = tuple(
        _factor(t, f"{file}: factor[{i}]", design) for i, t in enumerate(_list(doc, "factor", file))
    )
    criteria = tuple(
        parse_criterion(t, f"{file}: criterion[{i}]")
        for i, t in enumerate(_list(doc, "criterion", file))
    )
    named = (("factor", [f.name for f in factors]), ("criterion", [c.name for c in criteria]))
    for what, names in named:
        dup = next((n for n in names if names.count(n) > 1), None)
        if dup is not None:
            raise ConfigError(f"{file}: two {what}s are named {dup!r}")
    paths = [f.path for f in factors]
    dup = next((p for p in paths if paths.count(p) > 1), None)
    if dup is not None:
        raise ConfigError(f"{file}: two factors set {dup!r}")
    base = _base(doc.get("base"), file, base_dir)
    points, dropped = _design_points(factors, design_t, design, file)
    runs = resolve_runs(points, {f.name: f.path for f in factors}, base, file, base_dir)
    return Campaign(
        name,
        str(head.get("description", "")),
        file,
        file_sha,
        design,
        factors,
        criteria,
        runs,
        dropped,
    )


def _list(doc: Mapping[str, Any], key: str, file: str) -> list[Any]:
    v = doc.get(key, [])
    if not isinstance(v, list):
        raise ConfigError(f"{file}: {key}: use [[{key}]] tables, one per {key}")
    return v


# --------------------------------------------------------------------------- base case

_BASE_KEYS = (
    "vehicle",
    "scenario",
    "duration_s",
    "seed",
    "faults",
    "controller",
    "set",
    "random_faults",
)


def _base(t: Any, file: str, base_dir: Path) -> dict[str, Any]:
    where = f"{file}: [base]"
    t = _keys(t, where, _BASE_KEYS)
    out: dict[str, Any] = {
        "vehicle": "reference",
        "scenario": "upshifts-2-5",
        "duration_s": None,
        "seed": 0,
        "faults": [],
    }
    for k in ("vehicle", "scenario", "duration_s", "seed", "faults"):
        if k in t:
            out[k] = t[k]
    for k, v in _keys(t.get("controller"), f"{where}.controller", tuple(_CONTROLLER)).items():
        out[f"controller.{k}"] = v
    sets = t.get("set") or {}
    if not isinstance(sets, Mapping):
        raise ConfigError(f"{where}.set: must be a table of PATH = VALUE")
    for k, v in sets.items():
        out[_check_path(k, f"{where}.set")] = v
    rf = t.get("random_faults")
    if rf is not None:
        rf = _keys(rf, f"{where}.random_faults", ("kinds", "first_s", "gap_s", "length_s"))
        out["random_faults"] = dict(rf)
    out["_where"] = where
    return out


# --------------------------------------------------------------------------- design


def _design_points(
    factors: tuple[Factor, ...], t: Mapping[str, Any], design: str, file: str
) -> tuple[list[tuple[tuple[str, Any], ...]], int]:
    """Factor levels of every run (name, value) in factor order; duplicates dropped count."""
    if design == "grid":
        for k in ("samples", "seed"):
            if k in t:
                raise ConfigError(f'{file}: [design] {k} is for kind = "random"')
        levels = [[(f.name, v) for v in f.values] for f in factors]
        return [tuple(p) for p in itertools.product(*levels)], 0
    samples, seed = t.get("samples"), t.get("seed", 0)
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise ConfigError(f"{file}: [design] samples = {samples!r}: a random design needs >= 1")
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ConfigError(f"{file}: [design] seed = {seed!r} must be an integer")
    if not factors:
        raise ConfigError(f"{file}: a random design needs at least one [[factor]]")
    rng = random.Random(seed)
    points: list[tuple[tuple[str, Any], ...]] = []
    seen: set[str] = set()
    for _ in range(samples):
        p = tuple((f.name, _draw(rng, f)) for f in factors)
        k = json.dumps(p)
        if k not in seen:
            seen.add(k)
            points.append(p)
    return points, samples - len(points)


def _draw(rng: random.Random, f: Factor) -> Any:
    if f.range is None:
        return f.values[rng.randrange(len(f.values))]
    lo, hi = f.range
    return rng.randint(int(lo), int(hi)) if f.integer else float(f"{rng.uniform(lo, hi):.6g}")


# --------------------------------------------------------------------------- resolution
