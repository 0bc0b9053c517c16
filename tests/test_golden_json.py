"""Every command's JSON output stays the same: goldens recorded before the re-layout.

The goldens in ``tests/golden/`` were written by the commands named in ``CASES`` (virtual
clock, deterministic). Wall-clock fields (``wall_time_s``, ``plant_cpu_share``) are dropped.
Floats are compared to 1e-6 relative, or one unit in the last printed digit (1e-4), the
JSON's own rounding.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from hil.cli.main import main

GOLDEN = Path(__file__).parent / "golden"
WALL_CLOCK_KEYS = {"wall_time_s", "plant_cpu_share"}
CASES = {
    "simulate_upshifts-2-5.json": ["simulate", "upshifts-2-5", "--json"],
    "simulate_upshifts-2-5_no-motor.json": ["simulate", "upshifts-2-5", "--no-motor", "--json"],
    "simulate_tip-in-3rd.json": ["simulate", "tip-in-3rd", "--json"],
    "simulate_accel-0-100_crc-fault.json": [
        "simulate",
        "accel-0-100",
        "--json",
        "--fault",
        "crc:MCU_TorqueCmd@2-2.5",
    ],
    "modal_paper-as-printed.json": ["modal", "--json"],
    "faults.json": ["faults", "--json"],
}


def _diff(path: str, want: object, got: object, out: list[str]) -> None:
    if isinstance(want, dict) and isinstance(got, dict):
        keys = (set(want) | set(got)) - WALL_CLOCK_KEYS
        for k in sorted(keys):
            if k not in got or k not in want:
                out.append(f"{path}.{k}: {'missing' if k not in got else 'new key'}")
            else:
                _diff(f"{path}.{k}", want[k], got[k], out)
    elif isinstance(want, list) and isinstance(got, list):
        if len(want) != len(got):
            out.append(f"{path}: length {len(got)} != {len(want)}")
        for i, (a, b) in enumerate(zip(want, got)):
            _diff(f"{path}[{i}]", a, b, out)
    elif isinstance(want, float) or isinstance(got, float):
        if not (
            isinstance(got, (int, float))
            and isinstance(want, (int, float))
            and math.isclose(want, got, rel_tol=1e-6, abs_tol=1e-4)
        ):
            out.append(f"{path}: {got!r} != golden {want!r}")
    elif want != got:
        out.append(f"{path}: {got!r} != golden {want!r}")


@pytest.mark.parametrize("name", sorted(CASES))
def test_json_output_matches_golden(name, capsys):
    assert main(CASES[name]) == 0
    got = json.loads(capsys.readouterr().out)
    want = json.loads((GOLDEN / name).read_text(encoding="utf-8"))
    diffs: list[str] = []
    _diff("$", want, got, diffs)
    assert not diffs, "\n".join(diffs[:20])
