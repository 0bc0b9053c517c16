"""`hil replay` (issue 17): timing on the virtual clock, byte-for-byte frames, E2E
regeneration of a cut log against the ECU emulator, loops, bad logs.

One recorded closed-loop run (module fixture, virtual bus and clock) is the log.
"""

from __future__ import annotations

import json
import uuid
from collections import defaultdict

import can
import numpy as np
import pytest

import dbc
from dbc.e2e_profiles import P01_COUNTER_MODULUS, p01_check
from hil.cli.main import main
from hil.env.scenarios import get_scenario
from hil.io.readers import read_frames
from hil.run.closed_loop import RunConfig, run_closed_loop
from plant.vehicle import load_vehicle

CONTRACT = dbc.load_contract()
PLANT_IDS = CONTRACT.frame_ids_owned_by(("EMS", "TCU", "VCU", "BMS", "INV"))
ECU_IDS = CONTRACT.frame_ids_owned_by("MCU")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A 4 s closed-loop run of upshifts-2-5: its frame log and frames (MF4, which keeps
    the run's times; a BLF of a virtual-clock run restarts them at 0)."""
    pytest.importorskip("asammdf")
    d = tmp_path_factory.mktemp("replay")
    path = d / "rec.mf4"
    run_closed_loop(
        RunConfig(
            vehicle=load_vehicle("reference"),
            scenario=get_scenario("upshifts-2-5"),
            duration_s=4.0,
            can_log_path=str(path),
        )
    )
    return path, read_frames(path)


def _receiver():
    channel = f"replay-test-{uuid.uuid4().hex}-bus"
    return channel, can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)


def _drain(bus):
    out = []
    while (m := bus.recv(0.0)) is not None:
        out.append(m)
    return out


def _periods(frames):
    by_id = defaultdict(list)
    for m in frames:
        by_id[m.arbitration_id].append(m.timestamp)
    return {fid: np.diff(np.array(ts)) for fid, ts in by_id.items()}


def _json(capsys, argv, rc=0):
    assert main(argv) == rc
    return json.loads(capsys.readouterr().out)


def test_replay_keeps_the_log_timing_and_bytes(recorded, capsys):
    path, logged = recorded
    channel, rx = _receiver()
    try:
        s = _json(
            capsys,
            ["replay", str(path), "-i", "virtual", "-c", channel, "--virtual-clock", "--json"],
        )
        got = _drain(rx)
    finally:
        rx.shutdown()
    assert s["sent_total"] == len(logged) == len(got)
    for a, b in zip(logged, got):  # byte for byte, in order
        assert (a.arbitration_id, bytes(a.data), a.dlc) == (b.arbitration_id, bytes(b.data), b.dlc)
    want, have = _periods(logged), _periods(got)
    assert set(want) == set(have) == PLANT_IDS | ECU_IDS
    for fid in want:
        assert len(want[fid]) == len(have[fid]) > 50
        assert np.max(np.abs(want[fid] - have[fid])) < 1e-3, hex(fid)
        # the DBC period, to show the comparison is not between two empty things
        period = CONTRACT.cycle_time_s(CONTRACT.message_by_id(fid).name)
        assert np.median(have[fid]) == pytest.approx(period, abs=1e-6)


def test_replay_loop_keeps_every_period_across_the_wrap(recorded, capsys):
    path, logged = recorded
    channel, rx = _receiver()
    argv = ["replay", str(path), "-i", "virtual", "-c", channel, "--virtual-clock"]
    try:
        s = _json(capsys, [*argv, "--loop", "--duration", "10", "--only", "plant", "--json"])
        got = _drain(rx)
    finally:
        rx.shutdown()
    assert s["passes"] == 3 and s["loop_period_s"] == pytest.approx(4.0, abs=1e-9)
    assert set(s["sent"]) == {CONTRACT.message_by_id(i).name for i in PLANT_IDS}
    for fid, p in _periods(got).items():
        period = CONTRACT.cycle_time_s(CONTRACT.message_by_id(fid).name)
        assert np.max(np.abs(p - period)) < 1e-3, (hex(fid), p.min(), p.max())
        assert len(p) >= int(9.9 / period)


def _cut(frames, start_s, length_s):
    """The log without [start, start + length): later frames moved back by `length`."""
    out = []
    for m in frames:
        if m.timestamp < start_s:
            out.append(m)
        elif m.timestamp >= start_s + length_s:
            out.append(
                can.Message(
                    timestamp=m.timestamp - length_s,
                    arbitration_id=m.arbitration_id,
                    is_extended_id=False,
                    data=m.data,
                    dlc=m.dlc,
                )
            )
    return out


def _expected_counter_rejects(frames, ids):
    """Counter supervision (max delta 1) on the logged counters: a jump rejects one frame."""
    last, rejects = {}, 0
    for m in frames:
        if m.arbitration_id not in ids:
            continue
        c = m.data[1] & 0x0F
        prev = last.get(m.arbitration_id)
        if prev is not None and (c - prev) % P01_COUNTER_MODULUS != 1:
            rejects += 1
        last[m.arbitration_id] = c
    return rejects


def test_regenerate_e2e_makes_a_cut_log_valid_for_the_ecu(recorded, tmp_path, capsys):
    _, logged = recorded
    cut = _cut(logged, 1.5, 0.04)  # 4 frames of each 10 ms message, 2 of each 20 ms one
    path = tmp_path / "cut.blf"
    with can.BLFWriter(str(path)) as w:
        for m in cut:
            w.on_message_received(m)
    expected = _expected_counter_rejects(cut, PLANT_IDS)
    assert expected == len(PLANT_IDS)  # one jump per plant message, at the cut
    argv = ["replay", str(path), "--only", "plant", "--with-ecu", "--virtual-clock", "--json"]
    plain = _json(capsys, argv)["ecu"]
    assert plain["rejected"] == {"counter_jump": expected}
    regen = _json(capsys, [*argv, "--regenerate-e2e"])
    assert regen["ecu"]["rejected"] == {}
    n_plant = sum(1 for m in cut if m.arbitration_id in PLANT_IDS)
    assert sum(regen["ecu"]["accepted"].values()) == n_plant
    assert sum(plain["accepted"].values()) == n_plant - expected


def test_regenerated_frames_change_only_counter_and_crc(recorded):
    from hil.run.replay import E2eRegenerator

    _, logged = recorded
    regen = E2eRegenerator(CONTRACT)
    seen = defaultdict(int)
    for m in logged[:500]:
        new = regen(m)
        name = CONTRACT.message_by_id(m.arbitration_id).name
        assert new.data[1] & 0x0F == seen[name] % P01_COUNTER_MODULUS
        seen[name] += 1
        assert bytes(new.data[2:]) == bytes(m.data[2:])
        assert new.data[1] & 0xF0 == m.data[1] & 0xF0
        assert p01_check(bytes(new.data), CONTRACT.e2e_data_id(name))
    assert regen.regenerated == 500


def test_open_loop_replay_reproduces_the_controller(recorded, tmp_path, capsys):
    """The plant side of a recorded run, replayed to the same ECU emulator: it answers
    with the torque commands it sent in the recorded run, frame for frame."""
    path, logged = recorded
    answers = tmp_path / "answers.mf4"
    s = _json(
        capsys,
        [
            "replay",
            str(path),
            "--only",
            "plant",
            "--with-ecu",
            "--virtual-clock",
            "--can-log",
            str(answers),
            "--json",
        ],
    )
    assert s["ecu"]["rejected"] == {}
    cmd_id = CONTRACT.message(dbc.TorqueCmd.MESSAGE).frame_id
    rec = [bytes(m.data) for m in logged if m.arbitration_id == cmd_id]
    rep = [bytes(m.data) for m in read_frames(answers) if m.arbitration_id == cmd_id]
    # the replay gives the ECU one task period after the last frame: one answer more
    assert len(rep) == len(rec) + 1 and len(rec) > 300
    same = sum(a == b for a, b in zip(rec, rep))
    assert same == len(rec)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--only", "NoSuchMessage"], "NoSuchMessage"),
        (["--speed", "2"], "virtual clock has no speed"),
        (["--loop"], "give --duration"),
        (["--with-ecu", "-i", "socketcan"], "virtual interface"),
    ],
)
def test_bad_replay_options_are_one_line(recorded, capsys, argv, needle):
    path, _ = recorded
    assert main(["replay", str(path), "--virtual-clock", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err


@pytest.mark.parametrize("suffix", [".blf", ".log", ".asc", ".mf4"])
def test_corrupt_or_truncated_log_exit_2_before_any_frame(recorded, tmp_path, capsys, suffix):
    _, logged = recorded
    good = tmp_path / f"good{suffix}"
    with can.Logger(str(good)) if suffix != ".mf4" else _mf4(good) as w:
        for m in logged[:300]:
            w.on_message_received(m)
    data = good.read_bytes()
    cut = tmp_path / f"cut{suffix}"
    half = len(data) // 2
    while data[half - 1 : half] == b"\n":
        half += 1
    cut.write_bytes(data[:half])
    channel, rx = _receiver()
    try:
        for bad in (cut, tmp_path / "missing.blf"):
            rc = main(["replay", str(bad), "-i", "virtual", "-c", channel, "--virtual-clock"])
            err = capsys.readouterr().err.strip().splitlines()
            assert rc == 2 and len(err) == 1 and bad.name in err[0], err
        assert _drain(rx) == []  # nothing was sent
    finally:
        rx.shutdown()


def _mf4(path):
    from hil.io.mdf import MdfFrameLog

    pytest.importorskip("asammdf")
    return MdfFrameLog(path)


def test_wall_clock_replay_sends_every_frame(recorded, capsys):
    """The wall-clock path (--speed 40: 4 s of log in 0.1 s); counts only, no timing."""
    path, logged = recorded
    channel, rx = _receiver()
    try:
        argv = ["replay", str(path), "-i", "virtual", "-c", channel, "--speed", "40", "--json"]
        s = _json(capsys, argv)
        got = _drain(rx)
    finally:
        rx.shutdown()
    assert s["clock"] == "wall" and s["timing"]["speed"] == 40.0
    assert s["timing"]["lateness_s"]["n"] == len(logged) == len(got) == s["sent_total"]
    assert [bytes(m.data) for m in got] == [bytes(m.data) for m in logged]
