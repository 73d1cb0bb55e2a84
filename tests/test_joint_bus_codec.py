"""The joint bus's compiled codecs against their references, byte for byte and value for
value: the DBC's frame layouts against cantools, the udp_multicast datagrams against
python-can, over the signals' full ranges and over what any sender may put on the group."""

from __future__ import annotations

import math
import can
import msgpack
import numpy as np
import pytest
from can.interfaces.udp_multicast.utils import pack_message, unpack_message
from hypothesis import given, settings, strategies as st

from netns import run_job
from quadarm_iface.can_datagram import pack_frame, unpack_frame
from quadarm_iface.joint_bus import (STATE_IDS, TORQUE_IDS, Frame, FrameLayout, JointBusCodec,
                                     JointState, JointTorque, load_dbc)

DB = load_dbc()
MESSAGES = [DB.get_message_by_frame_id(i) for i in (*STATE_IDS, *TORQUE_IDS)]


def _signal_values(msg):
    """A strategy of {signal: value} over each signal's whole DBC range."""
    return st.fixed_dictionaries({
        sig.name: (st.floats(float(sig.minimum), float(sig.maximum))
                   if sig.scale != 1 else st.integers(int(sig.minimum), int(sig.maximum)))
        for sig in msg.signals})


@pytest.mark.parametrize("msg", MESSAGES, ids=lambda m: m.name)
@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_a_compiled_layout_encodes_and_decodes_as_cantools(msg, data):
    values = data.draw(_signal_values(msg))
    layout = FrameLayout(msg)
    reference = msg.encode(values, scaling=True, padding=True, strict=False)
    ours = layout.encode([values[name] for name in layout.names])
    assert ours == reference
    assert layout.decode(ours) == msg.decode(reference, scaling=True, decode_choices=False)


@pytest.mark.parametrize("msg", MESSAGES, ids=lambda m: m.name)
@settings(max_examples=200, deadline=None)
@given(raw=st.binary(min_size=8, max_size=8))
def test_any_payload_decodes_as_cantools_decodes_it(msg, raw):
    decoded = FrameLayout(msg).decode(raw)
    reference = msg.decode(raw, scaling=True, decode_choices=False)
    assert decoded == reference
    assert [type(v) for v in decoded.values()] == [type(v) for v in reference.values()]


def test_a_value_outside_its_signal_is_refused_as_cantools_refuses_it():
    msg = DB.get_message_by_frame_id(TORQUE_IDS[0])
    with pytest.raises(ValueError, match="JointTorqueA"):
        FrameLayout(msg).encode([0, 1.0, 0.0])        # 1 N m: 5e7 counts of a 24-bit signal
    with pytest.raises(Exception):
        msg.encode({"Tick": 0, "Tau1": 1.0, "Tau2": 0.0}, scaling=True, strict=False)


def test_the_codec_frames_are_the_cantools_frames_of_the_same_values():
    codec = JointBusCodec()
    q = np.array([0.1, -3.4, 1.0, 3.4, -0.2])          # two outside the range: clipped
    frames = codec.encode_state(JointState(70000, q, 300, True, False))
    lo, hi = -3.3554432, 3.3554428
    qc = np.clip(q, lo, hi)
    reference = [
        DB.get_message_by_name("JointStateA").encode(
            {"Tick": 70000 % 65536, "Q1": qc[0], "Q2": qc[1]}, padding=True, strict=False),
        DB.get_message_by_name("JointStateB").encode(
            {"Tick": 70000 % 65536, "Q3": qc[2], "Q4": qc[3]}, padding=True, strict=False),
        DB.get_message_by_name("JointStateC").encode(
            {"Tick": 70000 % 65536, "Q5": qc[4], "PoseCount": 300 % 256, "JointFresh": 1,
             "EndOfRun": 0}, padding=True, strict=False)]
    assert [f.data for f in frames] == reference
    tau = [0.01, math.nan, 1.0, -1.0, 0.0]
    frames = codec.encode_torque(JointTorque(5, tau, 0))
    c = DB.get_message_by_name("JointTorqueC").decode(frames[2].data)
    assert c["Saturated"] == 0b01110                   # NaN, and the two out of range


# -- python-can's udp_multicast datagrams --------------------------------------------------

FRAMES = st.builds(Frame, st.integers(0, 0x7FF), st.binary(max_size=8))


@settings(max_examples=300, deadline=None)
@given(frame=FRAMES)
def test_a_frame_packs_to_python_cans_datagram(frame):
    message = can.Message(arbitration_id=frame.arbitration_id, data=frame.data,
                          is_extended_id=False)
    assert pack_frame(frame) == pack_message(message)


def _fields(m):
    return (m.arbitration_id, bytes(m.data), bool(m.is_extended_id), bool(m.is_remote_frame),
            bool(m.is_error_frame), bool(m.is_fd), m.dlc)


MESSAGE_FIELDS = st.fixed_dictionaries({
    "timestamp": st.one_of(st.floats(allow_nan=True), st.integers(-5, 5)),
    "arbitration_id": st.one_of(st.integers(-2, 0x20000001), st.sampled_from([0x110, 0x120])),
    "is_extended_id": st.one_of(st.booleans(), st.integers(0, 1)),
    "is_remote_frame": st.one_of(st.booleans(), st.just(0)),
    "is_error_frame": st.booleans(),
    "channel": st.one_of(st.none(), st.text(max_size=3), st.integers(0, 3)),
    "dlc": st.one_of(st.integers(-1, 70), st.none()),
    "data": st.binary(max_size=70),
    "is_fd": st.booleans(),
    "bitrate_switch": st.booleans(),
    "error_state_indicator": st.booleans(),
})


@settings(max_examples=600, deadline=None)
@given(fields=MESSAGE_FIELDS, drop=st.sets(st.sampled_from(["dlc", "channel", "is_fd"])),
       extra=st.booleans())
def test_any_datagram_is_read_as_python_can_reads_it(fields, drop, extra):
    fields = {k: v for k, v in fields.items() if k not in drop}
    if extra:
        fields["stranger"] = 1
    datagram = msgpack.packb(fields)
    try:
        reference = _fields(unpack_message(datagram, replace={"timestamp": 0.0}, check=True))
    except Exception:           # noqa: BLE001
        reference = None
    try:
        ours = _fields(unpack_frame(datagram))
    except Exception:           # noqa: BLE001
        ours = None
    assert ours == reference


@settings(max_examples=200, deadline=None)
@given(junk=st.binary(max_size=40))
def test_junk_is_unreadable_where_python_can_finds_it_unreadable(junk):
    def read(f):
        try:
            return _fields(f(junk))
        except Exception:       # noqa: BLE001
            return None
    assert read(unpack_frame) == read(
        lambda d: unpack_message(d, replace={"timestamp": 0.0}, check=True))


@pytest.mark.netns
def test_the_multicast_node_reads_what_python_can_sends_in_a_namespace_of_its_own():
    """Sends on a multicast group only in a private network namespace (tests/netns.py)."""
    out = run_job("python_can_peers")
    assert out["ours_heard"] == out["python_can_sent"]
    assert out["python_can_heard"] == out["ours_sent"]
    assert out["unreadable"] == 1
