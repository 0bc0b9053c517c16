"""Campaign runs resolved to plain data, each checked and keyed before any run starts.

:func:`resolve_runs` turns the design points into :class:`RunSpec` records: the vehicle with
its changed fields loaded and validated, the calibration built (ControllerParams checks every
range), the scenario read, every fault spec parsed and the random faults drawn from the seed.
The run key hashes all of it together with the package version and the DBC.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass, replace
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

from ecu_sim.params import ControllerParams
from hil import __version__
from hil.env.vehicles import vehicle_or_fail
from hil.errors import ConfigError
from hil.faults.scenario_file import scenario_with_faults
from hil.faults.specs import parse_fault_spec, random_faults
from plant.vehicle import list_vehicles

__all__ = ["RunSpec", "controller_params", "dbc_sha", "path_ref", "resolve_runs", "short"]


@dataclass(frozen=True)
class RunSpec:
    """One run, fully resolved: plain data (JSON), so any worker can rebuild it.

    ``key`` hashes the resolved configuration (every calibration value, the vehicle file's
    bytes and changes, the scenario, faults, seed), the package version and the DBC.
    """

    index: int
    name: str
    key: str
    factors: tuple[tuple[str, Any], ...]
    vehicle: str
    vehicle_set: tuple[tuple[str, Any], ...]
    controller_set: tuple[tuple[str, Any], ...]
    scenario: str
    duration_s: float | None
    faults: tuple[str, ...]
    seed: int

    def config(self) -> dict[str, Any]:
        """The run as JSON (``results.jsonl``'s ``config``)."""
        return {
            "vehicle": self.vehicle,
            "vehicle_set": dict(self.vehicle_set),
            "controller_set": dict(self.controller_set),
            "scenario": self.scenario,
            "duration_s": self.duration_s,
            "faults": list(self.faults),
            "seed": self.seed,
        }

    def label(self) -> str:
        """``run-0003 (mass=1200, handback=100)``."""
        levels = ", ".join(f"{k}={short(v)}" for k, v in self.factors)
        return f"{self.name} ({levels})" if levels else self.name


def short(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, list | tuple):
        return "[" + " ".join(short(x) for x in v) + "]"
    return str(v)


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


@cache
def dbc_sha() -> str:
    """SHA-256 of the shipped CAN contract (part of every run key)."""
    return _sha(resources.files("dbc").joinpath("mhev.dbc").read_bytes())


@cache
def _file_sha(kind: str, name: str) -> str | None:
    """SHA-256 of a vehicle / scenario file (built-in: its package data; None if none)."""
    if kind == "vehicle" and name in list_vehicles():
        data = resources.files("plant").joinpath("data", "vehicles", f"{name}.toml")
        return _sha(data.read_bytes())
    p = Path(name)
    return _sha(p.read_bytes()) if p.is_file() else None


def path_ref(value: Any, base_dir: Path, where: str, kind: str) -> str:
    """A vehicle/scenario name as given, or a file made absolute (relative to the campaign)."""
    if not isinstance(value, str) or not value:
        raise ConfigError(f"{where}: {kind} must be a name or a file path")
    p = base_dir / value
    return str(p.resolve()) if value.endswith(".toml") and p.is_file() else value


def resolve_runs(
    points: list[tuple[tuple[str, Any], ...]],
    path_of: Mapping[str, str],
    base: dict[str, Any],
    file: str,
    base_dir: Path,
) -> tuple[RunSpec, ...]:
    """One checked :class:`RunSpec` per design point (factor name, level), in order.

    ``path_of`` maps factor names to their paths; ``base`` holds the base case by path.
    Raises :class:`ConfigError` naming the run and its levels.
    """
    if not points:
        raise ConfigError(f"{file}: the design has no runs")
    runs: list[RunSpec] = []
    seen: dict[str, str] = {}
    for index, point in enumerate(points, start=1):
        name = f"run-{index:04d}"
        values = {k: v for k, v in base.items() if not k.startswith("_")}
        values.update({path_of[n]: v for n, v in point})
        where = f"{file}: {name} ({', '.join(f'{n}={short(v)}' for n, v in point) or 'base'})"
        run = _run(index, name, point, values, where, base_dir)
        if run.key in seen:
            raise ConfigError(f"{where}: same configuration as {seen[run.key]} (run key {run.key})")
        seen[run.key] = name
        runs.append(run)
    return tuple(runs)


def _run(
    index: int,
    name: str,
    point: tuple[tuple[str, Any], ...],
    values: dict[str, Any],
    where: str,
    base_dir: Path,
) -> RunSpec:
    vehicle = path_ref(values["vehicle"], base_dir, where, "vehicle")
    scenario_ref = path_ref(values["scenario"], base_dir, where, "scenario")
    seed = values["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"{where}: seed = {seed!r} must be an integer >= 0")
    duration = values["duration_s"]
    if duration is not None and (
        isinstance(duration, bool) or not isinstance(duration, int | float) or not duration > 0
    ):
        raise ConfigError(f"{where}: duration_s = {duration!r} must be a number > 0")
    duration = None if duration is None else float(duration)
    vset = tuple(sorted((k[8:], _plain(v)) for k, v in values.items() if k.startswith("vehicle.")))
    cset = tuple(
        sorted((k[11:], _plain(v)) for k, v in values.items() if k.startswith("controller."))
    )
    params = _controller(cset, where)
    _vehicle(vehicle, vset, where)
    scenario_len = _scenario_length(scenario_ref, where)
    faults = values["faults"]
    if isinstance(faults, str):
        faults = [faults]
    if not isinstance(faults, list) or not all(isinstance(x, str) for x in faults):
        raise ConfigError(f"{where}: faults must be a list of fault specs, got {faults!r}")
    specs = [parse_fault_spec(x, where=f"{where}: fault").text() for x in faults]
    rf = values.get("random_faults")
    if rf is not None:
        specs += _random_faults(rf, seed, duration or scenario_len, where)
    key_doc = {
        "vehicle": vehicle,
        "vehicle_sha": _file_sha("vehicle", vehicle),
        "vehicle_set": dict(vset),
        "controller": asdict(params),
        "scenario": scenario_ref,
        "scenario_sha": _file_sha("scenario", scenario_ref),
        "duration_s": duration,
        "faults": specs,
        "seed": seed,
        "version": __version__,
        "dbc_sha": dbc_sha(),
    }
    key = _sha(json.dumps(key_doc, sort_keys=True, separators=(",", ":")).encode())[:16]
    return RunSpec(
        index,
        name,
        key,
        tuple((n, _plain(v)) for n, v in point),
        vehicle,
        vset,
        cset,
        scenario_ref,
        duration,
        tuple(specs),
        seed,
    )


def _plain(v: Any) -> Any:
    """TOML values as JSON-stable data (lists stay lists)."""
    return [_plain(x) for x in v] if isinstance(v, list | tuple) else v


def controller_params(cset: tuple[tuple[str, Any], ...]) -> ControllerParams:
    """The calibration: ControllerParams defaults with ``cset`` applied (ValueError if bad)."""
    changes: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in cset}
    return replace(ControllerParams(), **changes)


@cache
def _controller_cached(cset_json: str) -> ControllerParams:
    return controller_params(tuple((k, v) for k, v in json.loads(cset_json)))


def _controller(cset: tuple[tuple[str, Any], ...], where: str) -> ControllerParams:
    try:
        return _controller_cached(json.dumps(cset))
    except (ValueError, TypeError) as err:
        raise ConfigError(f"{where}: calibration: {err}") from err


@cache
def _vehicle_cached(vehicle: str, vset_json: str) -> None:
    vehicle_or_fail(vehicle, dict(json.loads(vset_json)))


def _vehicle(vehicle: str, vset: tuple[tuple[str, Any], ...], where: str) -> None:
    try:
        _vehicle_cached(vehicle, json.dumps(vset))
    except ConfigError as err:
        raise ConfigError(f"{where}: {err}") from err


@cache
def _scenario_length_cached(ref: str) -> float:
    scenario, _ = scenario_with_faults(ref)
    return float(scenario.total_duration_s)


def _scenario_length(ref: str, where: str) -> float:
    try:
        return _scenario_length_cached(ref)
    except ConfigError as err:
        raise ConfigError(f"{where}: {err}") from err


def _random_faults(rf: Mapping[str, Any], seed: int, duration_s: float, where: str) -> list[str]:
    kw: dict[str, Any] = {}
    for key in ("first_s",):
        if key in rf:
            kw[key] = float(rf[key])
    for key in ("gap_s", "length_s"):
        if key in rf:
            v = rf[key]
            if not (isinstance(v, list) and len(v) == 2 and v[0] <= v[1]):
                raise ConfigError(f"{where}: random_faults.{key} must be [lo, hi], got {v!r}")
            kw[key] = (float(v[0]), float(v[1]))
    if "kinds" in rf:
        kw["kinds"] = list(rf["kinds"])
    try:
        specs = random_faults(seed, duration_s, **kw)
    except KeyError as err:
        raise ConfigError(f"{where}: random_faults.kinds: unknown kind {err}") from err
    return [s.text() for s in specs]
