"""The compiled fast path against the cantools/package reference path, byte for byte.

Every message of the shipped contract, plus a variant of it with Motorola
(big-endian) and multiplexed messages: random records (signed values, raw edge
values, quantisation ties), junk field values, random payloads and frame streams
must give the same bytes, records, errors, reject reasons and counts on both paths.
"""

from __future__ import annotations

import dataclasses
import functools
import pickle
from fractions import Fraction
from pathlib import Path

import can
import numpy as np
import pytest
from cantools.database.can import Message as DbcMessage
from cantools.database.can import Signal as DbcSignal
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dbc import (
    RECORD_TYPES,
    Accepted,
    DataIdMode,
    EmsEngine,
    EncodeError,
    Packer,
    Parser,
    TcuClutchGear,
    load_contract,
    message_codec,
    read_contract,
)
from dbc.codec import MessageCodec
from dbc.e2e_profiles import p01_crc, p01_crc8, p01_crc_states, p01_protect
from dbc.fastpath import _placement_mismatch, bit_field, slots_constructor
from dbc.records import FieldKind, bindings

CONTRACT = load_contract()
MODES = [DataIdMode.BOTH, DataIdMode.ALT, DataIdMode.LOW]
SETTINGS = settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# -- a contract variant with Motorola and multiplexed messages -------------------------------
_VARIANT_EDITS = {
    # INV_Motor: 16-bit signed Motorola fields in bytes 2-3 and 4-5, Intel state, 8-bit Motorola
    " SG_ INV_MotorSpeed_rpm : 16|16@1-": " SG_ INV_MotorSpeed_rpm : 23|16@0-",
    " SG_ INV_MotorTorque_Nm : 32|16@1-": " SG_ INV_MotorTorque_Nm : 39|16@0-",
    " SG_ INV_CmdRejects : 48|8@1+": " SG_ INV_CmdRejects : 55|8@0+",
    # BMS_Status: 12-bit Motorola fields straddling nibbles, one of them signed
    " SG_ BMS_Voltage_V : 16|12@1+": " SG_ BMS_Voltage_V : 23|12@0+",
    " SG_ BMS_Current_A : 28|12@1-": " SG_ BMS_Current_A : 27|12@0-",
    # TCU_ClutchGear: a Motorola nibble next to the Intel counter
    " SG_ TCU_ShiftPhase : 12|4@1+": " SG_ TCU_ShiftPhase : 15|4@0+",
    # VCU_Vehicle: multiplexed on the brake switch
    " SG_ VCU_BrakeSwitch : 48|1@1+": " SG_ VCU_BrakeSwitch M : 48|1@1+",
    " SG_ VCU_MotorEnable : 49|1@1+": " SG_ VCU_MotorEnable m1 : 49|1@1+",
}


@pytest.fixture(scope="module")
def variant(tmp_path_factory: pytest.TempPathFactory):
    text = (Path(__file__).parents[2] / "dbc" / "mhev.dbc").read_text(encoding="utf-8")
    for old, new in _VARIANT_EDITS.items():
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    path = tmp_path_factory.mktemp("dbc") / "variant.dbc"
    path.write_text(text, encoding="utf-8")
    return read_contract(path)


def _codecs(contract) -> dict[str, MessageCodec]:
    return {n: message_codec(contract, n) for n in contract.message_names}


# -- outcomes -------------------------------------------------------------------------------------
def _outcome(fn, *args):
    """Bytes, or the EncodeError's parts (message, signal, reason)."""
    try:
        return ("ok", fn(*args))
    except EncodeError as err:
        return ("error", err.message, err.signal, err.reason)


def _typed(record) -> list[tuple[type, object]]:
    return [
        (type(getattr(record, f.name)), getattr(record, f.name)) for f in dataclasses.fields(record)
    ]


def _same_decode(fast, ref) -> None:
    if isinstance(ref, str):
        assert fast == ref
    else:
        assert type(fast) is type(ref) and _typed(fast) == _typed(ref)


def _same_result(fast, ref) -> None:
    assert type(fast) is type(ref)
    assert fast == ref, (fast, ref)
    if isinstance(ref, Accepted):
        assert _typed(fast.record) == _typed(ref.record)
        assert type(fast.timestamp_s) is type(ref.timestamp_s)


# -- strategies -----------------------------------------------------------------------------------
def _float_values(sc):
    """Physical values in range: free floats, exact raw multiples (edges included) and
    quantisation ties (raw + 1/2), which the two paths must round the same way."""
    raws = st.integers(sc.raw_min, sc.raw_max)
    clip = lambda x: min(max(x, sc.minimum), sc.maximum)  # noqa: E731
    return st.one_of(
        st.floats(sc.minimum, sc.maximum, allow_nan=False),
        raws.map(lambda r: r * sc.factor + sc.offset).map(clip),
        raws.map(lambda r: (r + 0.5) * sc.factor + sc.offset).map(clip),
        st.sampled_from(
            [sc.minimum, sc.maximum, -0.0 if sc.minimum <= 0 <= sc.maximum else sc.minimum]
        ),
    )


def _good_value(sc):
    kind = sc.binding.kind
    if kind is FieldKind.FLOAT:
        return _float_values(sc)
    if kind is FieldKind.BOOL:
        return st.one_of(st.booleans(), st.sampled_from([0, 1]))
    if kind is FieldKind.INT:
        return st.integers(sc.raw_min, sc.raw_max)
    members = [m for m in sc.binding.enum if int(m) in sc.allowed]
    return st.one_of(st.sampled_from(members), st.sampled_from(sorted(sc.allowed)))


_JUNK = st.one_of(
    st.floats(),
    st.integers(-(1 << 20), 1 << 20),
    st.booleans(),
    st.none(),
    st.text(max_size=3),
    st.floats(-1e4, 1e4).map(np.float64),
    st.integers(-300, 300).map(np.int64),
    st.integers(-300, 300).map(lambda i: Fraction(i, 3)),
    st.sampled_from(list(DataIdMode)),
)


def _values(sc, junk: bool):
    return st.one_of(_good_value(sc), _JUNK) if junk else _good_value(sc)


@functools.cache
def _records(codec: MessageCodec, junk: bool = False):
    return st.builds(
        codec.record_type, **{sc.binding.field: _values(sc, junk) for sc in codec.signals}
    )


def _edge_payloads(codec: MessageCodec):
    """Payloads whose bound signals sit at raw edges (min, max, +-1, 0, all ones)."""
    fields = codec._fast.fields if codec._fast is not None else ()

    def build(parts):
        data, picks = parts
        for bf, raw in zip(fields, picks):
            order = "big" if bf.big_endian else "little"
            word = int.from_bytes(data, order) & ~(bf.mask << bf.shift) | bf.place(raw)
            data = word.to_bytes(8, order)
        return data

    def edges(sc, bf):
        lo = -(1 << (bf.length - 1)) if bf.signed else 0
        hi = (1 << (bf.length - 1)) - 1 if bf.signed else bf.mask
        cand = {sc.raw_min, sc.raw_max, sc.raw_min - 1, sc.raw_max + 1, 0, -1, lo, hi}
        return st.sampled_from(sorted(r for r in cand if lo <= r <= hi))

    picks = st.tuples(*[edges(sc, bf) for sc, bf in zip(codec.signals, fields)])
    return st.tuples(st.binary(min_size=8, max_size=8), picks).map(build)


# -- E2E CRC table --------------------------------------------------------------------------------
@settings(max_examples=300, deadline=None)
@given(
    data=st.binary(min_size=8, max_size=8),
    data_id=st.integers(0, 0xFFFF),
    mode=st.sampled_from(MODES),
)
def test_table_crc_matches_the_package(data, data_id, mode):
    states = p01_crc_states(data_id, mode)
    assert states is not None
    assert p01_crc8(data, states[data[1] & 1]) == p01_crc(data, data_id, mode=mode)
    buf = bytearray(data)
    p01_protect(buf, data_id, mode=mode)
    assert p01_crc8(bytearray(data), states[data[1] & 1]) == buf[0]


def test_table_crc_vectors_and_nibble():
    data = bytearray(8)
    data[1] = 1
    assert p01_crc8(data, p01_crc_states(0x123, DataIdMode.BOTH)[1]) == 0x91  # e2e-vectors.md
    assert p01_crc8(data, p01_crc_states(0x123, DataIdMode.ALT)[1]) == 0x02
    assert p01_crc_states(0x123, DataIdMode.NIBBLE) is None  # rewrites byte 1: package only
    with pytest.raises(ValueError):
        p01_crc_states(0x10000, DataIdMode.BOTH)


# -- layouts --------------------------------------------------------------------------------------
def test_every_shipped_message_is_compiled():
    reasons = {n: c._fallback_reason for n, c in _codecs(CONTRACT).items()}
    assert reasons == dict.fromkeys(CONTRACT.message_names)


def test_variant_compiles_motorola_and_falls_back_on_multiplexing(variant):
    codecs = _codecs(variant)
    assert (
        "multiplexed" in codecs["VCU_Vehicle"]._fallback_reason
        and codecs["VCU_Vehicle"]._fast is None
    )
    for name in ("INV_Motor", "BMS_Status", "TCU_ClutchGear"):
        assert codecs[name]._fallback_reason is None
        assert any(bf.big_endian for bf in codecs[name]._fast.fields)


@st.composite
def _single_signal(draw):
    length = draw(st.integers(1, 64))
    signed = draw(st.booleans())
    if draw(st.booleans()):
        msb = draw(st.integers(0, 64 - length))  # MSB-first index of the MSB
        sig = DbcSignal("S", 8 * (msb // 8) + 7 - msb % 8, length, "big_endian", signed)
    else:
        sig = DbcSignal("S", draw(st.integers(0, 64 - length)), length, "little_endian", signed)
    return DbcMessage(0x1, "M", 8, [sig])


@settings(max_examples=300, deadline=None)
@given(msg=_single_signal(), payload=st.binary(min_size=8, max_size=8))
def test_bit_positions_match_cantools_for_any_layout(msg, payload):
    sig = msg.signals[0]
    bf = bit_field(sig)
    assert _placement_mismatch(msg, [bf]) is None
    word = int.from_bytes(payload, "big" if bf.big_endian else "little")
    bits = word >> bf.shift & bf.mask
    raw = bits - (1 << bf.length) if bf.signed and bits >> (bf.length - 1) else bits
    assert msg.decode(payload, scaling=False)["S"] == raw


# -- encode ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", CONTRACT.message_names)
@pytest.mark.parametrize("which", ["shipped", "variant"])
def test_encode_matches_cantools_on_random_records(name, which, variant):
    codec = message_codec(CONTRACT if which == "shipped" else variant, name)

    @SETTINGS
    @given(
        record=_records(codec), counter=st.integers(0, 14), mode=st.sampled_from(list(DataIdMode))
    )
    def check(record, counter, mode):
        fast = _outcome(codec.encode, record, counter, mode)
        assert fast == _outcome(codec._encode_reference, record, counter, mode)
        if codec._fast is not None:
            assert fast[0] == "ok", fast

    check()


@pytest.mark.parametrize("name", CONTRACT.message_names)
@pytest.mark.parametrize("which", ["shipped", "variant"])
def test_encode_errors_match_cantools_on_junk(name, which, variant):
    codec = message_codec(CONTRACT if which == "shipped" else variant, name)

    counters = st.one_of(st.integers(-2, 16), st.just(True), st.just(1.0))

    @SETTINGS
    @given(record=_records(codec, junk=True), counter=counters)
    def check(record, counter):
        assert _outcome(codec.encode, record, counter) == _outcome(
            codec._encode_reference, record, counter, DataIdMode.BOTH
        )

    check()


def test_encode_of_wrong_record_type_matches():
    codec = message_codec(CONTRACT, "EMS_Engine")
    other = TcuClutchGear(0, 0.0, 1, 1, False, 0)
    assert _outcome(codec.encode, other, 0) == _outcome(
        codec._encode_reference, other, 0, DataIdMode.BOTH
    )
    assert _outcome(codec.encode, other, 0)[0] == "error"


# -- decode ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", CONTRACT.message_names)
@pytest.mark.parametrize("which", ["shipped", "variant"])
def test_decode_matches_cantools_on_random_and_edge_payloads(name, which, variant):
    codec = message_codec(CONTRACT if which == "shipped" else variant, name)
    payloads = st.one_of(st.binary(min_size=8, max_size=8), _edge_payloads(codec))

    @SETTINGS
    @given(data=payloads, as_bytearray=st.booleans())
    def check(data, as_bytearray):
        try:
            ref = codec._decode_reference(data)
        except Exception as err:
            with pytest.raises(type(err)):
                codec.decode(bytearray(data) if as_bytearray else data)
            return
        _same_decode(codec.decode(bytearray(data) if as_bytearray else data), ref)

    check()


def test_decoded_records_are_ordinary_frozen_records():
    record = EmsEngine(850.25, -12.3, 10.0, True, False)
    codec = message_codec(CONTRACT, "EMS_Engine")
    got = codec.decode(codec.encode(record, 3))
    assert type(got) is EmsEngine and got == record and hash(got) == hash(record)
    assert repr(got) == repr(record) and pickle.loads(pickle.dumps(got)) == got
    with pytest.raises(dataclasses.FrozenInstanceError):
        got.fuel_cut = True  # type: ignore[misc]
    assert dataclasses.replace(got, fuel_cut=True).fuel_cut is True


def test_slots_constructor_matches_init_and_refuses_post_init():
    build = slots_constructor(Accepted)
    record = EmsEngine(0.0, 0.0, 0.0, False, False)
    fast, ref = build(record, "EMS_Engine", 3, 1.5, 0), Accepted(record, "EMS_Engine", 3, 1.5, 0)
    assert fast == ref and repr(fast) == repr(ref)
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.counter = 4  # type: ignore[misc]

    @dataclasses.dataclass(frozen=True, slots=True)
    class Checked:
        x: int

        def __post_init__(self) -> None:
            if self.x < 0:
                raise ValueError

    assert slots_constructor(Checked) is Checked


# -- Packer and Parser end to end -----------------------------------------------------------------
def _reference(obj):
    obj._use_reference_path()
    return obj


def _frame_fields(frame: can.Message):
    return (
        frame.timestamp,
        frame.arbitration_id,
        frame.is_extended_id,
        frame.is_remote_frame,
        frame.is_error_frame,
        frame.is_fd,
        frame.dlc,
        type(frame.data),
        bytes(frame.data),
    )


@pytest.mark.parametrize("which", ["shipped", "variant"])
@pytest.mark.parametrize("mode", MODES, ids=[m.name for m in MODES])
def test_packer_matches_reference(which, mode, variant):
    contract = CONTRACT if which == "shipped" else variant
    codecs = _codecs(contract)
    records = st.one_of([_records(c, junk=True) for c in codecs.values()])

    @settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(batch=st.lists(st.tuples(records, st.one_of(st.none(), st.floats(0, 1e6))), max_size=30))
    def check(batch):
        fast = Packer(None, contract=contract, mode=mode)
        ref = _reference(Packer(None, contract=contract, mode=mode))
        for record, ts in batch:
            a, b = _outcome(fast.pack, record, ts), _outcome(ref.pack, record, ts)
            if a[0] == "ok" and b[0] == "ok":
                assert _frame_fields(a[1]) == _frame_fields(b[1])
            else:
                assert a == b
        assert [fast.next_counter(n) for n in fast.messages] == [
            ref.next_counter(n) for n in ref.messages
        ]

    check()


@st.composite
def _streams(draw, contract, mode):
    """Frame streams that reach every check: good frames with gaps and repeats,
    corrupted or re-protected payloads, random payloads, and malformed frames."""
    codecs = _codecs(contract)
    packer = Packer(None, contract=contract, mode=mode)
    frames = []
    for _ in range(draw(st.integers(1, 30))):
        codec = draw(st.sampled_from(list(codecs.values())))
        branch = draw(
            st.sampled_from(["good"] * 4 + ["skip", "corrupt", "repeat", "random", "odd"])
        )
        ts = draw(st.one_of(st.floats(0, 1e6), st.integers(0, 10)))
        if branch == "repeat" and frames:
            frames.append(frames[-1])
            continue
        if branch in ("good", "skip", "corrupt", "repeat"):
            try:
                for _ in range(draw(st.integers(1, 3)) if branch == "skip" else 0):
                    packer.pack(draw(_records(codec)))  # lost frames
                frame = packer.pack(draw(_records(codec)), ts)
            except EncodeError:  # the multiplexed variant message cannot be built
                continue
            data = bytearray(frame.data)
            if branch == "corrupt":
                if draw(st.booleans()):
                    data[draw(st.integers(0, 7))] ^= draw(st.integers(1, 255))
                else:
                    data[1] |= 0x0F  # counter 15
                if draw(st.booleans()):
                    p01_protect(data, codec.data_id, mode=mode)
        else:
            data = bytearray(draw(st.binary(min_size=8, max_size=8)))
            if draw(st.integers(0, 3)):
                p01_protect(data, codec.data_id, mode=mode)
        odd = branch == "odd"
        fid = draw(st.sampled_from([codec.frame_id, 0x7FF, 0x123])) if odd else codec.frame_id
        if odd and draw(st.booleans()):
            data = data[: draw(st.integers(0, 8))]
        frame = can.Message(
            timestamp=ts,
            arbitration_id=fid,
            data=data,
            is_extended_id=odd and draw(st.booleans()),
            is_fd=odd and draw(st.booleans()),
            is_remote_frame=odd and draw(st.booleans()),
            is_error_frame=odd and draw(st.booleans()),
        )
        if draw(st.integers(0, 9)) == 0:
            frame.data = bytes(frame.data)  # not a bytearray: the step-by-step path
        frames.append(frame)
    return frames


@pytest.mark.parametrize("which", ["shipped", "variant"])
@pytest.mark.parametrize(
    "mode, max_delta",
    [
        (DataIdMode.BOTH, 1),
        (DataIdMode.BOTH, 2),
        (DataIdMode.ALT, 1),
        (DataIdMode.LOW, 2),
        (DataIdMode.NIBBLE, 1),
    ],
    ids=["BOTH-1", "BOTH-2", "ALT-1", "LOW-2", "NIBBLE-1"],
)
def test_parser_matches_reference_on_frame_streams(which, mode, max_delta, variant):
    contract = CONTRACT if which == "shipped" else variant
    tx_mode = DataIdMode.BOTH if mode is DataIdMode.NIBBLE else mode

    @settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(frames=_streams(contract, tx_mode))
    def check(frames):
        fast = Parser(None, contract=contract, mode=mode, max_delta_counter=max_delta)
        ref = _reference(Parser(None, contract=contract, mode=mode, max_delta_counter=max_delta))
        for frame in frames:
            _same_result(fast.parse(frame), ref.parse(frame))
        assert fast.stats == ref.stats

    check()


def test_parser_inline_path_handles_the_common_frames():
    # the round trip a tick does: every shipped message, consecutive counters
    packer, parser = Packer(None), Parser(None)
    assert set(parser._fast) == set(parser.frame_ids)
    codecs = _codecs(CONTRACT)
    for k in range(20):
        for name, cls in RECORD_TYPES.items():
            record = codecs[name].decode(codecs[name].encode(_zero_record(cls), 0))
            result = parser.parse(packer.pack(record, timestamp_s=k * 1e-3))
            assert (
                isinstance(result, Accepted) and result.record == record and result.lost_frames == 0
            )
    assert (
        parser.stats.total_accepted == 20 * len(RECORD_TYPES) and parser.stats.total_rejected == 0
    )


def _zero_record(cls):
    values = {}
    for b in bindings(cls):
        if b.kind is FieldKind.FLOAT:
            values[b.field] = 0.0
        elif b.kind is FieldKind.BOOL:
            values[b.field] = False
        elif b.kind is FieldKind.INT:
            values[b.field] = 0
        else:
            values[b.field] = next(iter(b.enum))
    return cls(**values)
