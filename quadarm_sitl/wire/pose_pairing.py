"""The controller's pose from the wire: ATTITUDE and LOCAL_POSITION_NED of one sample
paired by their time_boot_ms (firmware_iface/SPEC.md), converted from NED / FRD to the
world frame and body FLU of the contract once the pair is complete."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from quadarm_iface.ned import NedConversion


class Pose(NamedTuple):
    stamp_s: float
    p_world_m: np.ndarray
    euler_zyx_rad: np.ndarray      # of body FLU in the world frame


@dataclass
class _Halves:
    att: object = None
    pos: object = None


class PosePairing:
    def __init__(self, ned: NedConversion):
        self.ned = ned
        self.latest: Pose | None = None
        self.count = 0                 # complete samples (JointState's PoseCount, mod 256)
        self.arrivals: list[float] = []    # wall times of complete samples
        self.last_stamp_ms = -1
        self._partial: dict[int, _Halves] = {}

    def add(self, m) -> None:
        """An ATTITUDE or LOCAL_POSITION_NED; one of a sample already paired (a re-send)
        is ignored."""
        stamp = int(m.time_boot_ms)
        if stamp <= self.last_stamp_ms:
            return
        part = self._partial.setdefault(stamp, _Halves())
        if m.get_type() == "ATTITUDE":
            part.att = m
        else:
            part.pos = m
        if part.att is None or part.pos is None:
            return
        for older in [s for s in self._partial if s <= stamp]:
            del self._partial[older]       # this one, and halves of samples never completed
        self.last_stamp_ms = stamp
        self.count += 1
        self.arrivals.append(time.perf_counter())
        euler_ned = np.array([part.att.yaw, part.att.pitch, part.att.roll])
        p_ned = np.array([part.pos.x, part.pos.y, part.pos.z])
        self.latest = Pose(stamp * 1e-3, self.ned.position_from_ned(p_ned),
                           self.ned.euler_from_ned(euler_ned))

    @property
    def latest_count(self) -> int | None:
        """The PoseCount (mod 256) a JointState announces when it announces the latest
        sample here (None: no sample yet)."""
        return None if self.latest is None else self.count % 256
