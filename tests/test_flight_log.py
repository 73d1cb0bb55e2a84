"""Flight logs: MCAP valid by the spec, decodable with their schemas, reproducible in
lockstep, analysable to the run's own summary, exportable to the field's formats, and
readable after the run was killed."""

import json
import os
import signal
import subprocess
import sys
import time

import can
import jsonschema
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from conftest import cmdline, descendants
from identity import (assert_same_log, assert_same_summary, log_messages, resends,
                      without_resends)
from quadarm_sitl.analysis.recompute import METRIC_KEYS
from quadarm_sitl.flightlog import topics as T
from quadarm_sitl.flightlog.reader import read_log
from quadarm_sitl.flightlog.recorder import JSON_CHANNELS
from quadarm_sitl.config import shipped_control_rate_hz

CLI = [sys.executable, "-m", "quadarm_sitl.cli"]


def fly(tmp_path, name, *extra, transport="wire", scenario="builtin:short_hop"):
    log, summary = tmp_path / f"{name}.mcap", tmp_path / f"{name}.json"
    proc = subprocess.run([*CLI, "run", "--transport", transport, "--scenario", scenario,
                           "--quiet", "--log", str(log), "--summary", str(summary), *extra],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode in (0, 1), proc.stdout + proc.stderr
    return log, json.loads(summary.read_text())


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("logs")
    return {"wire1": fly(tmp, "wire1"), "wire2": fly(tmp, "wire2"),
            "inproc": fly(tmp, "inproc", transport="inproc"),
            "table2": fly(tmp, "table2", "--gains", "table2", transport="inproc",
                          scenario="builtin:paper_helix")}


def test_two_lockstep_runs_give_identical_logs(logs):
    (log_a, summary_a), (log_b, summary_b) = logs["wire1"], logs["wire2"]
    assert len(log_messages(log_a)) > 10000
    assert_same_log(log_a, log_b)
    assert_same_summary(summary_a, summary_b)
    for path in (log_a, log_b):
        log = log_messages(path)
        if not resends(log):
            assert len(without_resends(log)) == len(log) - 6   # only EndOfRun's: 2 x 3 frames


def test_mcap_is_valid_and_every_channel_decodes_with_its_schema(logs):
    path = logs["wire1"][0]
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.chunk_indexes and summary.statistics.chunk_count == len(summary.chunk_indexes)
        counts = {}
        validators = {}
        for schema, channel, message in reader.iter_messages():
            counts[channel.id] = counts.get(channel.id, 0) + 1
            if channel.message_encoding == "json":
                v = validators.setdefault(channel.id, jsonschema.Draft202012Validator(
                    json.loads(schema.data)))
                v.validate(json.loads(message.data))
            else:
                assert channel.message_encoding == "protobuf" and schema.encoding == "protobuf"
        assert counts == {k: v for k, v in summary.statistics.channel_message_counts.items() if v}
        for _s, _channel, _m, decoded in reader.iter_decoded_messages(
                topics=[T.TF, T.EE_ACTUAL_POSE]):
            assert decoded.DESCRIPTOR.full_name in ("foxglove.FrameTransforms",
                                                    "foxglove.PoseInFrame")
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    still_air = set(JSON_CHANNELS) - set(T.WORLD_TOPICS)     # a world's: when it has one
    assert still_air <= {c.topic for c in summary.channels.values()}
    run = meta["run"]
    assert run["seed"] == "1" and run["transport"] == "wire"
    assert json.loads(run["config"])["scenario"]["name"] == "short_hop"
    assert "pin" in json.loads(run["packages"]) and run["git_revision"]


@pytest.mark.parametrize("name", ["wire1", "inproc", "table2"])
def test_analyze_reproduces_the_summary_exactly(logs, tmp_path, name):
    log, run_summary = logs[name]
    out = tmp_path / "analysis"
    proc = subprocess.run([*CLI, "analyze", str(log), "--out", str(out), "--quiet"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    again = json.loads((out / "summary.json").read_text())
    for key in METRIC_KEYS:
        assert again[key] == run_summary[key], key
    assert again == run_summary              # the rest too (tests/test_one_summary.py)
    assert (out / "report.md").exists()


def test_exports_read_back_frame_for_frame_and_message_for_message(logs, tmp_path):
    log_path = logs["wire1"][0]
    out = {k: tmp_path / f"x.{k}" for k in ("tlog", "log", "blf", "asc")}
    proc = subprocess.run([*CLI, "export", str(log_path), "--tlog", str(out["tlog"]),
                           "--candump", str(out["log"]), "--blf", str(out["blf"]),
                           "--asc", str(out["asc"])], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    log = read_log(log_path)
    frames = [(d["arbitration_id"], bytes.fromhex(d["data_hex"]))
              for _t, d in log.topic(T.CAN_JOINT_BUS)]
    distinct = {(t, d["arbitration_id"], d["data_hex"]) for t, d in log.topic(T.CAN_JOINT_BUS)}
    assert len(frames) >= 6 * 1000 + 9          # EndOfRun three times; a re-send adds copies
    assert len(distinct) == 6 * 1000 + 3
    for ext in ("log", "blf", "asc"):
        back = [(m.arbitration_id, bytes(m.data)) for m in can.LogReader(str(out[ext]))]
        assert back == frames, ext
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil
    tlog = mavutil.mavlink_connection(str(out["tlog"]), dialect="common")
    back = []
    while (m := tlog.recv_match()) is not None:
        back.append(bytes(m.get_msgbuf()))
    logged = sorted(((t, d["raw_hex"]) for topic in T.MAVLINK
                     for t, d in log.topic(topic)), key=lambda r: r[0])
    assert back == [bytes.fromhex(h) for _t, h in logged]
    assert len(logged) >= 204 + 2004            # a re-send adds copies of a tick's messages


def _start(tmp_path, *extra):
    log = tmp_path / "killed.mcap"
    proc = subprocess.Popen([*CLI, "run", "--quiet", "--log", str(log), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    return proc, log


def _wait_for_chunks(log, size=300_000, timeout=120):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if log.exists() and log.stat().st_size > size:
            return
        time.sleep(0.1)
    raise TimeoutError("the log did not grow")


@pytest.mark.parametrize("transport", ["inproc", "wire"])
def test_a_sigkilled_run_leaves_a_log_analyze_reads_up_to_the_kill(tmp_path, transport):
    proc, log = _start(tmp_path, "--transport", transport)
    _wait_for_chunks(log)
    if transport == "inproc":
        proc.send_signal(signal.SIGKILL)           # the process that writes the log
    else:
        # the simulator among the run's own descendants (never a process found by name)
        victims = [pid for pid, _start in descendants(proc.pid)
                   if " -m quadarm_sitl.cli sim " in cmdline(pid)]
        assert victims, "simulator not found"
        for pid in victims:
            os.kill(pid, signal.SIGKILL)
    proc.wait(60)
    partial = read_log(log)
    assert not partial.complete
    n_truth = len(partial.topic(T.TRUTH))
    assert n_truth > 100
    out = tmp_path / "analysis"
    res = subprocess.run([*CLI, "analyze", str(log), "--out", str(out), "--quiet"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "cut short" in res.stderr
    s = json.loads((out / "summary.json").read_text())
    assert 0 < s["sim_time_s"] < 36 and s["log_complete"] is False
    assert s["sim_time_s"] == pytest.approx(n_truth / shipped_control_rate_hz(), abs=0.01)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_sigint_and_sigterm_finalise_the_log(tmp_path, sig):
    proc, log = _start(tmp_path, "--transport", "inproc")
    _wait_for_chunks(log)
    proc.send_signal(sig)
    proc.wait(60)
    assert proc.returncode == 130
    with open(log, "rb") as f:
        assert make_reader(f, validate_crcs=True).get_summary() is not None
    assert read_log(log).complete
