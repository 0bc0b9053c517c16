"""Driving cycles: shipped data, NEDC construction from the regulation tables, lookups."""

from __future__ import annotations

import csv
import io
from importlib import resources

import numpy as np
import pytest

from hil.env.cycles import (
    ECE15_DURATION_S,
    DriveCycle,
    ece15_cycle,
    eudc_cycle,
    interp_scalar,
    list_cycles,
    load_cycle,
    parse_cycle_csv,
    read_cycle_csv,
)


def _table(name: str) -> list[dict[str, str]]:
    text = resources.files("hil").joinpath("data", "cycles", name).read_text(encoding="utf-8")
    return list(csv.DictReader(io.StringIO(text)))


def test_every_listed_cycle_loads_and_aliases_resolve():
    for name in list_cycles():
        c = load_cycle(name)
        assert c.name == name and c.duration_s > 0.0 and c.source
    assert load_cycle("wltc") is load_cycle("wltc-class3")
    with pytest.raises(KeyError, match="known: nedc"):
        load_cycle("ftp75")


def test_package_data_keeps_provenance_and_licence():
    d = resources.files("hil").joinpath("data", "cycles")
    names = {f.name for f in d.iterdir()}
    assert {"README.md", "README-reference.md", "LICENSE-carculator_utils.txt"} <= names
    lic = d.joinpath("LICENSE-carculator_utils.txt").read_text(encoding="utf-8")
    assert "Paul Scherrer Institut" in lic and "BSD 3-Clause" in lic


def test_nedc_duration_speed_and_distance():
    c = load_cycle("nedc")
    assert c.duration_s == 1180.0
    assert c.max_speed_kmh == 120.0
    assert c.distance_km == pytest.approx(11.0, rel=0.01)
    assert c.has_gears and c.gear is not None and c.gear.size == c.time_s.size


def test_nedc_is_four_ece15_and_the_eudc():
    c, ece, eudc = load_cycle("nedc"), ece15_cycle(), eudc_cycle()
    assert ece.duration_s == ECE15_DURATION_S and eudc.duration_s == 400.0
    for k in range(4):
        sl = slice(195 * k, 195 * (k + 1) + 1)
        np.testing.assert_array_equal(c.speed_kmh[sl], ece.speed_kmh)
        np.testing.assert_array_equal(c.gear[195 * k : 195 * (k + 1)], ece.gear[:-1])
    np.testing.assert_array_equal(c.speed_kmh[780:], eudc.speed_kmh)
    assert eudc.distance_km == pytest.approx(6.955, rel=0.005)  # regulation value


@pytest.mark.parametrize("part", range(4))
def test_nedc_gear_schedule_matches_the_ece15_totals(part):
    c = load_cycle("nedc")
    g = c.gear[195 * part : 195 * (part + 1)]
    totals = {k: int(np.sum(g == k)) for k in range(6)}
    assert totals[1] == pytest.approx(24, abs=1)
    assert totals[2] == pytest.approx(53, abs=1)
    assert totals[3] == pytest.approx(41, abs=1)
    assert totals[4] == totals[5] == 0
    # no gear drives for idle 60 s + clutch-disengaged decelerations 9 s + gear changes 8 s
    assert totals[0] == 60 + 9 + 8


def test_eudc_gears_and_gear_change_windows():
    e = eudc_cycle()
    t = e.time_in_gear_s()
    assert (t[1], t[2], t[3]) == (5.0, 9.0, 8.0)
    # 2 s windows at constant speed between the gears of the first accelerations
    for t0, v in ((25, 15.0), (36, 35.0), (46, 50.0)):
        assert e.gear_at(t0) == e.gear_at(t0 + 1.5) == 0
        assert e.speed_at(t0) == e.speed_at(t0 + 2) == v
        assert e.next_gear(t0, 2.5) == e.gear_at(t0 + 2)
    assert e.gear_at(114.5) == 5 and e.gear_at(115.0) == 4  # "5 until 115 s then 4"
    assert e.gear_at(375.0) == 0 and e.next_gear(375.0, 10.0) == 0  # K5, then N


def test_ece15_row_23_is_the_only_start_speed_mismatch_and_is_ramped():
    rows = _table("ece15_operations.csv")
    mismatched = [
        r["row"]
        for prev, r in zip(rows, rows[1:])
        if float(r["speed_start_kmh"]) != float(prev["speed_end_kmh"])
    ]
    assert mismatched == ["23"]
    ece = ece15_cycle()
    assert ece.speed_at(178.0) == 35.0 and ece.speed_at(185.0) == 10.0
    assert ece.speed_at(181.5) == pytest.approx(22.5)  # straight 35 -> 10 km/h ramp
    assert ece.gear_at(180.0) == 2


def test_nedc_against_the_1hz_trace_at_the_operation_breakpoints():
    """The documented comparison with carculator's trace (see the hil.env.cycles docstring)."""
    nedc, ref = load_cycle("nedc"), load_cycle("nedc-1hz")
    assert ref.duration_s == 1180.0
    # the trace's ECE-15 lasts 196 s: map table time -> trace time
    steady_ends: list[tuple[float, float]] = []  # (nedc time, trace time)
    ramp_points: list[tuple[float, float]] = []
    for k in range(4):
        t = 0
        for r in _table("ece15_operations.csv"):
            t0, t = t, int(r["cumulative_s"])
            target = steady_ends if r["operation"] in ("idle", "steady") else ramp_points
            target += [(195 * k + t0, 196 * k + t0), (195 * k + t, 196 * k + t)]
    for r in _table("eudc_gears.csv"):
        if r["speed_start_kmh"] == r["speed_end_kmh"]:
            for t in (int(r["t_start_s"]), int(r["t_end_s"])):
                if t < 396:  # the trace's final idle is 4 s short
                    steady_ends.append((780 + t, 784 + t))
    diff = [abs(nedc.speed_at(a) - ref.speed_at(b)) for a, b in steady_ends]
    assert max(diff) <= 1.0
    ramp = [abs(nedc.speed_at(a) - ref.speed_at(b)) for a, b in ramp_points]
    assert 5.0 < max(ramp) <= 5.8 + 1e-9  # straight through the gear-change plateaus, row 23
    assert nedc.distance_km == pytest.approx(ref.distance_km, rel=0.01)


def test_artemis_rural_road():
    c = load_cycle("artemis-rural")
    assert c.distance_km == pytest.approx(17.27, rel=0.01)
    assert c.max_speed_kmh == pytest.approx(111.5)
    assert not c.has_gears


def test_wltc_class3():
    c = load_cycle("wltc")
    assert c.duration_s == 1800.0
    assert c.distance_km == pytest.approx(23.27, rel=0.01)
    assert c.max_speed_kmh == pytest.approx(131.3)


def test_speed_at_interpolates_and_holds_the_ends():
    c = DriveCycle(
        "t", np.array([0.0, 10.0, 20.0]), np.array([0.0, 36.0, 36.0]), np.array([0, 1, 0])
    )
    assert c.speed_at(5.0) == pytest.approx(18.0)
    assert c.speed_at(-1.0) == 0.0 and c.speed_at(99.0) == 36.0
    np.testing.assert_allclose(c.speeds_at([2.5, 15.0]), [9.0, 36.0])
    assert c.distance_km == pytest.approx((5.0 + 10.0) * 10.0 / 1000.0)
    assert (c.gear_at(9.99), c.gear_at(10.0), c.gear_at(25.0), c.gear_at(-1.0)) == (0, 1, 0, 0)
    assert c.next_gear(0.0, 10.0) == 1 and c.next_gear(0.0, 9.0) == 0


@pytest.mark.parametrize("name", ["nedc", "wltc", "artemis-rural"])
def test_scalar_lookups_are_numpys_bit_for_bit(name: str) -> None:
    """The driver's scalar lookups (plain lists, bisect) against numpy's interp and
    searchsorted at random times, at every sample and beyond both ends (gears: NEDC, the
    cycle with a schedule)."""
    c = load_cycle(name)
    rng = np.random.default_rng(7)
    ts = np.concatenate([rng.uniform(-5.0, c.duration_s + 5.0, 20_000), c.time_s, [-0.0]])
    speeds = [c.speed_at(float(t)) for t in ts]
    assert speeds == np.interp(ts, c.time_s, c.speed_kmh).tolist()
    assert np.isnan(interp_scalar(float("nan"), [0.0, 1.0], [0.0, 1.0]))
    g = c.gear
    if name != "nedc":
        return
    assert g is not None
    for t in ts[::20]:
        k = int(np.searchsorted(c.time_s, t, side="right")) - 1
        assert c.gear_at(float(t)) == (0 if t < 0.0 else int(g[min(k, g.size - 1)]))
        k0, k1 = np.searchsorted(c.time_s, [t, t + 3.0], side="right")
        nz = np.flatnonzero(g[k0:k1])
        assert c.next_gear(float(t), 3.0) == (int(g[k0 + nz[0]]) if nz.size else 0)


def test_gear_lookup_without_schedule_raises():
    c = load_cycle("artemis-rural")
    with pytest.raises(ValueError, match="no gear schedule"):
        c.gear_at(10.0)


@pytest.mark.parametrize(
    ("t", "v", "g", "match"),
    [
        ([0.0, 1.0, 1.0], [0.0, 1.0, 2.0], None, "strictly increase"),
        ([1.0, 2.0], [0.0, 1.0], None, "start at 0"),
        ([0.0, 1.0], [0.0, -1.0], None, "negative speed"),
        ([0.0, 1.0], [0.0, 1.0], [0, 6], "gear outside"),
        ([0.0, 1.0], [0.0, 1.0], [0, 1.5], "integers"),
        ([0.0, 1.0], [0.0], None, "same length"),
    ],
)
def test_drive_cycle_validation(t, v, g, match):
    with pytest.raises(ValueError, match=match):
        DriveCycle("bad", np.array(t), np.array(v), None if g is None else np.array(g))


def test_cycle_arrays_are_read_only():
    c = load_cycle("nedc")
    with pytest.raises(ValueError):
        c.speed_kmh[0] = 1.0


def test_cycle_csv_parsing(tmp_path):
    c = parse_cycle_csv("time_s,speed_kmh,gear\n0,0,0\n1,5,1\n2,10,1\n", "x")
    assert c.has_gears and c.gear_at(1.5) == 1 and c.speed_at(1.5) == 7.5
    with pytest.raises(ValueError, match="missing column"):
        parse_cycle_csv("t,v\n0,0\n", "x")
    with pytest.raises(ValueError, match="line 3"):
        parse_cycle_csv("time_s,speed_kmh\n0,0\n1,fast\n", "x")
    p = tmp_path / "mine.csv"
    p.write_text("time_s,speed_kmh\n0,0\n10,20\n", encoding="utf-8")
    assert read_cycle_csv(p).name == "mine" and read_cycle_csv(p).duration_s == 10.0
