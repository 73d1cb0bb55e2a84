"""Bad input on the command line ends with one line and exit status 2, never a traceback;
options that would be ignored are refused; a log cut by a kill is recovered into a
complete, indexed MCAP."""

import json
import os
import struct
import subprocess
import sys

import pytest
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader

from quadarm_sitl.flightlog.reader import read_log

CLI = [sys.executable, "-m", "quadarm_sitl.cli"]
INPROC = ["--transport", "inproc", "--quiet"]
HOP = [*INPROC, "--scenario", "builtin:short_hop"]


def cli(*args, timeout=120, **kwargs):
    if "stdout" not in kwargs:
        kwargs["capture_output"] = True
    return subprocess.run([*CLI, *map(str, args)], text=True, timeout=timeout, **kwargs)


def assert_one_line_error(proc, *words):
    """Exit status 2 and one line on stderr that holds every one of `words`."""
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    for word in words:
        assert word in lines[0], lines[0]


@pytest.fixture(scope="module")
def flight_log(tmp_path_factory):
    """A complete log of a short in-process flight."""
    log = tmp_path_factory.mktemp("flight") / "hop.mcap"
    proc = cli("run", *HOP, "--log", log)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return log


@pytest.fixture
def cut_log(flight_log, tmp_path):
    """The flight log truncated at 60 % of its size, as a SIGKILL leaves it: no summary
    section, a partial last chunk."""
    data = flight_log.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:int(len(data) * 0.6)])
    return cut


# --------------------------------------------------------------------------------------
# Item 10: one line, exit 2, where a traceback was

@pytest.mark.parametrize("command", [
    ["run", *HOP, "--no-log", "--scenario", "folder"],
    ["run", *HOP, "--no-log", "--config", "folder"],
    ["analyze", "folder"],
    ["export", "folder", "--tlog", "x.tlog"],
    ["recover", "folder"],
])
def test_a_directory_where_a_file_belongs_is_a_one_line_error(command):
    os.mkdir("folder")
    assert_one_line_error(cli(*command), "folder", "is a directory")


def test_a_binary_config_file_is_a_one_line_error():
    with open("run.toml", "wb") as f:
        f.write(bytes(range(256)) * 4)
    assert_one_line_error(cli("run", *HOP, "--no-log", "--config", "run.toml"),
                          "run.toml", "not valid TOML", "UTF-8")


@pytest.mark.parametrize("text, words", [
    ("[wire]\nsim_port = 70000\n", ["run.toml: run.wire.sim_port: 70000 out of range"]),
    ('scenario = "s.toml"\n', ["s.toml: file not found"]),
    ('scenario = "hop.toml"\n', ["hop.toml: scenario.duration_s"]),
    ('gains = "tabel2"\n', ["builtin:gains: gains: no profile 'tabel2'"]),
])
def test_config_errors_name_the_file_they_come_from(text, words):
    with open("run.toml", "w") as f:
        f.write(text)
    with open("hop.toml", "w") as f:
        f.write('name = "hop"\nduration_s = -1.0\n')
    assert_one_line_error(cli("run", *INPROC, "--no-log", "--config", "run.toml"), *words)


def test_config_errors_of_command_line_values_say_so():
    assert_one_line_error(cli("run", *HOP, "--no-log", "--seed", "-1"),
                          "command line: run.seed: -1 out of range")
    assert_one_line_error(cli("run", *HOP, "--no-log", "--fault", "can.loss=2"),
                          "command line: run.faults.can.loss")


def test_export_creates_missing_folders_as_run_log_does(flight_log):
    proc = cli("export", flight_log, "--tlog", "new/dir/x.tlog", "--candump", "new/can/x.log")
    assert proc.returncode == 0, proc.stderr
    assert os.path.isfile("new/dir/x.tlog") and os.path.isfile("new/can/x.log")


def test_export_to_a_path_that_cannot_be_written_is_a_one_line_error(flight_log):
    with open("a_file", "w") as f:
        f.write("not a folder")
    assert_one_line_error(cli("export", flight_log, "--tlog", "a_file/x.tlog"),
                          "a_file/x.tlog")
    assert_one_line_error(cli("export", flight_log, "--asc", "a_file/x.asc"), "a_file/x.asc")


def test_export_of_a_file_that_is_not_mcap_fails_and_writes_nothing():
    with open("notes.txt", "w") as f:
        f.write("this is not a flight log\n" * 100)
    assert_one_line_error(cli("export", "notes.txt", "--tlog", "x.tlog"),
                          "notes.txt", "not an MCAP file")
    assert not os.path.exists("x.tlog")
    assert_one_line_error(cli("analyze", "notes.txt"), "notes.txt", "not an MCAP file")


def _closed_pipe():
    """The writing end of a pipe whose reader has gone, as `| head -2` leaves it."""
    read_end, write_end = os.pipe()
    os.close(read_end)
    return write_end


@pytest.mark.parametrize("command", ["run", "export", "recover"])
def test_a_closed_stdout_ends_the_command_quietly(command, flight_log):
    argv = {"run": ["run", *HOP, "--no-log", "--summary", "s.json"],
            "export": ["export", flight_log, "--tlog", "x.tlog"],
            "recover": ["recover", flight_log, "-o", "copy.mcap"]}[command]
    stdout = _closed_pipe()
    try:
        proc = cli(*argv, stdout=stdout, stderr=subprocess.PIPE)
    finally:
        os.close(stdout)
    assert proc.returncode == 141, proc.stderr
    assert proc.stderr == ""
    if command == "run":
        assert json.loads(open("s.json").read())["stable"] is True   # written all the same


# --------------------------------------------------------------------------------------
# Item 11: options that would be ignored are refused

@pytest.mark.parametrize("fault, key", [
    ("udp.loss=0.5", "udp.loss"),
    ("can.controller_to_sim.delay_s=0.01", "can.controller_to_sim.delay_s"),
    ("kill.controller_at_s=1", "kill.controller_at_s"),
    ("sensor.pose_dropout_s=[1, 2]", "sensor.pose_dropout_s"),
])
def test_faults_are_refused_in_process(fault, key):
    proc = cli("run", *HOP, "--log", "x.mcap", "--fault", fault)
    assert_one_line_error(proc, key, "wire run only", "--transport wire")
    assert not os.path.exists("x.mcap")           # it did not fly


def test_a_faults_table_is_refused_in_process():
    with open("run.toml", "w") as f:
        f.write('scenario = "builtin:short_hop"\n[faults.udp]\nduplicate = 0.1\n')
    proc = cli("run", *INPROC, "--no-log", "--config", "run.toml")
    assert_one_line_error(proc, "udp.duplicate", "wire run only")


@pytest.mark.parametrize("command", ["run", "sim", "controller"])
def test_a_negative_instance_is_refused(command):
    extra = HOP + ["--no-log"] if command == "run" else []
    proc = cli(command, *extra, "--instance", "-1", timeout=60)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr
    assert "argument --instance: -1" in proc.stderr.strip().splitlines()[-1]


@pytest.mark.parametrize("instance, words", [
    (6000, ["--instance 6000", "wire.sim_port", "74600", "65535"]),
    (300, ["--instance 300", "wire.can_group", "239.74.163.302"]),
])
@pytest.mark.parametrize("command", ["sim", "controller"])
def test_an_instance_past_the_last_port_or_group_is_refused(command, instance, words):
    assert_one_line_error(cli(command, "--instance", instance, timeout=60), *words)


SWEEP_OF_ONE = '[base]\nscenario = "builtin:short_hop"\n[axes]\nseed = [1]\n'
TUNE_OF_ONE = ('[tune]\ntrials = 1\nseeds = [1]\nfresh_seeds = [2]\n[base]\n'
               'scenario = "builtin:short_hop"\n[objective]\nee_pos_err_max_m = 0.04\n'
               '[params]\nposition_kp = {uniform = [2.5, 3.5]}\n')


@pytest.mark.parametrize("command, text", [("sweep", SWEEP_OF_ONE), ("tune", TUNE_OF_ONE)])
def test_a_ray_auth_mode_ray_does_not_take_is_a_one_line_error(command, text):
    """Refused before Ray starts (no traceback from inside it): the line after the
    command's banner names RAY_AUTH_MODE and the values Ray takes."""
    with open(f"{command}.toml", "w") as f:
        f.write(text)
    proc = cli(command, f"{command}.toml", "--out", "out", "--address", "127.0.0.1:9",
               env=dict(os.environ, RAY_AUTH_MODE="off"))
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    banner, line = proc.stderr.strip().splitlines()
    assert banner.startswith(f"quadarm-sitl {command} {command}: "), banner
    assert line.startswith("quadarm-sitl: configuration error: RAY_AUTH_MODE='off': Ray "
                           "takes 'token' (the default, when it is unset) or 'disabled'"), line


# --------------------------------------------------------------------------------------
# Item 12: a cut log, recovered into a complete, indexed MCAP

def _indexed_messages(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        return [(ch.topic, m.log_time, m.publish_time, m.sequence, m.data)
                for _s, ch, m in reader.iter_messages()]


def _streamed_messages(path):
    """The messages mcap's stream reader finds before the cut, as _indexed_messages."""
    topics = {}
    rows = []
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f).records:
                if isinstance(record, Channel):
                    topics[record.id] = record.topic
                elif isinstance(record, Message):
                    rows.append((topics[record.channel_id], record.log_time,
                                 record.publish_time, record.sequence, record.data))
        except (McapError, struct.error):          # the cut
            pass
    return rows


def test_recover_writes_a_complete_indexed_copy_of_a_cut_log(cut_log):
    with open(cut_log, "rb") as f, pytest.raises(Exception):
        list(make_reader(f).iter_messages())          # what indexed readers do today
    streamed = read_log(cut_log)
    assert not streamed.complete
    n = sum(len(rows) for rows in streamed.messages.values())
    assert n > 1000

    proc = cli("recover", cut_log)
    assert proc.returncode == 0, proc.stderr
    copy = cut_log.with_name("cut-recovered.mcap")
    assert f"kept {n} messages" in proc.stdout

    indexed = _indexed_messages(copy)
    assert len(indexed) == n
    assert sorted(indexed, key=lambda r: (r[0], r[1], r[3])) == \
        sorted(_streamed_messages(cut_log), key=lambda r: (r[0], r[1], r[3]))
    recovered = read_log(copy)
    assert recovered.messages == streamed.messages
    assert recovered.metadata["run"] == streamed.metadata["run"]
    assert recovered.recovered_from == "cut.mcap" and not recovered.complete


@pytest.mark.slow
def test_analyze_names_recover_for_a_cut_log_and_reads_the_recovered_copy(cut_log):
    cut = cli("analyze", cut_log, "--out", "cut", "--quiet", timeout=300)
    assert cut.returncode == 0, cut.stderr
    assert "cut short" in cut.stderr
    assert f"`quadarm-sitl recover {cut_log}` writes an indexed copy" in cut.stderr
    assert cli("recover", cut_log, "-o", "fixed/copy.mcap").returncode == 0
    copy = cli("analyze", "fixed/copy.mcap", "--out", "copy", "--quiet", timeout=300)
    assert copy.returncode == 0, copy.stderr
    assert "recovered copy of cut.mcap" in copy.stderr
    a = json.loads(open("cut/summary.json").read())
    b = json.loads(open("copy/summary.json").read())
    assert a == b and b["log_complete"] is False and 0 < b["sim_time_s"] < 4.0


def test_recover_of_a_complete_log_keeps_it_all(flight_log):
    proc = cli("recover", flight_log, "-o", "copy.mcap")
    assert proc.returncode == 0, proc.stderr
    assert "was complete already" in proc.stdout
    assert _indexed_messages("copy.mcap") == _indexed_messages(flight_log)
    assert read_log("copy.mcap").complete


def test_recover_refuses_what_it_cannot_read_or_write(cut_log):
    with open("notes.txt", "w") as f:
        f.write("not a log")
    assert_one_line_error(cli("recover", "notes.txt"), "notes.txt", "not an MCAP file")
    assert_one_line_error(cli("recover", "nowhere.mcap"), "nowhere.mcap", "no such file")
    assert_one_line_error(cli("recover", cut_log, "-o", cut_log), "is the cut log itself")
    assert_one_line_error(cli("recover", cut_log, "-o", "notes.txt/copy.mcap"),
                          "notes.txt/copy.mcap", "cannot be written")
