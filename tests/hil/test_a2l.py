"""`hil a2l`: the A2L parses with pya2l (a real A2L parser, ASAP2 1.71 grammar) and says
what the XCP slave serves: every characteristic and measurement at its address with its
type, unit and limits; the XCP on CAN IF_DATA with the contract's identifiers."""

from __future__ import annotations

import struct
from typing import Any

import pytest

pya2l_parser = pytest.importorskip("pya2l.parser")
from google.protobuf.json_format import MessageToDict  # noqa: E402

from dbc.services import SERVICE_IDS  # noqa: E402
from ecu_sim.calibration import CALIBRATION, CalibrationPage  # noqa: E402
from ecu_sim.measurements import MEASUREMENTS  # noqa: E402
from ecu_sim.params import ControllerParams  # noqa: E402
from ecu_sim.xcp import Cmd, EcuMemory, XcpSlave  # noqa: E402
from hil.cli.main import main  # noqa: E402

_CODES = {"FLOAT32_IEEE": "<f", "UBYTE": "<B", "UWORD": "<H", "ULONG": "<I"}


@pytest.fixture(scope="module", params=["plain", "with-a2ml"])
def tree(tmp_path_factory, request):
    pytest.importorskip("pyxcp")
    out = tmp_path_factory.mktemp("a2l") / "mcu.a2l"
    extra = ["--a2ml"] if request.param == "with-a2ml" else []
    assert main(["a2l", "--out", str(out), *extra]) == 0
    text = out.read_text(encoding="ascii")
    assert ("/begin A2ML" in text) == bool(extra)
    with pya2l_parser.A2lParser() as parser:
        t = parser.tree_from_a2l(out.read_bytes())
        errors = [w for w in parser.warnings if "error" in w.lower()]
    assert not errors
    return t


def _module(tree: Any) -> Any:
    assert len(tree.PROJECT.MODULE) == 1
    return tree.PROJECT.MODULE[0]


def test_characteristics_match_the_calibration_page(tree):
    m = _module(tree)
    chars = {c.Name.Value: c for c in m.CHARACTERISTIC}
    assert list(chars) == [p.name for p in CALIBRATION]
    layouts = {r.Name.Value: r for r in m.RECORD_LAYOUT}
    methods = {c.Name.Value: c for c in m.COMPU_METHOD}
    for p in CALIBRATION:
        c = chars[p.name]
        assert c.Address.Value == p.address
        assert (c.LowerLimit.Value, c.UpperLimit.Value) == pytest.approx((p.lower, p.upper))
        assert c.Type == ("VAL_BLK" if p.count > 1 else "VALUE")
        if p.count > 1:
            assert c.MATRIX_DIM.XDim.Value == p.count
        layout = layouts[c.Deposit.Value]
        assert layout.FNC_VALUES.DataType.Value == p.asam_type.name
        assert methods[c.Conversion.Value].Unit.Value == p.unit


def test_measurements_match_the_ram_layout(tree):
    m = _module(tree)
    meas = {x.Name.Value: x for x in m.MEASUREMENT}
    assert list(meas) == [x.name for x in MEASUREMENTS]
    for x in MEASUREMENTS:
        a = meas[x.name]
        assert a.ECU_ADDRESS.Address.Value == x.address
        assert a.DataType.Value == x.asam_type.name
        assert (a.LowerLimit.Value, a.UpperLimit.Value) == pytest.approx((x.lower, x.upper))


def _find(node: Any, name: str) -> list[Any]:
    """Generic IF_DATA blocks called ``name`` (depth first)."""
    found = []
    if isinstance(node, dict):
        if node.get("Name", {}).get("Value") == name:
            found.append(node)
        for v in node.values():
            found += _find(v, name)
    elif isinstance(node, list):
        for v in node:
            found += _find(v, name)
    return found


def _values(block: dict) -> list[Any]:
    out = []
    for e in block.get("Element", []):
        for kind in ("Long", "Identifier", "String", "Float"):
            if kind in e:
                out.append(e[kind].get("Value"))
    return out


def test_if_data_xcp_on_can(tree):
    m = _module(tree)
    xcp = [d for d in m.IF_DATA if d.Name.Value == "XCP"]
    assert len(xcp) == 1
    d = MessageToDict(xcp[0], preserving_proto_field_name=True)
    can = _values(_find(d, "XCP_ON_CAN")[0])
    assert int(can[can.index("CAN_ID_MASTER") + 1]) == SERVICE_IDS.xcp_cro
    assert int(can[can.index("CAN_ID_SLAVE") + 1]) == SERVICE_IDS.xcp_dto
    assert int(can[can.index("BAUDRATE") + 1]) == 500_000
    proto = _values(_find(d, "PROTOCOL_LAYER")[0])
    assert [int(v) for v in proto[8:10]] == [8, 8]  # MAX_CTO, MAX_DTO
    event = _values(_find(d, "EVENT")[0])
    assert event[0] == "controller_step_10ms"


def test_a2l_addresses_read_the_defaults_through_the_slave(tree):
    """A master that knows only the A2L reads every characteristic's default value."""
    s = XcpSlave(EcuMemory(CalibrationPage()))
    s.handle(bytes((Cmd.CONNECT, 0)), 0.0)
    defaults = ControllerParams()
    layouts = {r.Name.Value: r.FNC_VALUES.DataType.Value for r in _module(tree).RECORD_LAYOUT}
    for c in _module(tree).CHARACTERISTIC:
        code = _CODES[layouts[c.Deposit.Value]]
        n = c.MATRIX_DIM.XDim.Value if c.Type == "VAL_BLK" else 1
        values = []
        for k in range(n):
            size = struct.calcsize(code)
            addr = c.Address.Value + k * size
            r = s.handle(bytes((Cmd.SHORT_UPLOAD, size, 0, 0, *struct.pack("<I", addr))), 0.0)
            assert r[0][0] == 0xFF, c.Name.Value
            values.append(struct.unpack(code, r[0][1:])[0])
        expected = getattr(defaults, c.Name.Value)
        expected = expected if isinstance(expected, tuple) else (expected,)
        assert values == pytest.approx([float(v) for v in expected], rel=1e-6), c.Name.Value
