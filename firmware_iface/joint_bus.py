"""Joint-bus codec: the DBC (`joint_bus.dbc`) through cantools, frames as python-can Messages.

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

import can
import cantools
import numpy as np

DBC_PATH = resources.files("quadarm_iface") / "joint_bus.dbc"
TICK_MODULO = 1 << 16
STATE_IDS = (0x110, 0x111, 0x112)
TORQUE_IDS = (0x120, 0x121, 0x122)
Q_RESOLUTION_RAD = 4e-7
TAU_RESOLUTION_NM = 2e-8
_Q_NAMES = (("Q1", "Q2"), ("Q3", "Q4"), ("Q5",))
_TAU_NAMES = (("Tau1", "Tau2"), ("Tau3", "Tau4"), ("Tau5",))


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


class JointBusCodec:
    """Encode and decode joint-bus frames; values outside a signal's range are clipped."""

    def __init__(self):
        self.db = load_dbc()
        self._state = [self.db.get_message_by_frame_id(i) for i in STATE_IDS]
        self._torque = [self.db.get_message_by_frame_id(i) for i in TORQUE_IDS]
        self._by_id = {m.frame_id: m for m in self._state + self._torque}
        self._q_lim = self._limits(self._state[0].get_signal_by_name("Q1"))
        self._tau_lim = self._limits(self._torque[0].get_signal_by_name("Tau1"))

    @staticmethod
    def _limits(sig) -> tuple[float, float]:
        return float(sig.minimum), float(sig.maximum)

    def _frames(self, messages, names, values, head, tail) -> list[can.Message]:
        frames = []
        it = iter(values)
        for msg, group in zip(messages, names):
            fields = dict(head)
            for name in group:
                fields[name] = next(it)
            if msg is messages[-1]:
                fields.update(tail)
            data = msg.encode(fields, scaling=True, padding=True, strict=False)
            frames.append(can.Message(arbitration_id=msg.frame_id, data=data,
                                      is_extended_id=False))
        return frames

    def encode_state(self, s: JointState) -> list[can.Message]:
        q = np.clip(np.asarray(s.q_joint_rad, float), *self._q_lim)
        tail = {"PoseCount": s.pose_count % 256, "JointFresh": int(s.fresh),
                "EndOfRun": int(s.end_of_run)}
        return self._frames(self._state, _Q_NAMES, q.tolist(), {"Tick": s.tick % TICK_MODULO},
                            tail)

    def encode_torque(self, t: JointTorque) -> list[can.Message]:
        lo, hi = self._tau_lim
        mask, clipped = t.saturated_mask, []
        for i, tau in enumerate(float(v) for v in t.joint_torque_nm):
            if not lo <= tau <= hi:                  # out of range, inf or NaN
                mask |= 1 << i                       # bit i: tau(i+1)
            clipped.append(min(max(0.0 if math.isnan(tau) else tau, lo), hi))   # NaN -> 0
        return self._frames(self._torque, _TAU_NAMES, clipped, {"Tick": t.tick % TICK_MODULO},
                            {"Saturated": mask})

    @staticmethod
    def is_state(frame: can.Message) -> bool:
        return frame.arbitration_id in STATE_IDS

    @staticmethod
    def is_torque(frame: can.Message) -> bool:
        return frame.arbitration_id in TORQUE_IDS

    def classify(self, frame: can.Message) -> tuple[str, tuple | None]:
        """("ok", (message name, tick, signals)) for a frame of ours; otherwise
        ("foreign", None) for an id the DBC does not name (an extended id included) and
        ("malformed", None) for one of our ids in the wrong shape: CAN FD, remote, error
        frame, a DLC other than the DBC's, or a signal that decodes to NaN / inf."""
        msg = None if frame.is_extended_id else self._by_id.get(frame.arbitration_id)
        if msg is None:
            return "foreign", None
        if frame.is_fd or frame.is_remote_frame or frame.is_error_frame \
                or frame.dlc != msg.length or len(frame.data) != msg.length:
            return "malformed", None
        signals = msg.decode(bytes(frame.data), scaling=True, decode_choices=False)
        if any(isinstance(v, float) and not math.isfinite(v) for v in signals.values()):
            return "malformed", None
        return "ok", (msg.name, int(signals["Tick"]), signals)

    def decode(self, frame: can.Message) -> tuple[str, int, dict] | None:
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


def drain_bus(bus: can.BusABC, codec: JointBusCodec, assembler: FrameAssembler,
              counts: dict, in_window=None) -> list:
    """Read every waiting frame; return the ticks the assembler completed.

    Frames of our own direction (seen on the shared bus) are skipped. A frame of the other
    direction is counted under one of the accounts of `new_bus_counts()`; only a
    well-formed frame whose Tick passes `in_window(tick16)` (when given) reaches the
    assembler and counts as received.
    """
    own = codec.is_torque if assembler.kind == "state" else codec.is_state
    done = []
    for frame in read_frames(bus, counts):
        if own(frame) and not frame.is_extended_id:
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
