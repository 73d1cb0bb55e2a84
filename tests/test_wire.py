"""The wire: codecs within their quantisation, and lockstep runs of two real processes over
real UDP sockets and the real python-can udp_multicast bus, inside a private network
namespace that the run makes itself (`quadarm-sitl run --transport wire`)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from identity import assert_same_summary
from quadarm_iface.joint_bus import (FrameAssembler, JointBusCodec, JointState, JointTorque,
                                     Q_RESOLUTION_RAD, TAU_RESOLUTION_NM, torque_range_nm)
from quadarm_iface.mavlink_wire import MavlinkCodec
from quadarm_iface.ned import NedConversion

# Lockstep wire vs in-process: the wire quantises q to 4e-7 rad, torques to 2e-8 N m, and
# pose, attitude and rotor setpoints to float32; the closed loop carries those differences
# along the 36 s flight. Measured: 1e-7 m and 2e-5 rad at most. Bound (5x margin, still
# 500x below the sensor noise):
WIRE_EE_POS_BOUND_M = 1e-5
WIRE_EE_ROT_BOUND_RAD = 1e-4


def assert_lockstep_flies_the_in_process_flight(tmp_path, *run_args: str) -> None:
    """`quadarm-sitl run RUN_ARGS` over the wire in lockstep and in process: both stable,
    the EE's path the same within the wire's quantisation (the bounds above)."""
    traces = {}
    for transport in ("wire", "inproc"):
        summary, trace = tmp_path / f"{transport}.json", tmp_path / f"{transport}.npz"
        proc = subprocess.run(
            [sys.executable, "-m", "quadarm_sitl.cli", "run", "--transport", transport,
             "--quiet", "--no-log", *run_args, "--summary", str(summary),
             "--trace", str(trace)],
            capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        traces[transport] = (json.loads(summary.read_text()), np.load(trace)["ee"])
    (w, tw), (i, ti) = traces["wire"], traces["inproc"]
    assert w["stable"] and i["stable"] and tw.shape == ti.shape
    assert np.max(np.abs(tw[:, 1:4] - ti[:, 1:4])) <= WIRE_EE_POS_BOUND_M
    assert np.max(np.abs(tw[:, 4:] - ti[:, 4:])) <= WIRE_EE_ROT_BOUND_RAD


def test_joint_state_round_trip_within_quantisation():
    codec = JointBusCodec()
    rng = np.random.default_rng(0)
    for tick in (0, 1, 65535, 65536 + 7):
        q = rng.uniform(-3.3, 3.3, 5)
        frames = codec.encode_state(JointState(tick, q, 200, True, False))
        assert [f.dlc for f in frames] == [8, 8, 8]
        asm = FrameAssembler("state")
        out = [asm.add(*codec.decode(f)) for f in frames][-1]
        assert out.tick == tick % 65536 and out.pose_count == 200 and out.fresh
        assert np.max(np.abs(out.q_joint_rad - q)) <= Q_RESOLUTION_RAD / 2 + 1e-12


def test_joint_torque_round_trip_within_quantisation_and_saturation_flagged():
    codec = JointBusCodec()
    tau = np.array([1e-5, -3.3e-2, 9.9e-2, -1e-1, 6e-6])
    asm = FrameAssembler("torque")
    out = [asm.add(*codec.decode(f)) for f in codec.encode_torque(JointTorque(9, tau, 0))][-1]
    assert np.max(np.abs(out.joint_torque_nm - tau)) <= TAU_RESOLUTION_NM / 2 + 1e-15
    assert out.saturated_mask == 0
    big = np.array([0.2, 0.0, 0.0, 0.0, np.nan])
    out = [asm.add(*codec.decode(f)) for f in codec.encode_torque(JointTorque(10, big, 0))][-1]
    assert out.saturated_mask == 0b10001
    assert out.joint_torque_nm[0] == pytest.approx(0.16777214, abs=1e-9)   # (2^23 - 1) * 2e-8


def test_torques_above_the_vehicle_limit_cross_the_wire_so_the_simulator_saturation_acts():
    """The vehicle's joint torque limit lies inside the DBC's Tau range: a torque between the
    two arrives unclipped and unflagged, and it is the simulator's saturation to the
    vehicle's limit (the same as in process) that acts on it."""
    from quadarm_sim.vehicle import load_vehicle

    limit = load_vehicle().arm.joint_torque_limit_nm
    codec = JointBusCodec()
    sig = codec.db.get_message_by_name("JointTorqueC").get_signal_by_name("Tau5")
    lo, hi = torque_range_nm()
    assert (lo, hi) == (sig.minimum, sig.maximum)
    between = (limit + hi) / 2
    tau = np.array([between, -between, limit, 0.0, 0.0])
    asm = FrameAssembler("torque")
    out = [asm.add(*codec.decode(f)) for f in codec.encode_torque(JointTorque(3, tau, 0))][-1]
    assert out.saturated_mask == 0
    np.testing.assert_allclose(out.joint_torque_nm, tau, rtol=0, atol=TAU_RESOLUTION_NM)
    assert np.all(np.abs(out.joint_torque_nm[:2]) > limit)
    assert np.array_equal(np.clip(out.joint_torque_nm, -limit, limit)[:2], [limit, -limit])


def test_ned_conversions_both_ways():
    enu = NedConversion("enu")
    np.testing.assert_allclose(enu.position_to_ned([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
    # facing east (ENU yaw 0) is NED yaw +pi/2; pitching nose up is positive in both
    np.testing.assert_allclose(enu.euler_to_ned([0.0, 0.0, 0.0]), [np.pi / 2, 0, 0], atol=1e-15)
    nwu = NedConversion("nwu")
    np.testing.assert_allclose(nwu.euler_to_ned([0.2, 0.1, 0.3]), [-0.2, -0.1, 0.3], atol=1e-12)
    rng = np.random.default_rng(1)
    for conv in (enu, nwu):
        for _ in range(50):
            e = np.array([rng.uniform(-3, 3), rng.uniform(-1.4, 1.4), rng.uniform(-3, 3)])
            np.testing.assert_allclose(conv.euler_from_ned(conv.euler_to_ned(e)), e, atol=1e-12)
            p = rng.normal(size=3)
            np.testing.assert_allclose(conv.position_from_ned(conv.position_to_ned(p)), p)


def test_mavlink_round_trip_float32_and_bad_input_counted():
    tx = MavlinkCodec(1, 191, (1, 1), ())
    rx = MavlinkCodec(1, 1, (1, 191), ("HIL_ACTUATOR_CONTROLS",))
    f = np.array([5.123456, -8.5, 19.25, 0.001])
    data = tx.pack(tx.actuator_controls(123 * 4000, f, 100.0))
    (msg,) = rx.parse(data)
    assert msg.time_usec == 492000
    np.testing.assert_allclose(np.array(msg.controls[:4]) * 100.0, f, rtol=1e-6, atol=1e-6)
    bad = bytearray(data)
    bad[-1] ^= 0xFF
    assert rx.parse(bytes(bad)) == []
    assert rx.parse(data[:9]) == []
    other = MavlinkCodec(7, 1, (1, 1), ())
    assert rx.parse(other.pack(other.actuator_controls(0, f, 100.0))) == []
    c = rx.counters
    assert (c.received, c.malformed, c.unexpected_sender) == (1, 2, 1)
    assert rx.parse(data) != []          # the receiver goes on


def _start_run(tmp_path, name, transport="wire", seed=2) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "quadarm_sitl.cli", "run", "--transport", transport, "--quiet",
         "--seed", str(seed), "--summary", str(tmp_path / f"{name}.json"),
         "--trace", str(tmp_path / f"{name}.npz")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _result(tmp_path, name, proc: subprocess.Popen):
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, out + err
    return (json.loads((tmp_path / f"{name}.json").read_text()),
            np.load(tmp_path / f"{name}.npz")["ee"])


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The paper task twice over the wire in lockstep and once in process, all at once (a
    lockstep flight is the same however busy the machine)."""
    tmp = tmp_path_factory.mktemp("wire")
    procs = {"wire1": _start_run(tmp, "wire1"), "wire2": _start_run(tmp, "wire2"),
             "inproc": _start_run(tmp, "inproc", transport="inproc")}
    return {name: _result(tmp, name, proc) for name, proc in procs.items()}


def test_lockstep_wire_runs_are_identical(runs):
    (a, ta), (b, tb) = runs["wire1"], runs["wire2"]
    assert a["wire"]["can_interface"] == "udp_multicast" or a["wire"]["can_interface"] == "socketcan"
    assert_same_summary(a, b)
    assert np.array_equal(ta, tb)


def test_lockstep_wire_reproduces_the_inproc_run(runs):
    (w, tw), (i, ti) = runs["wire1"], runs["inproc"]
    assert w["stable"] and i["stable"]
    assert tw.shape == ti.shape
    assert np.array_equal(tw[:, 0], ti[:, 0])
    assert np.max(np.abs(tw[:, 1:4] - ti[:, 1:4])) <= WIRE_EE_POS_BOUND_M
    assert np.max(np.abs(tw[:, 4:] - ti[:, 4:])) <= WIRE_EE_ROT_BOUND_RAD
    assert w["ee_pos_err_max_m"] == pytest.approx(i["ee_pos_err_max_m"], abs=WIRE_EE_POS_BOUND_M)


def test_wire_section_counts_every_stream(runs):
    w = runs["wire1"][0]["wire"]
    ticks = w["lockstep"]["ticks"]
    assert ticks == 9000 and w["controller"]["steps"] == 9000
    c2s, s2c = w["mavlink_controller_to_sim"], w["mavlink_sim_to_controller"]
    # distinct messages; `sent` and `received` also hold the re-sends of a slow machine
    assert c2s["messages"] == 2 * ticks + 36     # controls + telemetry + 1 Hz of sim time
    assert s2c["messages"] == 2 * 900 + 36       # 25 Hz pose pairs + 1 Hz heartbeats
    resent = w["lockstep"]["resends"] > 0
    for link in (c2s, s2c, w["can_joint_torque"], w["can_joint_state"]):
        assert link["received"] == link["sent"]
    assert w["can_joint_torque"]["sent"] >= 3 * ticks and w["can_joint_state"]["sent"] >= 3 * ticks
    if not resent:
        assert c2s["heartbeats_received"] == 36
        assert w["can_joint_torque"]["sent"] == 3 * ticks
    for stream in ("mavlink_sim_to_controller", "mavlink_controller_to_sim",
                   "can_joint_state", "can_joint_torque"):
        assert w[stream]["malformed"] == 0 and w[stream]["dropped"] == 0, stream
    assert w["lockstep"]["reply_latency_ms"]["p50"] > 0


def test_assembler_completes_the_current_tick_however_many_ticks_stay_partial():
    codec = JointBusCodec()
    asm = FrameAssembler("state")
    for tick in range(20):              # 20 ticks whose C frame was lost
        a, b, _c = codec.encode_state(JointState(tick, np.zeros(5), 0, True, False))
        assert asm.add(*codec.decode(a)) is None and asm.add(*codec.decode(b)) is None
    frames = codec.encode_state(JointState(20, np.ones(5), 0, True, False))
    out = [asm.add(*codec.decode(f)) for f in frames][-1]
    assert out is not None and out.tick == 20
