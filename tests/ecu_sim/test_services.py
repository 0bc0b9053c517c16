"""The services glue: frames in, frames out; malformed CAN frames never raise."""

from __future__ import annotations

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("isotp")
from dbc.services import SERVICE_IDS
from ecu_sim.calibration import CalibrationPage
from ecu_sim.services import EcuServices, ServicesConfig


def _services() -> EcuServices:
    return EcuServices(CalibrationPage(), ServicesConfig(xcp=True, uds=True))


def _frame(can_id: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=False)


def test_routes_only_its_identifiers():
    s = _services()
    assert s.accepts(_frame(SERVICE_IDS.xcp_cro, b"\xff\x00"))
    assert s.accepts(_frame(SERVICE_IDS.uds_request, b"\x02\x3e\x00"))
    assert not s.accepts(_frame(SERVICE_IDS.xcp_dto, b"\xff"))
    assert not s.accepts(can.Message(arbitration_id=SERVICE_IDS.xcp_cro, is_extended_id=True))
    off = EcuServices(CalibrationPage(), ServicesConfig())
    assert not off.accepts(_frame(SERVICE_IDS.xcp_cro, b"\xff\x00"))


def test_xcp_connect_and_uds_single_frame_exchange():
    s = _services()
    (r,) = s.on_frame(_frame(SERVICE_IDS.xcp_cro, b"\xff\x00"), 0.0)
    assert r.arbitration_id == SERVICE_IDS.xcp_dto and r.data[0] == 0xFF
    (u,) = s.on_frame(_frame(SERVICE_IDS.uds_request, b"\x02\x3e\x00"), 0.0)
    assert u.arbitration_id == SERVICE_IDS.uds_response and bytes(u.data[:3]) == b"\x02\x7e\x00"
    (f,) = s.on_frame(_frame(SERVICE_IDS.uds_functional, b"\x02\x3e\x00"), 0.0)
    assert bytes(f.data[:3]) == b"\x02\x7e\x00"


@settings(max_examples=300, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.sampled_from(
                [SERVICE_IDS.xcp_cro, SERVICE_IDS.uds_request, SERVICE_IDS.uds_functional]
            ),
            st.binary(min_size=0, max_size=8),
        ),
        min_size=1,
        max_size=20,
    )
)
def test_no_frame_sequence_raises(frames):
    s = _services()
    for k, (can_id, data) in enumerate(frames):
        out = s.on_frame(_frame(can_id, data), 0.001 * k)
        assert all(len(m.data) <= 8 for m in out)
        s.poll(0.001 * k)
