"""The two links of the wire, each behind a small interface chosen by configuration.

- `UdpLink`: MAVLink 2 datagrams on a UDP socket bound to 127.0.0.1 (by default), with a
  fixed peer;
- `GroundStationLink`: the simulator's datagram socket of its own to a ground station (UDP
  to `gcs_port`, or the socketpair end `run --gcs` relays out of the namespace);
- `open_joint_bus`: a node on the CAN joint bus (`udp_multicast` on a group, in
  python-can's datagrams; `socketcan` on vcanN or `virtual` in one process, through
  python-can).
"""

from __future__ import annotations

import os
import socket
import struct

import can

from quadarm_iface.can_datagram import pack_frame, unpack_frame
from quadarm_iface.joint_bus import read_frames

from quadarm_sim.tomlcheck import ConfigError

from quadarm_sitl.config.wire import WireConfig


def vcan_available(channel: str) -> bool:
    return os.path.exists(f"/sys/class/net/{channel}")


def resolve_can_interface(wire: WireConfig) -> str:
    if wire.can_interface != "auto":
        return wire.can_interface
    return "socketcan" if vcan_available(wire.can_channel) else "udp_multicast"


MAX_DATAGRAM = 4096          # python-can's receive buffer on udp_multicast


def open_joint_bus(wire: WireConfig, interface: str):
    """A node on the joint bus: `MulticastJointBus` on `udp_multicast`, python-can's bus
    (`PythonCanJointBus`) on `socketcan` and `virtual`."""
    if interface == "udp_multicast":
        return MulticastJointBus(wire.can_group, wire.can_port)
    if interface == "socketcan":
        return PythonCanJointBus(can.Bus(interface="socketcan", channel=wire.can_channel))
    if interface == "virtual":
        return PythonCanJointBus(can.Bus(interface="virtual", channel=wire.can_channel,
                                         receive_own_messages=False))
    raise ConfigError(f"wire.can_interface: {interface!r} is not one of socketcan, "
                      "udp_multicast, virtual")


class MulticastJointBus:
    """A node on python-can's `udp_multicast` joint bus, its datagrams made and read by
    quadarm_iface.can_datagram (python-can's bytes) on a socket set up as python-can sets
    up its own (`GeneralPurposeUdpMulticastBus`: the group joined on every interface,
    SO_REUSEADDR and SO_REUSEPORT so that every node binds the group's port, hop limit 1),
    so that any python-can node on the group is a peer. Every node hears every frame on
    the group, its own included (the multicast loop)."""

    HOP_LIMIT = 1
    SENT_KEPT = 64           # own datagrams remembered until they are heard back
    hears_itself = True

    def __init__(self, group: str, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL,
                                 struct.pack("@I", self.HOP_LIMIT))
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            self.sock.bind(("", port))
            self.sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                                 socket.inet_aton(group) + struct.pack("@I", socket.INADDR_ANY))
        except OSError as exc:
            self.sock.close()
            raise can.CanInitializationError(
                f"cannot join the joint bus's multicast group {group}:{port}: {exc}") from exc
        self.sock.setblocking(False)
        self._group = (group, port)
        self._sent: dict[bytes, object] = {}   # our datagrams on their way back: their frames

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, frame) -> None:
        datagram = pack_frame(frame)
        try:
            self.sock.sendto(datagram, self._group)
        except OSError as exc:
            raise can.CanOperationError(f"failed to send on the joint bus: {exc}") from exc
        if len(self._sent) >= self.SENT_KEPT:      # some never came back (a full buffer)
            self._sent.clear()
        self._sent[datagram] = frame

    def recv_frames(self, counts: dict) -> list:
        """Every frame waiting; a datagram that is no frame is counted in
        counts["unreadable"] and dropped."""
        out = []
        while True:
            try:
                datagram = self.sock.recv(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return out
            own = self._sent.pop(datagram, None)
            if own is not None:    # our own frame heard back: known, not read again
                out.append(own)
                continue
            try:
                out.append(unpack_frame(datagram))
            except Exception:      # noqa: BLE001 - whatever python-can's reader refuses
                counts["unreadable"] += 1

    def shutdown(self) -> None:
        self.sock.close()


class PythonCanJointBus:
    """A node on the joint bus through a python-can bus (socketcan, virtual). It does not
    hear its own frames (python-can's default on both)."""

    hears_itself = False

    def __init__(self, bus: can.BusABC):
        self.bus = bus

    def fileno(self) -> int:
        return self.bus.fileno()

    def send(self, frame) -> None:
        self.bus.send(frame.message())

    def recv_frames(self, counts: dict) -> list:
        return list(read_frames(self.bus, counts))

    def shutdown(self) -> None:
        self.bus.shutdown()


class UdpLink:
    """A bound UDP socket with one peer."""

    def __init__(self, host: str, port: int, peer_port: int, faults=None):
        """`faults(send)`, when given, wraps the sends to the peer (a FaultyOutput). A
        ground station has a link of its own (GroundStationLink), which gets each message
        once, never the lockstep re-sends."""
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.peer = (host, peer_port)
        self.to_peer = faults(self._send_peer) if faults else self._send_peer
        self.foreign = 0          # datagrams from any address but the peer's: dropped
        self.sent = 0             # datagrams handed to the peer (re-sends included)
        self.send_errors = 0      # of those, refused by the socket (nobody listening yet)

    def fileno(self) -> int:
        return self.sock.fileno()

    def _sendto(self, data: bytes, addr) -> None:
        try:
            self.sock.sendto(data, addr)
        except OSError:          # nobody listening (ECONNREFUSED on loopback): a lost datagram
            self.send_errors += 1

    def _send_peer(self, data: bytes) -> None:
        self._sendto(data, self.peer)

    def send(self, data: bytes) -> None:
        self.sent += 1
        self.to_peer(data)

    def reset_sent(self) -> None:
        self.sent = self.send_errors = 0

    def recv_all(self) -> list[tuple[bytes, tuple]]:
        """Datagrams from the peer's address; others are counted (`foreign`) and dropped."""
        out = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return out
            except ConnectionRefusedError:
                continue
            if addr == self.peer:
                out.append((data, addr))
            else:
                self.foreign += 1

    def close(self) -> None:
        self.sock.close()


class GroundStationLink:
    """The simulator's datagram socket to a ground station, apart from the controller's:
    UDP from an ephemeral port of `host` to (host, port), taking datagrams back from that
    address only (a ground station listening there: `udpin:127.0.0.1:14550`); or an
    inherited AF_UNIX datagram socket (`fd`), one end of the socketpair that `run --gcs`
    relays out of the private namespace. Never blocks: a datagram the other side has no
    room for is dropped (counted)."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0, fd: int | None = None):
        if fd is not None:
            self.sock = socket.socket(fileno=fd)
            self.peer = None
        else:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.bind((host, 0))
            self.peer = (host, port)
        self.sock.setblocking(False)
        self.sent = 0             # datagrams handed to the socket
        self.dropped = 0          # no room, or nobody listening
        self.foreign = 0          # datagrams from another address than the ground station's

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, data: bytes) -> None:
        try:
            if self.peer is None:
                self.sock.send(data)
            else:
                self.sock.sendto(data, self.peer)
            self.sent += 1
        except OSError:
            self.dropped += 1

    def recv_all(self) -> list[bytes]:
        out = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:       # ECONNREFUSED on loopback, the relay gone
                if self.peer is None:
                    return out
                continue
            if self.peer is None or addr == self.peer:
                out.append(data)
            else:
                self.foreign += 1

    def close(self) -> None:
        self.sock.close()
