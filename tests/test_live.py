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
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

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


STEP = re.compile(r"\.([A-Za-z_]\w*)|\[(\d+)\]")     # a message path's .field or [index]


def _layout() -> dict:
    return json.loads(layout_path().read_text())


def _message_paths(layout: dict) -> list[str]:
    """What the layout's panels read of the messages: every plot's series, every raw view's
    topic. (The 3-D panel's `publish` topics are what it would send on a click: not read.)"""
    panels = layout["configById"].values()
    return ([p["value"] for cfg in panels for p in cfg.get("paths", [])]
            + [cfg["topicPath"] for cfg in panels if "topicPath" in cfg])


def _split(path: str) -> tuple[str, list[str | int]]:
    """A Foxglove message path as (topic, the fields and indices into its message)."""
    topic = next((t for t in sorted(T.ALL, key=len, reverse=True)
                  if path == t or path.startswith((t + ".", t + "["))), None)
    assert topic is not None, f"{path}: on no topic the log writes"
    rest = path[len(topic):]
    steps = list(STEP.finditer(rest))
    assert "".join(m.group(0) for m in steps) == rest, f"{path}: not a path of fields"
    return topic, [m.group(1) or int(m.group(2)) for m in steps]


def _schema_at(schema: dict, steps: list, path: str) -> dict | None:
    """The JSON Schema of the field `steps` leads to, or None past an object the schema
    leaves open (its fields: those of a flown flight's messages, checked below)."""
    for step in steps:
        if isinstance(step, int):
            assert schema.get("type") == "array" and step < schema.get("maxItems", 0), \
                f"{path}: [{step}] is no index of the schema's array"
            schema = schema["items"]
        elif "properties" not in schema:
            return None
        else:
            assert step in schema["properties"], f"{path}: {step!r} is no field of the schema"
            schema = schema["properties"][step]
    return schema


def _is_number(schema: dict) -> bool:
    kinds = schema.get("type")
    return "number" in (kinds if isinstance(kinds, list) else [kinds])


def _frames_of(transforms) -> set[str]:
    return {f for parent, child, *_ in transforms for f in (parent, child)}


def _layout_frames(layout: dict) -> set[str]:
    """The /tf frames the 3-D panel shows, follows and lays its grid in."""
    panel = layout["configById"]["3D!vehicle"]
    return ({name.removeprefix("frame:") for name in panel["transforms"]}
            | {panel["followTf"]} | {layer["frameId"] for layer in panel["layers"].values()
                                      if "frameId" in layer})


def test_the_layout_plots_only_fields_the_log_schemas_have():
    """Every field path of the shipped Foxglove layout, to its last nested field and index,
    is one of its topic's schema, and a plot's a number; the 3-D panel's topics are
    Foxglove messages the log writes, its frames those the plant's frame tree gives /tf;
    every panel is placed in the layout and every place is a panel."""
    from quadarm_sitl.config import load_run_config
    from quadarm_sitl.flight.inputs import flight_start

    layout = _layout()
    paths = _message_paths(layout)
    assert paths
    for path in paths:
        topic, steps = _split(path)
        assert topic in JSON_CHANNELS, f"{path}: a plot of a protobuf topic (not checked here)"
        leaf = _schema_at(JSON_CHANNELS[topic][1], steps, path)
        if steps and leaf is not None:
            assert _is_number(leaf), f"{path}: plots a {leaf.get('type')}, not a number"
    panel = layout["configById"]["3D!vehicle"]
    assert panel["topics"] and all(t in PROTOBUF_CHANNELS for t in panel["topics"]), \
        panel["topics"]
    plant, _sensors, _reference = flight_start(load_run_config())
    assert not _layout_frames(layout) - _frames_of(plant.frame_tree()), "frames no /tf has"

    def placed(node):
        return [node] if isinstance(node, str) else [*placed(node["first"]),
                                                     *placed(node["second"])]
    assert sorted(placed(layout["layout"])) == sorted(layout["configById"])


@pytest.mark.slow
@pytest.mark.netns
@pytest.mark.skipif(not have_netns(), reason="no private network namespace here")
def test_every_field_the_layout_plots_is_in_a_flown_lockstep_log(tmp_path):
    """A lockstep flight over the wire, logged: every path the layout reads is in every
    message of its topic (a number or null: a rate is null until a second has passed) and
    a number in the last; the /tf messages hold the frames the 3-D panel shows, and its
    topics are in the log (a world's: when the flight has one)."""
    log = tmp_path / "flight.mcap"
    r = subprocess.run([*CLI, "run", "--quiet", "--scenario", "builtin:short_hop",
                        "--log", str(log)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    layout = _layout()
    wanted = {_split(p)[0] for p in _message_paths(layout)}
    flight = read_log(log, topics=tuple(wanted))
    for path in _message_paths(layout):
        topic, steps = _split(path)
        records = [d for _t, d in flight.topic(topic)]
        assert records, f"{path}: no message on {topic}"
        for record in records:
            value = record
            for step in steps:
                assert isinstance(value, (dict, list)), f"{path}: {step!r} of a {value!r}"
                assert (step in value) if isinstance(value, dict) else step < len(value), \
                    f"{path}: no {step!r} in {value}"
                value = value[step]
            if steps:
                assert value is None or isinstance(value, (int, float)), (path, value)
        if steps:
            assert isinstance(value, (int, float)), f"{path}: {value!r} in the last message"
    with open(log, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        logged = {c.topic for c in reader.get_summary().channels.values()}
        transforms = [(x.parent_frame_id, x.child_frame_id)
                      for *_, tf in reader.iter_decoded_messages(topics=[T.TF])
                      for x in tf.transforms]
    assert not _layout_frames(layout) - _frames_of(transforms), "frames not in the log's /tf"
    assert set(layout["configById"]["3D!vehicle"]["topics"]) - set(T.WORLD_TOPICS) <= logged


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


def test_the_relay_carries_a_feeds_topics_to_a_client_and_its_subscriptions_back():
    """`run --live` over the wire, without the flight: a LiveFeed on the relay's socketpair
    end advertises a topic, the relay's server shows it to a client, the client's
    subscription reaches the feed, and the feed's message reaches the client."""
    import os
    from quadarm_sitl.flightlog.live import ChannelSpec, LiveFeed, LiveRelay
    relay = LiveRelay(port=0)
    feed = LiveFeed(os.dup(relay.inner.fileno()))
    client = FoxgloveClient(relay.view.url)
    try:
        schema = json.dumps({"type": "object", "properties": {"n": {"type": "number"}}})
        feed.advertise("/probe", ChannelSpec("json", "Probe", "jsonschema", schema.encode()))
        channel = client.wait_for_topics(["/probe"])["/probe"]
        assert not feed.wants("/probe")                    # nobody subscribes yet
        client.subscribe([channel])
        deadline = time.monotonic() + 5.0
        while not feed.wants("/probe") and time.monotonic() < deadline:
            time.sleep(0.01)
        assert feed.wants("/probe"), "the subscription did not reach the feed"
        feed.publish("/probe", 123_456_789, b'{"n": 7}')
        got = None
        while got is None and time.monotonic() < deadline:
            got = client.receive(deadline - time.monotonic())
        assert got == ("/probe", 123_456_789, {"n": 7})
    finally:
        client.close()
        feed.close()
        relay.close()
