"""A ground station in the loop (docs/ground-station.md): the documented pymavlink command
on the host's loopback sees the vehicle through `quadarm-sitl run --gcs PORT` (the pair in
its private namespace, the stream relayed out), each pose sample once at 25 Hz of sim time
even when lockstep re-sends, a HEARTBEAT pymavlink and MAVProxy name a mode for, the run's
parameters on request; and a ground station that keeps asking does not change the flight."""

import dataclasses
import json
import os
import socket
import subprocess
import sys
import time
import uuid
from collections import Counter

import pytest

os.environ["MAVLINK20"] = "1"          # mavutil: parse MAVLink 2
from pymavlink import mavutil          # noqa: E402
from pymavlink.dialects.v20 import common as mavlink2   # noqa: E402

from identity import assert_same_summary                 # noqa: E402
from netns import free_ports, have_netns, run_job       # noqa: E402
from quadarm_iface.mavlink_wire import VEHICLE_BASE_MODE   # noqa: E402
from quadarm_iface.parameters import PARAM_NAMES   # noqa: E402
from quadarm_sitl.config import load_run_config         # noqa: E402
from quadarm_sitl.wire.pair import GcsRelay             # noqa: E402
from quadarm_sitl.wire.ground_station import answers     # noqa: E402
from quadarm_sitl.wire.simulator import Simulator         # noqa: E402

PY = [sys.executable, "-m", "quadarm_sitl.cli"]
POSE_MS = list(range(0, 4000, 40))       # short_hop: 4 s, a pose sample each 40 ms (25 Hz)
# what a ground station that asks adds to a lockstep flight's summary: the counts of its
# own link (requests, answers, copies sent to it), nothing of the flight or of the pair's wire
GROUND_STATION = ("wire.ground_station",)
EXPECTED_PARAMS = {"QS_CTRL_HZ": 250.0, "QS_POSE_HZ": 25.0, "QS_JOINT_HZ": 250.0,
                   "QS_DT_US": 4000.0, "QS_RUN_TICKS": 1000.0, "QS_SIM_SYSID": 1.0,
                   "QS_SIM_COMPID": 1.0, "QS_CTL_SYSID": 1.0, "QS_CTL_COMPID": 191.0,
                   "QS_THRUST_FS": 100.0, "QS_TELEMETRY": 1.0}

needs_netns = pytest.mark.skipif(not have_netns(), reason="cannot make a private network "
                                 "namespace here (unshare -rn, ip)")


def fly_with_gcs(tmp_path, *run_args, ask_every_s=None):
    """`quadarm-sitl run --gcs PORT` (lockstep, short_hop) from the host's namespace, with
    a pymavlink ground station `udpin:127.0.0.1:PORT` (PORT free: the machine is shared)
    that asks for the parameters and AUTOPILOT_VERSION at the first HEARTBEAT, and with
    `ask_every_s` keeps asking all along. Returns (what it saw, the summary, the run)."""
    link = mavutil.mavlink_connection("udpin:127.0.0.1:0", dialect="common")
    port = link.port.getsockname()[1]
    out = tmp_path / f"gcs-{port}.json"
    proc = subprocess.Popen([*PY, "run", "--scenario", "builtin:short_hop", "--quiet",
                             "--no-log", "--summary", str(out), "--gcs", str(port),
                             *run_args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen, asked, next_ask = [], False, 0.0
    try:
        end = time.monotonic() + 240
        quiet_after_exit = None
        while time.monotonic() < end:
            m = link.recv_match(blocking=True, timeout=0.1)
            if m is not None and m.get_type() != "BAD_DATA":
                seen.append(m)
                if m.get_type() == "HEARTBEAT" and not asked:
                    asked = True
                    link.mav.param_request_list_send(1, 1)
                    link.mav.command_long_send(1, 1, mavlink2.MAV_CMD_REQUEST_MESSAGE, 0,
                                               mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                               0, 0, 0, 0, 0, 0)
            if asked and ask_every_s and time.monotonic() >= next_ask:
                next_ask = time.monotonic() + ask_every_s
                link.mav.param_request_list_send(1, 1)
                link.mav.param_request_read_send(1, 1, b"QS_DT_US", -1)
                link.mav.param_set_send(1, 1, b"QS_CTRL_HZ", 1000.0,
                                        mavlink2.MAV_PARAM_TYPE_REAL32)
                link.mav.command_long_send(1, 1, mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                                           0, 1, 0, 0, 0, 0, 0, 0)
                link.mav.heartbeat_send(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID,
                                        0, 0, 0)
            if proc.poll() is not None:
                quiet_after_exit = quiet_after_exit or time.monotonic() + 0.3
                if time.monotonic() >= quiet_after_exit:
                    break
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        link.close()
    summary = json.loads(out.read_text()) if out.exists() else None
    return seen, summary, {"rc": proc.returncode, "stdout": stdout, "stderr": stderr}


def check_the_stream(seen, summary):
    """Each pose sample once, at 25 Hz of sim time; one stream without duplicates (seq
    numbers one after the other); the HEARTBEAT a mode name; the parameters."""
    vehicle = [m for m in seen if (m.get_srcSystem(), m.get_srcComponent()) == (1, 1)]
    assert vehicle == seen
    for kind in ("ATTITUDE", "LOCAL_POSITION_NED"):
        stamps = [m.time_boot_ms for m in seen if m.get_type() == kind]
        assert max(Counter(stamps).values()) == 1, f"{kind} duplicated"
        assert stamps == POSE_MS                      # 25 Hz of sim time, none missing
    seqs = [m.get_seq() for m in seen]
    assert all((b - a) % 256 == 1 for a, b in zip(seqs, seqs[1:])), "seq gap or repeat"
    gs = summary["wire"]["ground_station"]
    beats = [m for m in seen if m.get_type() == "HEARTBEAT"]
    # 1 Hz of sim time (t = 0, 1, 2, 3 s), and by wall time where a second passed without
    assert len(beats) == 4 + gs["heartbeats_by_wall_time"]
    for hb in beats:
        assert mavutil.mode_string_v10(hb) == "GUIDED"
        assert hb.base_mode == VEHICLE_BASE_MODE and hb.custom_mode == 4
        assert hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.type == mavlink2.MAV_TYPE_QUADROTOR
        assert hb.autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA    # the GCS's convention
    for kind in ("ATTITUDE_QUATERNION", "GLOBAL_POSITION_INT"):      # with each pose sample
        assert [m.time_boot_ms for m in seen if m.get_type() == kind] == POSE_MS
    for kind in ("SYS_STATUS", "EXTENDED_SYS_STATE", "HOME_POSITION"):   # 1 Hz of sim time
        assert sum(m.get_type() == kind for m in seen) == 4
    check_the_derived_streams(seen)
    params = {m.param_id: m for m in seen if m.get_type() == "PARAM_VALUE"}
    assert {k: v.param_value for k, v in params.items()} == EXPECTED_PARAMS
    assert {v.param_count for v in params.values()} == {len(PARAM_NAMES)}
    assert sorted(v.param_index for v in params.values()) == list(range(len(PARAM_NAMES)))
    assert any(m.get_type() == "AUTOPILOT_VERSION" for m in seen)
    assert gs["copied"] == 4 * len(POSE_MS) + 4 * 4 and gs["dropped"] == 0


def check_the_derived_streams(seen):
    """ATTITUDE_QUATERNION is ATTITUDE's rotation (scipy's, from the Euler angles);
    GLOBAL_POSITION_INT is LOCAL_POSITION_NED placed at the origin (a degree of latitude
    is 111046 m at 40.64 N); the status streams as documented."""
    from scipy.spatial.transform import Rotation

    from quadarm_sitl.wire import gcs_streams as g
    by_ms = {}
    for m in seen:
        if hasattr(m, "time_boot_ms"):
            by_ms.setdefault(m.time_boot_ms, {})[m.get_type()] = m
    for ms in POSE_MS:
        a, q = by_ms[ms]["ATTITUDE"], by_ms[ms]["ATTITUDE_QUATERNION"]
        x, y, z, w = Rotation.from_euler("ZYX", [a.yaw, a.pitch, a.roll]).as_quat()
        sign = 1.0 if w * q.q1 >= 0 else -1.0
        assert [q.q1, q.q2, q.q3, q.q4] == pytest.approx([sign * v for v in (w, x, y, z)],
                                                         abs=1e-6)
        assert (q.rollspeed, q.pitchspeed, q.yawspeed) == (a.rollspeed, a.pitchspeed,
                                                           a.yawspeed)
        p, gp = by_ms[ms]["LOCAL_POSITION_NED"], by_ms[ms]["GLOBAL_POSITION_INT"]
        assert (gp.lat * 1e-7 - g.ORIGIN_LAT_DEG) * 111046.0 == pytest.approx(p.x, abs=0.02)
        assert gp.relative_alt == round(-p.z * 1e3)
        assert gp.alt == round((g.ORIGIN_ALT_M - p.z) * 1e3)
        assert (gp.vx, gp.vy, gp.vz) == tuple(round(v * 100) for v in (p.vx, p.vy, p.vz))
    status = next(m for m in seen if m.get_type() == "SYS_STATUS")
    assert status.onboard_control_sensors_health == (status.onboard_control_sensors_present
                                                     | mavlink2.MAV_SYS_STATUS_GEOFENCE)
    assert status.voltage_battery == g.BATTERY_MV
    landed = next(m for m in seen if m.get_type() == "EXTENDED_SYS_STATE")
    assert landed.landed_state == mavlink2.MAV_LANDED_STATE_IN_AIR
    home = next(m for m in seen if m.get_type() == "HOME_POSITION")
    assert (home.latitude, home.longitude) == (406400000, 158000000)


@needs_netns
@pytest.mark.parametrize("faults", [(), ("udp.controller_to_sim.loss=0.2",)],
                         ids=["clean", "loss_forces_resends"])
def test_the_documented_gcs_command_sees_each_pose_sample_once_and_a_mode_name(tmp_path, faults):
    fault_args = [a for f in faults for a in ("--fault", f)]
    seen, summary, run = fly_with_gcs(tmp_path, *fault_args)
    assert run["rc"] == 0, run["stderr"]
    assert "ground station stream on udp 127.0.0.1:" in run["stderr"]
    check_the_stream(seen, summary)
    if faults:                           # the loss did force re-sends (a loaded machine may too)
        assert summary["wire"]["lockstep"]["resends"] > 0


@needs_netns
def test_a_ground_station_asking_all_along_leaves_the_lockstep_flight_bit_identical(tmp_path):
    plain = tmp_path / "plain.json"
    proc = subprocess.run([*PY, "run", "--scenario", "builtin:short_hop", "--quiet",
                           "--no-log", "--summary", str(plain)],
                          capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr
    without = json.loads(plain.read_text())
    seen, asking, run = fly_with_gcs(tmp_path, ask_every_s=0.01)
    assert run["rc"] == 0, run["stderr"]
    assert asking["wire"]["ground_station"]["requests"] > 100     # it did keep asking
    assert_same_summary(asking, without, apart=GROUND_STATION)
    # a PARAM_SET of a read-only parameter is answered with the value unchanged
    assert {m.param_value for m in seen if m.get_type() == "PARAM_VALUE"
            and m.param_id == "QS_CTRL_HZ"} == {250.0}


@needs_netns
def test_gcs_port_of_the_run_file_inside_the_namespace_under_resends():
    """The other way in (README): `[wire] gcs_port` with the ground station in the pair's
    namespace; lockstep under 20 % loss of the answers."""
    r = run_job("gcs", "lockstep", "udp.controller_to_sim.loss=0.2")
    assert r["sim"]["rc"] == 0 and r["controller"]["rc"] == 0
    assert r["summary"]["wire"]["lockstep"]["resends"] > 0
    msgs = r["messages"]
    for kind in ("ATTITUDE", "LOCAL_POSITION_NED"):
        assert [m["time_boot_ms"] for m in msgs if m["type"] == kind] == POSE_MS
    seqs = [m["seq"] for m in msgs]
    assert all((b - a) % 256 == 1 for a, b in zip(seqs, seqs[1:]))
    by_wall_time = r["summary"]["wire"]["simulator"]["ground_station"]["heartbeats_by_wall_time"]
    assert [m["mode"] for m in msgs if m["type"] == "HEARTBEAT"] == ["GUIDED"] * (4 + by_wall_time)
    assert {m["param_id"]: m["param_value"] for m in msgs
            if m["type"] == "PARAM_VALUE"} == EXPECTED_PARAMS


# -- in one process ------------------------------------------------------------------

def _recv_all(sock, mav, wait_s=1.0):
    out, end = [], time.monotonic() + wait_s
    sock.settimeout(0.05)
    while time.monotonic() < end:
        try:
            data = sock.recv(65535)
        except socket.timeout:
            if out:
                break
            continue
        out += mav.parse_buffer(data) or []
    return out


def test_the_controller_that_asks_is_answered_on_its_own_port():
    cfg = load_run_config(overrides={"scenario": "builtin:short_hop"})
    sim_port, ctl_port = free_ports(2)
    wire = dataclasses.replace(cfg.wire, sim_port=sim_port, controller_port=ctl_port,
                               can_channel=f"gcs-{uuid.uuid4().hex[:8]}")
    sim = Simulator(cfg, wire, "virtual")
    ctl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ctl.bind(("127.0.0.1", ctl_port))
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
    try:
        for msg in (mavlink2.MAVLink_param_request_read_message(1, 1, b"QS_DT_US", -1),
                    mavlink2.MAVLink_param_request_read_message(1, 1, b"", 4),
                    mavlink2.MAVLink_param_request_read_message(1, 1, b"NO_SUCH", -1),
                    mavlink2.MAVLink_param_request_list_message(2, 1),     # not us
                    mavlink2.MAVLink_command_long_message(
                        1, 1, mavlink2.MAV_CMD_REQUEST_MESSAGE, 0,
                        mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)):
            ctl.sendto(msg.pack(mav), ("127.0.0.1", sim_port))
            mav.seq = (mav.seq + 1) % 256
        time.sleep(0.05)
        sim.receive()
        got = _recv_all(ctl, mavlink2.MAVLink(None))
    finally:
        ctl.close()
        sim.close()
    kinds = [m.get_type() for m in got]
    assert kinds == ["PARAM_VALUE", "PARAM_VALUE", "COMMAND_ACK", "AUTOPILOT_VERSION"]
    assert (got[0].param_id, got[0].param_value) == ("QS_DT_US", 4000.0)
    assert (got[1].param_id, got[1].param_value) == ("QS_RUN_TICKS", 1000.0)
    assert got[2].result == mavlink2.MAV_RESULT_ACCEPTED
    assert got[3].capabilities & mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    assert sim.requests_answered == 4


def test_answers_of_the_vehicle():
    values = tuple(float(i) for i in range(len(PARAM_NAMES)))
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)

    def parsed(msg):
        return mav.decode(bytearray(msg.pack(mav)))
    listed = answers(parsed(mavlink2.MAVLink_param_request_list_message(0, 0)), (1, 1), values)
    assert [parsed(m).param_id for m in listed] == list(PARAM_NAMES)
    unsupported = answers(parsed(mavlink2.MAVLink_command_long_message(
        1, 1, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)), (1, 1), values)
    assert [m.result for m in unsupported] == [mavlink2.MAV_RESULT_UNSUPPORTED]
    assert unsupported[0].target_system == 255 and unsupported[0].target_component == 190
    ftp = answers(parsed(mavlink2.MAVLink_file_transfer_protocol_message(
        0, 1, 1, bytes([7, 0, 0, 4]) + bytes(247))), (1, 1), values)
    assert len(ftp) == 1 and ftp[0].payload[3] == 129 and ftp[0].payload[5] == 4   # NAK
    assert answers(parsed(mavlink2.MAVLink_param_request_list_message(1, 2)), (1, 1), values) == []


def test_the_relay_carries_both_ways_and_only_from_the_ground_station():
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.settimeout(2.0)
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    relay = GcsRelay(gcs.getsockname()[1])
    try:
        relay.inner.send(b"to the ground station")
        data, relay_addr = gcs.recvfrom(100)
        assert data == b"to the ground station" and relay_addr[0] == "127.0.0.1"
        stranger.sendto(b"not the ground station", relay_addr)
        gcs.sendto(b"a request", relay_addr)
        relay.inner.settimeout(2.0)
        assert relay.inner.recv(100) == b"a request"
        time.sleep(0.05)
        assert relay.counts["foreign"] == 1 and relay.counts["from_gcs"] == 1
    finally:
        relay.close()
        gcs.close()
        stranger.close()


def test_a_ground_station_gets_heartbeats_by_wall_time_while_the_flight_is_away():
    """No tick for 2.5 s of wall time (a lockstep run slower than real time, or waiting
    for its controller): the ground station still gets a HEARTBEAT each second, in the
    stream's sequence, so that MAVSDK's 3 s time-out does not drop the link."""
    from quadarm_sitl.wire.ground_station import GroundStation
    from quadarm_sitl.wire.links import GroundStationLink
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
    gcs = GroundStation(GroundStationLink(fd=ours.detach()), (1, 1), (0.0,) * len(PARAM_NAMES))
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    try:
        end = time.monotonic() + 2.5
        while time.monotonic() < end:
            gcs.serve()                        # what the simulator does while it waits
            time.sleep(0.05)
        theirs.setblocking(False)
        got = []
        while True:
            try:
                got += mav.parse_buffer(theirs.recv(65535)) or []
            except BlockingIOError:
                break
        assert [m.get_type() for m in got] == ["HEARTBEAT"] * 3     # t = 0, 1, 2 s
        assert [m.get_seq() for m in got] == [0, 1, 2]
        assert gcs.accounts()["heartbeats_by_wall_time"] == 3
    finally:
        gcs.close()
        theirs.close()


def test_what_only_a_ground_station_is_answered():
    """COMMAND_INT as COMMAND_LONG; HOME_POSITION on request; a refused write with a
    PARAM_ERROR; AUTOPILOT_VERSION with an identity. The controller's answers stay SPEC.md's
    (a COMMAND_INT from it gets nothing)."""
    from quadarm_sitl.wire.ground_station import gcs_answers
    values = tuple(float(i) for i in range(len(PARAM_NAMES)))
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)

    def parsed(msg):
        return mav.decode(bytearray(msg.pack(mav)))
    goto = parsed(mavlink2.MAVLink_command_int_message(
        1, 1, 0, mavlink2.MAV_CMD_DO_REPOSITION, 0, 0, -1, 0, 0, 0, 406410000, 158010000, 805))
    assert [(m.get_type(), m.result, m.command) for m in gcs_answers(goto, (1, 1), values)] \
        == [("COMMAND_ACK", mavlink2.MAV_RESULT_UNSUPPORTED, mavlink2.MAV_CMD_DO_REPOSITION)]
    assert answers(goto, (1, 1), values) == []
    for ask in (mavlink2.MAVLink_command_long_message(
                    1, 1, mavlink2.MAV_CMD_REQUEST_MESSAGE, 0,
                    mavlink2.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0),
                mavlink2.MAVLink_command_int_message(
                    1, 1, 0, mavlink2.MAV_CMD_GET_HOME_POSITION, 0, 0, 0, 0, 0, 0, 0, 0, 0)):
        out = gcs_answers(parsed(ask), (1, 1), values)
        assert [m.get_type() for m in out] == ["COMMAND_ACK", "HOME_POSITION"]
        assert out[0].result == mavlink2.MAV_RESULT_ACCEPTED
    write = parsed(mavlink2.MAVLink_param_set_message(1, 1, b"QS_DT_US", 5.0,
                                                      mavlink2.MAV_PARAM_TYPE_INT32))
    value, error = gcs_answers(write, (1, 1), values)
    assert value.param_value == 3.0 and error.error == mavlink2.MAV_PARAM_ERROR_READ_ONLY
    assert (error.param_id, error.param_index, error.target_system) == ("QS_DT_US", 3, 255)
    version = parsed(mavlink2.MAVLink_command_long_message(
        1, 1, mavlink2.MAV_CMD_REQUEST_MESSAGE, 0, mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
        0, 0, 0, 0, 0, 0))
    ours = gcs_answers(version, (1, 1), values)[1]
    spec = answers(version, (1, 1), values)[1]
    assert spec.flight_custom_version == b"quadarm\0" and spec.uid == 0
    assert ours.uid != 0 and ours.flight_custom_version != spec.flight_custom_version
