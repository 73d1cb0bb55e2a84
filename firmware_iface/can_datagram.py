"""The joint bus's frames as datagrams on python-can's `udp_multicast` transport.

python-can sends each CAN frame as one UDP datagram holding a msgpack map of the Message's
fields (`can.interfaces.udp_multicast.utils.pack_message`). These functions make and read
those same bytes without a `can.Message` in between: `pack_frame` gives python-can's bytes
for a frame of ours (the Message's defaults: timestamp 0.0, no channel, classic CAN), and
`unpack_frame` reads a datagram of any sender. A datagram in the common shape (the eleven
fields, a classic data frame with an 11-bit id) becomes a `Frame` directly; any other is
handed to python-can's own `unpack_message(..., check=True)`, so that what python-can
rejects is rejected here too, and a frame it accepts comes back as its Message.
tests/test_joint_bus_codec.py holds both byte for byte and value for value against
python-can.
"""

from __future__ import annotations

import msgpack
from can.interfaces.udp_multicast.utils import unpack_message

from quadarm_iface.joint_bus import Frame

_FIELDS = ("timestamp", "arbitration_id", "is_extended_id", "is_remote_frame",
           "is_error_frame", "channel", "dlc", "data", "is_fd", "bitrate_switch",
           "error_state_indicator")
_KEYS = frozenset(_FIELDS)
MAX_STANDARD_ID = 0x7FF
RECEIVED = {"timestamp": 0.0}  # python-can's receiver puts the arrival time in its place


def pack_frame(frame: Frame) -> bytes:
    """python-can's datagram for a classic data frame with an 11-bit id."""
    return msgpack.packb({
        "timestamp": 0.0, "arbitration_id": frame.arbitration_id, "is_extended_id": False,
        "is_remote_frame": False, "is_error_frame": False, "channel": None,
        "dlc": len(frame.data), "data": frame.data, "is_fd": False, "bitrate_switch": False,
        "error_state_indicator": False})


def unpack_frame(datagram: bytes):
    """The frame a datagram holds: a Frame, or python-can's Message for a shape other than
    the common one. Raises (any exception) for a datagram python-can cannot read."""
    try:
        fields = msgpack.unpackb(datagram)
    except Exception:          # noqa: BLE001 - python-can's reader decides and raises
        fields = None
    if type(fields) is dict and fields.keys() == _KEYS:
        frame_id, data = fields["arbitration_id"], fields["data"]
        if (type(frame_id) is int and 0 <= frame_id <= MAX_STANDARD_ID
                and type(data) is bytes and len(data) <= 8 and fields["dlc"] == len(data)
                and type(fields["dlc"]) is int and not (
                    fields["is_extended_id"] or fields["is_remote_frame"]
                    or fields["is_error_frame"] or fields["is_fd"]
                    or fields["bitrate_switch"] or fields["error_state_indicator"])):
            return Frame(frame_id, data)
    return unpack_message(datagram, replace=RECEIVED, check=True)
