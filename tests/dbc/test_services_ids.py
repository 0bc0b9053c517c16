"""The service identifiers (XCP, UDS) are distinct and collide with no contract message."""

from __future__ import annotations

import dbc
from dbc.services import SERVICE_IDS


def test_service_ids_are_free_in_the_contract():
    ids = SERVICE_IDS.all()
    assert len(set(ids)) == len(ids)
    assert all(0 <= i <= 0x7FF for i in ids)
    contract = dbc.load_contract()
    used = {m.frame_id for m in contract.database.messages}
    assert not used & set(ids)
