"""Scenarios: built-ins, profile tables, the one command function, TOML files and errors."""

from __future__ import annotations

import dataclasses
import pickle
from pathlib import Path

import numpy as np
import pytest

from hil.env.cycles import load_cycle
from hil.env.driver import ClutchMode, DriverObservation, DriverState
from hil.env.scenarios import (
    GearSchedule,
    Profile,
    Scenario,
    ScenarioError,
    Table,
    get_scenario,
    initial_state,
    list_scenarios,
    load_scenario_file,
    parse_scenario_toml,
    scenario_command,
    scenario_done,
)

BUILTINS = ("accel-0-100", "upshifts-2-5", "nedc", "artemis-rural", "wltc")


def obs(
    v: float = 0.0, n: float = 800.0, gear: int = 0, shifting: bool = False, locked: bool = False
) -> DriverObservation:
    return DriverObservation(v, n, gear, shifting, locked)


# --------------------------------------------------------------------------- built-ins


def test_builtins_are_listed_with_the_shipped_example():
    names = list_scenarios()
    assert names[:5] == BUILTINS and "tip-in-3rd" in names
    for n in names:
        assert get_scenario(n).name == n
    with pytest.raises(KeyError, match="known: accel-0-100"):
        get_scenario("nope")


def test_accel_0_100_definition():
    s = get_scenario("accel-0-100")
    p = s.profile
    assert s.kind == "profile" and p is not None
    assert (s.initial_speed_kmh, s.initial_gear) == (0.0, 1)
    assert p.gears.at(0.0) == 1 and p.upshift_rpm is not None
    assert 5500.0 <= p.upshift_rpm <= 6000.0 and p.max_gear == 5
    assert p.throttle_pct.at(0.0) == 0.0
    assert all(p.throttle_pct.at(t) == 100.0 for t in np.arange(0.5, 25.0, 0.5))
    assert (s.end_speed_kmh, s.end_delay_s) == (100.0, 2.0)
    assert 20.0 <= s.duration_s <= 25.0


def test_upshifts_2_5_definition():
    s = get_scenario("upshifts-2-5")
    p = s.profile
    assert p is not None and s.duration_s == 15.0
    assert 20.0 <= s.initial_speed_kmh <= 25.0 and s.initial_gear == 2
    assert initial_state(s).mode is ClutchMode.ENGAGED  # clutch locked from the start
    assert all(p.throttle_pct.at(t) == 60.0 for t in range(16))
    assert [p.gears.at(t) for t in (0.0, 2.9, 3.0, 6.9, 7.0, 10.9, 11.0, 15.0)] == [
        2,
        2,
        3,
        3,
        4,
        4,
        5,
        5,
    ]
    assert p.upshift_rpm is None


@pytest.mark.parametrize(
    ("name", "cycle", "gears", "duration_s"),
    [
        ("nedc", "nedc", "cycle", 1180.0),
        ("artemis-rural", "artemis-rural", "strategy", 1081.0),
        ("wltc", "wltc-class3", "strategy", 1800.0),
    ],
)
def test_trace_builtins(name, cycle, gears, duration_s):
    s = get_scenario(name)
    assert s.kind == "trace" and s.cycle is load_cycle(cycle)
    assert s.gears == gears and s.duration_s == duration_s
    assert s.driver().use_cycle_gears is (gears == "cycle")


# --------------------------------------------------------------------------- tables


def test_table_interpolation_and_holds():
    t = Table((0.0, 1.0, 3.0), (0.0, 10.0, 30.0))
    assert [t.at(x) for x in (-1.0, 0.0, 0.5, 1.0, 2.0, 3.0, 9.0)] == [
        0.0,
        0.0,
        5.0,
        10.0,
        20.0,
        30.0,
        30.0,
    ]
    assert Table.constant(7.0).at(123.0) == 7.0
    with pytest.raises(ValueError, match="strictly increase"):
        Table((0.0, 0.0), (1.0, 2.0))
    with pytest.raises(ValueError, match="same"):
        Table((0.0, 1.0), (1.0,))


def test_gear_schedule_is_a_zero_order_hold():
    g = GearSchedule((0.0, 2.0, 5.0), (1, 2, 0))
    assert [g.at(x) for x in (-1.0, 0.0, 1.99, 2.0, 4.9, 5.0, 50.0)] == [1, 1, 1, 2, 2, 0, 0]
    with pytest.raises(ValueError, match="0..5"):
        GearSchedule((0.0,), (6,))


def test_profile_command_returns_the_table_values():
    s = get_scenario("upshifts-2-5")
    st = initial_state(s)
    st, cmd = scenario_command(s, st, obs(30.0, 1600.0, 2, locked=True), 1.0, 0.01)
    assert (cmd.throttle_pct, cmd.brake_pct, cmd.gear_demand, cmd.clutch_demand_pct) == (
        60.0,
        0.0,
        2,
        0.0,
    )
    st, cmd = scenario_command(s, st, obs(33.0, 1800.0, 2, locked=True), 3.0, 0.01)
    assert cmd.gear_demand == 3 and cmd.target_speed_kmh is None
    _, cmd = scenario_command(s, st, obs(33.0, 1700.0, 0, shifting=True), 3.1, 0.01)
    # an AMT driver keeps the pedal: the TCU's torque intervention takes the torque off
    assert cmd.throttle_pct == 60.0 and cmd.gear_demand == 3
    lift = dataclasses.replace(s, profile=dataclasses.replace(s.profile, shift_throttle_pct=0.0))
    _, cmd = scenario_command(lift, st, obs(33.0, 1700.0, 0, shifting=True), 3.1, 0.01)
    assert cmd.throttle_pct == 0.0 and cmd.gear_demand == 3  # explicit lift-off


def test_profile_automatic_upshift_by_engine_speed():
    s = get_scenario("accel-0-100")
    st = DriverState(mode=ClutchMode.ENGAGED, clutch_pct=0.0, gear_demand=1)
    _, cmd = scenario_command(s, st, obs(55.0, 5400.0, 1, locked=True), 8.0, 0.01)
    assert cmd.gear_demand == 1
    st, cmd = scenario_command(s, st, obs(58.0, 5550.0, 1, locked=True), 8.5, 0.01)
    assert cmd.gear_demand == 2
    # no second up-shift while that shift runs or before 2nd is engaged
    st, cmd = scenario_command(s, st, obs(58.0, 5600.0, 0, shifting=True), 8.6, 0.01)
    assert cmd.gear_demand == 2
    _, cmd = scenario_command(s, st, obs(59.0, 5600.0, 1, locked=True), 8.7, 0.01)
    assert cmd.gear_demand == 2


def test_profile_slip_launch_then_engaged():
    s = get_scenario("accel-0-100")
    st = initial_state(s)
    assert st.mode is ClutchMode.RELEASED and st.gear_demand == 1
    st, cmd = scenario_command(s, st, obs(0.0, 800.0, 1), 0.0, 0.01)
    assert cmd.clutch_demand_pct == 100.0 and cmd.throttle_pct == 0.0  # no throttle yet
    clutch = []
    for k in range(1, 200):
        n = 1500.0 + 10.0 * k
        st, cmd = scenario_command(s, st, obs(0.1 * k, n, 1), 0.01 * k, 0.01)
        clutch.append(cmd.clutch_demand_pct)
    assert st.mode is ClutchMode.LAUNCH and clutch[-1] == 0.0
    assert np.all(np.diff(clutch) <= 0.0) and clutch[0] < 100.0
    st, cmd = scenario_command(s, st, obs(20.0, 2500.0, 1, locked=True), 2.0, 0.01)
    assert st.mode is ClutchMode.ENGAGED and cmd.clutch_demand_pct == 0.0


def test_trace_command_runs_the_driver_from_none():
    s = get_scenario("nedc")
    st, cmd = scenario_command(s, None, obs(), 0.0, 0.01)
    assert cmd.gear_demand == 0 and cmd.clutch_demand_pct == 100.0 and cmd.brake_pct >= 20.0
    assert cmd.target_speed_kmh == 0.0
    st, cmd = scenario_command(s, st, obs(), 9.0, 0.01)
    assert cmd.gear_demand == 1  # 1st selected before the launch at 11 s (K1)


def test_repeat_restarts_the_profile_and_end_condition():
    s = Scenario(
        name="loop",
        description="",
        duration_s=10.0,
        repeat=3,
        initial_gear=1,
        profile=Profile(throttle_pct=Table((0.0, 10.0), (0.0, 50.0))),
        end_speed_kmh=80.0,
        end_delay_s=1.5,
    )
    assert s.total_duration_s == 30.0
    st, cmd = scenario_command(s, None, obs(10.0, 2000.0, 1, locked=True), 12.0, 0.01)
    assert cmd.throttle_pct == pytest.approx(10.0) and st.loop_index == 1
    _, cmd = scenario_command(s, st, obs(10.0, 2000.0, 1, locked=True), 29.0, 0.01)
    assert cmd.throttle_pct == pytest.approx(45.0)
    assert not scenario_done(s, st, 29.9) and scenario_done(s, st, 30.0)
    st, _ = scenario_command(s, st, obs(81.0, 4000.0, 1, locked=True), 20.0, 0.01)
    assert st.end_reached_s == 20.0
    assert not scenario_done(s, st, 21.4) and scenario_done(s, st, 21.5)


@pytest.mark.parametrize(
    "kw",
    [
        {},  # neither profile nor cycle
        {"profile": Profile(Table.constant(1.0)), "cycle": load_cycle("wltc")},
        {"cycle": load_cycle("wltc"), "gears": "cycle"},
        {"cycle": load_cycle("wltc"), "gears": "auto"},
        {"profile": Profile(Table.constant(1.0)), "repeat": 0},
    ],
)
def test_scenario_validation(kw):
    with pytest.raises(ValueError):
        Scenario(name="x", description="", duration_s=10.0, **kw)


# --------------------------------------------------------------------------- TOML

GOOD_PROFILE = """
[scenario]
name = "p"
duration_s = 5.0
initial_speed_kmh = 30.0
initial_gear = 2
[profile]
time_s = [0.0, 1.0, 5.0]
throttle_pct = [0.0, 50.0, 50.0]
gear_time_s = [0.0, 2.0]
gear = [2, 3]
"""


def test_shipped_example_loads():
    s = get_scenario("tip-in-3rd")
    assert s.kind == "profile" and s.initial_gear == 3 and s.initial_speed_kmh == 40.0
    assert s.profile is not None and s.profile.throttle_pct.at(4.0) == 80.0


def test_profile_toml_round_trip(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text(GOOD_PROFILE, encoding="utf-8")
    s = load_scenario_file(f)
    assert s.source == str(f) and s.profile is not None
    assert s.profile.throttle_pct.at(0.5) == 25.0 and s.profile.gears.at(2.0) == 3
    assert s.profile.brake_pct.at(3.0) == 0.0 and s.profile.clutch_pct is None


def test_trace_toml_inline_csv_and_builtin(tmp_path):
    (tmp_path / "tr.csv").write_text(
        "time_s,speed_kmh,gear\n0,0,0\n5,20,1\n10,0,0\n", encoding="utf-8"
    )
    f = tmp_path / "t.toml"
    f.write_text('[scenario]\nname = "t"\n[trace]\ncsv = "tr.csv"\n', encoding="utf-8")
    s = load_scenario_file(f)
    assert s.gears == "cycle" and s.duration_s == 10.0 and s.cycle is not None
    assert s.cycle.speed_at(2.5) == 10.0 and s.initial_gear == 0
    s = parse_scenario_toml(
        '[scenario]\nname = "i"\nrepeat = 2\n[trace]\n'
        "time_s = [0, 10, 20]\nspeed_kmh = [0, 30, 0]\n"
    )
    assert s.gears == "strategy" and s.total_duration_s == 40.0
    s = parse_scenario_toml('[scenario]\nname = "w"\nduration_s = 100.0\n[trace]\ncycle = "wltc"\n')
    assert s.cycle is load_cycle("wltc") and s.duration_s == 100.0


BAD = [
    ("[scenario\nname = 1", None, "TOML syntax"),
    (GOOD_PROFILE.replace('name = "p"', ""), "scenario.name", "missing"),
    (
        GOOD_PROFILE.replace('name = "p"', 'name = "p"\ncolour = "red"'),
        "scenario.colour",
        "unknown key",
    ),
    (
        GOOD_PROFILE.replace("duration_s = 5.0", 'duration_s = "five"'),
        "scenario.duration_s",
        "expected number, got 'five'",
    ),
    (GOOD_PROFILE.replace("duration_s = 5.0", ""), "scenario.duration_s", "missing"),
    (
        GOOD_PROFILE.replace("initial_gear = 2", "initial_gear = 7"),
        "scenario.initial_gear",
        "outside 0..5",
    ),
    (
        GOOD_PROFILE.replace("initial_gear = 2", "initial_gear = 2.0"),
        "scenario.initial_gear",
        "integer",
    ),
    (
        GOOD_PROFILE.replace("[0.0, 50.0, 50.0]", "[0.0, 50.0]"),
        "profile.throttle_pct",
        "expected 3",
    ),
    (
        GOOD_PROFILE.replace("[0.0, 50.0, 50.0]", "[0.0, 150.0, 50.0]"),
        "profile.throttle_pct[1]",
        "outside 0..100",
    ),
    (
        GOOD_PROFILE.replace("[0.0, 1.0, 5.0]", "[0.0, 1.0, 1.0]"),
        "profile.time_s",
        "strictly increase",
    ),
    (GOOD_PROFILE.replace("throttle_pct =", "throttle ="), "profile.throttle", "unknown key"),
    (GOOD_PROFILE.replace("gear = [2, 3]", "gear = [2]"), "profile.gear", "expected 2"),
    (GOOD_PROFILE.replace("gear = [2, 3]", "gear = [2, 9]"), "profile.gear[1]", "outside"),
    (GOOD_PROFILE + '[trace]\ncycle = "nedc"\n', "profile", "exactly one of"),
    ('[scenario]\nname = "t"\n[trace]\ncycle = "ftp75"\n', "trace.cycle", "unknown cycle"),
    (
        '[scenario]\nname = "t"\n[trace]\ncycle = "wltc"\ngears = "cycle"\n',
        "trace.gears",
        "needs a gear schedule",
    ),
    (
        '[scenario]\nname = "t"\n[trace]\ncycle = "wltc"\ngears = "auto"\n',
        "trace.gears",
        "expected one of 'cycle', 'strategy', got 'auto'",
    ),
    ('[scenario]\nname = "t"\n[trace]\ncsv = "nowhere.csv"\n', "trace.csv", "cannot read"),
    (
        '[scenario]\nname = "t"\n[trace]\ncycle = "wltc"\ncsv = "x.csv"\n',
        "trace.cycle",
        "exactly one of",
    ),
    (
        '[scenario]\nname = "t"\n[trace]\ntime_s = [0, 1]\nspeed_kmh = [0]\n',
        "trace.speed_kmh",
        "expected 2",
    ),
    (
        '[scenario]\nname = "t"\n[trace]\ntime_s = [1, 2]\nspeed_kmh = [0, 1]\n',
        "trace.time_s",
        "start at 0",
    ),
    ('scenario = 3\n[trace]\ncycle = "wltc"\n', "scenario", "expected table, got 3"),
    (
        '[scenario]\nname = "t"\n[extra]\n',
        "extra",
        "(allowed: scenario, profile, trace)",
    ),
    ('[trace]\ncycle = "wltc"\n', "scenario", "missing, expected table"),
    (
        GOOD_PROFILE.replace("initial_gear = 2", "initial_gear = 2.0"),
        "scenario.initial_gear",
        "expected integer, got 2.0",
    ),
    (
        GOOD_PROFILE.replace("gear = [2, 3]", "gear = [2, true]"),
        "profile.gear[1]",
        "expected integer, got true",
    ),
    (GOOD_PROFILE.replace('name = "p"', 'name = " "'), "scenario.name", "must not be blank"),
    (
        GOOD_PROFILE.replace("gear = [2, 3]", ""),
        "profile.gear",
        "missing, expected array of integers",
    ),
    (
        GOOD_PROFILE.replace("gear_time_s = [0.0, 2.0]", ""),
        "profile.gear_time_s",
        "missing, expected array of numbers",
    ),
]


@pytest.mark.parametrize(("text", "key", "what"), BAD)
def test_toml_errors_name_file_and_key(tmp_path, text, key, what):
    f = tmp_path / "bad.toml"
    f.write_text(text, encoding="utf-8")
    with pytest.raises(ScenarioError) as info:
        load_scenario_file(f)
    err = info.value
    assert err.file == str(f) and err.key == key and what in err.message
    assert str(f) in str(err) and (key is None or key in str(err))
    assert isinstance(err, ValueError)


def test_csv_content_errors_name_the_csv_key(tmp_path):
    (tmp_path / "bad.csv").write_text("time_s,speed\n0,0\n", encoding="utf-8")
    f = tmp_path / "t.toml"
    f.write_text('[scenario]\nname = "t"\n[trace]\ncsv = "bad.csv"\n', encoding="utf-8")
    with pytest.raises(ScenarioError, match="trace.csv.*missing column"):
        load_scenario_file(f)


def test_missing_file_and_pickling(tmp_path):
    with pytest.raises(ScenarioError) as info:
        load_scenario_file(tmp_path / "absent.toml")
    assert info.value.key is None and "cannot read" in str(info.value)
    err = pickle.loads(pickle.dumps(ScenarioError("f.toml", "scenario.name", "missing")))
    assert (err.file, err.key, err.message) == ("f.toml", "scenario.name", "missing")


def test_example_file_is_valid_toml_for_every_documented_profile_key():
    text = (
        Path(__file__)
        .resolve()
        .parents[2]
        .joinpath("hil", "data", "scenarios", "tip-in-3rd.toml")
        .read_text(encoding="utf-8")
    )
    for key in (
        "upshift_rpm",
        "max_gear",
        "shift_throttle_pct",
        "launch_bite_rpm",
        "launch_full_rpm",
        "clutch_pct",
        "gear_time_s",
    ):
        assert key in text
