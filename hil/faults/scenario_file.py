"""A scenario by name or file together with the faults its ``[[fault]]`` tables declare."""

from __future__ import annotations

from pathlib import Path

import dbc
from hil.env.inputs import read_text_file
from hil.env.scenarios import (
    Scenario,
    ScenarioError,
    list_scenarios,
    read_scenario_document,
    scenario_from_document,
    scenario_or_fail,
)
from hil.errors import ConfigError
from hil.faults.specs import FaultSpec, split_scenario_faults

__all__ = ["scenario_with_faults"]


def scenario_with_faults(
    name: str, contract: dbc.Contract | None = None
) -> tuple[Scenario, tuple[FaultSpec, ...]]:
    """The built-in scenario ``name``, or the scenario file at that path and its
    ``[[fault]]`` tables (each checked against the contract).

    Raises
    ------
    ConfigError
        One line naming the file and key (or the unknown name).
    """
    path = Path(name)
    if name in list_scenarios() or not (path.suffix == ".toml" or path.exists()):
        return scenario_or_fail(name), ()
    text = read_text_file(path, "scenario")  # refuses devices, folders, binary files
    try:
        doc = read_scenario_document(text, str(path))
        doc, faults = split_scenario_faults(doc, str(path), contract)
        return scenario_from_document(doc, str(path), base_dir=path.parent), faults
    except ScenarioError as err:
        raise ConfigError(f"scenario: {err}") from err
