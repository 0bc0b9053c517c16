"""Issue 15 on whole cycles (slow tier): charge-sustaining mild hybrid that saves fuel,
down-shifts without jolts, no gear hunting. The same runs as ``hil simulate CYCLE [--no-motor]
--json`` (figures in the README)."""

from __future__ import annotations

import pytest

from hil.env.scenarios import get_scenario
from hil.run.closed_loop import RunConfig, run_closed_loop
from plant.vehicle import load_vehicle

VEHICLE = load_vehicle("reference")


def _pair(cycle: str) -> dict[bool, dict]:
    sc = get_scenario(cycle)
    return {
        m: run_closed_loop(RunConfig(vehicle=VEHICLE, scenario=sc, motor=m)).summary
        for m in (True, False)
    }


@pytest.mark.slow
@pytest.mark.parametrize("cycle", ["nedc", "wltc"])
def test_mild_hybrid_is_charge_sustaining_and_saves_fuel(cycle: str) -> None:
    runs = _pair(cycle)
    hev, conv = runs[True], runs[False]
    assert abs(hev["soc_end_pct"] - hev["soc_start_pct"]) <= 3.0
    saving = 1.0 - hev["fuel_soc_corrected_l_per_100km"] / conv["fuel_soc_corrected_l_per_100km"]
    assert saving >= 0.05, f"SOC-corrected saving {100 * saving:.1f} %"
    for s in runs.values():
        assert abs(s["energy"]["energy_balance_residual_j"]) < 1.0
        q = s["shift_quality"]
        assert q["downshifts_over_1_m_s2"] == 0, q
