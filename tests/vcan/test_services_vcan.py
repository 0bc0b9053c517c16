"""XCP and UDS across processes on a real SocketCAN vcan0: `hil ecu --xcp --uds` in one
process, `hil xcp` and `hil diag` as others (the bench side as a user runs it).

The ECU runs alone (no plant): every input times out, so its fault memory holds the five
timeout DTCs, confirmed, and the safe-state derating. Written after test_two_processes.py.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from vcan_support import REPORT, add_lines, require_vcan, slowdown, speed

pytestmark = [pytest.mark.vcan, pytest.mark.timeout(1800)]

pytest.importorskip("pyxcp")
pytest.importorskip("udsoncan")
pytest.importorskip("isotp")

HIL = [sys.executable, "-m", "hil"]


def _bus(channel: str) -> list[str]:
    return ["-i", "socketcan", "-c", channel]


def _run(argv: list[str], timeout_s: float) -> subprocess.CompletedProcess[str]:
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout_s, check=False)


@pytest.fixture(scope="module")
def ecu(tmp_path_factory: pytest.TempPathFactory):
    """`hil ecu --xcp --uds` on vcan0 until SIGTERM; yields (channel, popen, stderr path)."""
    channel = require_vcan()
    work: Path = tmp_path_factory.mktemp("services")
    out, err = work / "ecu.stdout", work / "ecu.stderr"
    fo, fe = open(out, "wb"), open(err, "wb")
    popen = subprocess.Popen(
        [*HIL, "ecu", "--xcp", "--uds", "--speed", str(speed()), "--json", *_bus(channel)],
        stdout=fo,
        stderr=fe,
        stdin=subprocess.DEVNULL,
        cwd=work,
    )
    deadline = time.monotonic() + 30.0 * slowdown()
    while "hil ecu: bus" not in err.read_text(errors="replace"):
        assert popen.poll() is None, err.read_text(errors="replace")
        assert time.monotonic() < deadline, "ECU did not start"
        time.sleep(0.2)
    # past the DTC enable delay (0.5 s simulated) and the confirmation (5 steps)
    time.sleep(1.0 / speed() + 2.0)
    yield channel, popen, out
    if popen.poll() is None:
        popen.send_signal(signal.SIGTERM)
    popen.wait(timeout=60 * slowdown())
    fo.close()
    fe.close()


def _timeout() -> list[str]:
    # one controller task is 10 ms simulated: 10 ms / speed of wall time, then the VM's pace
    return ["--timeout", f"{2.0 + 0.05 / speed() * slowdown():.1f}"]


def test_xcp_write_read_across_processes(ecu) -> None:
    channel, popen, out = ecu
    wait = 120.0 * slowdown()
    r = _run(
        [*HIL, "xcp", "set", "boost_torque_nm", "33", "--json", *_timeout(), *_bus(channel)], wait
    )
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)
    assert (got["previous"], got["value"]) == (54.0, 33.0)
    r = _run([*HIL, "xcp", "get", "boost_torque_nm", "--json", *_timeout(), *_bus(channel)], wait)
    assert r.returncode == 0 and json.loads(r.stdout)["value"] == 33.0, r.stderr
    r = _run([*HIL, "xcp", "set", "boost_torque_nm", "5000", *_timeout(), *_bus(channel)], wait)
    assert r.returncode == 2 and "ERR_OUT_OF_RANGE" in r.stderr
    r = _run([*HIL, "xcp", "get", "step_counter", "--json", *_timeout(), *_bus(channel)], wait)
    steps = json.loads(r.stdout)["value"]
    assert steps > 50
    REPORT["services_xcp"] = {"steps_at_read": steps}
    add_lines(
        f"XCP across processes on {channel}: set/get boost_torque_nm 54 -> 33 Nm, 5000 refused"
    )


def test_dtc_read_across_processes(ecu) -> None:
    channel, popen, out = ecu
    wait = 120.0 * slowdown()
    r = _run([*HIL, "diag", "dtc", "--mask", "0x08", "--json", *_timeout(), *_bus(channel)], wait)
    assert r.returncode == 0, r.stderr
    dtcs = {d["code"]: d for d in json.loads(r.stdout)}
    for code in ("U0100-00", "U0101-00", "U0122-00", "U0298-00", "U0111-00"):
        assert code in dtcs, (code, sorted(dtcs))
        assert int(dtcs[code]["status"], 16) & 0x09 == 0x09  # failing now and confirmed
    r = _run([*HIL, "diag", "read", "software_version", *_timeout(), *_bus(channel)], wait)
    assert r.returncode == 0 and "MHEV-MCU-EMU" in r.stdout, r.stderr
    add_lines(
        f"UDS across processes on {channel}: {len(dtcs)} confirmed DTCs read ({', '.join(sorted(dtcs))})"
    )


def test_ecu_summary_logs_the_calibration_write(ecu) -> None:
    channel, popen, out = ecu
    popen.send_signal(signal.SIGTERM)
    assert popen.wait(timeout=60 * slowdown()) == 128 + signal.SIGTERM  # stopped by SIGTERM
    text = out.read_text()
    summary = json.loads(text[text.index("{") :])
    writes = summary["services"]["calibration_writes"]
    assert any("boost_torque_nm 54.0 -> 33.0" in w for w in writes), writes
    assert any("refused" in w for w in writes), writes
