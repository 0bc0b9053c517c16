"""Issue 16, as a hostile user would try it: every case gives its exit code and one clear line,
no input file changes, and every output is either complete or absent (a write that failed
leaves ``NAME.partial`` with a whole-row prefix, never a cut ``NAME``).

In-process through ``main([...])`` where the case allows; signals and start-up through a
subprocess. Runs that would be long use a tiny ``--duration``.
"""

from __future__ import annotations

import argparse
import csv
import errno
import hashlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

import hil.cli.main as cli_main
from hil.cli.main import main
from hil.errors import Terminated
from hil.io.outputs import SafeOutput, partial_path
from hil.io.trace import TRACE_COLUMNS, TraceWriter

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals and /dev files")

ROOT = Path(__file__).resolve().parents[2]
REFERENCE = ROOT / "plant" / "data" / "vehicles" / "reference.toml"
TIP_IN = ROOT / "hil" / "data" / "scenarios" / "tip-in-3rd.toml"
RATIOS = "gear_ratios = [3.45, 2.05, 1.45, 1.08, 0.853]"


def _vehicle(tmp_path: Path, ratios: str, name: str = "car.toml") -> Path:
    text = REFERENCE.read_text(encoding="utf-8")
    assert RATIOS in text
    p = tmp_path / name
    p.write_text(text.replace(RATIOS, f"gear_ratios = [{ratios}]"), encoding="utf-8")
    return p


def _digest(paths: list[Path]) -> dict[Path, str]:
    return {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in paths if p.is_file()}


def _one_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert all(c.isprintable() for c in lines[0]), repr(lines[0])
    return lines[0]


def _trace_complete(path: Path) -> int:
    """Rows of a complete trace (header, then whole rows of every column)."""
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == TRACE_COLUMNS
    assert all(len(r) == len(TRACE_COLUMNS) for r in rows[1:])
    return len(rows) - 1


def _run(capsys, argv: list[str], inputs: list[Path] = ()) -> tuple[int, str, str]:
    before = _digest(list(inputs))
    code = main(argv)
    out, err = capsys.readouterr()
    assert _digest(list(inputs)) == before, "an input file changed"
    return code, out, err


# ------------------------------------------------------------------ 1, 6: bad combinations
@pytest.mark.parametrize(
    ("ratios", "argv", "line"),
    [
        (
            "3.45, 2.05",
            ["simulate", "nedc"],
            r"asks for gear 5 \(the prescribed gears.*has 2 gears",
        ),
        ("3.45, 2.05", ["simulate", "upshifts-2-5"], r"asks for gear 5 .*has 2 gears"),
        ("3.45, 2.05, 1.45, 1.08, 0.853, 0.7, 0.6", ["simulate", "nedc"], r"7 gear ratios"),
        ("0.853, 1.08, 1.45, 2.05, 3.45", ["simulate", "nedc"], r"do not fall .*modal analysis"),
        ("3.45, 0.5, 0.4, 0.35, 0.3", ["simulate", "wltc"], r"shift strategy .*lug limit"),
    ],
)
def test_vehicle_scenario_mismatch_refused(tmp_path, capsys, ratios, argv, line):
    car = _vehicle(tmp_path, ratios)
    code, out, err = _run(capsys, [*argv, "--vehicle", str(car), "--duration", "1"], [car])
    assert code == 2 and out == ""
    assert re.search(line, _one_line(err)), err


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "upshifts-2-5", "--vehicle", "paper-as-printed"],
        ["bench", "upshifts-2-5", "--vehicle", "paper-as-printed", "--duration", "0.1"],
        ["plant", "--vehicle", "paper-as-printed", "-i", "virtual", "-c", "hostile"],
        ["report", "--quick", "--vehicle", "paper-as-printed", "--out", "{tmp}/r"],
    ],
)
def test_modal_only_vehicle_refused_everywhere(tmp_path, capsys, argv):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    code, out, err = _run(capsys, argv)
    assert code == 2
    assert "modal analysis only" in _one_line(err)
    assert not (tmp_path / "r" / "runs").exists() or not any((tmp_path / "r" / "runs").iterdir())


@pytest.mark.parametrize(
    ("argv", "line"),
    [
        (["simulate", "upshifts-2-5", "--duration", "inf"], "--duration inf: must be a finite"),
        (["simulate", "upshifts-2-5", "--duration", "nan"], "--duration nan: must be"),
        (["simulate", "upshifts-2-5", "--duration", "1e12"], "longer than 1e+06 s"),
        (["simulate", "upshifts-2-5", "--duration", "0.0001"], "shorter than one plant tick"),
        (["bench", "upshifts-2-5", "--duration", "inf"], "--duration inf"),
        (["bench", "upshifts-2-5", "--speed", "inf", "--duration", "0.1"], "--speed inf"),
        (["bench", "upshifts-2-5", "--speed", "1e9", "--duration", "0.1"], "--speed 1e+09"),
        (["plant", "--duration", "inf", "-i", "virtual", "-c", "h"], "--duration inf"),
        (["ecu", "--duration", "inf", "-i", "virtual", "-c", "h"], "--duration inf"),
        (["ecu", "--speed", "inf", "-i", "virtual", "-c", "h"], "--speed inf"),
        (
            ["simulate", "upshifts-2-5", "--duration", "1", "--fault", "crc:MCU_TorqueCmd@20-21"],
            "starts at 20 s, at or after the end of the run",
        ),
        (
            ["simulate", "upshifts-2-5", "--no-motor", "--duration", "1", "--fault", "crc:ecu@0.2"],
            "no ECU",
        ),
        (
            [
                "simulate",
                "upshifts-2-5",
                "--no-motor",
                "--duration",
                "1",
                "--fault",
                "stuck:MCU_TorqueCmd.MCU_TorqueCmd_Nm@0.2,value=3",
            ],
            "no ECU",
        ),
        (["report", "--workers", "0"], "--workers 0: must be within 1.."),
        (["report", "--out", "/dev/null/x", "--quick"], "--out /dev/null/x: cannot create"),
    ],
)
def test_nonsense_options_refused(capsys, argv, line):
    code, out, err = _run(capsys, argv)
    assert code == 2
    assert line in _one_line(err), err


# ------------------------------------------------------------------ 3: outputs vs inputs
def test_output_equal_to_another_output_or_an_input(tmp_path, capsys):
    sc = tmp_path / "sc.toml"
    sc.write_bytes(TIP_IN.read_bytes())
    car = _vehicle(tmp_path, "3.45, 2.05, 1.45, 1.08, 0.853")
    same = tmp_path / "same.csv"
    cases = [
        (["--trace", str(same), "--can-log", str(same)], "same file as --trace"),
        (["--trace", str(sc)], "is the input scenario"),
        (["--can-log", str(car.with_suffix(".toml"))], "is the input --vehicle"),
        (["--trace", str(tmp_path / "." / "sc.toml")], "is the input scenario"),
    ]
    for extra, line in cases:
        argv = ["simulate", str(sc), "--vehicle", str(car), "--duration", "0.05", *extra]
        code, out, err = _run(capsys, argv, [sc, car])
        assert code == 2 and line in _one_line(err), (extra, err)
    assert not same.exists() and not partial_path(same).exists()


def test_second_writer_refused_and_stale_partial_protected(tmp_path, capsys):
    trace = tmp_path / "t.csv"
    holder = SafeOutput(trace, "trace")  # another run writing t.csv (holds the lock)
    code, _, err = _run(
        capsys, ["simulate", "upshifts-2-5", "--duration", "0.05", "--trace", str(trace)]
    )
    assert code == 2 and "another process is writing it" in _one_line(err)
    holder.abandon()  # that run dies: its partial file stays, unlocked
    code, _, err = _run(
        capsys, ["simulate", "upshifts-2-5", "--duration", "0.05", "--trace", str(trace)]
    )
    assert code == 2 and "did not end cleanly" in _one_line(err)
    assert partial_path(trace).exists() and not trace.exists()


def test_outputs_in_a_missing_folder_or_onto_a_folder(tmp_path, capsys):
    for extra, line in (
        (["--trace", str(tmp_path / "no" / "t.csv")], "does not exist"),
        (["--trace", str(tmp_path)], "is a folder"),
        (["--can-log", str(tmp_path / "no" / "f.asc")], "does not exist"),
    ):
        code, _, err = _run(capsys, ["simulate", "upshifts-2-5", "--duration", "0.05", *extra])
        assert code == 2 and line in _one_line(err), err


def test_two_reports_into_one_folder(tmp_path, capsys):
    from hil.io.outputs import FolderLock

    runs = tmp_path / "r" / "runs"
    runs.mkdir(parents=True)
    with FolderLock(runs, "--out"):  # another hil report writing there
        code, _, err = _run(capsys, ["report", "--quick", "--out", str(tmp_path / "r")])
    assert code == 2 and "another process is writing it" in _one_line(err)
    assert list(runs.iterdir()) == []


def test_clean_run_renames_outputs_and_leaves_no_partial(tmp_path, capsys):
    trace, log = tmp_path / "t.csv", tmp_path / "f.asc"
    code, out, _ = _run(
        capsys,
        [
            "simulate",
            "upshifts-2-5",
            "--duration",
            "0.5",
            "--trace",
            str(trace),
            "--can-log",
            str(log),
        ],
    )
    assert code == 0
    assert _trace_complete(trace) == 50  # one row per 10 ms
    assert not partial_path(trace).exists() and not partial_path(log).exists()
    frames = list(can.LogReader(str(log)))
    import dbc
    from hil.restbus.plantnode import PLANT_NODES

    plant_ids = dbc.load_contract().frame_ids_owned_by(PLANT_NODES)
    assert frames and {m.is_rx for m in frames} == {True, False}
    assert all(m.is_rx == (m.arbitration_id not in plant_ids) for m in frames)  # 7: Tx/Rx


# ------------------------------------------------------------------ 2: disk full
def test_disk_full_trace_one_line_exit_3_summary_kept(capsys):
    code, out, err = _run(
        capsys, ["simulate", "upshifts-2-5", "--duration", "6", "--trace", "/dev/full"]
    )
    assert code == 3
    line = _one_line(err)
    assert "No space left on device" in line and "kept" in line
    assert "frames: plant sent" in out  # the summary of what ran is printed


def test_disk_full_frame_log_mid_run(tmp_path, capsys, monkeypatch, recwarn):
    log = tmp_path / "f.asc"
    calls = {"n": 0}
    real = can.ASCWriter.on_message_received

    def full_after_200(self, msg):
        calls["n"] += 1
        if calls["n"] > 200:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real(self, msg)

    monkeypatch.setattr(can.ASCWriter, "on_message_received", full_after_200)
    code, out, err = _run(
        capsys, ["simulate", "upshifts-2-5", "--duration", "2", "--can-log", str(log)]
    )
    assert code == 3
    line = _one_line(err)
    assert "No space left on device" in line and str(partial_path(log)) in line
    assert not log.exists() and partial_path(log).exists()  # complete or absent
    assert not [w for w in recwarn if "not properly shut down" in str(w.message)]


def test_trace_cut_back_to_whole_rows_on_write_error(tmp_path):
    path = tmp_path / "t.csv"
    w = TraceWriter(path, columns=("a", "b"), flush_rows=2)
    for k in range(4):
        w.write((float(k), -9.88e-324))  # 7: subnormal noise written as 0
    real = w._fh

    class Failing:
        def __init__(self, fh):
            self._fh = fh

        def write(self, data):
            self._fh.write(data[:5])  # a torn half row, then the disk is full
            raise OSError(errno.ENOSPC, "No space left on device")

        def fileno(self):
            return self._fh.fileno()

        def close(self):
            self._fh.close()

    w._fh = Failing(real)
    w.write((4.0, 1.0))
    with pytest.raises(Exception, match="kept the header and 4 whole rows"):
        w.write((5.0, 1.0))
    assert partial_path(path).read_bytes() == b"a,b\r\n0,0\r\n1,0\r\n2,0\r\n3,0\r\n"
    assert not path.exists()


# ------------------------------------------------------------------ 5: inputs that are not files
@pytest.mark.parametrize(
    ("what", "argv", "line"),
    [
        ("binary scenario", ["simulate", "{bin}"], r"scenario: .*bin\.toml: not a utf-8 text file"),
        ("/dev/zero scenario", ["simulate", "/dev/zero"], r"/dev/zero: not a regular file"),
        (
            "/dev/zero vehicle",
            ["simulate", "upshifts-2-5", "--vehicle", "/dev/zero"],
            "not a regular file",
        ),
        (
            "binary vehicle",
            ["simulate", "upshifts-2-5", "--vehicle", "{bin}"],
            "not a utf-8 text file",
        ),
        ("folder scenario", ["simulate", "{tmp}"], "is a folder"),
        ("binary DBC", ["check-dbc", "{bindbc}"], r"DBC: .*not a (cp1252 )?text file"),
        ("/dev/zero DBC", ["check-dbc", "/dev/zero"], "not a regular file"),
        ("/dev/zero mapping", ["check-dbc", "--map", "/dev/zero"], "not a regular file"),
        (
            "unknown log format",
            ["simulate", "upshifts-2-5", "--can-log", "{tmp}/x.zip"],
            "unknown log format",
        ),
    ],
)
def test_input_files_that_are_not_text(tmp_path, capsys, what, argv, line):
    bin_toml = tmp_path / "bin.toml"
    bin_toml.write_bytes(bytes(range(256)) * 3)
    bin_dbc = tmp_path / "bin.dbc"
    bin_dbc.write_bytes(b'VERSION ""\n\x00\x01\x02\x9d\xff' * 20)
    subst = {"{bin}": str(bin_toml), "{bindbc}": str(bin_dbc), "{tmp}": str(tmp_path)}
    argv = [next((a.replace(k, v) for k, v in subst.items() if k in a), a) for a in argv]
    code, out, err = _run(capsys, argv, [bin_toml, bin_dbc])
    assert code == 2, (what, err)
    assert re.search(line, _one_line(err), re.IGNORECASE), (what, err)
    assert "\\x00" not in err or "bin" not in err  # never the raw bytes of the file


def test_check_dbc_errors_on_stderr(tmp_path, capsys):
    bad = tmp_path / "bad.dbc"
    bad.write_text('VERSION ""\nBO_ 1 X: 8 Y\n SG_ broken\n')
    code, out, err = _run(capsys, ["check-dbc", str(bad)], [bad])
    assert code == 1 and "FAILED" in out  # the report on stdout, its verdict on stderr
    assert "FAILED" in _one_line(err)
    code, out, err = _run(capsys, ["check-dbc", str(tmp_path / "absent.dbc")])
    assert code == 2 and out == "" and "absent.dbc" in _one_line(err)


def test_mf4_without_asammdf(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "asammdf", None)  # `import asammdf` raises ImportError
    log = tmp_path / "x.mf4"
    code, _, err = _run(
        capsys, ["simulate", "upshifts-2-5", "--duration", "0.05", "--can-log", str(log)]
    )
    assert code == 2 and "needs asammdf" in _one_line(err)
    assert not log.exists() and not partial_path(log).exists()


@pytest.mark.parametrize(
    ("env", "canrc", "line"),
    [
        ({"CAN_BITRATE": "abc"}, None, "bit rate 'abc' (environment) is not a whole number"),
        ({}, "garbage without a section\n", "python-can configuration file"),
        ({}, "[default\ninterface = virtual\n", "python-can configuration file"),
        ({}, "[default]\ninterface = virtual\nchannel = q\nbitrate = zz\n", "bit rate 'zz'"),
    ],
)
def test_bus_configuration_errors(tmp_path, capsys, monkeypatch, env, canrc, line):
    for k in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(k, raising=False)
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    if canrc is not None:
        (tmp_path / ".canrc").write_text(canrc)
    argv = ["plant", "--duration", "0.05"] + (["-i", "virtual", "-c", "h"] if env else [])
    code, _, err = _run(capsys, argv)
    assert code == 2 and line in _one_line(err)


# ------------------------------------------------------------------ 7: the text summary
def test_text_summary_shows_faults_trips_and_rejects(capsys):
    argv = ["simulate", "upshifts-2-5", "--duration", "4", "--fault", "crc:MCU_TorqueCmd@1-2"]
    code, out, _ = _run(capsys, argv)
    assert code == 0
    assert "rejected 101 (crc_mismatch 100, counter_jump 1)" in out
    assert "{" not in out
    assert "inverter watchdog tripped 1 time(s), at 1 s" in out
    assert re.search(r"fault crc:MCU_TorqueCmd@1-2: recovered \(detected at 1\.001 s", out)


def test_text_summary_neutral_engagement_is_no_shift(capsys):
    code, out, _ = _run(capsys, ["simulate", "nedc", "--duration", "26"])
    assert code == 0
    assert "gear 1 engaged at" in out and "disengaged to neutral" in out
    assert "nan" not in out and "shift 0->" not in out


# ------------------------------------------------------------------ 4, 5, 7: signals
def _hil(*argv: str, session: bool = False) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(
        [sys.executable, "-m", "hil", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=session,  # its own process group, as a terminal's job
    )


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize("delay_s", [0.3, 0.8])
def test_signal_during_start_up_no_traceback(sig, delay_s):
    proc = _hil("simulate", "nedc", "--duration", "5")
    time.sleep(delay_s)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=120)
    if "Fatal Python error: init_import_site" in err:
        # the interpreter's own start-up (site packages), before any code of ours runs:
        # CPython prints this itself; nothing the bench can catch
        assert proc.returncode != 0
        return
    assert "Traceback" not in err, err
    # the documented code, or (in the first instants of the interpreter, before Python
    # installs its handlers) the signal's own default action; or the short run ended
    assert proc.returncode in (128 + sig, -sig, 0), (proc.returncode, err)


@pytest.mark.parametrize(
    ("argv", "ready"),
    [
        pytest.param(["simulate", "nedc", "--json"], None, marks=pytest.mark.slow),
        (["plant", "-i", "virtual", "-c", "sigterm-h", "--json"], "hil plant: bus"),
    ],
)
def test_sigterm_exit_143_everywhere(tmp_path, argv, ready):
    trace = tmp_path / "t.csv"
    proc = _hil(*argv, "--trace", str(trace))
    try:
        if ready is not None:
            assert ready in proc.stderr.readline()
        else:
            deadline = time.monotonic() + 120
            while not partial_path(trace).exists() or partial_path(trace).stat().st_size < 1000:
                assert proc.poll() is None and time.monotonic() < deadline
                time.sleep(0.1)
        time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 143, err
    assert "Traceback" not in err
    s = json.loads(out)
    assert s["interrupted"] is True and s.get("terminated", True) is True
    # complete (a SIGTERM while the node is still being built stops before the first row)
    assert _trace_complete(trace) >= 0 and not partial_path(trace).exists()


def _children(pid: int) -> set[int]:
    """The worker processes (multiprocessing spawn) whose parent is ``pid``."""
    out = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            cmd = (stat.parent / "cmdline").read_bytes()
        except OSError:
            continue
        if int(fields[1]) == pid and b"spawn_main" in cmd and b"resource_tracker" not in cmd:
            out.add(int(stat.parent.name))
    return out


def _gone(pids: set[int], within_s: float = 30.0) -> bool:
    deadline = time.monotonic() + within_s  # a hang guard, not a timing bound
    while any(Path(f"/proc/{p}").exists() for p in pids):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


@pytest.mark.parametrize(
    ("sig", "to_group"),
    [
        (signal.SIGINT, True),  # Ctrl-C in a terminal: the whole process group
        (signal.SIGINT, False),  # the parent alone (kill -INT)
        pytest.param(signal.SIGTERM, False, marks=pytest.mark.slow),
    ],
)
def test_report_signal_stops_every_worker(tmp_path, sig, to_group):
    proc = _hil("report", "--quick", "--out", str(tmp_path / "r"), "--workers", "2", session=True)
    try:
        assert "runs in 2 worker processes" in proc.stderr.readline()
        deadline = time.monotonic() + 120
        while len(_children(proc.pid)) < 2:
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.1)
        workers = _children(proc.pid)
        t0 = time.monotonic()
        if to_group:
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
        out, err = proc.communicate(timeout=300)  # generous: a loaded machine spawns slowly
        stop_s = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 128 + sig, err
    assert "Traceback" not in err and "stopped by a signal" in err
    assert _gone(workers), "workers left running"
    assert not list((tmp_path / "r" / "runs").glob("*.partial"))
    assert not (tmp_path / "r" / "report.md").exists()
    print(f"report stopped {stop_s:.2f} s after the signal")  # reported, not bounded


@pytest.mark.parametrize("workers", [1, pytest.param(2, marks=pytest.mark.slow)])
def test_report_stop_keeps_finished_runs(tmp_path, workers):
    import threading

    from hil.report.runs import Case, run_cases

    cases = [
        Case("upshifts-2-5", "conventional", duration_s=0.05),
        Case("upshifts-2-5", "mild-hybrid", duration_s=30.0),
    ]
    stop = threading.Event()
    runs = tmp_path / "runs"

    def first_done(name, wall):
        stop.set()

    done = run_cases(cases, "reference", runs, workers=workers, on_done=first_done, stop=stop)
    assert done == ["upshifts-2-5_conventional"]
    assert (runs / "upshifts-2-5_conventional.json").exists()
    assert _trace_complete(runs / "upshifts-2-5_conventional.csv") == 5
    assert not list(runs.glob("upshifts-2-5_mild-hybrid*"))


def test_readme_exit_code_table_matches_the_code():
    from hil.cli._common import EXIT_CODES

    text = (ROOT / "README.md").read_text(encoding="utf-8")
    table = dict(re.findall(r"^\| (\d+) \| (.+) \|$", text, re.MULTILINE))
    assert sorted(int(k) for k in table) == sorted(EXIT_CODES)


_SELF_INTERRUPTING_MODULE = """
import os
import signal


class Field:
    # what a dataclass field does at class creation: a Ctrl-C landing here is wrapped by
    # Python 3.11 into "RuntimeError: Error calling __set_name__"
    def __set_name__(self, owner, name):
        os.kill(os.getpid(), signal.{sig})
        for _ in range(10000):
            pass


class Holder:
    page = Field()


print("imported", flush=True)


def main(argv):
    print("main ran", flush=True)
    return 0
"""

_LAUNCH_IT = """
import json
import signal
import sys

# what this process inherited: a signal blocked or ignored by the parent stays so across
# exec, and a Ctrl-C would then never arrive (once seen in a full tier, not reproduced:
# main ran); the test is about the launcher, so it starts from the signals a terminal gives
held = sorted(int(s) for s in signal.pthread_sigmask(signal.SIG_UNBLOCK, set()))
ignored = signal.getsignal(signal.SIGINT) is signal.SIG_IGN
with open(sys.argv[1], "w") as f:
    json.dump({"blocked": held, "sigint_ignored": ignored}, f)
signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
signal.signal(signal.SIGINT, signal.default_int_handler)

import hil.cli.launch as launch

launch._MAIN_MODULE = "self_interrupting"  # the hil executable, with this module as its main
raise SystemExit(launch.run([]))
"""


@pytest.mark.parametrize(
    ("sig", "code", "line"), [("SIGINT", 130, "interrupted"), ("SIGTERM", 143, "terminated")]
)
def test_a_signal_inside_the_start_up_import_arrives_after_it(tmp_path, sig, code, line):
    # the start-up race of test_signal_during_start_up_no_traceback made deterministic: the
    # hil launcher imports a main module that signals its own process while a class body is
    # being created; the signal is taken after the import, before main runs
    (tmp_path / "self_interrupting.py").write_text(_SELF_INTERRUPTING_MODULE.format(sig=sig))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT)])}
    inherited = tmp_path / "inherited.json"
    done = subprocess.run(
        [sys.executable, "-c", _LAUNCH_IT, str(inherited)],
        check=False,
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert "Traceback" not in done.stderr, done.stderr
    # main never ran (the signals the child inherited, reset before the launcher, say what
    # the test process's state was if this ever fails again)
    assert done.stdout.splitlines() == ["imported"], (done.stdout, inherited.read_text())
    assert done.stderr.strip() == f"hil: {line}"
    assert done.returncode == code


@pytest.mark.parametrize(
    ("raised", "code", "line"),
    [(KeyboardInterrupt, 130, "interrupted"), (Terminated, 143, "terminated")],
)
def test_a_signal_python_wrapped_in_a_subcommand_is_reported_as_the_signal(
    monkeypatch, capsys, raised, code, line
):
    # a subcommand's own later import (signals live) hit by a signal inside a dataclass
    # field: Python 3.11 raises RuntimeError with the signal as its cause
    def subcommand(args):
        try:
            raise raised
        except raised as err:
            raise RuntimeError("Error calling __set_name__ on 'Field' instance") from err

    parser = argparse.ArgumentParser(prog="hil")
    parser.set_defaults(func=subcommand, command="demo")
    monkeypatch.setattr(cli_main, "build_parser", lambda: parser)
    assert cli_main.main([]) == code
    assert capsys.readouterr().err.strip() == f"hil demo: {line}"

    def other(args):  # a RuntimeError no signal caused stays an error with its traceback
        raise RuntimeError("not a signal")

    parser.set_defaults(func=other)
    with pytest.raises(RuntimeError, match="not a signal"):
        cli_main.main([])
