"""The fault layer on bare virtual buses: what each kind does to the frames, on simulated time.

A sender (the ECU side or the plant side) packs frames through a :class:`FaultyBus`; a third
bus on the channel receives what crossed the wire and a contract parser judges it.
"""

from __future__ import annotations

import math
import uuid

import can
import pytest

import dbc
from hil.faults.injector import FaultInjector, FaultSpec
from hil.faults.specs import side_messages

C = dbc.load_contract()
DT = 1e-3
CMD = dbc.TorqueCmd.MESSAGE
STATUS = dbc.McuStatus.MESSAGE
CMD_ID = C.message(CMD).frame_id
FRAME_BITS = dbc.frame_bits_worst_case(8)


class Wire:
    """Plant and ECU buses behind one injector, plus a listener on the same channel."""

    def __init__(self, *specs: FaultSpec, seed: int = 0) -> None:
        ch = f"faults-{uuid.uuid4().hex}"
        self.raw = [
            can.Bus(interface="virtual", channel=ch, preserve_timestamps=True) for _ in range(3)
        ]
        self.inj = FaultInjector(specs, dt_s=DT, seed=seed)
        self.plant, self.ecu = self.inj.wrap(self.raw[0], self.raw[1])
        self.packers = {
            "ecu": dbc.Packer("MCU"),
            "plant": dbc.Packer(("EMS", "TCU", "VCU", "BMS", "INV")),
        }
        self.parser = dbc.Parser(None)
        self.got: list[tuple[float, can.Message]] = []

    def run(self, t_end: float, send) -> None:
        """Tick to ``t_end``: ``send(k, t)`` returns (side, record) pairs to send at tick k."""
        for k in range(int(round(t_end / DT))):
            t = (k + 1) * DT
            self.inj.advance(t)
            for side, rec in send(k + 1, t):
                bus = self.ecu if side == "ecu" else self.plant
                bus.send(self.packers[side].pack(rec, timestamp_s=t))
            while (m := self.raw[2].recv(0.0)) is not None:
                self.got.append((t, m))

    def close(self) -> None:
        for b in self.raw:
            b.shutdown()

    def parsed(self):
        return [(t, m, self.parser.parse(m)) for t, m in self.got]


def torque_every_10ms(torque=lambda t: 10.0):
    def send(k, t):
        return (
            [("ecu", dbc.TorqueCmd(torque_nm=torque(t), enable=True, mode=dbc.McuMode.DAMPING))]
            if k % 10 == 0
            else []
        )

    return send


def vehicle_every_20ms(speed=lambda t: 50.0):
    def send(k, t):
        return (
            [
                (
                    "plant",
                    dbc.VcuVehicle(
                        vehicle_speed_kmh=speed(t),
                        accel_pedal_pct=10.0,
                        brake_pedal_pct=0.0,
                        brake_switch=False,
                        motor_enable=True,
                    ),
                )
            ]
            if k % 20 == 0
            else []
        )

    return send


@pytest.fixture
def wire():
    made: list[Wire] = []

    def make(*specs, seed=0):
        w = Wire(*specs, seed=seed)
        made.append(w)
        return w

    yield make
    for w in made:
        w.close()


def _reasons(w, t0, t1):
    return [
        r.reason.value if isinstance(r, dbc.Rejected) else "ok"
        for t, m, r in w.parsed()
        if t0 <= t < t1 and not m.is_error_frame
    ]


def test_window_is_start_inclusive_end_exclusive(wire):
    w = wire(FaultSpec("crc", CMD, 0.1, 0.15))
    w.run(0.2, torque_every_10ms())
    by_t = {round(t, 3): r for t, m, r in w.parsed()}
    assert isinstance(by_t[0.09], dbc.Accepted)
    assert [by_t[x].reason for x in (0.1, 0.11, 0.12, 0.13, 0.14)] == [
        dbc.RejectReason.CRC_MISMATCH
    ] * 5
    # rejected frames leave the counter state alone: one jump to resynchronise, then fine
    assert by_t[0.15].reason is dbc.RejectReason.COUNTER_JUMP
    assert isinstance(by_t[0.16], dbc.Accepted)
    f = w.inj.report()[0]
    assert (f["first_hit_s"], f["end_s"], f["frames_affected"]) == (0.1, 0.15, 5)


@pytest.mark.parametrize(
    "kind, reason",
    [
        ("crc", "crc_mismatch"),
        ("counter-skip", "counter_jump"),
        ("counter-frozen", "counter_repeated"),
        ("dlc", "wrong_dlc"),
        ("out-of-range", "out_of_range"),
        ("reorder", "counter_jump"),
    ],
)
def test_corruptions_are_what_the_parser_says(wire, kind, reason):
    w = wire(FaultSpec(kind, "ecu", 0.1, 0.2))
    w.run(0.3, torque_every_10ms())
    inside = _reasons(w, 0.1, 0.2)
    if kind == "counter-frozen":  # the first frame carries its own, new counter
        assert inside[0] == "ok"
        inside = inside[1:]
    assert inside and set(inside) == {reason}, inside
    # after the window: at most one counter jump to resynchronise, then accepted
    after = _reasons(w, 0.2, 0.3)
    assert after[-5:] == ["ok"] * 5 and after.count("counter_jump") <= 1


def test_reorder_swaps_pairs(wire):
    w = wire(FaultSpec("reorder", "ecu", 0.1, 0.2))
    w.run(0.25, torque_every_10ms())
    counters = [m.data[1] & 0x0F for _, m in w.got]
    sent = [10, 9, 12, 11, 14, 13, 16, 15, 18, 17]  # frames 9..18 (sent 0.10..0.19) in pairs
    assert counters == [n % 15 for n in [*range(9), *sent, *range(19, 25)]]


def test_stuck_holds_the_value_with_valid_e2e(wire):
    w = wire(FaultSpec("stuck", dbc.VcuVehicle.MESSAGE, 0.1, 0.2))
    w.run(0.3, vehicle_every_20ms(speed=lambda t: 100.0 * t))
    rows = [(round(t, 3), r) for t, m, r in w.parsed()]
    assert all(isinstance(r, dbc.Accepted) for _, r in rows)
    v = {t: r.record.vehicle_speed_kmh for t, r in rows}
    assert v[0.08] == pytest.approx(8.0)
    assert all(v[x] == pytest.approx(10.0) for x in (0.1, 0.12, 0.14, 0.16, 0.18))
    assert v[0.2] == pytest.approx(20.0)


def test_delay_in_order_and_flushed_at_end(wire):
    w = wire(FaultSpec("delay", "ecu", 0.1, 0.3, (("d_s", 0.05),)))
    w.run(0.4, torque_every_10ms())
    seen = [(round(t, 3), m.data[1] & 0x0F) for t, m in w.got]
    times = dict((c, t) for t, c in reversed(seen))
    assert times[9] == 0.15 and times[10] == 0.16  # sent at 0.10 / 0.11, 50 ms later
    counters = [c for _, c in seen]
    assert counters == sorted(counters[:15]) + counters[15:]  # order kept
    # at the end (0.3) the frames still held (sent 0.25..0.29, frames 24..28) come out at
    # once, in order, before the first undelayed one (frame 29)
    assert [c for t, c in seen if t == 0.3] == [n % 15 for n in range(24, 30)]
    assert w.inj.report()[0]["frames_dropped"] == 0 and len(w.got) == 40


def test_drop_is_seeded_and_has_its_rate(wire):
    def lost(seed):
        w = wire(FaultSpec("drop", "ecu", 0.0, None, (("p", 0.3),)), seed=seed)
        w.run(20.0, torque_every_10ms())
        return w.inj.report()[0]["frames_dropped"], [m.data[1] & 0x0F for _, m in w.got]

    a, b, c = lost(1), lost(1), lost(2)
    assert a == b and a != c
    n, p = 2000, 0.3
    assert abs(a[0] - n * p) <= 4 * math.sqrt(n * p * (1 - p))


def test_burst_drops_n_of_each_message(wire):
    w = wire(FaultSpec("burst", "ecu", 0.1, None, (("n", 3),)))

    def send(k, t):
        out = torque_every_10ms()(k, t)
        if k % 20 == 0:
            out.append(
                (
                    "ecu",
                    dbc.McuStatus(
                        fault_word=0,
                        active_fault=dbc.McuFault.NONE,
                        torque_avail_nm=10.0,
                        fill_active=False,
                        anti_jerk_active=False,
                        safe_state=False,
                    ),
                )
            )
        return out

    w.run(0.3, send)
    f = w.inj.report()[0]
    assert f["frames_dropped"] == 6 and f["end_s"] == pytest.approx(0.141)  # 3rd status at 0.14
    ids = [m.arbitration_id for t, m in w.got if 0.1 <= t < 0.13]
    assert ids == []


def test_silent_plant_side_only(wire):
    w = wire(FaultSpec("silent", "plant", 0.1, 0.2))

    def send(k, t):
        return torque_every_10ms()(k, t) + vehicle_every_20ms()(k, t)

    w.run(0.3, send)
    names = [C.message_by_id(m.arbitration_id).name for t, m in w.got if 0.1 <= t < 0.2]
    assert names == [CMD] * 10


def test_error_frames_drive_the_sender_bus_off_and_restart(wire):
    w = wire(FaultSpec("error-frames", "ecu", 0.1, 0.35, (("p", 1.0), ("restart_s", 0.1))))
    w.run(0.5, torque_every_10ms())
    errors = [round(t, 3) for t, m in w.got if m.is_error_frame]
    # 32 destroyed attempts (TEC 8 x 32 = 256) -> bus-off; restart 100 ms later, again
    assert errors == [0.1] * 32 + [0.2] * 32 + [0.3] * 32
    # bus-off outlasts the fault (ends 0.35) until the restart at 0.4: nothing gets through
    data = [round(t, 3) for t, m in w.got if not m.is_error_frame]
    assert data == [round(0.01 * i, 3) for i in (*range(1, 10), *range(40, 51))]
    f = w.inj.report()[0]
    assert f["frames_added"] == 96 and f["frames_dropped"] == 30


def test_rare_error_frames_do_not_bus_off(wire):
    w = wire(FaultSpec("error-frames", "ecu", 0.0, None, (("p", 0.05),)), seed=3)
    w.run(20.0, torque_every_10ms())
    f = w.inj.report()[0]
    data = [m for _, m in w.got if not m.is_error_frame]
    assert len(data) == 2000 and f["frames_dropped"] == 0  # retransmitted, all delivered
    n_err = f["frames_added"]
    expect = 2000 * 0.05 / 0.95
    assert abs(n_err - expect) <= 4 * math.sqrt(expect)


def test_babble_starves_the_bus_then_mailboxes_flush(wire):
    w = wire(FaultSpec("babble", "plant", 0.1, 0.2))
    w.run(0.3, torque_every_10ms())
    flood = [t for t, m in w.got if m.arbitration_id == w.inj.babble_id_default]
    assert w.inj.babble_id_default < min(C.message(n).frame_id for n in C.message_names)
    expected = 0.1 * C.baudrate_bps / FRAME_BITS
    assert abs(len(flood) - expected) <= 1
    cmds = [(round(t, 3), m.data[1] & 0x0F) for t, m in w.got if m.arbitration_id == CMD_ID]
    assert [c for t, c in cmds if 0.1 <= t < 0.2] == []
    # one mailbox: the newest command (sent at 0.19, counter 18 % 15) goes out at the end
    assert (0.2, 18 % 15) in cmds
    f = w.inj.report()[0]
    assert f["frames_dropped"] == 9 and f["frames_added"] == len(flood)


def test_babble_with_room_left_delays_nothing(wire):
    w = wire(FaultSpec("babble", "ecu", 0.1, 0.2, (("load", 0.5),)))
    w.run(0.3, torque_every_10ms())
    cmds = [round(t, 3) for t, m in w.got if m.arbitration_id == CMD_ID]
    assert cmds == [round(0.01 * i, 3) for i in range(1, 31)]


def test_accounting_matches_the_wire(wire):
    specs = [
        FaultSpec(k, s, 0.1 * i, 0.1 * i + 0.08)
        for i, (k, s) in enumerate(
            [
                ("drop", "ecu"),
                ("duplicate", "plant"),
                ("delay", "ecu"),
                ("babble", "plant"),
                ("error-frames", "ecu"),
                ("burst", "plant"),
                ("reorder", "ecu"),
                ("silent", "plant"),
            ],
            start=1,
        )
    ]
    w = wire(*specs)

    def send(k, t):
        return torque_every_10ms()(k, t) + vehicle_every_20ms()(k, t)

    w.run(0.95, send)  # the reorder of the last pair is still held at the end
    rep = w.inj.report()
    sent = sum(w.inj.sent_in.values())
    assert len(w.got) == sum(w.inj.on_bus.values())
    assert len(w.got) == sent - sum(f["frames_dropped"] for f in rep) + sum(
        f["frames_added"] for f in rep
    )


def test_side_messages_come_from_the_contract():
    assert side_messages(C, "ecu") == C.messages_sent_by("MCU")
    assert set(side_messages(C, "plant")) == set(C.message_names) - set(side_messages(C, "ecu"))


def test_overlapping_faults_compose_without_raising(wire):
    """A frame cut short by one fault passes the payload faults that follow unchanged."""
    w = wire(
        FaultSpec("dlc", "ecu", 0.1, 0.2, (("dlc", 2),)),
        FaultSpec("stuck", "ecu", 0.1, 0.2),
        FaultSpec("crc", "ecu", 0.15, 0.2),
        FaultSpec("duplicate", "ecu", 0.1, 0.2),
    )
    w.run(0.3, torque_every_10ms())
    inside = [m for t, m in w.got if 0.1 <= t < 0.2]
    assert len(inside) == 20 and all(m.dlc == 2 for m in inside)
    assert set(_reasons(w, 0.1, 0.2)) == {"wrong_dlc"}


def test_babble_without_an_ecu_node_sends_nothing():
    ch = f"faults-{uuid.uuid4().hex}"
    raw = [can.Bus(interface="virtual", channel=ch, preserve_timestamps=True) for _ in range(2)]
    try:
        inj = FaultInjector([FaultSpec("babble", "ecu", 0.0, 0.1)], dt_s=DT)
        plant, ecu = inj.wrap(raw[0], None)
        assert ecu is None
        for k in range(100):
            inj.advance((k + 1) * DT)
        assert raw[1].recv(0.0) is None and inj.report()[0]["outcome"] == "not_injected"
    finally:
        for b in raw:
            b.shutdown()
