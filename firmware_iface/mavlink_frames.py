"""MAVLink 2 frames made and read from pymavlink's own message definitions, at the cost of
their bytes.

pymavlink packs a message in about 9 us and parses one in 15-20 us (its byte-wise buffer,
then a header object, a CRC object and a list per array). The wire carries a handful of
message types each tick, so `pack_frame` and `parse_frames` do the same work in a few
struct calls from each message class's definition: its payload struct (`unpacker`), field
order (`orders`, `lengths`), `crc_extra` and id; the CRC is pymavlink's (fastcrc's
MCRF4XX, as pymavlink uses it). Messages come out as pymavlink's message objects, equal
to what pymavlink's `decode` makes (fields, header, buffer, CRC), so everything that reads
them is unchanged.

Unsigned MAVLink 2 only. A signed link, and any datagram that is not a run of complete,
valid, unsigned MAVLink 2 frames of the dialect, is left to pymavlink itself (the caller's
fallback), so that pymavlink stays the one judge of what is malformed.
tests/test_mavlink_frames.py holds the bytes and the decoded messages equal to pymavlink's.
"""

from __future__ import annotations

import struct

from pymavlink.dialects.v20 import common as mavlink2

_HEADER = struct.Struct("<BBBBBBBHB")     # magic, len, incompat, compat, seq, sys, comp, id
_HEADER_LEN = 10
_CRC_LEN = 2
_MAGIC_V2 = 0xFD


_MCRF4XX = getattr(mavlink2, "mcrf4xx", None)   # the dialect's own CRC: fastcrc's, if there
if _MCRF4XX is not None:
    def _crc(buf: bytes) -> int:
        return _MCRF4XX(buf, 0xFFFF)
else:
    def _crc(buf: bytes) -> int:
        return mavlink2.x25crc(buf).crc


class _Layout:
    """How one message type's fields sit in its payload (pymavlink's definition)."""

    def __init__(self, cls):
        self.cls = cls
        self.id = cls.id
        self.crc_extra = bytes([cls.crc_extra])
        self.struct = cls.unpacker
        self.size = cls.unpacker.size
        native = cls.native_format[1:]         # one type letter per field, in wire order
        self.wire_fields = []                  # (attribute, array length or 0)
        for i, name in enumerate(cls.ordered_fieldnames):
            length = cls.array_lengths[i]
            is_char = native[i] == ord("c")
            self.wire_fields.append((f"_{name}_raw" if is_char and length else name,
                                     0 if is_char else length))
        # where each constructor argument (fieldnames' order) starts in the unpacked
        # tuple and how many values it takes, as pymavlink's decode reads them
        self.ctor_fields = [(sum(cls.lengths[:order]), cls.lengths[order])
                            for order in cls.orders]
        self.has_char = any(letter == ord("c") for letter in native)

    def payload(self, msg) -> bytes:
        values = []
        for name, length in self.wire_fields:
            v = getattr(msg, name)
            if length:
                values += v
            else:
                values.append(v)
        return self.struct.pack(*values)

    def message(self, t: tuple):
        args = [t[at] if length == 1 else list(t[at:at + length])
                for at, length in self.ctor_fields]
        if self.has_char:
            args = [a.rstrip(b"\x00") if isinstance(a, bytes) else a for a in args]
        return self.cls(*args)


_LAYOUTS: dict[int, _Layout] = {}


def layout(cls) -> _Layout:
    found = _LAYOUTS.get(cls.id)
    if found is None:
        found = _LAYOUTS[cls.id] = _Layout(cls)
    return found


def pack_frame(msg, seq: int, system: int, component: int) -> bytes:
    """The unsigned MAVLink 2 frame of `msg` with sequence `seq`: pymavlink's
    `msg.pack(mav)` byte for byte (the payload's trailing zeros trimmed, one byte at
    least), and the message left as that leaves it (its header, buffer, payload, CRC)."""
    lay = layout(type(msg))
    payload = lay.payload(msg)
    trimmed = payload.rstrip(b"\x00") or payload[:1]
    body = _HEADER.pack(_MAGIC_V2, len(trimmed), 0, 0, seq, system, component,
                        lay.id & 0xFFFF, lay.id >> 16) + trimmed
    crc = _crc(body[1:] + lay.crc_extra)
    frame = body + struct.pack("<H", crc)
    _stamp(msg, frame, trimmed, crc, len(trimmed), seq, system, component)
    return frame


def _stamp(m, frame: bytes, payload: bytes, crc: int, mlen: int, seq: int, system: int,
           component: int) -> None:
    """What pymavlink's pack and decode leave on a message: its frame and header."""
    m._signed = False
    m._msgbuf = bytearray(frame)
    m._payload = payload
    m._crc = crc
    m._header = mavlink2.MAVLink_header(type(m).id, 0, 0, mlen, seq, system, component)


def parse_frames(datagram: bytes) -> list | None:
    """The messages of a datagram made only of complete, valid, unsigned MAVLink 2 frames
    of the dialect, as pymavlink's decode makes them; None for anything else (pymavlink
    then reads it)."""
    out = []
    at, end = 0, len(datagram)
    while at < end:
        if end - at < _HEADER_LEN + _CRC_LEN or datagram[at] != _MAGIC_V2:
            return None
        (_magic, mlen, incompat, compat, seq, system, component, id_low,
         id_high) = _HEADER.unpack_from(datagram, at)
        stop = at + _HEADER_LEN + mlen + _CRC_LEN
        msg_id = id_low | (id_high << 16)
        cls = mavlink2.mavlink_map.get(msg_id)
        if incompat or compat or stop > end or cls is None:
            return None
        lay = layout(cls)
        frame = datagram[at:stop]
        crc = frame[-2] | (frame[-1] << 8)
        if crc != _crc(frame[1:-2] + lay.crc_extra):
            return None
        payload = frame[_HEADER_LEN:-2]
        if len(payload) < lay.size:
            payload = payload + bytes(lay.size - len(payload))
        m = lay.message(lay.struct.unpack(payload[:lay.size]))
        _stamp(m, frame, frame[6:-2], crc, mlen, seq, system, component)   # (decode's slice)
        out.append(m)
        at = stop
    return out
