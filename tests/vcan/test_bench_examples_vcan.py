"""The user's bench tests (``examples/test_bench_examples.py``), unchanged, against ``hil ecu``
as a second OS process on a real SocketCAN vcan0: flags only.

``hil ecu -i socketcan -c vcan0 --speed S`` runs for the whole session; the example file runs
in a pytest of its own with ``--hil-interface socketcan --hil-channel vcan0 --hil-speed S``
(wall clock, the ECU's speed: ``VCAN_BENCH_SPEED``, default 0.05 in the qemu VM, else the
tier's ``VCAN_SPEED``). Its JUnit report and the ECU's frame log stay in the tier's
artifacts. About 6 minutes in the VM; ``VCAN_BENCH_EXAMPLES=0`` skips it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from vcan_support import IN_VM, REPORT, ROOT, add_lines, require_vcan, slowdown, speed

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


@pytest.mark.skipif(
    os.environ.get("VCAN_BENCH_EXAMPLES") == "0",
    reason="VCAN_BENCH_EXAMPLES=0: the example file's run (about 7 minutes in the qemu VM) "
    "was switched off",
)
def test_example_file_runs_unchanged_against_hil_ecu_on_vcan(artifacts, tmp_path):
    channel = require_vcan()
    # in the VM (no KVM) 0.05, not the tier's 0.03: 3 passed in 247 s there (342-357 s at
    # 0.03), which keeps .ci/run under its 45 minutes; VCAN_BENCH_SPEED to change it
    s = float(os.environ.get("VCAN_BENCH_SPEED", 0.05 if IN_VM else speed()))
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
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-2000:]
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
        f"{len(cases)} passed in {wall_s:.0f} s wall"
    )
