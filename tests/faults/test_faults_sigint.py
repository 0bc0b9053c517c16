"""A long `hil simulate` interrupted with SIGINT: exit 130, the summary printed with
``interrupted: true``, and the trace and the frame log complete up to the interruption."""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time

import can
import pytest

from hil.io.outputs import partial_path
from hil.io.trace import TRACE_COLUMNS

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="needs POSIX signals")


def _rows(path) -> int:
    try:
        with path.open() as fh:
            return sum(1 for _ in fh) - 1
    except FileNotFoundError:
        return -1


@pytest.mark.parametrize("log_suffix", [".asc", ".blf"])
def test_sigint_keeps_trace_and_frame_log(tmp_path, log_suffix):
    trace, log = tmp_path / "t.csv", tmp_path / f"f{log_suffix}"
    cmd = [
        sys.executable,
        "-m",
        "hil",
        "simulate",
        "artemis-rural",
        "--json",
        "--trace",
        str(trace),
        "--can-log",
        str(log),
        "--fault",
        "drop:plant@0.5,p=0.05",
        "--fault",
        "delay:ecu@1,d_s=0.05",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120.0
        # the trace is written as t.csv.partial until the run ends (hil.io.outputs) and
        # flushed every 500 rows (5 s simulated): wait for the first flush
        while _rows(partial_path(trace)) < 500:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the run did not get going"
            time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, err
    s = json.loads(out)
    assert s["interrupted"] is True
    duration = s["duration_s"]
    assert 5.0 < duration < 1081.0

    assert not partial_path(trace).exists() and not partial_path(log).exists()
    with trace.open() as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == TRACE_COLUMNS
    body = rows[1:]
    assert all(len(r) == len(TRACE_COLUMNS) for r in body)
    times = [float(r[0]) for r in body]
    assert times[0] == pytest.approx(0.01)
    assert all(abs(b - a - 0.01) < 1e-6 for a, b in zip(times, times[1:])), "gap in the trace"
    assert duration - 0.01 - 1e-6 <= times[-1] <= duration + 1e-6

    frames = list(can.LogReader(str(log)))
    fr = s["frames"]
    sent = sum(fr["plant_sent"].values()) + sum(fr["ecu_sent"].values())
    dropped = sum(f["frames_dropped"] for f in s["faults"])
    added = sum(f["frames_added"] for f in s["faults"])
    assert len(frames) == sent - dropped + added > 0
    assert frames[-1].timestamp <= duration + 1e-6
    # both faults never end; where the SIGINT lands in simulated time depends on the
    # machine's speed, so a fault may be caught in a healthy stretch ("recovered") or not
    # ("active_at_end"); either way it was injected and detected (this assertion once
    # failed under load when it required "active_at_end")
    for f in s["faults"]:
        assert f["outcome"] in ("active_at_end", "recovered"), f
        assert f["first_hit_s"] is not None and f["detected_at_s"] is not None, f
