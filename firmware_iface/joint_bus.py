"""Joint-bus codec: the DBC (`joint_bus.dbc`), read by cantools and compiled once into
each message's bit layout (`FrameLayout`); frames as `Frame`s.

SIM -> CTRL: JointStateA/B/C (0x110-0x112) per control tick: q1..q5 (4e-7 rad/bit),
the tick counter, the pose count and flags. CTRL -> SIM: JointTorqueA/B/C (0x120-0x122)
answering a tick: tau1..tau5 (2e-8 N m/bit). Encoders and decoders live side by side;
`FrameAssembler` collects the three frames of one tick.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from importlib import resources
from typing import NamedTuple

import can
import cantools
import numpy as np

DBC_PATH = resources.files("quadarm_iface") / "joint_bus.dbc"
TICK_MODULO = 1 << 16
STATE_IDS = (0x110, 0x111, 0x112)
TORQUE_IDS = (0x120, 0x121, 0x122)
Q_RESOLUTION_RAD = 4e-7
TAU_RESOLUTION_NM = 2e-8
# the signals of each frame in the order the encoders give their values (checked against
# the DBC's own order when the codec is made)
STATE_SIGNALS = (("Tick", "Q1", "Q2"), ("Tick", "Q3", "Q4"),
                 ("Tick", "Q5", "PoseCount", "JointFresh", "EndOfRun"))
TORQUE_SIGNALS = (("Tick", "Tau1", "Tau2"), ("Tick", "Tau3", "Tau4"),
                  ("Tick", "Tau5", "Saturated"))


def load_dbc() -> cantools.database.can.Database:
    with resources.as_file(DBC_PATH) as path:
        return cantools.database.load_file(str(path))


@functools.cache
def torque_range_nm() -> tuple[float, float]:
    """(min, max) of the torque signals Tau1..Tau5, as the DBC states them: what the joint
    bus can carry. The vehicle's joint torque limit is checked against it on load."""
    db = load_dbc()
    ranges = {(float(sig.minimum), float(sig.maximum))
              for frame_id in TORQUE_IDS for sig in db.get_message_by_frame_id(frame_id).signals
              if sig.name.startswith("Tau")}
    if len(ranges) != 1:
        raise ValueError(f"joint_bus.dbc: the Tau signals have different ranges {sorted(ranges)}")
    return ranges.pop()


@dataclass(frozen=True)
class JointState:
    tick: int                  # mod 65536
    q_joint_rad: np.ndarray    # (5)
    pose_count: int            # mod 256
    fresh: bool
    end_of_run: bool


@dataclass(frozen=True)
class JointTorque:
    tick: int
    joint_torque_nm: np.ndarray    # (5)
    saturated_mask: int


class Frame(NamedTuple):
    """A classic CAN frame as the joint bus carries it: the fields of python-can's Message
    that the bus reads (a received `can.Message` serves in its place)."""
    arbitration_id: int
    data: bytes
    is_extended_id: bool = False
    is_remote_frame: bool = False
    is_error_frame: bool = False
    is_fd: bool = False

    @property
    def dlc(self) -> int:
        return len(self.data)

    def message(self) -> can.Message:
        """The frame as python-can's Message (to send it on a python-can bus)."""
        return can.Message(arbitration_id=self.arbitration_id, data=self.data,
                           is_extended_id=self.is_extended_id,
                           is_remote_frame=self.is_remote_frame,
                           is_error_frame=self.is_error_frame, is_fd=self.is_fd)


class FrameLayout:
    """One DBC message compiled once from cantools' reading of it: each signal's bit field
    (start bit, length, sign) and cantools' own conversion object, so that a frame packs
    and unpacks by integer shifts on one int instead of through cantools' layers. The
    bytes are cantools' `encode(..., scaling=True, padding=True, strict=False)` and the
    values its `decode(..., scaling=True, decode_choices=False)` (tests/test_joint_bus_codec.py
    holds both equal over the signals' full ranges). Little-endian integer signals only:
    the joint bus's DBC has no other kind, and any other is refused by name."""

    def __init__(self, msg):
        self.name, self.frame_id, self.length = msg.name, msg.frame_id, msg.length
        if msg.is_multiplexed() or msg.is_container:
            raise ValueError(f"{msg.name}: multiplexed or container messages are not compiled")
        self.names = tuple(sig.name for sig in msg.signals)
        fields, used = [], 0
        for sig in msg.signals:
            if sig.byte_order != "little_endian" or sig.is_float:
                raise ValueError(f"{msg.name}.{sig.name}: only little-endian integer signals "
                                 "are compiled")
            mask = (1 << sig.length) - 1
            fields.append((sig.start, mask, (1 << (sig.length - 1)) if sig.is_signed else 0,
                           sig.conversion))
            used |= mask << sig.start
        self._fields = tuple(fields)
        all_bits = (1 << (8 * msg.length)) - 1
        pattern = int.from_bytes(bytes([msg.unused_bit_pattern]) * msg.length, "little")
        self._padding = all_bits & ~used & pattern

    def encode(self, values) -> bytes:
        """The frame's data from its signals' values, in the DBC's signal order."""
        raw = self._padding
        for (start, mask, sign_bit, conversion), value in zip(self._fields, values):
            r = conversion.numeric_scaled_to_raw(value)
            if not -sign_bit <= r <= (mask if not sign_bit else sign_bit - 1):
                raise ValueError(f"{self.name}: {value!r} does not fit its signal")
            raw |= (r & mask) << start
        return raw.to_bytes(self.length, "little")

    def decode(self, data) -> dict:
        """{signal: value} of a frame's data of the DBC's length."""
        raw = int.from_bytes(data, "little")
        out = {}
        for name, (start, mask, sign_bit, conversion) in zip(self.names, self._fields):
            r = (raw >> start) & mask
            if sign_bit and r & sign_bit:
                r -= mask + 1
            out[name] = conversion.raw_to_scaled(r, False)
        return out


class JointBusCodec:
    """Encode and decode joint-bus frames; values outside a signal's range are clipped."""

    def __init__(self):
        self.db = load_dbc()
        self._state = [FrameLayout(self.db.get_message_by_frame_id(i)) for i in STATE_IDS]
        self._torque = [FrameLayout(self.db.get_message_by_frame_id(i)) for i in TORQUE_IDS]
        self._by_id = {m.frame_id: m for m in self._state + self._torque}
        for layout, names in zip(self._state + self._torque, STATE_SIGNALS + TORQUE_SIGNALS):
            if layout.names != names:
                raise ValueError(f"joint_bus.dbc: {layout.name} has the signals "
                                 f"{layout.names}, the codec encodes {names}")
        self._q_lim = self._limits(self.db.get_message_by_frame_id(STATE_IDS[0]), "Q1")
        self._tau_lim = self._limits(self.db.get_message_by_frame_id(TORQUE_IDS[0]), "Tau1")

    @staticmethod
    def _limits(msg, name: str) -> tuple[float, float]:
        sig = msg.get_signal_by_name(name)
        return float(sig.minimum), float(sig.maximum)

    @staticmethod
    def _frames(layouts, values) -> list[Frame]:
        return [Frame(layout.frame_id, layout.encode(v)) for layout, v in zip(layouts, values)]

    def encode_state(self, s: JointState) -> list[Frame]:
        lo, hi = self._q_lim
        q1, q2, q3, q4, q5 = (min(max(float(v), lo), hi) for v in s.q_joint_rad)
        tick = s.tick % TICK_MODULO
        return self._frames(self._state, (
            (tick, q1, q2), (tick, q3, q4),
            (tick, q5, s.pose_count % 256, int(s.fresh), int(s.end_of_run))))

    def encode_torque(self, t: JointTorque) -> list[Frame]:
        lo, hi = self._tau_lim
        mask, clipped = t.saturated_mask, []
        for i, tau in enumerate(float(v) for v in t.joint_torque_nm):
            if not lo <= tau <= hi:                  # out of range, inf or NaN
                mask |= 1 << i                       # bit i: tau(i+1)
            clipped.append(min(max(0.0 if math.isnan(tau) else tau, lo), hi))   # NaN -> 0
        tau1, tau2, tau3, tau4, tau5 = clipped
        tick = t.tick % TICK_MODULO
        return self._frames(self._torque, ((tick, tau1, tau2), (tick, tau3, tau4),
                                           (tick, tau5, mask)))

    @staticmethod
    def is_state(frame) -> bool:
        return frame.arbitration_id in STATE_IDS

    @staticmethod
    def is_torque(frame) -> bool:
        return frame.arbitration_id in TORQUE_IDS

    def classify(self, frame) -> tuple[str, tuple | None]:
        """("ok", (message name, tick, signals)) for a frame of ours; otherwise
        ("foreign", None) for an id the DBC does not name (an extended id included) and
        ("malformed", None) for one of our ids in the wrong shape: CAN FD, remote, error
        frame, a DLC other than the DBC's. (Its signals are integers: none decodes to NaN.)
        `frame`: a Frame or a python-can Message."""
        layout = None if frame.is_extended_id else self._by_id.get(frame.arbitration_id)
        if layout is None:
            return "foreign", None
        if frame.is_fd or frame.is_remote_frame or frame.is_error_frame \
                or frame.dlc != layout.length or len(frame.data) != layout.length:
            return "malformed", None
        signals = layout.decode(frame.data)
        return "ok", (layout.name, signals["Tick"], signals)

    def decode(self, frame) -> tuple[str, int, dict] | None:
        """(message name, tick, signals) of a well-formed frame of ours; None otherwise."""
        return self.classify(frame)[1]


def ticks_ahead(tick16: int, ref16: int) -> int:
    """How far tick16 lies after ref16 on the 16-bit tick circle: 0 the same tick,
    1..32767 ahead, -32768..-1 behind."""
    d = (tick16 - ref16) % TICK_MODULO
    return d if d < TICK_MODULO // 2 else d - TICK_MODULO


class FrameAssembler:
    """Collects the A, B, C frames of one tick into a JointState or a JointTorque."""

    def __init__(self, kind: str):
        assert kind in ("state", "torque")
        self.kind = kind
        self._names = (("JointStateA", "JointStateB", "JointStateC") if kind == "state"
                       else ("JointTorqueA", "JointTorqueB", "JointTorqueC"))
        self._parts: dict[int, dict[str, dict]] = {}

    def add(self, name: str, tick: int, signals: dict):
        """Add a decoded frame; return the assembled value when its tick is complete."""
        if name not in self._names:
            return None
        parts = self._parts.setdefault(tick, {})
        parts[name] = signals
        if len(parts) < 3:
            if len(self._parts) > 8:   # forget the oldest ticks: they will never complete
                by_age = sorted(self._parts, key=lambda k: (tick - k) % TICK_MODULO)
                for old in by_age[8:]:
                    self._parts.pop(old, None)
            return None
        del self._parts[tick]
        a, b, c = (parts[n] for n in self._names)
        if self.kind == "state":
            q = np.array([a["Q1"], a["Q2"], b["Q3"], b["Q4"], c["Q5"]])
            return JointState(tick, q, int(c["PoseCount"]), bool(c["JointFresh"]),
                              bool(c["EndOfRun"]))
        tau = np.array([a["Tau1"], a["Tau2"], b["Tau3"], b["Tau4"], c["Tau5"]])
        return JointTorque(tick, tau, int(c["Saturated"]))


def read_frames(bus: can.BusABC, counts: dict, limit: int = 1000):
    """Every frame waiting on the bus (at most `limit`). What the interface cannot read as
    a frame (on udp_multicast: a datagram that is not python-can's msgpack) is counted in
    counts["unreadable"] and dropped; the bus goes on."""
    for _ in range(limit):
        try:
            frame = bus.recv(timeout=0)
        except can.CanOperationError:
            counts["unreadable"] += 1
            continue
        if frame is None:
            return
        yield frame


def new_bus_counts() -> dict:
    """The joint-bus accounts of one endpoint (SPEC.md, "Joint bus: what a receiver
    accepts"): frames sent; frames of ours received in the tick window; and, dropped,
    frames of ours in the wrong shape, frames of ids not ours, datagrams that are no
    frame, and frames of ours for a tick outside the window."""
    return {"sent": 0, "received": 0, "malformed": 0, "foreign": 0, "unreadable": 0,
            "out_of_window": 0}


def drain_bus(bus, codec: JointBusCodec, assembler: FrameAssembler, counts: dict,
              in_window=None, heard: list | None = None) -> list:
    """Read every waiting frame of a joint-bus node (its `recv_frames(counts)`); return the
    ticks the assembler completed. With `heard`, every frame read is appended to it as it
    came (for the flight log, which decodes it later).

    Frames of our own direction (seen on the shared bus) are skipped undecoded. A frame of
    the other direction is counted under one of the accounts of `new_bus_counts()`; only a
    well-formed frame whose Tick passes `in_window(tick16)` (when given) reaches the
    assembler and counts as received.
    """
    own = TORQUE_IDS if assembler.kind == "state" else STATE_IDS
    done = []
    frames = bus.recv_frames(counts)
    if heard is not None:
        heard += frames
    for frame in frames:
        if frame.arbitration_id in own and not frame.is_extended_id:
            continue
        kind, decoded = codec.classify(frame)
        if kind != "ok":
            counts[kind] += 1
            continue
        if in_window is not None and not in_window(decoded[1]):
            counts["out_of_window"] += 1
            continue
        counts["received"] += 1
        value = assembler.add(*decoded)
        if value is not None:
            done.append(value)
    return done
