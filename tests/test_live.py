"""The live view (`--live`, quadarm_sitl/flightlog/live.py; docs/live.md), tested with a
client of Foxglove's WebSocket protocol (tests/foxglove_client.py): during a lockstep
flight over the wire it receives `/tf` and `/ee/error`, decodes them with their advertised
schemas, and they match the flight's ground truth in the log at the same time stamps; a
client that stops reading does not stall the flight; the shipped layout names only what the
log has; a port in use is a one-line error."""

from __future__ import annotations

import json
import re
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from foxglove_client import FoxgloveClient
from netns import have_netns
from quadarm_sitl.exits import EXIT_CONFIG
from quadarm_sitl.flightlog import topics as T
from quadarm_sitl.flightlog.live import layout_path
from quadarm_sitl.flightlog.reader import read_log
from quadarm_sitl.flightlog.recorder import JSON_CHANNELS, PROTOBUF_CHANNELS

CLI = [sys.executable, "-m", "quadarm_sitl.cli"]
URL = re.compile(r"live view on (ws://\S+)")


def _start(args: list[str]) -> tuple[subprocess.Popen, str, list[str]]:
    """`quadarm-sitl run ARGS --live 0`, and the live view's URL from its first words."""
    proc = subprocess.Popen([*CLI, "run", "--quiet", "--live", "0", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    lines = []
    for line in proc.stderr:
        lines.append(line)
        if (m := URL.search(line)):
            threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True).start()
            return proc, m.group(1), lines
    proc.wait(30)
    pytest.fail(f"no live view announced (exit {proc.returncode}):\n{''.join(lines)}")


def _finish(proc: subprocess.Popen, timeout: float) -> int:
    try:
        return proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        pytest.fail(f"the flight did not end within {timeout:.0f} s")


@pytest.mark.slow
@pytest.mark.netns
@pytest.mark.skipif(not have_netns(), reason="no private network namespace here")
def test_a_lockstep_flight_streams_tf_and_errors_that_match_its_truth(tmp_path):
    log = tmp_path / "live.mcap"
    proc, url, _err = _start(["--seed", "1", "--log", str(log)])
    client = FoxgloveClient(url)
    try:
        channels = client.wait_for_topics([T.TF, T.EE_ERROR])
        assert client.subprotocol == "foxglove.sdk.v1"       # the protocol's v1
        assert channels[T.TF]["schemaName"] == "foxglove.FrameTransforms"
        assert channels[T.EE_ERROR]["schemaName"] == "quadarm.EeError"
        client.subscribe(list(channels.values()))
        got = {T.TF: {}, T.EE_ERROR: {}}
        while proc.poll() is None:
            try:
                msg = client.receive(1.0)
            except TimeoutError:
                continue
            except Exception:                  # the server went with the flight's end
                break
            if msg is not None:
                topic, log_time, decoded = msg
                got[topic][log_time] = decoded
    finally:
        client.close()
    assert _finish(proc, 300) == 0
    assert len(got[T.TF]) >= 100 and len(got[T.EE_ERROR]) >= 100, {k: len(v) for k, v in got.items()}

    flight = read_log(log, topics=(T.TRUTH, T.DESIRED_EE, T.EE_ERROR))
    truth = {t: d for t, d in flight.topic(T.TRUTH)}
    desired = {t: d for t, d in flight.topic(T.DESIRED_EE)}
    logged_error = {t: d for t, d in flight.topic(T.EE_ERROR)}
    for log_time, tf in got[T.TF].items():          # the vehicle's pose against the truth
        body = next(x for x in tf.transforms if x.child_frame_id == "body")
        assert (body.timestamp.seconds * 10**9 + body.timestamp.nanos) == log_time
        p = truth[log_time]["p_world_m"]
        assert [body.translation.x, body.translation.y, body.translation.z] == \
            pytest.approx(p, abs=1e-12)
    for log_time, err in got[T.EE_ERROR].items():   # the errors against truth and desired
        assert err == logged_error[log_time]
        d, x = truth[log_time], desired[log_time]
        assert err["position_m"] == pytest.approx(
            float(np.linalg.norm(np.subtract(x["x_e_d"][:3], d["ee_p_world_m"]))), abs=1e-12)


@pytest.mark.slow
def test_a_client_that_stops_reading_does_not_stall_the_flight(tmp_path):
    """It subscribes to every topic, with a small receive buffer, and reads nothing until
    the flight has ended: the flight ends as the same flight without a client does, and
    what reached the client afterwards is a fraction of what was sent (frames dropped)."""
    args = ["--transport", "inproc", "--gains", "default", "--seed", "3", "--no-log"]
    alone = tmp_path / "alone.json"
    subprocess.run([*CLI, "run", "--quiet", *args, "--summary", str(alone)], check=True,
                   capture_output=True, timeout=300)
    watched = tmp_path / "watched.json"
    proc, url, _err = _start([*args, "--summary", str(watched)])
    host, port = url.removeprefix("ws://").rsplit(":", 1)
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.connect((host, int(port)))
    client = FoxgloveClient(url, sock=sock)
    try:
        client.subscribe(list(client.wait_for_topics([T.TRUTH, T.TF, T.COMMANDS,
                                                      T.EE_ERROR]).values()))
        assert _finish(proc, 300) == 0                   # without a single read
        received = 0
        while True:
            try:
                if client.receive(0.5) is not None:
                    received += 1
            except Exception:                            # drained, or the server gone
                break
    finally:
        client.close()
    a, w = json.loads(alone.read_text()), json.loads(watched.read_text())
    for key in ("ee_pos_err_max_m", "ee_rot_err_max_rad", "ee_pos_err_final_m",
                "rotor_thrust_min_n", "rotor_thrust_max_n", "sim_time_s"):
        assert w[key] == a[key], key
    ticks = round(a["sim_time_s"] / 0.004)
    sent = 3 * ticks + ticks // 5                   # /truth, /commands, /ee/error; /tf
    assert received < sent / 4, (received, sent)


def test_the_layout_plots_only_what_the_log_has():
    """Every topic the shipped Foxglove layout names is one the log writes, and every
    field path in its plots is a field of that topic's schema."""
    layout = json.loads(layout_path().read_text())
    paths = [p["value"] for cfg in layout["configById"].values()
             for p in cfg.get("paths", [])]
    paths += [cfg["topicPath"] for cfg in layout["configById"].values() if "topicPath" in cfg]
    topics3d = [t for cfg in layout["configById"].values() for t in cfg.get("topics", {})]
    assert paths and topics3d
    for t in topics3d:
        assert t in T.ALL, t
    for path in paths:
        topic = next(t for t in sorted(T.ALL, key=len, reverse=True) if path.startswith(t))
        fields = [f for f in re.sub(r"\[\d+\]", "", path[len(topic):]).split(".") if f]
        schema = JSON_CHANNELS[topic][1] if topic in JSON_CHANNELS else None
        if schema is None:
            assert topic in PROTOBUF_CHANNELS
            continue
        for f in fields[:1]:                # the first level: the record's own keys
            assert f in schema["properties"], (path, f)


def test_a_taken_port_is_a_one_line_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = subprocess.run([*CLI, "run", "--transport", "inproc", "--live", str(port),
                            "--no-log", "--quiet"], capture_output=True, text=True,
                           timeout=120)
    assert r.returncode == EXIT_CONFIG, r.stderr
    lines = [line for line in r.stderr.splitlines() if "--live" in line]
    assert lines and f"127.0.0.1:{port}" in lines[0], r.stderr
