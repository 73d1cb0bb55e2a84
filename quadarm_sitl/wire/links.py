"""The two links of the wire, each behind a small interface chosen by configuration.

- `UdpLink`: MAVLink 2 datagrams on a UDP socket bound to 127.0.0.1 (by default), with a
  fixed peer;
- `GroundStationLink`: the simulator's datagram socket of its own to a ground station (UDP
  to `gcs_port`, or the socketpair end `run --gcs` relays out of the namespace);
- `open_joint_bus`: the CAN joint bus through python-can (`socketcan` on vcanN,
  `udp_multicast` on a group, or `virtual` in one process).
"""

from __future__ import annotations

import os
import socket

import can

from quadarm_sim.tomlcheck import ConfigError

from quadarm_sitl.config.wire import WireConfig


def vcan_available(channel: str) -> bool:
    return os.path.exists(f"/sys/class/net/{channel}")


def resolve_can_interface(wire: WireConfig) -> str:
    if wire.can_interface != "auto":
        return wire.can_interface
    return "socketcan" if vcan_available(wire.can_channel) else "udp_multicast"


def open_joint_bus(wire: WireConfig, interface: str) -> can.BusABC:
    if interface == "socketcan":
        return can.Bus(interface="socketcan", channel=wire.can_channel)
    if interface == "udp_multicast":
        return can.Bus(interface="udp_multicast", channel=wire.can_group, port=wire.can_port,
                       receive_own_messages=False)
    if interface == "virtual":
        return can.Bus(interface="virtual", channel=wire.can_channel, receive_own_messages=False)
    raise ConfigError(f"wire.can_interface: {interface!r} is not one of socketcan, "
                      "udp_multicast, virtual")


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
