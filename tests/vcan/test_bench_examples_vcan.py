"""The user's bench tests (``examples/test_bench_examples.py``), unchanged, against ``hil ecu``
as a second OS process on a real SocketCAN vcan0: flags only.

``hil ecu -i socketcan -c vcan0 --speed S`` runs for the whole session; the example file runs
in a pytest of its own with ``--hil-interface socketcan --hil-channel vcan0 --hil-speed S``
(wall clock, the ECU's speed: ``VCAN_BENCH_SPEED``, default the tier's ``VCAN_SPEED``, 0.03
in the qemu VM). Its JUnit report and the ECU's frame log stay in the tier's artifacts, and
the tier's figures give the largest gap in the plant frames the ECU received, against the
ECU's input timeout. About 7 minutes in the VM; ``VCAN_BENCH_EXAMPLES=0`` skips it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import pytest
from vcan_support import REPORT, ROOT, add_lines, require_vcan, slowdown, speed

pytestmark = [pytest.mark.vcan, pytest.mark.timeout(2400)]

EXAMPLES = ROOT / "examples" / "test_bench_examples.py"


def _wait_for(path: Path, text: str, proc: subprocess.Popen[bytes], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists() and text in path.read_text(errors="replace"):
            return
        if proc.poll() is not None:
            pytest.fail(f"hil ecu exited ({proc.returncode}):\n{path.read_text(errors='replace')}")
        time.sleep(0.2)
    pytest.fail(f"hil ecu: no {text!r} within {timeout_s:.0f} s")


#: a new bench's first frames of all plant messages come within this much simulated time
_BENCH_START_SPREAD_S = 0.05


def _plant_frame_gaps(asc: Path, speed_x: float) -> list[str]:
    """The largest gap between two plant frames of one message that the ECU received while
    a bench ran, in simulated ms (wall gap x speed), against the ECU's input timeout for
    their sender. A gap past the timeout puts the ECU in its safe state (no torque fill
    then), whatever the test checks. Frames count as received whether the ECU accepted them
    or not; its own input ages run from the last accepted one.

    A new bench (one per test) starts every plant message's E2E counter again at 0. A gap
    across which the counter does not go on by one is a bench ending and the next one
    beginning, not a gap within a run; so is a gap with such a restart of any other plant
    message inside it (a counter that ended on 14 before the restart looks continuous)."""
    import can

    import dbc
    from dbc.e2e_profiles import P01_COUNTER_MODULUS
    from ecu_sim.node import SOURCE_OF
    from ecu_sim.params import ControllerParams

    if not asc.exists():
        return [f"  no ECU frame log {asc}"]
    database, params = dbc.load_contract().database, ControllerParams()
    known: dict[int, tuple[Any, float]] = {}  # frame id -> (message, the ECU's timeout, s)
    for record, group in SOURCE_OF.items():  # the ECU's own record -> input group map
        msg = database.get_message_by_name(record.MESSAGE)
        known[msg.frame_id] = (msg, getattr(params, f"timeout_{group}_s"))
    last: dict[int, tuple[float, int]] = {}  # frame id -> (time, counter) of its last frame
    gaps: list[tuple[int, float, float]] = []  # (frame id, began, ended), wall s
    restarts: list[float] = []  # times of frames whose counter did not go on by one
    for m in can.ASCReader(str(asc)):
        if not m.is_rx or m.arbitration_id not in known:
            continue
        msg = known[m.arbitration_id][0]
        raw = msg.decode(m.data, decode_choices=False, scaling=False)
        counter = int(raw[f"{msg.name}_Counter"])
        before = last.get(m.arbitration_id)
        last[m.arbitration_id] = (m.timestamp, counter)
        if before is None:
            continue
        if counter != (before[1] + 1) % P01_COUNTER_MODULUS:
            restarts.append(m.timestamp)
        else:
            gaps.append((m.arbitration_id, before[0], m.timestamp))
    spread = _BENCH_START_SPREAD_S / speed_x
    worst: dict[int, tuple[float, float]] = {}  # frame id -> (gap, time it began), s
    for frame_id, began, ended in gaps:
        if any(began < t <= ended + spread for t in restarts):
            continue
        gap = (ended - began, began)
        worst[frame_id] = max(worst.get(frame_id, gap), gap)
    lines = [f"  ({len(restarts)} counter discontinuities and the gaps around them left out)"]
    for frame_id, (gap_s, at_s) in sorted(worst.items()):
        msg, limit_s = known[frame_id]
        lines.append(
            f"  {msg.name:16s} {gap_s * speed_x * 1e3:6.1f} ms simulated ({gap_s:.2f} s wall, "
            f"from {at_s:.1f} s in the ECU's log); the ECU's timeout {limit_s * 1e3:g} ms"
        )
    return lines


@pytest.mark.skipif(
    os.environ.get("VCAN_BENCH_EXAMPLES") == "0",
    reason="VCAN_BENCH_EXAMPLES=0: the example file's run (about 7 minutes in the qemu VM) "
    "was switched off",
)
def test_example_file_runs_unchanged_against_hil_ecu_on_vcan(artifacts, tmp_path):
    channel = require_vcan()
    # the tier's speed (0.03 in the VM). At 0.05 a CI run failed: a stall of the plant
    # process outlasted the ECU's 50 ms input timeout (the first shift into a gear built
    # tables then, before Plant.prepare_realtime; gaps of 33 ms in a passing run, 20-25 ms
    # after it). VCAN_BENCH_SPEED to change it
    s = float(os.environ.get("VCAN_BENCH_SPEED", speed()))
    out = artifacts / "bench-examples"
    out.mkdir(parents=True, exist_ok=True)
    ecu_err = out / "ecu.stderr"
    with open(out / "ecu.stdout", "wb") as fo, open(ecu_err, "wb") as fe:
        ecu = subprocess.Popen(
            [sys.executable, "-m", "hil", "ecu", "-i", "socketcan", "-c", channel]
            + ["--speed", f"{s:g}", "--can-log", str(tmp_path / "ecu.asc"), "--json"],
            stdout=fo,
            stderr=fe,
            stdin=subprocess.DEVNULL,
            cwd=tmp_path,
        )
        try:
            # the first process of the VM starts cold (page cache, byte code): minutes there
            _wait_for(ecu_err, "hil ecu: bus", ecu, 10.0 * slowdown() + 120.0)
            junit = out / "junit.xml"
            t0 = time.monotonic()
            run = subprocess.run(
                [sys.executable, "-m", "pytest", "-p", "hil.bench.pytest_plugin"]
                + ["-p", "no:cacheprovider", "-q", "-rs", str(EXAMPLES)]
                + ["--hil-interface", "socketcan", "--hil-channel", channel]
                + ["--hil-speed", f"{s:g}", f"--junitxml={junit}"]
                + [f"--basetemp={tmp_path / 'pytest'}"],
                check=False,
                capture_output=True,
                text=True,
                cwd=ROOT,
                timeout=2000,
            )
            wall_s = time.monotonic() - t0
        finally:
            ecu.send_signal(signal.SIGTERM)
            try:
                ecu.wait(timeout=60)
            except subprocess.TimeoutExpired:
                ecu.kill()
                ecu.wait(timeout=30)
    (out / "pytest.stdout").write_text(run.stdout + run.stderr)
    for f in (tmp_path / "ecu.asc",):
        if f.exists():
            (out / f.name).write_bytes(f.read_bytes())
    try:  # a diagnostic: never in the way of the run's own failure report
        gap_lines = _plant_frame_gaps(out / "ecu.asc", s)
    except Exception as err:  # e.g. a log cut short by the ECU's kill
        gap_lines = [f"  not computed: {err!r}"]
    gaps = ["largest gap between plant frames the ECU received (frames of one message):"]
    gaps += gap_lines
    ecu_summary = (out / "ecu.stdout").read_text(errors="replace")
    assert run.returncode == 0, "\n".join(
        [run.stdout[-4000:] + run.stderr[-2000:], *gaps, "hil ecu --json:", ecu_summary[-3000:]]
    )
    cases = list(ET.parse(junit).getroot().iter("testcase"))
    assert len(cases) == 3
    for case in cases:
        props = {p.get("name"): p.get("value") for p in case.iter("property")}
        assert props["hil_controller"] == f"socketcan:{channel}", props
        assert props["hil_clock"] == "wall"
        assert case.find("skipped") is None and case.find("failure") is None
    REPORT["bench_examples"] = {"speed": s, "wall_s": round(wall_s, 1), "tests": len(cases)}
    add_lines(
        f"examples/test_bench_examples.py against hil ecu on {channel} at speed {s:g}: "
        f"{len(cases)} passed in {wall_s:.0f} s wall",
        *gaps,
    )
