"""Deliberately broken firmwares for the conformance check (tests/test_conformance_broken.py).

    python tests/broken_controllers.py KIND [quadarm-sitl controller options ...]

Each is our controller process (`quadarm-sitl controller`, the same options) with one
rule of SPEC.md broken:

- `counts_resent_poses`: counts every pose sample it receives, a re-sent or duplicated
  one (same time_boot_ms) included, so after a re-send it waits for a PoseCount that never
  comes;
- `recounts_before_answer`: takes a pose datagram for new when its time_boot_ms is past
  the tick it answered last, not past the last sample's, so a re-sent or duplicated pose
  sample of the tick it waits for counts again: its count goes one ahead of PoseCount,
  and it answers only when the re-sends have brought it round (PoseCount is 8 bit);
- `late_tick`: answers tick k with the time_usec and Tick of tick k - 1 (tick 0 with its
  own);
- `no_heartbeat`: never sends HEARTBEAT.
"""

from __future__ import annotations

import sys

from quadarm_iface.joint_bus import JointTorque

import quadarm_sitl.wire.controller_node as controller_node
from quadarm_sitl.cli import build_parser
from quadarm_sitl.commands.flight import cmd_controller
from quadarm_sitl.wire.pose_pairing import PosePairing

ControllerNode = controller_node.ControllerNode


class CountingPosePairing(PosePairing):
    def add(self, m) -> None:
        if int(m.time_boot_ms) <= self.last_stamp_ms:
            if m.get_type() == "LOCAL_POSITION_NED":
                self.count += 1              # the bug: a repeated sample counted again
            return
        super().add(m)


class CountsResentPoses(ControllerNode):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.poses = CountingPosePairing(self.ned)


class RecountingPosePairing(PosePairing):
    def __init__(self, ned, node):
        super().__init__(ned)
        self.node = node

    def add(self, m) -> None:
        self.last_stamp_ms = round(self.node.last_tick * self.node.dt * 1e3)  # the bug
        super().add(m)


class RecountsBeforeAnswer(ControllerNode):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.poses = RecountingPosePairing(self.ned, self)


class LateTick(ControllerNode):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        actuator_controls, encode_torque = self.mav.actuator_controls, self.joints.encode_torque
        dt_us = self.dt_us
        self.mav.actuator_controls = lambda time_usec, *a: actuator_controls(
            max(0, time_usec - dt_us), *a)
        self.joints.encode_torque = lambda t: encode_torque(
            JointTorque(max(0, t.tick - 1), t.joint_torque_nm, t.saturated_mask))

    def _telemetry(self, k: int, pack) -> bytes:
        return super()._telemetry(max(0, k - 1), pack)


def _is_heartbeat(datagram: bytes) -> bool:
    """A MAVLink 2 frame of message id 0 (bytes 7..9, little-endian)."""
    return len(datagram) > 10 and datagram[0] == 0xFD and datagram[7:10] == b"\0\0\0"


class NoHeartbeat(ControllerNode):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        send = self.udp.send
        self.udp.send = lambda d, *a, **kw: None if _is_heartbeat(d) else send(d, *a, **kw)


KINDS = {"counts_resent_poses": CountsResentPoses,
         "recounts_before_answer": RecountsBeforeAnswer, "late_tick": LateTick,
         "no_heartbeat": NoHeartbeat}


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in KINDS:
        print(f"usage: broken_controllers.py {'|'.join(KINDS)} [controller options]",
              file=sys.stderr)
        return 2
    controller_node.ControllerNode = KINDS[argv[0]]    # what cmd_controller builds
    args = build_parser().parse_args(["controller", *argv[1:]])
    return cmd_controller(args)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
