"""`hil plant` and `hil ecu` as two OS processes on SocketCAN, with can-utils as peers.

One run, in this order:

1. ``candump -L CHANNEL`` starts first and records everything until the end;
2. ``hil ecu`` starts and opens its bus; then ``hil plant SCENARIO`` starts; both on the wall
   clock at ``--speed``, both with a frame log (ECU ``.asc``, plant ``.blf``), the plant with a
   signal trace; summaries as JSON on stdout;
3. this process watches ``TCU_ClutchGear`` and ``INV_Motor`` on its own socket (kernel
   filters: 20 frames per simulated 0.1 s) to follow the run: after the first up-shift, at
   ``inject_at_s`` of simulated time, ``cansend`` injects one torque command with a wrong
   CRC; after the shift into ``stop_gear`` and ``stop_at_s``, the plant, then the ECU, then
   candump get SIGTERM.

Simulated time is counted from the TCU frames (one per 10 ms), so nothing here sleeps on
the wall clock to guess where the run is; every wait has a deadline scaled to the speed.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import can

import dbc


class RunFailed(AssertionError):
    """The two-process run did not get where it should (with the processes' stderr)."""


@dataclass
class _Proc:
    name: str
    popen: subprocess.Popen[bytes]
    stdout: Path
    stderr: Path
    _files: tuple[IO[bytes], ...] = ()

    def tail(self, n: int = 15) -> str:
        text = self.stderr.read_text(errors="replace") if self.stderr.exists() else ""
        return f"--- {self.name} stderr (last {n} lines):\n" + "\n".join(text.splitlines()[-n:])

    def close_files(self) -> None:
        for f in self._files:
            f.close()


def _spawn(name: str, argv: list[str], workdir: Path) -> _Proc:
    out = workdir / f"{name}.stdout"
    err = workdir / f"{name}.stderr"
    fo, fe = open(out, "wb"), open(err, "wb")
    popen = subprocess.Popen(argv, stdout=fo, stderr=fe, stdin=subprocess.DEVNULL, cwd=workdir)
    return _Proc(name, popen, out, err, (fo, fe))


def _wait_for_text(proc: _Proc, text: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if text in proc.stderr.read_text(errors="replace"):
            return
        if proc.popen.poll() is not None:
            raise RunFailed(
                f"{proc.name} exited ({proc.popen.returncode}) before {text!r}\n{proc.tail()}"
            )
        time.sleep(0.2)
    raise RunFailed(f"{proc.name}: no {text!r} within {timeout_s:.0f} s\n{proc.tail()}")


@dataclass
class ClosedLoopRun:
    """Everything one run left behind."""

    speed: float
    workdir: Path
    candump_log: Path
    plant_log: Path
    ecu_log: Path
    trace: Path
    returncodes: dict[str, int]
    plant_summary: dict[str, Any]
    ecu_summary: dict[str, Any]
    injected_data: bytes
    #: simulated time at the injection, from the TCU frames counted so far (s)
    injected_at_s: float
    #: INV_State of the INV_Motor frames this process saw after cansend returned
    inv_states_after_injection: list[int]
    wall_s: dict[str, float] = field(default_factory=dict)


def corrupted_torque_command() -> can.Message:
    """A well-formed MCU_TorqueCmd (50 Nm, enabled) whose E2E CRC byte is inverted."""
    frame = dbc.Packer("MCU").pack(
        dbc.TorqueCmd(torque_nm=50.0, enable=True, mode=dbc.McuMode.TORQUE_FILL)
    )
    frame.data[0] ^= 0xFF
    return frame


def _cansend(channel: str, frame: can.Message) -> None:
    spec = f"{frame.arbitration_id:03X}#{bytes(frame.data).hex().upper()}"
    subprocess.run(["cansend", channel, spec], check=True, timeout=60)


def _stop(proc: _Proc, timeout_s: float) -> int:
    if proc.popen.poll() is None:
        proc.popen.send_signal(signal.SIGTERM)
    try:
        return proc.popen.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.popen.kill()
        proc.popen.wait(timeout=30)
        raise RunFailed(
            f"{proc.name} did not exit within {timeout_s:.0f} s of SIGTERM\n{proc.tail()}"
        ) from None


def run_two_processes(
    channel: str,
    speed: float,
    workdir: Path,
    *,
    scenario: str = "upshifts-2-5",
    inject_at_s: float = 4.5,
    stop_gear: int = 4,
    stop_at_s: float = 8.0,
    start_timeout_s: float = 120.0,
) -> ClosedLoopRun:
    """Run plant and ECU as two processes on ``channel`` (see the module docstring)."""
    contract = dbc.load_contract()
    tcu_id = contract.message(dbc.TcuClutchGear.MESSAGE).frame_id
    inv_id = contract.message(dbc.InvMotor.MESSAGE).frame_id
    tcu_period_s = contract.cycle_time_s(dbc.TcuClutchGear.MESSAGE)
    workdir.mkdir(parents=True, exist_ok=True)
    paths = {
        k: workdir / v
        for k, v in (
            ("candump", "candump.log"),
            ("plant", "plant.blf"),
            ("ecu", "ecu.asc"),
            ("trace", "plant-trace.csv"),
        )
    }
    for path in paths.values():
        path.unlink(missing_ok=True)
    hil = [sys.executable, "-m", "hil"]
    bus_args = ["-i", "socketcan", "-c", channel, "--speed", f"{speed:g}", "--json"]
    procs: dict[str, _Proc] = {}
    watcher: can.BusABC | None = None
    wall: dict[str, float] = {}
    t_start = time.monotonic()
    bad = corrupted_torque_command()
    injected_at_s: float | None = None
    inv_after: list[int] = []
    try:
        # candump writes its log itself (stdout is that file); it is up long before the
        # ECU (whose start-up takes seconds) sends its first frame
        fo = open(paths["candump"], "wb")
        fe = open(workdir / "candump.stderr", "wb")
        procs["candump"] = _Proc(
            "candump",
            subprocess.Popen(
                ["candump", "-L", channel], stdout=fo, stderr=fe, stdin=subprocess.DEVNULL
            ),
            paths["candump"],
            workdir / "candump.stderr",
            (fo, fe),
        )
        procs["ecu"] = _spawn(
            "ecu", hil + ["ecu", *bus_args, "--can-log", str(paths["ecu"])], workdir
        )
        _wait_for_text(procs["ecu"], "hil ecu: bus", start_timeout_s)
        wall["ecu_ready"] = time.monotonic() - t_start
        watcher = can.Bus(
            interface="socketcan",
            channel=channel,
            can_filters=[
                {"can_id": tcu_id, "can_mask": 0x7FF},
                {"can_id": inv_id, "can_mask": 0x7FF},
            ],
        )
        parser = dbc.Parser("MCU", contract=contract)
        procs["plant"] = _spawn(
            "plant",
            hil
            + [
                "plant",
                scenario,
                *bus_args,
                "--can-log",
                str(paths["plant"]),
                "--trace",
                str(paths["trace"]),
            ],
            workdir,
        )
        expected_s = stop_at_s / speed
        deadline = time.monotonic() + start_timeout_s + 3.0 * expected_s
        n_tcu = 0
        first_frame_wall = None
        shifted = False
        while True:
            for p in procs.values():
                if p.popen.poll() is not None:
                    raise RunFailed(
                        f"{p.name} exited ({p.popen.returncode}) during the run "
                        f"at {n_tcu * tcu_period_s:.2f} s simulated\n{p.tail()}"
                    )
            if time.monotonic() > deadline:
                raise RunFailed(
                    f"run not done within {deadline - t_start:.0f} s wall: "
                    f"{n_tcu * tcu_period_s:.2f} s simulated\n"
                    + "\n".join(p.tail() for p in procs.values())
                )
            msg = watcher.recv(timeout=1.0)
            if msg is None:
                continue
            res = parser.parse(msg)
            if not isinstance(res, dbc.Accepted):
                continue
            rec = res.record
            if isinstance(rec, dbc.InvMotor):
                if injected_at_s is not None:
                    inv_after.append(int(rec.state))
                continue
            assert isinstance(rec, dbc.TcuClutchGear)
            if first_frame_wall is None:
                first_frame_wall = time.monotonic()
                wall["plant_first_frame"] = first_frame_wall - t_start
            n_tcu += 1
            t_sim = n_tcu * tcu_period_s
            steady = not rec.shift_in_progress
            if injected_at_s is None and t_sim >= inject_at_s and steady:
                _cansend(channel, bad)
                injected_at_s = t_sim
            if (
                injected_at_s is not None
                and t_sim >= stop_at_s
                and steady
                and int(rec.gear_selected) == stop_gear
            ):
                shifted = True
                break
        assert shifted
        wall["simulated_s"] = n_tcu * tcu_period_s
        wall["sim_wall_s"] = time.monotonic() - first_frame_wall
        watcher.shutdown()
        watcher = None
        stop_timeout = 120.0  # the summary takes a second or two in the VM
        rcs = {
            "plant": _stop(procs["plant"], stop_timeout),
            "ecu": _stop(procs["ecu"], stop_timeout),
        }
        rcs["candump"] = _stop(procs["candump"], 30.0)
        wall["total_s"] = time.monotonic() - t_start
    finally:
        if watcher is not None:
            watcher.shutdown()
        for p in procs.values():
            if p.popen.poll() is None:
                p.popen.kill()
                p.popen.wait(timeout=30)
            p.close_files()

    def summary(name: str) -> dict[str, Any]:
        text = procs[name].stdout.read_text()
        try:
            return dict(json.loads(text))
        except ValueError as err:
            raise RunFailed(
                f"{name}: stdout is not its JSON summary ({err}): {text[:300]!r}"
                f"\n{procs[name].tail()}"
            ) from err

    assert injected_at_s is not None
    return ClosedLoopRun(
        speed=speed,
        workdir=workdir,
        candump_log=paths["candump"],
        plant_log=paths["plant"],
        ecu_log=paths["ecu"],
        trace=paths["trace"],
        returncodes=rcs,
        plant_summary=summary("plant"),
        ecu_summary=summary("ecu"),
        injected_data=bytes(bad.data),
        injected_at_s=injected_at_s,
        inv_states_after_injection=inv_after,
        wall_s=wall,
    )
