"""The pytest plugin through pytester: options, skip with the reason, evidence kept on failure
and removed on success, JUnit properties."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import pytest

# loaded here, so pytester's in-process runs find them in sys.modules (numpy and friends
# cannot be imported twice in one process)
import dbc.mapped.check  # noqa: F401
import ecu_sim.node  # noqa: F401
import hil.bench.bench
import hil.bench.pytest_plugin
import hil.faults.injector  # noqa: F401

pytest_plugins = ("pytester",)

PLUGIN = ("-p", "hil.bench.pytest_plugin")

TESTS = """
import pytest

def test_passes(bench):
    bench.set("accel_pedal_pct", 20)
    bench.run_for(0.05)
    assert bench.read("accel_pedal_pct") == 20

def test_fails(bench):
    bench.run_for(0.05)
    assert bench.read("vehicle_speed_kmh") > 100, "too slow"

@pytest.mark.bench(initial_speed_kmh=25, initial_gear=2, seed=9)
def test_marker(bench):
    bench.run_for(0.01)
    assert bench.read("gear") == 2 and bench.seed == 9

def test_options(bench, request):
    opt = request.config.getoption
    assert bench.clock == (opt("--hil-clock") or "virtual")
    assert bench.speed == opt("--hil-speed")
    assert bench.seed == opt("--hil-seed")
    assert bench.vehicle.name == opt("--hil-vehicle")
"""


def _run(pytester: pytest.Pytester, *args: str) -> pytest.RunResult:
    pytester.makepyfile(test_user=TESTS)
    return pytester.runpytest_inprocess(*PLUGIN, f"--basetemp={pytester.path / 'tmp'}", *args)


def _evidence_dirs(pytester: pytest.Pytester, test: str) -> list:
    return sorted((pytester.path / "tmp").glob(f"{test}0/hil-bench-*"))


def test_evidence_kept_on_failure_removed_on_success(pytester):
    result = _run(pytester, "-k", "passes or fails")
    result.assert_outcomes(passed=1, failed=1)
    out = result.stdout.str()
    assert "hil bench evidence (kept)" in out
    (kept,) = _evidence_dirs(pytester, "test_fails")
    for name in ("trace.csv", "frames.asc", "summary.json"):
        assert f"bench 0 {name.split('.')[0] if name != 'frames.asc' else 'frames'}:" in out
        assert str(kept / name) in out
    summary = json.loads((kept / "summary.json").read_text())
    assert summary["duration_s"] == pytest.approx(0.05)
    assert len((kept / "trace.csv").read_text().splitlines()) == 51  # header + 50 ticks
    assert _evidence_dirs(pytester, "test_passes") == []


def test_junit_properties(pytester):
    xml = pytester.path / "out.xml"
    result = _run(pytester, f"--junitxml={xml}", "--hil-seed", "7", "-k", "passes or fails")
    result.assert_outcomes(passed=1, failed=1)
    props = {
        case.get("name"): {p.get("name"): p.get("value") for p in case.iter("property")}
        for case in ET.parse(xml).getroot().iter("testcase")
    }
    for name in ("test_passes", "test_fails"):
        p = props[name]
        assert p["hil_vehicle"] == "reference"
        assert p["hil_scenario"] == "bench"
        assert p["hil_seed"] == "7"
        assert p["hil_controller"] == "emulator"
        assert p["hil_clock"] == "virtual"
    assert not any(k.startswith("hil_evidence") for k in props["test_passes"])
    kept = props["test_fails"]
    for kind in ("trace", "frames", "summary"):
        assert kept[f"hil_evidence_{kind}"].endswith(
            {"trace": "trace.csv", "frames": "frames.asc", "summary": "summary.json"}[kind]
        )


def test_marker_passes_bench_arguments(pytester):
    _run(pytester, "-k", "marker").assert_outcomes(passed=1)


def test_options_reach_the_bench(pytester):
    _run(
        pytester,
        "-k",
        "options",
        "--hil-clock",
        "wall",
        "--hil-speed",
        "50",
        "--hil-seed",
        "3",
        "--hil-vehicle",
        "reference",
    ).assert_outcomes(passed=1)


def test_a_bus_that_cannot_be_opened_skips_with_the_reason(pytester):
    result = _run(
        pytester, "-k", "passes", "-rs", "--hil-interface", "socketcan", "--hil-channel", "nosuch0"
    )
    result.assert_outcomes(skipped=1)
    result.stdout.fnmatch_lines(
        ["*SKIPPED*hil bench: cannot open bus interface=socketcan channel=nosuch0*"]
    )


def test_bad_option_combinations_fail_not_skip(pytester):
    # an external controller cannot run on the virtual clock: a configuration error
    result = _run(
        pytester,
        "-k",
        "passes",
        "--hil-interface",
        "virtual",
        "--hil-channel",
        "x",
        "--hil-clock",
        "virtual",
    )
    result.assert_outcomes(errors=1)
    result.stdout.fnmatch_lines(["*ConfigError: clock: an external controller*"])
    result = _run(pytester, "-k", "passes", "--hil-channel", "vcan0")
    result.stdout.fnmatch_lines(["*--hil-channel/--hil-bitrate need --hil-interface*"])
