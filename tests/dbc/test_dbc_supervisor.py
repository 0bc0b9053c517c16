"""Timeout supervision with time passed in as data (no clock, no sleeping)."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbc import Accepted, BmsStatus, EmsEngine, Packer, Parser, Supervisor

EMS = EmsEngine(900.0, 20.0, 15.0, False, False)
BMS = BmsStatus(48.0, 10.0, 60.0, 10.0, 10.0)


def test_timeouts_are_k_cycles_from_the_dbc():
    sup = Supervisor("MCU")
    assert sup.messages == (
        "EMS_Engine",
        "TCU_ClutchGear",
        "VCU_Vehicle",
        "INV_Motor",
        "BMS_Status",
    )
    assert sup.timeout_s("EMS_Engine") == pytest.approx(0.030)  # 3 x 10 ms
    assert sup.timeout_s("BMS_Status") == pytest.approx(0.060)  # 3 x 20 ms
    assert Supervisor("MCU", timeout_cycles=5).timeout_s("VCU_Vehicle") == pytest.approx(0.100)
    with pytest.raises(ValueError):
        Supervisor("MCU", timeout_cycles=0)


def test_ages_and_timeouts_from_start_and_from_frames():
    sup = Supervisor("MCU", start_s=1.0)
    assert sup.timed_out(1.0) == set()
    assert sup.ages(1.02)["EMS_Engine"] == pytest.approx(0.02)
    # never received: 10 ms messages time out 30 ms after start, 20 ms ones after 60 ms
    assert sup.timed_out(1.031) == {"EMS_Engine", "TCU_ClutchGear", "INV_Motor"}
    assert sup.timed_out(1.061) == set(sup.messages)
    packer, parser = Packer(None), Parser("MCU")
    sup.observe(parser.parse(packer.pack(EMS, timestamp_s=1.05)), now_s=1.05)
    sup.observe(parser.parse(packer.pack(BMS, timestamp_s=1.05)), now_s=1.05)
    assert sup.last_accepted_s("EMS_Engine") == 1.05
    assert sup.ages(1.07)["EMS_Engine"] == pytest.approx(0.02)
    assert "EMS_Engine" not in sup.timed_out(1.08)  # exactly 3 cycles: not yet
    assert "EMS_Engine" in sup.timed_out(1.0801)
    assert "BMS_Status" not in sup.timed_out(1.10)
    assert "BMS_Status" in sup.timed_out(1.1101)


def test_rejected_frames_do_not_refresh():
    sup = Supervisor("MCU")
    packer, parser = Packer("EMS"), Parser("MCU")
    frame = packer.pack(EMS)
    sup.observe(parser.parse(frame), now_s=0.0)
    repeated = parser.parse(frame)  # same counter -> rejected
    assert not isinstance(repeated, Accepted)
    sup.observe(repeated, now_s=0.025)
    assert "EMS_Engine" in sup.timed_out(0.031)


def test_unsupervised_messages_are_ignored_and_mark_checks_names():
    sup = Supervisor("INV")
    assert sup.messages == ("MCU_TorqueCmd",)
    sup.observe(Parser(None).parse(Packer("EMS").pack(EMS)), now_s=0.0)  # not supervised: no effect
    with pytest.raises(KeyError):
        sup.mark("EMS_Engine", 0.0)
    sup.mark("MCU_TorqueCmd", 0.5)
    assert sup.ages(0.52) == {"MCU_TorqueCmd": pytest.approx(0.02)}
    sup.reset(start_s=2.0)
    assert sup.last_accepted_s("MCU_TorqueCmd") is None and sup.timed_out(2.03) == set()


@settings(max_examples=100, deadline=None)
@given(gaps_ms=st.lists(st.integers(1, 80), min_size=1, max_size=40))
def test_timed_out_iff_gap_exceeds_three_cycles(gaps_ms):
    """Frames of EMS_Engine at integer-ms times; check just before each arrival."""
    sup, packer, parser = Supervisor("MCU"), Packer("EMS"), Parser("MCU", max_delta_counter=2)
    t_ms, last_ms = 0, 0
    for gap in gaps_ms:
        t_ms += gap
        before = (t_ms - 0.5) / 1000.0
        assert ("EMS_Engine" in sup.timed_out(before)) == (t_ms - 0.5 - last_ms > 30)
        parser.reset()  # the counter is not the subject here
        result = parser.parse(packer.pack(EMS, timestamp_s=t_ms / 1000.0))
        assert isinstance(result, Accepted)
        sup.observe(result, now_s=t_ms / 1000.0)
        last_ms = t_ms
        assert sup.ages(t_ms / 1000.0)["EMS_Engine"] == 0.0
