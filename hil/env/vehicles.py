"""Vehicles by name or file for the bench: :func:`plant.vehicle.load_vehicle` with bench errors."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from hil.env.inputs import check_text_file, printable
from hil.errors import ConfigError
from plant.errors import VehicleFileError
from plant.vehicle import Vehicle, list_vehicles, load_vehicle

__all__ = ["vehicle_or_fail"]


def vehicle_or_fail(name: str, overrides: Mapping[str, Any] | None = None) -> Vehicle:
    """The built-in vehicle ``name`` or the TOML vehicle file at that path, with
    ``overrides`` (``section.key -> value``, see :func:`plant.vehicle.load_vehicle`).

    Raises
    ------
    ConfigError
        One line naming the file and field of a broken vehicle file, or the unknown name.
    """
    if name not in list_vehicles() and Path(name).exists():
        check_text_file(name, "vehicle")
    try:
        return load_vehicle(name, overrides)
    except VehicleFileError as err:
        raise ConfigError(f"vehicle: {printable(str(err), 300)}") from err
    except FileNotFoundError as err:
        raise ConfigError(
            f"vehicle: no built-in vehicle or file named {name!r} "
            f"(built-ins: {', '.join(list_vehicles())})"
        ) from err
