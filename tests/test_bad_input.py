"""Bad input at every receiver of both processes: counted and dropped, the receiver goes on.
Real sockets on 127.0.0.1 and python-can's `virtual` bus in this process."""

import dataclasses
import socket
import uuid

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v10 import common as mavlink1
from pymavlink.dialects.v20 import common as mavlink2

from quadarm_iface.joint_bus import (FrameAssembler, JointBusCodec, JointState, drain_bus,
                                     new_bus_counts)
from netns import free_ports
from quadarm_iface.mavlink_wire import MavlinkCodec
from quadarm_sitl.config import load_run_config
from quadarm_sitl.wire.controller_node import ControllerNode
from quadarm_sitl.wire.links import PythonCanJointBus
from quadarm_sitl.wire.simulator import Simulator

KEY = bytes(range(32))


def make_pair(signing_key=None):
    """A Simulator and a ControllerNode on fresh ports and a fresh virtual bus."""
    cfg = load_run_config(overrides={"scenario": "builtin:short_hop"})
    sim_port, ctl_port = free_ports(2)
    wire = dataclasses.replace(cfg.wire, sim_port=sim_port, controller_port=ctl_port,
                               can_channel=f"fuzz-{uuid.uuid4().hex[:8]}",
                               signing_key=signing_key)
    return Simulator(cfg, wire, "virtual"), ControllerNode(cfg, wire, "virtual"), wire


@pytest.fixture(scope="module")
def pair():
    sim, ctl, wire = make_pair()
    attacker_bus = can.Bus(interface="virtual", channel=wire.can_channel,
                           receive_own_messages=False)
    yield sim, ctl, wire, attacker_bus
    attacker_bus.shutdown()
    sim.close()
    ctl.close()


def _hil(mav, controls):
    return mavlink2.MAVLink_hil_actuator_controls_message(0, list(controls) + [0.0] * 12, 0, 0)


def test_every_kind_of_bad_mavlink_is_counted_and_dropped():
    rx = MavlinkCodec(1, 1, (1, 191), ("HIL_ACTUATOR_CONTROLS",))
    tx = MavlinkCodec(1, 191, (1, 1), ())
    good = tx.pack(_hil(tx, [0.1] * 4))
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    unknown = bytearray(tx.pack(_hil(tx, [0.1] * 4)))
    unknown[7:10] = b"\xff\xff\x00"                 # msgid 65535: not in the dialect
    v1 = mavlink1.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(mavlink1.MAVLink(None, 1, 191))
    stranger = MavlinkCodec(9, 1, (1, 1), ())
    cases = [bytes(bad_crc), good[:11], bytes(unknown), v1, stranger.pack(_hil(stranger, [0.2] * 4)),
             b"", b"\x00" * 300]
    for data in cases:
        assert rx.parse(data) == []
    c = rx.counters
    # bad CRC, truncated, 300 zeros, and the empty datagram: malformed
    assert (c.malformed, c.mavlink1, c.unexpected_sender, c.unknown) == (4, 1, 1, 1)
    assert c.received == 0
    assert len(rx.parse(good)) == 1                 # the receiver goes on


def test_bad_can_frames_are_counted_and_dropped():
    codec = JointBusCodec()
    bus_a = can.Bus(interface="virtual", channel="bad-can", receive_own_messages=False)
    bus_b = can.Bus(interface="virtual", channel="bad-can", receive_own_messages=False)
    good = codec.encode_state(JointState(3, np.zeros(5), 0, True, False))
    bad = [can.Message(arbitration_id=0x110, data=b"\x00" * 4, is_extended_id=False),  # DLC
           can.Message(arbitration_id=0x555, data=b"\x00" * 8, is_extended_id=False),  # id
           can.Message(arbitration_id=0x110, data=b"\x00" * 8, is_extended_id=True),   # ext
           can.Message(arbitration_id=0x111, is_remote_frame=True, dlc=8, is_extended_id=False)]
    for f in bad + [f.message() for f in good]:
        bus_a.send(f)
    counts = new_bus_counts()
    done = drain_bus(PythonCanJointBus(bus_b), codec, FrameAssembler("state"), counts)
    # a project id in the wrong shape is malformed; an id not ours (extended ids too) foreign
    assert (counts["received"], counts["malformed"], counts["foreign"]) == (3, 2, 2)
    assert len(done) == 1 and done[0].tick == 3
    bus_a.shutdown()
    bus_b.shutdown()


def test_nonfinite_setpoints_are_the_controllers_failure_and_out_of_range_ones_counted(pair):
    """(Out of range ones then saturate to the vehicle's limits as every command does, in
    the failsafe: tests/test_one_verdict.py flies them on every path.)"""
    sim, _ctl, _wire, _bus = pair
    sim._checked_setpoints([0.1, np.nan, 0.1, 0.1])
    assert sim.controller_failure.reason == \
        "the controller's commands are invalid: rotor_thrust_n[1] is nan"
    f = sim._checked_setpoints([2.0, -3.0, 0.5, 0.0])
    np.testing.assert_allclose(f, [200.0, -300.0, 50.0, 0.0])
    assert sim.input_checks["nonfinite_setpoints"] == 1
    assert sim.input_checks["setpoints_out_of_range"] == 1


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(datagrams=st.lists(st.binary(min_size=0, max_size=300), min_size=1, max_size=4),
       frames=st.lists(st.tuples(st.integers(0, 0x7FF), st.binary(min_size=0, max_size=8),
                                 st.booleans()), max_size=6))
def test_fuzz_every_receiver_of_both_processes(pair, datagrams, frames):
    sim, ctl, wire, attacker_bus = pair
    # datagrams from the peer's own address, so that they reach the parsers
    to_sim = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    to_ctl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for d in datagrams:
            ctl.udp.sock.sendto(d, ("127.0.0.1", wire.sim_port))   # "controller" -> sim
            sim.udp.sock.sendto(d, ("127.0.0.1", wire.controller_port))   # "sim" -> ctl
            to_sim.sendto(d, ("127.0.0.1", wire.sim_port))          # a stranger
        for can_id, data, ext in frames:
            attacker_bus.send(can.Message(arbitration_id=can_id, data=data,
                                          is_extended_id=ext and can_id < 0x800))
        for _ in range(3):
            sim.receive()
            ctl.receive()
            ctl.serve_pending()
    finally:
        to_sim.close()
        to_ctl.close()
    assert sim.udp.foreign >= 1


def test_spoofed_actuator_controls_have_no_effect_with_signing_and_are_detected_without():
    # signing off: a second socket sends HIL_ACTUATOR_CONTROLS with the controller's ids
    sim, ctl, wire = make_pair()
    spoofer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    fake = MavlinkCodec(1, 191, (1, 1), ())
    try:
        spoofer.sendto(fake.pack(_hil(fake, [0.9] * 4)), ("127.0.0.1", wire.sim_port))
        _settle(sim)
        assert not _rotors_in(sim, 0) and sim.udp.foreign == 1          # detected, no effect
    finally:
        spoofer.close()
        sim.close()
        ctl.close()
    # signing on: even a message that arrives from the controller's address is rejected
    # unless it carries a valid, fresh signature
    sim, ctl, wire = make_pair(signing_key=KEY)
    try:
        unsigned = MavlinkCodec(1, 191, (1, 1), ())
        wrong_key = MavlinkCodec(1, 191, (1, 1), (), signing_key=bytes(32), link_id=2)
        # the real controller's next message, signed before the forgeries arrive: a forged
        # message with a newer timestamp must not lock it out (pymavlink would, see codec)
        signed = ctl.mav.pack(_hil(ctl.mav, [0.3] * 4))
        for data in (unsigned.pack(_hil(unsigned, [0.9] * 4)),
                     wrong_key.pack(_hil(wrong_key, [0.9] * 4))):
            ctl.udp.sock.sendto(data, ("127.0.0.1", wire.sim_port))
        _settle(sim)
        assert not _rotors_in(sim, 0) and sim.mav.counters.bad_signature == 2
        ctl.udp.sock.sendto(signed, ("127.0.0.1", wire.sim_port))
        ctl.udp.sock.sendto(signed, ("127.0.0.1", wire.sim_port))      # a replay
        _settle(sim)
        assert _rotors_in(sim, 0)
        commands, _ = sim.answers.take(0)
        np.testing.assert_allclose(commands.rotor_thrust_n, [30.0] * 4, rtol=1e-6)
        assert sim.mav.counters.bad_signature == 3 and sim.mav.counters.received == 1
    finally:
        sim.close()
        ctl.close()


def _rotors_in(sim, k):
    """Tick k's rotor setpoints are in the simulator's store: with tick k's joint torques
    put in beside them (the bus is idle here), its commands are complete."""
    sim.answers.put_torques(k, np.zeros(5))
    return sim.answers.has_commands(k)


def _settle(sim):
    import time
    end = time.monotonic() + 0.3
    while time.monotonic() < end:
        sim.receive()
        time.sleep(0.01)
