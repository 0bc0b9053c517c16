"""The criteria language on hand-made summaries: paths, operators, reducers, empties, nulls."""

from __future__ import annotations

import pytest

from hil.campaign.criteria import evaluate, parse_criterion, parse_path
from hil.errors import ConfigError


def summary(**kw):
    base = {
        "fuel_g": 10.0,
        "upshifts": 2,
        "shifts": [{"fill_ratio": 0.9, "peak_jerk_m_s3": 30.0}, {"fill_ratio": 0.7}],
        "faults": [
            {"start_s": 1.0, "end_s": 1.5, "safe_state_at_s": 1.02, "outcome": "recovered"},
            {"start_s": 4.0, "end_s": 4.2, "safe_state_at_s": None, "outcome": "not_detected"},
        ],
        "watchdog_trips_s": [1.01, 2.4, 9.0],
        "frames": {"plant_rejected": {"crc_mismatch": 3}},
    }
    return base | kw


def crit(**kw):
    return parse_criterion({"name": "c", **kw}, "test")


def test_all_reports_the_worst_element_with_its_path():
    r = evaluate(crit(metric="shifts[].fill_ratio", op=">=", value=0.8), summary())
    assert not r.passed
    assert r.value == 0.7 and r.at == "shifts[1].fill_ratio"
    assert r.margin == pytest.approx(-0.1)
    assert "shifts[1].fill_ratio = 0.7" in r.reason


def test_any_min_mean_count_and_index():
    s = summary()
    assert evaluate(crit(metric="shifts[].fill_ratio", op=">=", value=0.8, reduce="any"), s).passed
    r = evaluate(crit(metric="shifts[].fill_ratio", op=">", value=0.75, reduce="mean"), s)
    assert r.passed and r.value == pytest.approx(0.8)
    assert evaluate(crit(metric="shifts[].fill_ratio", op="<=", value=2, reduce="count"), s).passed
    r = evaluate(crit(metric="shifts[0].fill_ratio", op="==", value=0.9), s)
    assert r.passed and r.at == "shifts[0].fill_ratio"


def test_strict_bound_fails_on_equality():
    assert not evaluate(crit(metric="fuel_g", op="<", value=10.0), summary()).passed
    assert evaluate(crit(metric="fuel_g", op="<=", value=10.0), summary()).passed


def test_minus_and_null_values_fail():
    r = evaluate(
        crit(metric="faults[].safe_state_at_s", minus="faults[].start_s", op="<=", value=0.03),
        summary(),
    )
    assert not r.passed and r.value is None and r.at.startswith("faults[1]")
    first_only = summary(faults=summary()["faults"][:1])
    r = evaluate(
        crit(metric="faults[].safe_state_at_s", minus="faults[].start_s", op="<=", value=0.03),
        first_only,
    )
    assert r.passed and r.value == pytest.approx(0.02) and r.margin == pytest.approx(0.01)


def test_strings_and_in():
    s = summary()
    assert not evaluate(crit(metric="faults[].outcome", op="==", value="recovered"), s).passed
    assert evaluate(
        crit(metric="faults[].outcome", op="in", value=["recovered", "not_detected"]), s
    ).passed


def test_empty_lists_fail_unless_told():
    s = summary(faults=[], shifts=[])
    assert not evaluate(crit(metric="shifts[].fill_ratio", op=">=", value=0.8), s).passed
    assert evaluate(
        crit(metric="faults[].outcome", op="==", value="recovered", if_empty="pass"), s
    ).passed


def test_derived_trips_outside_faults_and_uncounted_frames():
    # 1.01 is inside fault 0, 2.4 is within 1 s after its end, 9.0 is outside every window
    r = evaluate(crit(metric="derived.watchdog_trips_outside_faults", op="==", value=0), summary())
    assert not r.passed and r.value == 1
    assert evaluate(
        crit(metric="frames.plant_rejected.crc_mismatch", op="==", value=3), summary()
    ).passed
    # a reason never counted is 0, not missing
    assert evaluate(
        crit(metric="frames.plant_rejected.dlc_mismatch", op="==", value=0), summary()
    ).passed


@pytest.mark.parametrize(
    ("table", "needle"),
    [
        ({"metric": "shifts[].fil_ratio", "op": ">=", "value": 1}, "unknown field 'fil_ratio'"),
        ({"metric": "shifts.fill_ratio", "op": ">=", "value": 1}, "is a list"),
        ({"metric": "fuel_g[]", "op": ">=", "value": 1}, "not a list"),
        ({"metric": "shifts[]", "op": ">=", "value": 1}, "is a table"),
        ({"metric": "frames.plant_sent", "op": ">=", "value": 1}, "is a table"),
        ({"metric": "fuel_g", "op": "=~", "value": 1}, "op '=~'"),
        ({"metric": "fuel_g", "op": "<", "value": "a lot"}, "needs a number"),
        ({"metric": "fuel_g", "op": "in", "value": 3}, "non-empty list"),
        ({"metric": "fuel_g", "op": "<", "value": 1, "reduce": "median"}, "reduce 'median'"),
        ({"metric": "wall_time_s", "op": "<", "value": 1}, "unknown field 'wall_time_s'"),
        ({"metric": "fuel_g", "op": "<", "value": 1, "code": "import os"}, "unknown key 'code'"),
        ({"metric": "faults[].end_s", "minus": "fuel_g", "op": "<", "value": 1}, "same lists"),
        ({"op": "<", "value": 1}, "missing key 'metric'"),
    ],
)
def test_bad_criteria_are_refused_at_load(table, needle):
    with pytest.raises(ConfigError) as err:
        crit(**table)
    assert needle in str(err.value)
    assert "\n" not in str(err.value)


def test_path_grammar():
    segs = parse_path("faults[2].detected_at_s", "t")
    assert [(s.name, s.each, s.index) for s in segs] == [
        ("faults", False, 2),
        ("detected_at_s", False, None),
    ]
