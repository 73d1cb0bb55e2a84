"""Jobs that attack a running pair from inside its private network namespace.

Run by tests/test_wire_edges.py and tests/test_fuzz_pair.py through `netns.run_job(..., jobs="fuzz_jobs.py")` (the
namespace keeps every datagram and the multicast joint bus on this machine). Each job
starts real `quadarm-sitl sim` and `controller` processes, sends what an outside tester
would at their ports and on their bus, and prints one JSON line: what was sent, per
category, and what the processes reported.

The attacker is an ordinary node: a UDP socket (a foreign address), a raw UDP socket that
forges the peer's source port (root in the namespace has CAP_NET_RAW), a plain socket on
the joint bus's multicast port (datagrams that are no frame), and a python-can
udp_multicast node (frames of every kind).
"""

from __future__ import annotations

import json
import random
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import can
import numpy as np
from pymavlink.dialects.v10 import common as mavlink1
from pymavlink.dialects.v20 import common as mavlink2

from quadarm_iface.joint_bus import (JointBusCodec, JointState, JointTorque, STATE_IDS,
                                     TICK_MODULO, TORQUE_IDS, new_bus_counts, read_frames)
from quadarm_iface.mavlink_wire import MavlinkCodec

from netns_jobs import finish          # noqa: E402 - the jobs' own end of a process

PY = [sys.executable, "-m", "quadarm_sitl.cli"]
SIM_PORT, CTL_PORT = 14600, 14601              # the defaults of [wire], instance 0
CAN_GROUP, CAN_PORT = "239.74.163.2", 43113
GCS_PORT = 14550                               # the simulator's copy of its MAVLink output
OUR_IDS = set(STATE_IDS) | set(TORQUE_IDS)


def write_config(tmp: Path, scenario: str = "builtin:short_hop") -> Path:
    cfg = tmp / "run.toml"
    cfg.write_text(f'scenario = "{scenario}"\n[wire]\ngcs_port = {GCS_PORT}\n')
    return cfg


def start(role: str, cfg: Path, mode: str, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([*PY, role, "--config", str(cfg), "--mode", mode,
                             "--can-interface", "udp_multicast", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def start_pair(tmp: Path, name: str, cfg: Path, mode: str, log: bool = True):
    ctl = start("controller", cfg, mode, "--report", str(tmp / f"{name}-ctl.json"))
    sim = start("sim", cfg, mode, "--summary", str(tmp / f"{name}-sim.json"),
                *(["--log", str(tmp / f"{name}.mcap")] if log else []))
    return sim, ctl


def results(tmp: Path, name: str, sim: dict, ctl: dict) -> dict:
    load = lambda p: json.loads(p.read_text()) if p.exists() else None   # noqa: E731
    return {"sim": sim, "controller": ctl, "summary": load(tmp / f"{name}-sim.json"),
            "report": load(tmp / f"{name}-ctl.json"),
            "log": str(tmp / f"{name}.mcap") if (tmp / f"{name}.mcap").exists() else None}


class Attacker:
    """An outside node on the pair's ports and bus, counting what it sends by category."""

    def __init__(self, seed: int = 7):
        self.rng = random.Random(seed)
        self.sent: dict[str, int] = {}
        self.udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.udp.bind(("127.0.0.1", 0))
        self.raw = socket.socket(socket.AF_INET, socket.SOCK_RAW, socket.IPPROTO_UDP)
        self.can_junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.can_junk.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
        self.bus = can.Bus(interface="udp_multicast", channel=CAN_GROUP, port=CAN_PORT)
        self.codec = JointBusCodec()
        self.own_counts = new_bus_counts()    # what the attacker's node reads (its own junk)
        self.gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.gcs.bind(("127.0.0.1", GCS_PORT))
        self.gcs.setblocking(False)
        self.flight_tick = None           # the flight's tick, from the ground-station copy
        ctl_ids, sim_ids, stranger = (1, 191), (1, 1), (9, 1)
        self.as_gcs = MavlinkCodec(250, 1, sim_ids, ("ATTITUDE",))
        self.as_controller = MavlinkCodec(*ctl_ids, sim_ids, ())
        self.as_sim = MavlinkCodec(*sim_ids, ctl_ids, ())
        self.as_stranger = MavlinkCodec(*stranger, sim_ids, ())

    def close(self) -> None:
        for s in (self.udp, self.raw, self.can_junk, self.gcs):
            s.close()
        self.bus.shutdown()

    def _count(self, category: str, n: int = 1) -> None:
        self.sent[category] = self.sent.get(category, 0) + n

    # -- seeing the flight -------------------------------------------------------
    def watch(self, dt_ms: int = 4) -> int | None:
        """The flight's tick, from the newest ATTITUDE of the simulator's ground-station
        copy (the bus cannot tell: it carries the attacker's own frames too)."""
        for _ in read_frames(self.bus, self.own_counts):
            pass                          # keep the node's receive buffer empty
        while True:
            try:
                data = self.gcs.recv(65535)
            except BlockingIOError:
                return self.flight_tick
            for m in self.as_gcs.parse(data):
                if m.get_type() == "ATTITUDE":
                    self.flight_tick = m.time_boot_ms // dt_ms

    # -- UDP ---------------------------------------------------------------------------
    def _junk(self, n_max: int = 200) -> bytes:
        """Random bytes without MAVLink's start bytes (0xFD, 0xFE): one malformed datagram."""
        return bytes(self.rng.choice(_NO_MAGIC) for _ in range(self.rng.randint(1, n_max)))

    def _spoof(self, payload: bytes, src_port: int, dst_port: int) -> None:
        """A datagram that seems to come from the peer's own address and port."""
        header = struct.pack("!HHHH", src_port, dst_port, 8 + len(payload), 0)  # no checksum
        self.raw.sendto(header + payload, ("127.0.0.1", 0))

    def _hil(self, codec: MavlinkCodec, value: float) -> bytes:
        msg = mavlink2.MAVLink_hil_actuator_controls_message(
            self.rng.randrange(1 << 40), [value] * 16, 0, 0)
        return codec.encode(msg)

    def _attitude(self, codec: MavlinkCodec) -> bytes:
        return codec.encode(mavlink2.MAVLink_attitude_message(
            self.rng.randrange(1 << 31), 0.1, 0.2, 0.3, 0.0, 0.0, 0.0))

    def udp_round(self) -> None:
        for port, peer_port, side, good in (
                (SIM_PORT, CTL_PORT, "sim", lambda: self._hil(self.as_controller, 0.5)),
                (CTL_PORT, SIM_PORT, "ctl", lambda: self._attitude(self.as_sim))):
            self.udp.sendto(self._junk(), ("127.0.0.1", port))
            self._count(f"udp_foreign_address_to_{side}")
            self._spoof(self._junk(), peer_port, port)
            self._count(f"udp_junk_to_{side}")
            frame = good()
            self._spoof(frame[:self.rng.randrange(1, len(frame))], peer_port, port)
            self._count(f"udp_truncated_to_{side}")
            flipped = bytearray(frame)
            bit = self.rng.randrange(8 * 10, 8 * len(frame))     # payload and checksum
            flipped[bit // 8] ^= 1 << (bit % 8)
            self._spoof(bytes(flipped), peer_port, port)
            self._count(f"udp_bitflip_to_{side}")
            v1 = mavlink1.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(
                mavlink1.MAVLink(None, 1, 191 if side == "sim" else 1))
            self._spoof(v1, peer_port, port)
            self._count(f"udp_mavlink1_to_{side}")
            value = self.rng.choice([float("nan"), float("inf"), -float("inf"), 1e30])
            stranger = self._hil(self.as_stranger, value) if side == "sim" else \
                self._attitude(self.as_stranger)
            self._spoof(stranger, peer_port, port)
            self._count(f"udp_foreign_sysid_to_{side}")

    # -- the joint bus ---------------------------------------------------------------
    def _send(self, category: str, frame) -> None:
        self.bus.send(frame if isinstance(frame, can.Message) else frame.message())
        self._count(category)

    def _tick_far(self, tick: int, ahead: bool) -> int:
        """A tick at least 2000 ticks (8 s at 250 Hz) before or after `tick`."""
        d = self.rng.randrange(2000, 20000)
        return (tick + d if ahead else tick - d) % TICK_MODULO

    def can_round(self) -> None:
        tick = self.flight_tick
        self.can_junk.sendto(self._junk(60), (CAN_GROUP, CAN_PORT))
        self._count("can_unreadable")
        foreign_id = self.rng.choice([i for i in range(0x700) if i not in OUR_IDS])
        self._send("can_foreign_id", can.Message(
            arbitration_id=foreign_id, is_extended_id=False,
            data=bytes(self.rng.randrange(256) for _ in range(self.rng.randint(0, 8)))))
        self._send("can_extended_id", can.Message(
            arbitration_id=self.rng.choice([0x110, 0x120, self.rng.randrange(1 << 29)]),
            is_extended_id=True, data=bytes(8)))
        for side, ids in (("state", STATE_IDS), ("torque", TORQUE_IDS)):
            fid = self.rng.choice(ids)
            dlc = self.rng.choice([0, 1, 4, 7])
            self._send(f"can_wrong_dlc_{side}", can.Message(
                arbitration_id=fid, is_extended_id=False, data=bytes(dlc)))
            self._send(f"can_fd_{side}", can.Message(
                arbitration_id=fid, is_extended_id=False, is_fd=True,
                data=self._encoded(side, tick)[ids.index(fid)].data))
            self._send(f"can_remote_{side}", can.Message(
                arbitration_id=fid, is_extended_id=False, is_remote_frame=True, dlc=8))
            for when in ("past", "future"):
                frames = self._encoded(side, self._tick_far(tick, when == "future"))
                self._send(f"can_{when}_tick_{side}", self.rng.choice(frames))

    def _encoded(self, side: str, tick: int) -> list:
        if side == "state":
            return self.codec.encode_state(JointState(tick, np.full(5, 0.3), 0, True, False))
        return self.codec.encode_torque(JointTorque(tick, np.full(5, 0.1), 0))

    def forge_end_of_run(self) -> None:
        """JointState A, B, C of a tick already answered (5 ticks back), EndOfRun = 1."""
        tick = (self.flight_tick - 5) % TICK_MODULO
        for frame in self.codec.encode_state(JointState(tick, np.zeros(5), 0, True, True)):
            self.bus.send(frame.message())
        self._count("forged_end_of_run_sets")


_NO_MAGIC = [b for b in range(256) if b not in (0xFD, 0xFE)]


def wait_for_flight(attacker: Attacker, proc: subprocess.Popen, min_tick: int = 20,
                    timeout_s: float = 120.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and proc.poll() is None:
        tick = attacker.watch()
        if tick is not None and min_tick <= tick < TICK_MODULO // 2:
            return True
        time.sleep(0.001)
    return False


STOP_AT_TICK = 850                 # short_hop: 1000 ticks


def job_fuzz(mode: str) -> dict:
    """The same flight twice (lockstep: once untouched as the reference), the second
    under every category of bad input at once."""
    tmp = Path(tempfile.mkdtemp())
    cfg = write_config(tmp)
    out = {}
    if mode == "lockstep":
        sim, ctl = start_pair(tmp, "reference", cfg, mode)
        out["reference"] = results(tmp, "reference", finish(sim, 120), finish(ctl, 30))
    attacker = Attacker()
    sim, ctl = start_pair(tmp, "fuzzed", cfg, mode)
    started = wait_for_flight(attacker, sim)
    # paced by the flight: three rounds (~80 datagrams and frames) per pose sample the
    # ground station sees (10 ticks), and in real time no more than 50 rounds a second,
    # so that the receivers read everything as a busy link would bring it
    pause = 0.0 if mode == "lockstep" else 0.02
    rounds, budget, seen = 0, 3, attacker.flight_tick
    # the attack ends 150 ticks before the flight does, so that both processes still
    # read all of it: every item is then counted
    while started and sim.poll() is None and attacker.flight_tick < STOP_AT_TICK:
        if budget == 0:
            time.sleep(0.0002)
        else:
            attacker.udp_round()
            attacker.can_round()
            if rounds % 10 == 0:
                attacker.forge_end_of_run()
            rounds += 1
            budget -= 1
            time.sleep(pause)
        if attacker.watch() != seen:
            seen, budget = attacker.flight_tick, 3
    attacker.close()
    out["fuzzed"] = results(tmp, "fuzzed", finish(sim, 120), finish(ctl, 30))
    out.update(started=started, rounds=rounds, sent=attacker.sent,
               udp_receive_buffer_errors=udp_receive_buffer_errors())
    return out


def udp_receive_buffer_errors() -> int:
    """Datagrams the kernel dropped because a socket's receive buffer was full (in this
    namespace): when non-zero, not everything sent could be counted by the receivers."""
    lines = [line.split() for line in open("/proc/net/snmp") if line.startswith("Udp:")]
    return int(dict(zip(lines[0], lines[1]))["RcvbufErrors"])


def job_can_edges(mode: str) -> dict:
    """Items 1, 2 and 4 of the wire's edges: a JointTorque frame for a tick ahead of the
    flight, a datagram on the CAN port that is no frame, a forged EndOfRun of a past tick,
    each while a logged flight runs."""
    tmp = Path(tempfile.mkdtemp())
    cfg = write_config(tmp)
    attacker = Attacker()
    sim, ctl = start_pair(tmp, "edges", cfg, mode)
    started = wait_for_flight(attacker, sim, min_tick=100)
    if started:
        for _ in range(5):
            attacker._send("torque_ahead", can.Message(
                arbitration_id=0x120, is_extended_id=False,
                data=bytes([0xF0, 0xFF, 0, 0, 0, 0, 0, 0])))
            attacker.can_junk.sendto(b"not msgpack", (CAN_GROUP, CAN_PORT))
            attacker._count("can_unreadable")
        zero = attacker.codec.encode_state(JointState(0, np.zeros(5), 0, True, True))
        for frame in zero:
            attacker.bus.send(frame.message())
        attacker._count("forged_end_of_run_tick0")
        attacker.forge_end_of_run()
    attacker.close()
    return {"started": started, "sent": attacker.sent,
            **results(tmp, "edges", finish(sim, 120), finish(ctl, 30))}


def job_flooded_peer_timeout(mode: str) -> dict:
    """The simulator dies while foreign datagrams and unknown-id frames flood the
    controller (~200 a second each): the controller must still give up after
    peer_timeout_s (2 s)."""
    tmp = Path(tempfile.mkdtemp())
    cfg = write_config(tmp, scenario="builtin:paper_helix")
    attacker = Attacker()
    sim, ctl = start_pair(tmp, "flood", cfg, mode, log=False)
    started = wait_for_flight(attacker, sim, min_tick=100)
    sim.send_signal(signal.SIGKILL)
    killed = time.monotonic()
    while ctl.poll() is None and time.monotonic() - killed < 30:
        attacker.udp.sendto(b"\x00" * 20, ("127.0.0.1", CTL_PORT))
        attacker._spoof(attacker._junk(), SIM_PORT, CTL_PORT)     # from the sim's port
        attacker.bus.send(can.Message(arbitration_id=0x555, is_extended_id=False, data=bytes(8)))
        time.sleep(0.005)
    exit_after_s = time.monotonic() - killed
    attacker.close()
    return {"started": started, "controller_exit_after_kill_s": exit_after_s,
            "controller": finish(ctl, 10), "sim": finish(sim, 10)}


def job_paused_controller(mode: str) -> dict:
    """The controller stopped (SIGSTOP) for 1.5 s mid-flight: the simulator (real time)
    engages the failsafe and flies it on (for 5 s here); the controller, resumed, reads
    what its socket kept (with a gap where it was full), must follow the ticks that go on
    and end on EndOfRun."""
    tmp = Path(tempfile.mkdtemp())
    cfg = write_config(tmp, scenario="builtin:paper_helix")
    cfg.write_text(cfg.read_text() + "failsafe_hold_s = 5.0\n[divergence]\n"   # flown on: no end
                   "ee_pos_err_m = 1000.0\nee_rot_err_rad = 1000.0\ntilt_rad = 1.57\n"
                   "speed_m_s = 1000.0\n")
    attacker = Attacker()
    sim, ctl = start_pair(tmp, "paused", cfg, mode, log=False)
    started = wait_for_flight(attacker, sim, min_tick=100)
    ctl.send_signal(signal.SIGSTOP)
    time.sleep(1.5)
    ctl.send_signal(signal.SIGCONT)
    attacker.close()
    return {"started": started, **results(tmp, "paused", finish(sim, 120), finish(ctl, 30))}


if __name__ == "__main__":
    job, mode = sys.argv[1], (sys.argv[2] if len(sys.argv) > 2 else "lockstep")
    print(json.dumps(globals()[f"job_{job}"](mode), default=str))
