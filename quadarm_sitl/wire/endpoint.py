"""One side of the wire, the scaffolding both processes share: a UDP link to the peer, a
node on the joint bus, the MAVLink and joint-bus codecs, fault injection on everything it
sends, and its accounts. The simulator (wire/simulator.py) and the controller node
(wire/controller_node.py) are endpoints with their own receive logic."""

from __future__ import annotations

import time

from quadarm_iface.joint_bus import JointBusCodec, new_bus_counts
from quadarm_iface.mavlink_wire import MavlinkCodec

from quadarm_sitl.config import RunConfig
from quadarm_sitl.config.wire import WireConfig
from quadarm_sitl.wire.faults import FaultyOutput
from quadarm_sitl.wire.links import UdpLink, open_joint_bus
from quadarm_sitl.wire.pinning import pin_to_cpu
from quadarm_sitl.wire.tick_window import TickWindow

SIM_TO_CONTROLLER, CONTROLLER_TO_SIM = "sim_to_controller", "controller_to_sim"


class Endpoint:
    def __init__(self, cfg: RunConfig, wire: WireConfig, can_interface: str, direction: str,
                 accept: tuple[str, ...]):
        """`direction`: what this side sends (SIM_TO_CONTROLLER or CONTROLLER_TO_SIM);
        `accept`: the MAVLink messages it consumes."""
        self.cfg, self.wire = cfg, wire
        self.dt = cfg.dt_s
        self.dt_us = round(self.dt * 1e6)
        self.window = TickWindow(cfg.conditions.control_rate_hz)   # both sides' (SPEC.md)
        ids = wire.ids
        is_sim = direction == SIM_TO_CONTROLLER
        own = (ids.sim_system, ids.sim_component) if is_sim else \
            (ids.controller_system, ids.controller_component)
        peer = (ids.controller_system, ids.controller_component) if is_sim else \
            (ids.sim_system, ids.sim_component)
        listen, peer_port = ((wire.sim_port, wire.controller_port) if is_sim
                             else (wire.controller_port, wire.sim_port))
        self.outputs: dict[str, FaultyOutput] = {}
        self.udp = UdpLink(wire.host, listen, peer_port,
                           faults=lambda send: self._faulty(f"udp.{direction}", send))
        self.bus = open_joint_bus(wire, can_interface)
        self.frames_heard: list | None = None   # every frame on the bus, when it is logged
        self.can_out = self._faulty(f"can.{direction}", self._put_on_bus)
        self.mav = MavlinkCodec(*own, peer, accept, signing_key=wire.signing_key,
                                link_id=1 if is_sim else 2)
        self.joints = JointBusCodec()
        self.can_counts = new_bus_counts()
        self.cpu = None                # the CPU this process is pinned to (or None)
        self._cpu_clock_from = None    # process_time() when the run's accounts started

    def _faulty(self, stream: str, send) -> FaultyOutput:
        out = FaultyOutput(self.cfg.faults.stream(stream), send, self.cfg.seed, stream,
                           self._note_fault)
        self.outputs[stream] = out
        return out

    def _put_on_bus(self, frame) -> None:
        """A frame onto the bus (after its faults); kept as heard where the node will not
        hear it back."""
        self.bus.send(frame)
        if self.frames_heard is not None and not self.bus.hears_itself:
            self.frames_heard.append(frame)

    def _note_fault(self, stream: str, kind: str) -> None:
        """An injected fault on one of this side's outputs (the simulator logs them)."""

    def pin_cpu(self, role: str) -> None:
        """Pin this process to its CPU of `cpu_affinity` (quadarm_sitl.wire.pinning)."""
        self.cpu = pin_to_cpu(role, self.wire.instance, self.wire.cpu_affinity)

    def transmit(self, datagrams: list[bytes], frames) -> None:
        """Datagrams to the peer, then frames on the bus, each through its faults."""
        for d in datagrams:
            self.udp.send(d)
        for f in frames:
            self.can_out(f)
            self.can_counts["sent"] += 1

    def restart_accounts(self) -> None:
        """The accounts start at tick 0: what went out before (discovery HEARTBEATs) is
        not counted, the MAVLink sequence starts with the first message of the run, and
        so does the process's CPU clock."""
        self.mav.restart_sequence()
        self.udp.reset_sent()
        for out in self.outputs.values():
            out.reset_counts()
        self.start_cpu_clock()

    def start_cpu_clock(self) -> None:
        """`cpu_time_s` counts this process's CPU time from now (its start-up and the
        discovery are not the run's)."""
        self._cpu_clock_from = time.process_time()

    def accounts(self) -> dict:
        return {"mavlink": self.mav.counters.as_dict(), "can": dict(self.can_counts),
                "foreign_datagrams": self.udp.foreign, "datagrams_sent": self.udp.sent,
                "datagram_send_errors": self.udp.send_errors,
                "cpu": self.cpu,
                "cpu_time_s": (None if self._cpu_clock_from is None
                               else time.process_time() - self._cpu_clock_from),
                "faults_injected": {k: o.counts for k, o in self.outputs.items()}}

    def close(self) -> None:
        for out in self.outputs.values():
            out.close()
        self.udp.close()
        self.bus.shutdown()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
