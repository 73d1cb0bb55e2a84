"""MAVSDK (the client QGroundControl's conventions are written into) as the ground station
of a lockstep paper flight, `quadarm-sitl run --gcs PORT` (docs/ground-station.md): it
discovers the vehicle, names its mode, reads every parameter equal to the run's, gets
every stream a ground station expects, and has each command it sends answered; and the
flight is the flight without it.

The MAVSDK server is the binary its wheel ships, started by the test on a gRPC port of its
own (the machine is shared) and stopped by it."""

import asyncio
import json
import socket
import subprocess
import sys
from pathlib import Path

import pytest

import mavsdk_grpc as mavsdk
from identity import summary_differences
from netns import have_netns

PY = [sys.executable, "-m", "quadarm_sitl.cli"]
SERVER = Path(mavsdk.__file__).parent / "bin" / "mavsdk_server"
# the paper task's parameters (SPEC.md "The run's parameters"), as integers where INT32
INT_PARAMS = {"QS_DT_US": 4000, "QS_RUN_TICKS": 9000, "QS_SIM_SYSID": 1, "QS_SIM_COMPID": 1,
              "QS_CTL_SYSID": 1, "QS_CTL_COMPID": 191, "QS_TELEMETRY": 1}
FLOAT_PARAMS = {"QS_CTRL_HZ": 250.0, "QS_POSE_HZ": 25.0, "QS_JOINT_HZ": 250.0,
                "QS_THRUST_FS": 100.0}

pytestmark = pytest.mark.skipif(not have_netns(), reason="cannot make a private network "
                                "namespace here (unshare -rn, ip)")


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _first(stream, timeout_s: float = 10.0):
    async def get():
        async for item in stream:
            return item
    return await asyncio.wait_for(get(), timeout_s)


async def _ask(drone) -> dict:
    """What MAVSDK reads of the vehicle, and how it takes the writes and the goto."""
    async for state in drone.core.connection_state():
        if state.is_connected:
            break
    seen = {"mode": (await _first(drone.telemetry.flight_mode())).name,
            "armed": await _first(drone.telemetry.armed()),
            "health": await _first(drone.telemetry.health()),
            "position": await _first(drone.telemetry.position()),
            "home": await _first(drone.telemetry.home()),
            "landed": (await _first(drone.telemetry.landed_state())).name,
            "battery": await _first(drone.telemetry.battery()),
            "quaternion": await _first(drone.telemetry.attitude_quaternion())}
    params = await asyncio.wait_for(drone.param.get_all_params(), 30)
    seen["int_params"] = {p.name: p.value for p in params.int_params}
    seen["float_params"] = {p.name: p.value for p in params.float_params}
    seen["version"] = await asyncio.wait_for(drone.info.get_version(), 10)
    seen["uid"] = (await asyncio.wait_for(drone.info.get_identification(), 10)).legacy_uid
    try:
        await asyncio.wait_for(drone.param.set_param_int("QS_DT_US", 5000), 30)
        seen["set_param"] = "accepted"
    except mavsdk.param.ParamError as exc:
        seen["set_param"] = exc._result.result.name
    try:
        await asyncio.wait_for(drone.action.goto_location(40.641, 15.801, 805.0, 0.0), 30)
        seen["goto"] = "accepted"
    except mavsdk.action.ActionError as exc:
        seen["goto"] = exc._result.result.name
    return seen


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """The lockstep paper flight with MAVSDK attached: (what MAVSDK saw, the summary)."""
    tmp = tmp_path_factory.mktemp("mavsdk")
    gcs_port, grpc_port = _free_port(socket.SOCK_DGRAM), _free_port(socket.SOCK_STREAM)
    server = subprocess.Popen([str(SERVER), "-p", str(grpc_port),
                               f"udpin://127.0.0.1:{gcs_port}"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    run = None
    try:
        run = subprocess.Popen([*PY, "run", "--scenario", "builtin:paper_helix", "--no-log",
                                "--quiet", "--summary", str(tmp / "s.json"),
                                "--gcs", str(gcs_port)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        drone = mavsdk.System(mavsdk_server_address="127.0.0.1", port=grpc_port)

        async def attach():
            await drone.connect()
            return await _ask(drone)
        seen = asyncio.run(attach())
        out, err = run.communicate(timeout=600)
        assert run.returncode == 0, out + err
        return seen, json.loads((tmp / "s.json").read_text())
    finally:
        for proc in (run, server):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()


def test_mavsdk_names_the_mode_and_reads_every_parameter_as_the_run_has_it(flight):
    seen, _summary = flight
    assert seen["mode"] == "OFFBOARD"        # MAVSDK's name for ArduCopter's GUIDED (4)
    assert seen["armed"] is True
    assert seen["int_params"] == INT_PARAMS
    assert seen["float_params"] == FLOAT_PARAMS
    assert (seen["version"].flight_sw_major, seen["version"].flight_sw_minor) == (0, 1)
    assert seen["uid"] != 0


def test_mavsdk_gets_every_stream_a_ground_station_expects(flight):
    seen, _summary = flight
    health = seen["health"]
    assert all([health.is_gyrometer_calibration_ok, health.is_accelerometer_calibration_ok,
                health.is_magnetometer_calibration_ok, health.is_local_position_ok,
                health.is_global_position_ok, health.is_home_position_ok,
                health.is_armable])
    home, position = seen["home"], seen["position"]
    assert (home.latitude_deg, home.longitude_deg) == pytest.approx((40.64, 15.80), abs=1e-7)
    assert home.absolute_altitude_m == pytest.approx(800.0, abs=1e-3)
    # the paper task flies within a few metres of the origin: 1e-4 deg of latitude is 11 m
    assert position.latitude_deg == pytest.approx(40.64, abs=1e-4)
    assert position.longitude_deg == pytest.approx(15.80, abs=1e-4)
    assert position.relative_altitude_m == pytest.approx(
        position.absolute_altitude_m - 800.0, abs=2e-3)
    assert seen["landed"] == "IN_AIR"
    assert seen["battery"].voltage_v == pytest.approx(11.1, abs=1e-3)
    assert seen["battery"].remaining_percent == pytest.approx(100.0)
    q = seen["quaternion"]
    assert q.w ** 2 + q.x ** 2 + q.y ** 2 + q.z ** 2 == pytest.approx(1.0, abs=1e-6)


def test_every_command_mavsdk_sends_is_answered(flight):
    seen, _summary = flight
    assert seen["set_param"] == "READ_ONLY"     # a refused write, not a time-out
    assert seen["goto"] == "UNSUPPORTED"        # COMMAND_INT acked, not a time-out


def test_the_flight_with_mavsdk_attached_is_the_flight_without(flight, tmp_path):
    _seen, summary = flight
    assert summary["wire"]["ground_station"]["requests"] > 0
    alone = subprocess.run([*PY, "run", "--scenario", "builtin:paper_helix", "--no-log",
                            "--quiet", "--summary", str(tmp_path / "alone.json")],
                           capture_output=True, text=True, timeout=600)
    assert alone.returncode == 0, alone.stdout + alone.stderr
    reference = json.loads((tmp_path / "alone.json").read_text())
    assert summary_differences(summary, reference, apart=("wire.ground_station",)) == []
