"""Issue 15 on whole cycles (slow tier): charge-sustaining mild hybrid that saves fuel,
the trace followed within 3 km/h where the car has the power, down-shifts without jolts,
no gear held under 2 s. The same runs as ``hil simulate CYCLE [--no-motor] --json``
(figures in the README); the goals the README reports as not met are xfail with the reason."""

from __future__ import annotations

import pytest
from cycle_runs import cycle_summary as _run

#: the cycle runs happen once, on one worker (tests/hil/cycle_runs.py); one group for the
#: three cycles (~11 min), so that the soak (~8 min) runs beside them on the other worker
CYCLES = pytest.mark.xdist_group("cycles")


def _cycles(xfail: dict[str, str] | None = None, names: tuple[str, ...] = ("nedc", "wltc")):
    """The cycles ``names`` as parameters in the cycles group; those in ``xfail`` expected
    failures with its text as the reason (a goal the README reports as not met). Strict:
    the runs are deterministic, so a pass means the README's "not met" is out of date."""
    xfail = xfail or {}
    return [
        pytest.param(
            name,
            marks=[CYCLES]
            + ([pytest.mark.xfail(reason=xfail[name], strict=True)] if name in xfail else []),
        )
        for name in names
    ]


ALL = ("nedc", "wltc", "artemis-rural")


@pytest.mark.slow
@pytest.mark.parametrize("cycle", _cycles())
def test_mild_hybrid_saves_5_percent_soc_corrected(cycle: str) -> None:
    hev, conv = _run(cycle, True), _run(cycle, False)
    saving = 1.0 - hev["fuel_soc_corrected_l_per_100km"] / conv["fuel_soc_corrected_l_per_100km"]
    assert saving >= 0.05, f"SOC-corrected saving {100 * saving:.1f} %"
    for s in (hev, conv):
        assert abs(s["energy"]["energy_balance_residual_j"]) < 1.0


@pytest.mark.slow
@pytest.mark.parametrize("cycle", _cycles())
def test_mild_hybrid_is_charge_sustaining(cycle: str) -> None:
    hev = _run(cycle, True)
    assert abs(hev["soc_end_pct"] - hev["soc_start_pct"]) <= 3.0


def _both(cycle: str, section: str) -> dict[str, dict]:
    """One summary section of the cycle's run for each car."""
    return {car: _run(cycle, car == "hybrid")[section] for car in ("hybrid", "conventional")}


#: the (cycle, car) pairs whose down-shift jolts are not zero (the README lists each): the
#: conventional comparison car's kickdowns at 96-98 % pedal against a trace accelerating at
#: 0.2-0.9 m/s^2, a torque hole of ~1 s that no motor fills
JOLTS_NOT_MET = {
    ("wltc", "conventional"): "conventional car: 2 full-load kickdowns (README)",
    ("artemis-rural", "conventional"): "conventional car: 1 full-load kickdown (README)",
}


@pytest.mark.slow
@pytest.mark.parametrize(
    ("cycle", "car"),
    [
        pytest.param(
            cycle,
            car,
            marks=[CYCLES]
            + (
                [pytest.mark.xfail(reason=JOLTS_NOT_MET[cycle, car], strict=True)]
                if (cycle, car) in JOLTS_NOT_MET
                else []
            ),
        )
        for cycle in ALL
        for car in ("hybrid", "conventional")
    ],
)
def test_no_downshift_jolts(cycle: str, car: str) -> None:
    q = _run(cycle, car == "hybrid")["shift_quality"]
    assert q["downshifts_over_1_m_s2"] == 0, q


@pytest.mark.slow
@pytest.mark.parametrize(
    ("cycle", "car"),
    [pytest.param(cycle, car, marks=CYCLES) for cycle in ALL for car in ("hybrid", "conventional")],
)
def test_speed_error_within_3_kmh_where_the_car_can_follow(cycle: str, car: str) -> None:
    f = _run(cycle, car == "hybrid")["speed_following"]
    assert f["speed_error_max_where_power_suffices_kmh"] <= 3.0, f


@pytest.mark.slow
@pytest.mark.parametrize(
    "cycle",
    _cycles(names=ALL),
)
def test_no_gear_engaged_under_2_s(cycle: str) -> None:
    q = _both(cycle, "shift_quality")
    assert all(x["short_gear_residences"] == 0 for x in q.values()), q


#: what the README reports (`hil simulate CYCLE [--no-motor] --json`): down-shifts beyond
#: 1 m/s^2 and gears held < 2 s, (hybrid, conventional). The goal is zero (the strict xfails
#: above); these keep a regression from hiding behind "still not zero".
REPORTED = {
    "nedc": {"downshifts_over_1_m_s2": (0, 0), "short_gear_residences": (0, 0)},
    "wltc": {"downshifts_over_1_m_s2": (0, 2), "short_gear_residences": (0, 0)},
    "artemis-rural": {"downshifts_over_1_m_s2": (0, 1), "short_gear_residences": (0, 0)},
}


@pytest.mark.slow
@pytest.mark.parametrize("cycle", _cycles(names=ALL))
def test_jolts_and_short_gears_no_more_than_reported(cycle: str) -> None:
    q = _both(cycle, "shift_quality")
    for key, (hev, conv) in REPORTED[cycle].items():
        got = (q["hybrid"][key], q["conventional"][key])
        assert got[0] <= hev and got[1] <= conv, (key, got, (hev, conv))
