"""`hil replay` of a recorded log to `hil ecu` on a real SocketCAN vcan0, checked by candump.

One run (module fixture): a closed-loop run of ``upshifts-2-5`` is recorded on the virtual
clock in this process (BLF) and cut in the middle of every counter sequence (frames of
0.04 s taken out); then ``candump -L`` records vcan0, ``hil ecu`` starts, and ``hil replay
--only plant --regenerate-e2e`` plays the plant side of the cut log onto vcan0 at
``VCAN_SPEED``; when it has finished, the ECU and candump get SIGTERM. The candump log must
show every replayed plant frame valid (E2E, ranges) with the log's periods, and the ECU's
answers; the ECU must have rejected nothing.
"""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import pytest
from candump_check import FrameCheck, check_frames, period_stats, read_log
from vcan_closed_loop import _Proc, _spawn, _stop, _wait_for_text
from vcan_support import REPORT, add_lines, require_vcan, slowdown, speed

import dbc
from hil.env.scenarios import get_scenario
from hil.run.closed_loop import RunConfig, run_closed_loop
from plant.vehicle import load_vehicle

pytestmark = [pytest.mark.vcan, pytest.mark.timeout(1800)]

CONTRACT = dbc.load_contract()
PLANT_MESSAGES = CONTRACT.messages_sent_by(("EMS", "TCU", "VCU", "BMS", "INV"))
ECU_MESSAGES = CONTRACT.messages_sent_by("MCU")
RECORD_S = 2.0
CUT_AT_S, CUT_S = 1.0, 0.04


@dataclass
class ReplayRun:
    speed: float
    cut_log: Path
    candump_log: Path
    replay_summary: dict[str, Any]
    ecu_summary: dict[str, Any]
    returncodes: dict[str, int]
    wall_s: float


def _record_and_cut(workdir: Path) -> Path:
    rec = workdir / "recorded.blf"
    run_closed_loop(
        RunConfig(
            vehicle=load_vehicle("reference"),
            scenario=get_scenario("upshifts-2-5"),
            duration_s=RECORD_S,
            can_log_path=str(rec),
        )
    )
    cut = workdir / "cut.blf"
    with can.LogReader(str(rec)) as reader, can.BLFWriter(str(cut)) as w:
        for m in reader:
            if m.timestamp < CUT_AT_S:
                w.on_message_received(m)
            elif m.timestamp >= CUT_AT_S + CUT_S:
                m.timestamp -= CUT_S
                w.on_message_received(m)
    return cut


@pytest.fixture(scope="module")
def run(artifacts: Path, tmp_path_factory: pytest.TempPathFactory) -> ReplayRun:
    channel = require_vcan()
    work = tmp_path_factory.mktemp("replay-vcan")
    v = speed()
    hil = [sys.executable, "-m", "hil"]
    procs: dict[str, _Proc] = {}
    try:
        cut = _record_and_cut(work)
        candump_log = work / "candump.log"
        fo, fe = open(candump_log, "wb"), open(work / "candump.stderr", "wb")
        procs["candump"] = _Proc(
            "candump",
            subprocess.Popen(["candump", "-L", channel], stdout=fo, stderr=fe),
            candump_log,
            work / "candump.stderr",
            (fo, fe),
        )
        bus = ["-i", "socketcan", "-c", channel, "--speed", f"{v:g}", "--json"]
        procs["ecu"] = _spawn("ecu", [*hil, "ecu", *bus, "--can-log", "ecu.asc"], work)
        _wait_for_text(procs["ecu"], "hil ecu: bus", 3.0 * slowdown() + 30.0)
        t0 = time.monotonic()
        replay = subprocess.run(
            [
                *hil,
                "replay",
                str(cut),
                "--only",
                "plant",
                "--regenerate-e2e",
                *bus,
                "--can-log",
                "replayed.blf",
            ],
            cwd=work,
            capture_output=True,
            check=False,
            timeout=RECORD_S / v * 2 + 10 * slowdown() + 30,
        )
        wall = time.monotonic() - t0
        (work / "replay.stderr").write_bytes(replay.stderr)
        assert replay.returncode == 0, replay.stderr.decode(errors="replace")
        time.sleep(0.5 + 0.05 * slowdown())  # the ECU's last answers reach candump
        rc = {"ecu": _stop(procs["ecu"], 60 * slowdown()), "candump": _stop(procs["candump"], 30)}
        ecu_summary = json.loads(procs["ecu"].stdout.read_text())
        result = ReplayRun(v, cut, candump_log, json.loads(replay.stdout), ecu_summary, rc, wall)
    finally:
        for p in procs.values():
            if p.popen.poll() is None:
                p.popen.kill()
            p.close_files()
        shutil.copytree(work, artifacts / "replay-vcan", dirs_exist_ok=True)
    REPORT["replay_vcan"] = {"speed": v, "wall_s": result.wall_s}
    add_lines(
        f"replay of a cut {RECORD_S:g} s log to hil ecu on vcan0 at speed {v:g}: "
        f"{result.replay_summary['sent_total']} frames in {result.wall_s:.1f} s wall"
    )
    return result


@pytest.fixture(scope="module")
def frames(run: ReplayRun) -> FrameCheck:
    return check_frames(read_log(run.candump_log), CONTRACT)


def test_replay_and_ecu_exit_cleanly(run: ReplayRun) -> None:
    # the ECU runs until the test stops it with SIGTERM: 128 + 15, the bench's exit code
    assert run.returncodes["ecu"] == 128 + signal.SIGTERM, run.ecu_summary
    assert not run.replay_summary["interrupted"]


def test_every_frame_on_the_bus_is_valid(run: ReplayRun, frames: FrameCheck) -> None:
    """Regenerated counters and CRCs: the cut does not show on the bus."""
    assert frames.rejected == [], frames.rejected[:5]
    assert frames.undecodable == []
    for name in PLANT_MESSAGES:
        assert frames.accepted[name] == run.replay_summary["sent"][name], name
    for name in ECU_MESSAGES:
        assert frames.accepted[name] > 0, name  # the ECU answered


def test_the_ecu_rejected_nothing(run: ReplayRun) -> None:
    assert run.ecu_summary["rejected"] == {}
    assert run.replay_summary["e2e_regenerated"] == run.replay_summary["sent_total"]


def test_replayed_periods_follow_the_log(run: ReplayRun, frames: FrameCheck) -> None:
    """The median interval within 5 % and the median |error| within 20 % of the DBC period
    at the run's speed (wall clock in a VM: p99 reported, not asserted)."""
    plant = [f for f in frames.accepted_frames if f[0] in PLANT_MESSAGES]
    periods = period_stats(plant, run.speed, CONTRACT)
    assert set(periods) == set(PLANT_MESSAGES)
    for p in periods.values():
        add_lines(
            f"  replayed {p.message:15s} median {p.median_s * 1e3:7.2f} ms (nominal "
            f"{p.nominal_s * 1e3:.2f}), |error| p99 {p.p99_abs_error_s * 1e3:.2f} ms"
        )
        assert abs(p.median_s - p.nominal_s) <= 0.05 * p.nominal_s, p
        assert p.p50_abs_error_s <= 0.2 * p.nominal_s, p
