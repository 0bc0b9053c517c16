"""Mode transitions, table-driven; enum values against the DBC; purity of the core."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

from ecu_sim import ClutchState, Fault, InverterState, Mode, ShiftPhase, fault_bit
from ecu_sim.diagnostics import lowest_fault
from ecu_sim.modes import ModeConditions, next_mode

M = Mode
FUNCTIONAL = [M.OFF, M.STANDBY, M.TORQUE_FILL, M.DAMPING, M.REGEN, M.BOOST]

# (previous mode, conditions, expected mode)
TABLE: list[tuple[Mode, dict[str, bool], Mode]] = [
    # normal selection, by priority: enable, fill, regen, boost, damping, standby
    *((m, {}, M.STANDBY) for m in FUNCTIONAL),
    *((m, {"damping": True}, M.DAMPING) for m in FUNCTIONAL),
    *((m, {"boost": True, "damping": True}, M.BOOST) for m in FUNCTIONAL),
    *((m, {"regen": True, "boost": True, "damping": True}, M.REGEN) for m in FUNCTIONAL),
    *((m, {"fill": True, "regen": True, "boost": True}, M.TORQUE_FILL) for m in FUNCTIONAL),
    *((m, {"motor_enable": False, "fill": True, "regen": True}, M.OFF) for m in FUNCTIONAL),
    # any fault: safe ramp, or straight to SAFE when the torque is already zero
    *((m, {"fault": True, "fill": True}, M.SAFE_RAMP) for m in FUNCTIONAL),
    *((m, {"fault": True, "ramp_complete": True}, M.SAFE) for m in FUNCTIONAL),
    *((m, {"fault": True, "motor_enable": False}, M.SAFE_RAMP) for m in FUNCTIONAL),
    # the safe ramp ends only at zero torque, fault or not
    (M.SAFE_RAMP, {"fault": True}, M.SAFE_RAMP),
    (M.SAFE_RAMP, {}, M.SAFE_RAMP),
    (M.SAFE_RAMP, {"recovered": True, "fill": True}, M.SAFE_RAMP),
    (M.SAFE_RAMP, {"ramp_complete": True}, M.SAFE),
    (M.SAFE_RAMP, {"ramp_complete": True, "fault": True}, M.SAFE),
    (M.SAFE_RAMP, {"ramp_complete": True, "recovered": True}, M.SAFE),
    # SAFE is left only by recovery, and only to STANDBY
    (M.SAFE, {}, M.SAFE),
    (M.SAFE, {"fault": True}, M.SAFE),
    (M.SAFE, {"fault": True, "recovered": True}, M.SAFE),
    (M.SAFE, {"fill": True, "regen": True, "boost": True, "damping": True}, M.SAFE),
    (M.SAFE, {"recovered": True}, M.STANDBY),
    (M.SAFE, {"recovered": True, "fill": True, "boost": True}, M.STANDBY),
    (M.SAFE, {"recovered": True, "motor_enable": False}, M.STANDBY),
]


@pytest.mark.parametrize(
    "previous, conditions, expected",
    TABLE,
    ids=[f"{p.name}-{'+'.join(c) or 'none'}" for p, c, _ in TABLE],
)
def test_transition_table(previous, conditions, expected):
    assert next_mode(previous, ModeConditions(**conditions)) == expected


def _dbc_values(signal: str) -> dict[int, str]:
    text = (Path(__file__).parents[2] / "dbc" / "mhev.dbc").read_text()
    match = re.search(rf"^VAL_ \d+ {signal} (.*?);", text, re.MULTILINE)
    assert match, f"{signal} has no value table in dbc/mhev.dbc"
    return {int(k): v for k, v in re.findall(r'(\d+) "([^"]*)"', match.group(1))}


@pytest.mark.parametrize(
    "enum, signal",
    [
        (Mode, "MCU_Mode"),
        (Fault, "MCU_ActiveFault"),
        (ShiftPhase, "TCU_ShiftPhase"),
        (ClutchState, "TCU_ClutchState"),
        (InverterState, "INV_State"),
    ],
)
def test_enums_are_the_dbc_value_tables(enum, signal):
    table = _dbc_values(signal)
    assert {int(m): m.name for m in enum}.items() <= table.items()
    # Entries the core does not use must be reserved ones (the DBC's fault 10).
    assert all(
        "RESERVED" in name for value, name in table.items() if value not in {int(m) for m in enum}
    )


def test_fault_word_bits():
    assert fault_bit(Fault.NONE) == 0
    assert [fault_bit(f) for f in list(Fault)[1:]] == [1 << i for i in range(9)]


CORE = [
    "__init__",
    "params",
    "signals",
    "diagnostics",
    "limits",
    "fill",
    "antijerk",
    "modes",
    "controller",
]
FORBIDDEN = {"can", "cantools", "time", "threading", "hil", "plant", "dbc"}


@pytest.mark.parametrize("module", CORE)
def test_core_is_pure(module):
    path = Path(__file__).parents[2] / "ecu_sim" / f"{module}.py"
    tree = ast.parse(path.read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            imported.add(node.module.split(".")[0])
    assert not imported & FORBIDDEN, f"ecu_sim/{module}.py imports {imported & FORBIDDEN}"


def test_lowest_fault_of_every_word_bit() -> None:
    """The fault word's lowest set bit names the fault; 0 names none."""
    faults = [f for f in Fault if f != Fault.NONE]
    assert lowest_fault(0) is Fault.NONE
    for i, f in enumerate(faults):
        assert lowest_fault(fault_bit(f)) is f
        higher = sum(fault_bit(g) for g in faults[i:])
        assert lowest_fault(higher) is f
