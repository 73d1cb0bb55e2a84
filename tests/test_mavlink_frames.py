"""The wire's MAVLink codec (quadarm_iface.mavlink_frames) against pymavlink: every message
type the wire carries packed byte for byte as pymavlink packs it, parsed into the message
pymavlink's decode makes, and any datagram (mutated, truncated, foreign) counted by
MavlinkCodec exactly as pymavlink's own parser makes it count."""

from __future__ import annotations

import pytest
from hypothesis import given, settings, strategies as st
from pymavlink.dialects.v20 import common as mavlink2

from quadarm_iface import mavlink_frames
from quadarm_iface.mavlink_wire import MavlinkCodec

# what the wire and the ground-station link carry (SPEC.md), and a few with other shapes
WIRE_TYPES = ["HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED", "HIL_ACTUATOR_CONTROLS",
              "DEBUG_FLOAT_ARRAY", "STATUSTEXT", "PARAM_VALUE", "PARAM_REQUEST_LIST",
              "PARAM_REQUEST_READ", "PARAM_SET", "AUTOPILOT_VERSION", "COMMAND_LONG",
              "COMMAND_ACK", "COMMAND_INT", "SYS_STATUS", "GLOBAL_POSITION_INT"]
CLASSES = {name: mavlink2.mavlink_map[getattr(mavlink2, f"MAVLINK_MSG_ID_{name}")]
           for name in WIRE_TYPES}

_INTS = {"uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535),
         "int16_t": (-32768, 32767), "uint32_t": (0, 2**32 - 1), "int32_t": (-2**31, 2**31 - 1),
         "uint64_t": (0, 2**64 - 1), "int64_t": (-2**63, 2**63 - 1)}


def _value(ftype: str, length: int):
    if ftype == "char":
        return st.binary(max_size=length or 1)
    if ftype in ("float", "double"):
        one = st.floats(width=32 if ftype == "float" else 64, allow_nan=False)
    else:
        one = st.integers(*_INTS[ftype.replace("_mavlink_version", "")])
    return st.lists(one, min_size=length, max_size=length) if length else one


def arguments_of(cls):
    """A strategy of constructor arguments of `cls`: any field values of their types."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    return st.tuples(*[_value(t, lengths[n]) for n, t in zip(cls.fieldnames, cls.fieldtypes)])


def message_of(cls):
    return arguments_of(cls).map(lambda args: cls(*args))


def _decoded(m) -> tuple:
    h = m.get_header()
    return (type(m), m.to_dict(), bytes(m.get_msgbuf()), bytes(m.get_payload()), m.get_crc(),
            (h.msgId, h.incompat_flags, h.compat_flags, h.mlen, h.seq, h.srcSystem,
             h.srcComponent), m._signed)


@pytest.mark.parametrize("name", WIRE_TYPES)
@settings(max_examples=120, deadline=None)
@given(data=st.data(), seq=st.integers(0, 255), system=st.integers(1, 255),
       component=st.integers(1, 255))
def test_a_message_packs_and_parses_as_pymavlink(name, data, seq, system, component):
    cls = CLASSES[name]
    args = data.draw(arguments_of(cls))
    mav = mavlink2.MAVLink(None, srcSystem=system, srcComponent=component)
    mav.seq = seq
    packed_by_pymavlink, packed_by_us = cls(*args), cls(*args)
    reference = packed_by_pymavlink.pack(mav)
    assert mavlink_frames.pack_frame(packed_by_us, seq, system, component) == reference
    assert _decoded(packed_by_us) == _decoded(packed_by_pymavlink)     # left as pack leaves it
    rx = mavlink2.MAVLink(None, 1, 1)
    expected = [_decoded(m) for m in rx.parse_buffer(reference)]
    assert [_decoded(m) for m in mavlink_frames.parse_frames(reference)] == expected


def _pair_of_codecs():
    """Two receivers of the same link: ours, and one that leaves every datagram to
    pymavlink."""
    ours = MavlinkCodec(1, 1, (1, 191), ("HIL_ACTUATOR_CONTROLS", "DEBUG_FLOAT_ARRAY"))
    reference = MavlinkCodec(1, 1, (1, 191), ("HIL_ACTUATOR_CONTROLS", "DEBUG_FLOAT_ARRAY"))
    reference._frames_by_struct = False
    return ours, reference


def _frames(draw) -> bytes:
    sender = mavlink2.MAVLink(None, 1, draw(st.sampled_from([191, 191, 7])))
    names = draw(st.lists(st.sampled_from(["HIL_ACTUATOR_CONTROLS", "DEBUG_FLOAT_ARRAY",
                                           "HEARTBEAT", "ATTITUDE"]), min_size=1, max_size=3))
    return b"".join(draw(message_of(CLASSES[n])).pack(sender) for n in names)


@st.composite
def datagrams(draw):
    data = bytearray(_frames(draw))
    how = draw(st.sampled_from(["as is", "flip", "cut", "extend", "junk", "mavlink1"]))
    if how == "flip" and data:
        i = draw(st.integers(0, len(data) - 1))
        data[i] ^= 1 << draw(st.integers(0, 7))
    elif how == "cut":
        data = data[:draw(st.integers(0, len(data)))]
    elif how == "extend":
        data += draw(st.binary(min_size=1, max_size=12))
    elif how == "junk":
        data = bytearray(draw(st.binary(max_size=60)))
    elif how == "mavlink1":
        from pymavlink.dialects.v10 import common as mavlink1
        data = bytearray(mavlink1.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(
            mavlink1.MAVLink(None, 1, 191)))
    return bytes(data)


@settings(max_examples=800, deadline=None)
@given(stream=st.lists(datagrams(), min_size=1, max_size=6))
def test_any_datagram_is_counted_as_pymavlinks_parser_counts_it(stream):
    ours, reference = _pair_of_codecs()
    for datagram in stream:
        got = [_decoded(m) for m in ours.parse(datagram)]
        want = [_decoded(m) for m in reference.parse(datagram)]
        assert got == want
    assert ours.counters.as_dict() == reference.counters.as_dict()


def test_a_signed_link_is_left_to_pymavlink():
    key = bytes(range(32))
    sender = MavlinkCodec(1, 191, (1, 1), (), signing_key=key, link_id=2)
    receiver = MavlinkCodec(1, 1, (1, 191), ("HIL_ACTUATOR_CONTROLS",), signing_key=key)
    data = sender.pack(MavlinkCodec.actuator_controls(4000, [1.0, 2.0, 3.0, 4.0], 100.0))
    assert data[2] & mavlink2.MAVLINK_IFLAG_SIGNED      # signed, by pymavlink
    assert mavlink_frames.parse_frames(data) is None    # never read by the struct codec
    [m] = receiver.parse(data)
    assert m.get_type() == "HIL_ACTUATOR_CONTROLS" and m.get_signed()
