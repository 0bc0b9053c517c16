"""Generated hostile configuration files (structure-aware): a scenario, a vehicle or a mapping
TOML file with keys dropped, added or given values of the wrong type or range may be refused
(exit 2, one line) or run (exit 0), never anything else and never a traceback.

The files start from the shipped ones, parsed, so the mutations hit real keys; each run is
short (``--duration 0.02``). Examples are few per test so the module stays well below a
minute; the seeds are fixed (derandomize) so a failure reproduces.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.cli.main import main

ROOT = Path(__file__).resolve().parents[2]
VEHICLE = ROOT / "plant" / "data" / "vehicles" / "reference.toml"
SCENARIO = ROOT / "hil" / "data" / "scenarios" / "tip-in-3rd.toml"
MAPPING = ROOT / "dbc" / "examples" / "acme_edrive.toml"

SETTINGS = settings(
    max_examples=12,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def _key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() and k.isascii() else _toml_value(k)


def dumps(doc: dict[str, Any]) -> str:
    """A small TOML writer: top-level scalars, tables, arrays of tables (enough here)."""

    def is_table(v: Any) -> bool:
        return isinstance(v, dict) or (
            isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)
        )

    lines = [f"{_key(k)} = {_toml_value(v)}" for k, v in doc.items() if not is_table(v)]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines.append(f"[{_key(k)}]")
            lines += [f"{_key(a)} = {_toml_value(b)}" for a, b in v.items()]
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for item in v:
                lines.append(f"[[{_key(k)}]]")
                lines += [f"{_key(a)} = {_toml_value(b)}" for a, b in item.items()]
    return "\n".join(lines) + "\n"


_scalars = st.one_of(
    st.integers(-(10**6), 10**6),
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.sampled_from([0, 1, -1, 0.0, -0.0, 1e-300, 1e300, 5, 6, 99]),
    st.text(max_size=8),
    st.booleans(),
)
_values = st.one_of(_scalars, st.lists(_scalars, max_size=6))


@st.composite
def mutated(draw: st.DrawFn, base: dict[str, Any]) -> dict[str, Any]:
    """``base`` with 1-3 mutations: a key dropped, a value replaced, a list cut or a key added."""
    doc = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
    for _ in range(draw(st.integers(1, 3))):
        tables = [k for k, v in doc.items() if isinstance(v, dict) and v]
        if not tables:
            break
        t = draw(st.sampled_from(sorted(tables)))
        key = draw(st.sampled_from(sorted(doc[t])))
        op = draw(st.sampled_from(["drop", "replace", "cut", "add", "drop-table"]))
        if op == "drop":
            del doc[t][key]
        elif op == "replace":
            doc[t][key] = draw(_values)
        elif op == "cut" and isinstance(doc[t][key], list):
            doc[t][key] = doc[t][key][: draw(st.integers(0, max(0, len(doc[t][key]) - 1)))]
        elif op == "add":
            doc[t][draw(st.text("abcdefghij_", min_size=1, max_size=10))] = draw(_values)
        elif op == "drop-table":
            del doc[t]
    return doc


def _load(path: Path) -> dict[str, Any]:
    return tomllib.loads(path.read_text(encoding="utf-8"))


def _exit_0_or_2(capsys: pytest.CaptureFixture[str], argv: list[str], codes=(0, 2)) -> None:
    code = main(argv)
    out, err = capsys.readouterr()
    assert code in codes, (code, err)
    assert "Traceback" not in err
    if code == 2:
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("hil "), err


def test_dumps_round_trips_the_shipped_files():
    for p in (VEHICLE, SCENARIO, MAPPING):
        doc = _load(p)
        assert tomllib.loads(dumps(doc)) == doc, p


@SETTINGS
@given(doc=mutated(_load(SCENARIO)))
def test_generated_scenarios(tmp_path, capsys, doc):
    f = tmp_path / "scenario.toml"
    f.write_text(dumps(doc), encoding="utf-8")
    _exit_0_or_2(capsys, ["simulate", str(f), "--duration", "0.02"])


@SETTINGS
@given(doc=mutated(_load(VEHICLE)))
def test_generated_vehicles(tmp_path, capsys, doc):
    f = tmp_path / "vehicle.toml"
    f.write_text(dumps(doc), encoding="utf-8")
    _exit_0_or_2(capsys, ["simulate", "upshifts-2-5", "--vehicle", str(f), "--duration", "0.02"])


@SETTINGS
@given(doc=mutated(_load(MAPPING)))
def test_generated_mappings(tmp_path, capsys, doc):
    f = tmp_path / "map.toml"
    f.write_text(dumps(doc), encoding="utf-8")
    dbc_file = MAPPING.with_suffix(".dbc")
    # check-dbc's verdict: 0 clean, 1 findings listed, 2 unreadable; never a traceback
    _exit_0_or_2(capsys, ["check-dbc", "--map", str(f), str(dbc_file)], codes=(0, 1, 2))
