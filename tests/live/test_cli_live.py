"""The live options on the commands: --telemetry on simulate, plant and ecu; --control on
simulate (a bench session); one-line errors for what does not go together; hil monitor."""

from __future__ import annotations

import json
import socket

import pytest

from hil.cli.main import main


@pytest.fixture
def rx():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.5)
    yield s
    s.close()


def _snaps(rx: socket.socket) -> list[dict]:
    out = []
    try:
        while True:
            out.append(json.loads(rx.recv(65536)))
    except TimeoutError:
        return out


def _url(rx: socket.socket) -> str:
    return f"udp://127.0.0.1:{rx.getsockname()[1]}"


def test_simulate_with_telemetry(rx, capsys):
    rc = main(["simulate", "upshifts-2-5", "--duration", "0.5", "--json", "--telemetry", _url(rx)])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    snaps = _snaps(rx)
    assert len(snaps) == 10 and summary["live"]["telemetry"]["sent"] == 10
    assert {s["source"] for s in snaps} == {"loop"}
    assert snaps[-1]["plant"]["state"]["time_s"] == pytest.approx(0.451)


def test_simulate_with_control_is_a_bench_session(rx, tmp_path, capsys):
    rc = main(
        [
            "simulate",
            "upshifts-2-5",
            "--duration",
            "0.3",
            "--json",
            "--telemetry",
            _url(rx),
            "--control",
            "udp://127.0.0.1:0",
            "--evidence",
            str(tmp_path),
            "--fault",
            "crc:MCU_TorqueCmd@0.1-0.2",
        ]
    )
    assert rc == 0
    out = capsys.readouterr()
    summary = json.loads(out.out)
    assert "control on udp://127.0.0.1:" in out.err
    live = summary["live"]
    assert live["stopped_by"] == "end of run" and live["control"]["received"] == 0
    assert live["telemetry"]["sent"] == 6
    assert [e["kind"] for e in summary["bench"]["events"]] == ["inject"]
    assert summary["faults"][0]["kind"] == "crc"
    assert json.loads((tmp_path / "summary.json").read_text())["live"] == live
    assert (tmp_path / "trace.csv").read_text().splitlines()[0].endswith(",event")


@pytest.mark.parametrize(
    ("argv", "why"),
    [
        (["--telemetry", "tcp://127.0.0.1:1"], "expected udp://"),
        (["--telemetry", "udp://127.0.0.1:0"], "give the port"),
        (["--control", "udp://127.0.0.1:0", "--trace", "t.csv"], "--trace"),
        (["--control", "udp://127.0.0.1:0", "--no-motor"], "--no-motor"),
        (["--control", "udp://127.0.0.1:0", "--allow-remote-control"], "loopback only"),
        (["--control", "nowhere"], "Unix socket path"),
        (["--telemetry-rate", "0", "--telemetry", "udp://127.0.0.1:9"], "0.1..1000"),
    ],
)
def test_bad_live_options_are_one_line(argv, why, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "upshifts-2-5", "--duration", "0.1", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and why in err[0] and "Traceback" not in err[0]


@pytest.mark.parametrize(("command", "key"), [("ecu", "ecu"), ("plant", "plant")])
def test_node_processes_publish(command, key, rx, capsys):
    argv = [command, "--duration", "0.3", "--json", "--telemetry", _url(rx)]
    argv += ["-i", "virtual", "-c", f"hil-live-{command}-bus"]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    snaps = _snaps(rx)
    assert snaps and {s["source"] for s in snaps} == {key}
    assert key in snaps[-1] and ({"plant", "ecu"} - {key}).isdisjoint(snaps[-1])
    assert summary["live"]["telemetry"]["sent"] == len(snaps)
    assert snaps[-1]["clock"] == "wall" and snaps[-1]["lateness_ms"]["n"] > 0


def test_monitor_help_lists_the_keys(capsys):
    with pytest.raises(SystemExit):
        main(["monitor", "--help"])
    text = capsys.readouterr().out
    assert "--run SCENARIO" in text and "f fault" in text and "? help" in text


def test_monitor_run_and_control_conflict(capsys):
    assert main(["monitor", "--run", "nedc", "--control", "udp://127.0.0.1:1"]) == 2
    assert "--run starts its own bench" in capsys.readouterr().err


def test_monitor_run_starts_a_bench_and_stops_it(rx):
    """What ``hil monitor --run`` does around the UI: the child bench sends to the monitor's
    port and ends on the stop command (exit 0, its summary says so)."""
    import subprocess

    from hil.cli.monitor import _free_udp_port, _stop_child, bench_command
    from hil.live.address import Address

    telemetry = Address(host="127.0.0.1", port=rx.getsockname()[1])
    control = Address(host="127.0.0.1", port=_free_udp_port())
    cmd = bench_command("upshifts-2-5", telemetry, control, "--duration 600")
    child = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        rx.settimeout(60.0)
        first = json.loads(rx.recv(65536))
        assert first["source"] == "bench" and first["clock"] == "wall"
        rc = _stop_child(child, control)
    finally:
        if child.poll() is None:
            child.kill()
    out = child.stdout.read().decode() if child.stdout else ""
    assert rc == 0
    assert "stopped by control" in out


def test_plant_with_control_takes_a_command_on_the_wall_clock(rx, capsys):
    """``hil plant --control``: the plant node as a bench session on its bus (here a virtual
    channel, no controller on it); a command sent while it runs is acknowledged with the
    tick it took effect and is in the summary's stimulus log."""
    import threading

    from hil.cli.monitor import _free_udp_port

    port = _free_udp_port()
    replies: list[dict] = []

    def poke() -> None:
        rx.settimeout(30.0)
        rx.recv(65536)  # running: its first snapshot
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as c:
            c.settimeout(10.0)
            c.sendto(
                b'{"cmd": "set", "name": "accel_pedal_pct", "value": 30, "id": 9}',
                ("127.0.0.1", port),
            )
            replies.append(json.loads(c.recv(4096)))

    t = threading.Thread(target=poke, daemon=True)
    t.start()
    argv = ["plant", "upshifts-2-5", "--duration", "1.0", "--json", "--telemetry", _url(rx)]
    argv += ["--control", f"udp://127.0.0.1:{port}", "-i", "virtual", "-c", "hil-live-ctl-bus"]
    assert main(argv) == 0
    t.join(10)
    summary = json.loads(capsys.readouterr().out)
    assert replies and replies[0]["ok"] and replies[0]["id"] == 9
    events = summary["bench"]["events"]
    assert [(e["kind"], e["name"], e["tick"]) for e in events] == [
        ("set", "accel_pedal_pct", replies[0]["tick"])
    ]
    assert summary["live"]["control"]["accepted"] == 1
    assert summary["clock"] == "wall"
