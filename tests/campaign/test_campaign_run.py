"""A small campaign (4 runs of 2 simulated seconds, one up-shift, one fault each) end to end: the same per-run results in
this process, on the process pool and on a Dask LocalCluster; interrupt + resume; failing
criteria reported with run key and value; junit.xml parsed back; --keep."""

from __future__ import annotations

import json
import re
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from hil.campaign.results import ResultsFile
from hil.campaign.runner import run_campaign
from hil.campaign.spec import load_campaign
from hil.cli.main import main
from hil.run.pool import PoolConfig

SCENARIO = """
[scenario]
name = "shift-2-3"
description = "One 2->3 up-shift at 0.5 s from 25 km/h at 60 % throttle"
duration_s = 2.0
initial_speed_kmh = 25.0
initial_gear = 2
[profile]
time_s = [0.0, 2.0]
throttle_pct = [60.0, 60.0]
gear_time_s = [0.0, 0.5]
gear = [2, 3]
"""

SMALL = """
[campaign]
name = "small"
[base]
scenario = "shift.toml"
[base.random_faults]
kinds = ["crc", "counter-frozen", "drop", "delay", "silent"]
first_s = 0.2
length_s = [0.1, 0.3]
gap_s = [100.0, 100.0]
[[factor]]
name = "ramp"
path = "controller.torque_ramp_rate_nm_s"
values = [400.0, 1500.0]
[[factor]]
name = "seed"
path = "seed"
values = [3, 8]
[[criterion]]
name = "fill"
metric = "shifts[].fill_ratio"
op = ">="
value = 0.999
[[criterion]]
name = "recovers"
metric = "faults[].outcome"
op = "=="
value = "recovered"
if_empty = "pass"
"""


def strip_wall(rec: dict) -> dict:
    """A record without what depends on the machine (the documented ``wall`` block)."""
    return {k: v for k, v in rec.items() if k != "wall"}


def by_key(out: Path) -> dict[str, dict]:
    return {k: strip_wall(r) for k, r in ResultsFile(out / "results.jsonl").load().items()}


@pytest.fixture(scope="module")
def small_file(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("campaign")
    (d / "shift.toml").write_text(SCENARIO)  # found relative to the campaign file
    p = d / "small.toml"
    p.write_text(SMALL)
    return p


@pytest.fixture(scope="module")
def serial(small_file, tmp_path_factory):
    """The reference: every run in this process, uninterrupted, all files kept."""
    out = tmp_path_factory.mktemp("serial")
    outcome = run_campaign(
        load_campaign(small_file),
        out,
        PoolConfig(workers=1, progress=False),
        keep="all",
        log=lambda m: None,
    )
    return out, outcome


def test_serial_campaign_writes_every_output(serial):
    out, outcome = serial
    assert outcome.ran == 4 and not outcome.interrupted
    recs = ResultsFile(out / "results.jsonl").load()
    assert len(recs) == 4
    assert all(
        r["verdict"] in ("pass", "fail") and r["summary"]["duration_s"] == 2.0
        for r in recs.values()
    )
    for name in (
        "campaign.md",
        "junit.xml",
        "plan.json",
        "figures/pass-rate.png",
        "figures/criterion-fill.png",
    ):
        assert (out / name).stat().st_size > 0, name
    # --keep all: a trace and a frame log per run, named by key
    for r in recs.values():
        assert (out / "runs" / r["files"]["trace"]).stat().st_size > 0
        assert (out / "runs" / r["files"]["frames"]).stat().st_size > 0


def test_failing_criteria_reported_with_key_and_value(serial):
    out, outcome = serial
    recs = ResultsFile(out / "results.jsonl").load()
    md = (out / "campaign.md").read_text()
    failing = md.split("## Failing runs")[1].split("## Factor")[0]
    rows = [line for line in failing.splitlines() if line.startswith("| run-")]
    expected_fail = {
        k
        for k, r in recs.items()
        if any(s["fill_ratio"] is None or s["fill_ratio"] < 0.999 for s in r["summary"]["shifts"])
        or any(f["outcome"] != "recovered" for f in r["summary"]["faults"])
    }
    assert expected_fail and len(expected_fail) < 4  # the campaign has both verdicts
    assert {re.search(r"`([0-9a-f]{16})`", row).group(1) for row in rows} == expected_fail
    for row in rows:
        key = re.search(r"`([0-9a-f]{16})`", row).group(1)
        shifts = recs[key]["summary"]["shifts"]
        worst = min(s["fill_ratio"] for s in shifts if s["fill_ratio"] is not None)
        if worst < 0.999:
            assert f"fill_ratio = {worst:g} fails: >= 0.999" in row
    assert outcome.count("fail") == len(expected_fail)


def test_junit_parsed_back(serial):
    out, outcome = serial
    root = ET.parse(out / "junit.xml").getroot()
    suite = root.find("testsuite")
    cases = suite.findall("testcase")
    assert root.tag == "testsuites" and suite.get("name") == "small"
    assert len(cases) == int(suite.get("tests")) == 4
    failures = [c for c in cases if c.find("failure") is not None]
    assert len(failures) == int(suite.get("failures")) == outcome.count("fail")
    assert int(suite.get("errors")) == 0 and int(suite.get("skipped")) == 0
    for c in cases:
        assert c.get("classname") == "campaign.small" and float(c.get("time")) > 0
        info = json.loads(c.find("system-out").text)
        assert re.fullmatch(r"[0-9a-f]{16}", info["key"])
    for c in failures:
        assert "fails:" in c.find("failure").get("message")


@pytest.mark.slow  # spawning and importing two workers takes 10-30 s on this shared machine
def test_process_pool_gives_the_same_records_and_keeps_failing_files(serial, small_file, tmp_path):
    out = tmp_path / "pool"
    run_campaign(
        load_campaign(small_file),
        out,
        PoolConfig(workers=2, progress=False),
        keep="failing",
        log=lambda m: None,
    )
    recs = by_key(out)
    assert {k: {**r, "files": {}} for k, r in recs.items()} == {
        k: {**r, "files": {}} for k, r in by_key(serial[0]).items()
    }
    # --keep failing: a trace and frame log for each failing run, none for a passing one
    for r in recs.values():
        assert bool(r["files"]) == (r["verdict"] != "pass")
    kept = sorted(p.name for p in (out / "runs").iterdir())
    assert kept == sorted(n for r in recs.values() for n in r["files"].values())


@pytest.mark.slow
def test_dask_local_cluster_gives_the_same_records(serial, small_file, tmp_path):
    pytest.importorskip("dask.distributed")
    out = tmp_path / "dask"
    run_campaign(
        load_campaign(small_file),
        out,
        PoolConfig(workers=2, dask="local", progress=False),
        keep="none",
        log=lambda m: None,
    )
    ref = {k: {**r, "files": {}} for k, r in by_key(serial[0]).items()}
    assert by_key(out) == ref


def test_resume_after_interrupt_runs_only_missing_keys(serial, small_file, tmp_path):
    campaign = load_campaign(small_file)
    out = tmp_path / "resume"
    first: list[str] = []

    def stop_after_two(rec):
        first.append(rec["key"])
        if len(first) == 2:
            raise KeyboardInterrupt  # as a Ctrl-C right after the 2nd run is written

    pool = PoolConfig(workers=1, progress=False)
    outcome = run_campaign(
        campaign, out, pool, keep="all", log=lambda m: None, on_record=stop_after_two
    )
    assert outcome.interrupted and outcome.ran == 2 and outcome.count(None) == 2
    assert set(by_key(out)) == set(first)
    md = (out / "campaign.md").read_text()
    assert "Incomplete: 2 of 4 runs not run yet" in md
    assert sum(1 for _ in ET.parse(out / "junit.xml").getroot().iter("skipped")) == 2
    # without --resume the directory is refused; with it only the two missing keys run
    with pytest.raises(Exception, match="--resume"):
        run_campaign(campaign, out, pool, log=lambda m: None)
    second: list[str] = []
    outcome = run_campaign(
        campaign,
        out,
        pool,
        resume=True,
        keep="all",
        log=lambda m: None,
        on_record=lambda r: second.append(r["key"]),
    )
    assert not outcome.interrupted and outcome.ran == 2
    assert set(second) == {r.key for r in campaign.runs} - set(first)
    # the final results.jsonl equals the uninterrupted one, record by record (order by key)
    assert by_key(out) == by_key(serial[0])
    assert len((out / "results.jsonl").read_text().splitlines()) == 4
    # a further resume has nothing to do
    assert run_campaign(campaign, out, pool, resume=True, log=lambda m: None).ran == 0


def test_torn_last_line_is_dropped(tmp_path):
    f = ResultsFile(tmp_path / "results.jsonl")
    f.append({"key": "a", "verdict": "pass"})
    with open(f.path, "a") as fh:
        fh.write('{"key": "b", "verd')  # killed mid-write
    assert set(f.load()) == {"a"}
    f.append({"key": "c", "verdict": "pass"})
    assert set(f.load()) == {"a", "c"}


def test_cli_exit_code_and_summary_line(serial, small_file, tmp_path, capsys):
    """Through main([...]): the finished records of the serial run, resumed (nothing to run)."""
    out = tmp_path / "cli"
    out.mkdir()
    shutil.copy(serial[0] / "results.jsonl", out / "results.jsonl")
    rc = main(["campaign", str(small_file), "--out", str(out), "--resume", "--workers", "1"])
    n_fail = serial[1].count("fail")
    assert rc == 1 and n_fail
    assert f"{4 - n_fail} pass, {n_fail} fail, 0 error, 0 not run of 4" in capsys.readouterr().out
    assert (out / "junit.xml").exists() and (out / "campaign.md").exists()


def test_a_run_that_raises_is_recorded_as_error_not_lost(small_file, tmp_path):
    from dataclasses import replace

    from hil.campaign.execute import execute_run

    spec = load_campaign(small_file).runs[0]
    broken = replace(spec, scenario=str(tmp_path / "gone.toml"))  # deleted after loading
    rec = execute_run(broken, (), str(tmp_path / "runs"), "failing")
    assert rec["verdict"] == "error" and rec["summary"] is None
    assert "gone.toml" in rec["error"] and "\n" not in rec["error"]
    assert rec["key"] == spec.key and rec["files"] == {}
