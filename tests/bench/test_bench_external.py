"""The example file, unchanged, against an external controller through the plugin's flags:
the ECU emulator in a thread of its own on a python-can ``virtual`` channel, wall clock.

The in-process stand-in for the SocketCAN tier (``tests/vcan/test_bench_examples_vcan.py``
runs the same file against ``hil ecu`` on vcan0). Slow: about 80 s on the wall clock.

One emulator serves all three tests, as a real controller on a bench does: each bench starts
its plant somewhere else (a restart, counters from zero, the last frames of the previous
bench still fresh). This is what found the anti-jerk re-seeding defect (a stale engine speed
mixed with the new gear, high-passed into -54 Nm for a second after the safe state).
"""

from __future__ import annotations

import sys
import threading
import uuid
from pathlib import Path

import can
import pytest

# loaded before pytester snapshots sys.modules (numpy cannot be imported twice)
import hil.bench.bench
import hil.bench.pytest_plugin  # noqa: F401
from ecu_sim.node import EcuNode
from hil.run.clock import WallClock

pytest_plugins = ("pytester",)
pytestmark = [pytest.mark.slow, pytest.mark.wallclock]

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "test_bench_examples.py"
#: slow motion: the emulator thread and the bench share one interpreter (the GIL) and a busy
#: machine; at 0.1 a scheduling delay of 10 ms is 1 ms of simulated time
SPEED = 0.1


def test_the_example_file_runs_against_an_external_controller(pytester, monkeypatch):
    # the session collected examples/test_bench_examples.py under this module name too (it is
    # in testpaths): without this, the inner run refuses the copy ("import file mismatch")
    monkeypatch.delitem(sys.modules, EXAMPLES.stem, raising=False)
    channel = f"ext-{uuid.uuid4().hex}-x"
    bus = can.Bus(interface="virtual", channel=channel)
    stop = threading.Event()

    def ecu() -> None:
        node = EcuNode(bus)
        clock = WallClock(SPEED, reanchor_sim_s=0.01)
        clock.start()
        k = 0
        while not stop.is_set():
            clock.wait_until(int(k * 1_000_000))
            node.tick(k * 1e-3)
            k += 1

    thread = threading.Thread(target=ecu, daemon=True)
    thread.start()
    try:
        pytester.copy_example(str(EXAMPLES))
        result = pytester.runpytest_inprocess(
            "-p",
            "hil.bench.pytest_plugin",
            "--hil-interface",
            "virtual",
            "--hil-channel",
            channel,
            "--hil-speed",
            str(SPEED),
            "test_bench_examples.py",
        )
    finally:
        stop.set()
        thread.join(10)
        bus.shutdown()
    result.assert_outcomes(passed=3)
