"""The control channel: a command takes effect at the next tick, is acknowledged with that
tick and is in the trace and the summary; invalid ones are refused with the bench's reason;
malformed datagrams, strangers and floods are counted and never crash the session."""

from __future__ import annotations

import csv
import json
import socket
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hil
from hil.errors import ConfigError
from hil.live.address import Address
from hil.live.control import MAX_COMMAND_BYTES, ControlServer, parse_command
from hil.live.session import LiveSession


def _server(**kw: Any) -> ControlServer:
    return ControlServer(Address(host="127.0.0.1", port=0), **kw)


class Client:
    def __init__(self, server: ControlServer) -> None:
        self.to = server.bound.sockaddr
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(5.0)

    def send(self, obj: Any) -> None:
        self.sock.sendto(obj if isinstance(obj, bytes) else json.dumps(obj).encode(), self.to)

    def reply(self) -> dict[str, Any]:
        return json.loads(self.sock.recv(65536))

    def close(self) -> None:
        self.sock.close()


def _serve_until(session: LiveSession, n: int) -> None:
    """Serve until the server has seen ``n`` datagrams (loopback delivers at once, but a
    test must not depend on it: poll with a bound)."""
    for _ in range(2000):
        session.serve()
        if session.control.stats.received >= n:
            return
    raise AssertionError(f"only {session.control.stats.received} of {n} datagrams arrived")


def test_command_takes_effect_at_next_tick_in_trace_and_summary(tmp_path):
    server = _server()
    client = Client(server)
    bench = hil.Bench(initial_speed_kmh=20, initial_gear=2, evidence_dir=tmp_path)
    with bench:
        session = LiveSession(bench, control=server)
        bench.run_for(0.1)
        k = bench.loop.k
        client.send({"cmd": "set", "name": "accel_pedal_pct", "value": 55, "id": 1})
        _serve_until(session, 1)
        session.step()
        ack = client.reply()
        client.send({"cmd": "ramp", "name": "road_grade_pct", "to": 4, "over_s": 0.01, "id": 2})
        client.send({"cmd": "inject", "fault": "crc:MCU_TorqueCmd@0-0.05", "id": 3})
        _serve_until(session, 3)
        session.step()
        acks = [client.reply(), client.reply()]
        for _ in range(20):
            session.step()
        pedal = bench.history("accel_pedal_pct")
        grade = bench.history("road_grade_pct")
    client.close()
    session.close()
    assert ack == {
        "ok": True,
        "id": 1,
        "cmd": "set",
        "text": "set accel_pedal_pct=55",
        "tick": k,
        "t_s": pytest.approx((k + 1) * 1e-3),
    }
    assert pedal[k - 1] == 0.0 and pedal[k] == 55.0  # the tick acknowledged is the first
    assert [a["tick"] for a in acks] == [k + 1, k + 1]
    assert grade[k] == 0.0 and grade[k + 1] == pytest.approx(0.4) and grade[k + 10] == 4.0
    with open(tmp_path / "trace.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert rows[k - 1]["event"] == ""
    assert rows[k]["event"] == "set accel_pedal_pct=55"
    assert rows[k + 1]["event"] == (
        "ramp road_grade_pct=4 over 0.01 s; inject crc:MCU_TorqueCmd@0-0.05"
    )
    events = bench.summary["bench"]["events"]
    assert [(e["kind"], e["tick"]) for e in events] == [
        ("set", k),
        ("ramp", k + 1),
        ("inject", k + 1),
    ]
    faults = bench.summary["faults"]
    assert faults and faults[0]["kind"] == "crc"
    assert [e["tick"] for e in session.report()["control"]["log"]] == [k, k + 1, k + 1]


def test_refused_commands_say_why_and_change_nothing():
    server = _server()
    client = Client(server)
    with hil.Bench(clock="wall", speed=1.0) as bench:
        session = LiveSession(bench, control=server)
        for cmd in (
            {"cmd": "set", "name": "acel_pedal_pct", "value": 10, "id": 1},
            {"cmd": "set", "name": "accel_pedal_pct", "value": 400, "id": 2},
            {"cmd": "override", "name": "torque_cmd_nm", "value": 5, "id": 3},
            {"cmd": "release", "name": "vehicle_speed_kmh", "id": 4},
            {"cmd": "inject", "fault": "crc:NoSuchMessage", "id": 5},
            {"cmd": "pause", "id": 6},
            {"cmd": "sett", "name": "accel_pedal_pct", "value": 1, "id": 7},
            {"cmd": "set", "node": "ecu", "name": "accel_pedal_pct", "value": 1},
        ):
            client.send(cmd)
        _serve_until(session, 8)
        replies = [client.reply() for _ in range(8)]
        session.step()
        assert bench.events == []
    client.close()
    session.close()
    why = {r.get("id"): r["error"] for r in replies}
    assert all(not r["ok"] for r in replies)
    assert "did you mean accel_pedal_pct" in why[1]
    assert "outside its range 0..100" in why[2]
    assert "received from the controller" in why[3]
    assert "not overridden" in why[4]
    assert "NoSuchMessage" in why[5]
    assert "only the virtual clock" in why[6]
    assert "did you mean set" in why[7]
    assert "bench side" in why[None]
    assert server.stats.refused == 6 and server.stats.malformed == 2


def test_pause_resume_and_stop():
    server = _server()
    client = Client(server)
    with hil.Bench() as bench:
        session = LiveSession(bench, control=server, paused=True, duration_s=10.0)
        client.send({"cmd": "set", "name": "brake_pedal_pct", "value": 20})
        client.send({"cmd": "resume"})
        client.send({"cmd": "stop"})  # all three are served before the first tick
        session.run()
        t = bench.t_s
    replies = [client.reply() for _ in range(2)]
    client.close()
    session.close()
    assert t == 0.0 and session.stopped_by == "control"
    assert session.report()["control"]["log"] == [
        {"tick": 0, "command": "resume"},
        {"tick": 0, "command": "stop"},
    ]
    assert [r["cmd"] for r in replies] == ["resume", "stop"]
    assert bench.events[0].tick is None  # queued, never applied: the run stopped first


def test_strangers_and_floods_are_counted():
    ticks = iter(range(10**6))
    server = _server(rate_hz=5.0, clock=lambda: next(ticks) * 1e-3)  # 1 ms per datagram
    try:
        assert server.handle(b'{"cmd": "status"}', ("192.0.2.7", 4000)) is None
        assert server.stats.foreign == 1
        got = [server.handle(b'{"cmd": "status"}', ("127.0.0.1", 4000)) for _ in range(20)]
        assert sum(g is not None for g in got) == 5  # the bucket holds 5; 20 ms refill 0.1
        assert server.stats.rate_limited == 15
    finally:
        server.close()
    remote = ControlServer(Address(host="127.0.0.1", port=0), allow_remote=True)
    try:
        assert remote.handle(b'{"cmd": "status"}', ("192.0.2.7", 4000)) is not None
    finally:
        remote.close()


def test_unix_socket_control(tmp_path):
    path = tmp_path / "ctl.sock"
    server = ControlServer(Address(path=str(path)))
    peer = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    peer.bind(str(tmp_path / "me.sock"))
    peer.settimeout(5.0)
    try:
        with hil.Bench() as bench:
            session = LiveSession(bench, control=server)
            peer.sendto(b'{"cmd": "set", "name": "gear_request", "value": 1}', str(path))
            _serve_until(session, 1)
            session.step()
            assert json.loads(peer.recv(4096))["tick"] == 0
        with pytest.raises(ConfigError, match="exists"):
            ControlServer(Address(path=str(path)))
    finally:
        peer.close()
        server.close()
    assert not path.exists()


def test_parse_command_never_evaluates():
    with pytest.raises(ValueError, match="not JSON"):
        parse_command(b"__import__('os').system('true')")
    with pytest.raises(ValueError, match="must be a number"):
        parse_command(b'{"cmd": "set", "name": "soc_pct", "value": "1+1"}')
    with pytest.raises(ValueError, match="bytes, at most"):
        parse_command(b" " * (MAX_COMMAND_BYTES + 1))


_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=20),
    lambda kids: (
        st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=8), kids, max_size=4)
    ),
    max_leaves=12,
)
_names = st.sampled_from(["accel_pedal_pct", "soc_pct", "gear_request", "vehicle_speed_kmh", "x"])
_commands = st.fixed_dictionaries(
    {"cmd": st.sampled_from(["set", "ramp", "override", "release", "inject", "pause", "sett"])},
    optional={
        "name": _names | _json,
        "value": st.floats(allow_nan=True) | st.integers() | _json,
        "to": st.floats(-1e3, 1e3),
        "over_s": st.floats(-1.0, 5.0),
        "fault": st.text(max_size=30) | st.sampled_from(["crc:plant@0-0.01", "drop"]),
        "id": st.integers() | st.booleans(),
        "node": st.sampled_from(["plant", "ecu"]),
    },
)
_datagrams = st.one_of(
    st.binary(max_size=2 * MAX_COMMAND_BYTES),
    _json.map(lambda v: json.dumps(v).encode()),
    _commands.map(lambda v: json.dumps(v).encode()),
)


def test_fuzzed_datagrams_never_crash_the_session_and_are_counted():
    server = _server(rate_hz=1e9)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sender.bind(("127.0.0.1", 0))
    with hil.Bench(initial_speed_kmh=10, initial_gear=1) as bench:
        session = LiveSession(bench, control=server)

        @settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
        @given(st.lists(_datagrams, max_size=12))
        def run(datagrams: list[bytes]) -> None:
            sent = 0
            for d in datagrams:
                try:
                    sender.sendto(d, server.bound.sockaddr)
                    sent += 1
                except OSError:  # larger than a datagram can be: not sent
                    pass
            n0 = server.stats.received
            _serve_until(session, n0 + sent) if sent else None
            k = bench.loop.k
            session.step()
            assert bench.loop.k == k + 1
            s = server.stats
            settled = s.accepted + s.refused + s.malformed + s.foreign + s.rate_limited
            assert s.received == settled + len(session._waiting)

        run()
        assert server.stats.received > 0 and server.stats.malformed > 0
        bench.run_for(0.05)  # still running
    sender.close()
    session.close()
