"""A real two-node Ray cluster on this machine: `quadarm-sitl sweep --address` flies its
flights there, and every flight flown again alone (`quadarm-sitl run --config
DIR/flights/<id>/run.toml`) gives the same summary, bit for bit, but for the figures that
measure the wall clock.

The cluster lives in a private network namespace of its own (`unshare -rn`, loopback
only): Ray rewrites `--node-ip-address 127.0.0.1` into the machine's outward address and
its gRPC servers listen on every interface, so the namespace is what keeps the cluster on
loopback, and what keeps it apart from any other Ray instance on this machine. The head
is `ray start --head --block` in that namespace, the second node `ray start --address
--block` entered into it (nsenter); each is a session and process group of its own, and
the teardown ends those and checks that nothing of them is left. The sweep's driver runs
in the namespace too; the flights flown alone run outside it (a wire flight makes a
namespace of its own, as `quadarm-sitl run` always does).

The cluster's token: docs/sweeps.md's recipe typed as written (`ray start` without
`--block`) by machines that are each a HOME of their own, in one private network and
process namespace that ends with the test, Ray's processes with it.
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import re
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from identity import summary_differences
from netns import have_netns
from quadarm_sitl.sweeps.spec import load_sweep
from quadarm_sitl.wire.pair import NETNS_ENV, NETNS_SETUP

# the `ray` command (its console script's entry point) of this Python: the nodes import
# the code the driver imports, whichever `ray` is first on PATH
RAY = [sys.executable, "-m", "ray.scripts.scripts"]
CLI = [sys.executable, "-m", "quadarm_sitl.cli"]

pytestmark = [
    pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="Ray is not installed"),
    pytest.mark.skipif(shutil.which("nsenter") is None, reason="nsenter (util-linux) is missing"),
    pytest.mark.skipif(not have_netns(), reason="cannot make a private network namespace "
                                                "here (unshare -rn, ip)"),
]

CLUSTER_START_S = 90.0          # both nodes alive within this, or the test fails
CLUSTER_ATTEMPTS = 2            # starts of the cluster when Ray's own startup wait runs out
STOP_GRACE_S = 30.0             # SIGTERM, then this long, then SIGKILL
GONE_WITHIN_S = 10.0            # after the SIGKILL

# where a wire flight flew, not what: the sweep gives each flight an --instance of its
# own, and the config records the wire as it flew
WIRE_PLACE = ("instance", "sim_port", "controller_port", "gcs_port", "can_channel",
              "can_group", "can_port")

# the sweep command's last line when every flight flew and settled
TWO_FLOWN = "2 of 2 flights: 2 stable (2 settled, 0 not settled), 0 diverged, 0 failed"
FOUR_FLOWN = "4 of 4 flights: 4 stable (4 settled, 0 not settled), 0 diverged, 0 failed"

SHORT_HOP = """\
[sweep]
name = "{name}"
transport = "{transport}"

[base]
scenario = "builtin:short_hop"

[axes]
seed = [1, 2]
"""


# -- processes, by session -----------------------------------------------------------------
def _proc_stat(pid: int) -> tuple[str, int, int] | None:
    """(state, process group, session) of a process, None if it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2:].split()
    return fields[0], int(fields[2]), int(fields[3])


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(
            errors="replace").strip()
    except OSError:
        return ""


def session_members(sids: set[int]) -> dict[int, tuple[int, int]]:
    """Live (not zombie) processes of the sessions `sids`: pid -> (process group,
    session). A Ray node's processes are all in the session of its `ray start`; its
    workers are process groups of their own in that session."""
    out = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            st = _proc_stat(int(entry.name))
            if st is not None and st[2] in sids and st[0] != "Z":
                out[int(entry.name)] = (st[1], st[2])
    return out


def _free_tcp_ports(n: int) -> list[int]:
    socks = []
    try:
        for _ in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.bind(("127.0.0.1", 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


# -- the cluster ---------------------------------------------------------------------------
@dataclass
class Cluster:
    address: str
    nsenter: list[str]                    # runs a command inside the cluster's namespace
    nodes: dict[str, subprocess.Popen]    # "head", "node2": each a session of its own
    temp_dir: Path
    logs: dict[str, Path] = field(default_factory=dict)
    ips: list[str] = field(default_factory=list)     # the alive nodes' addresses
    client_port: int = 0                  # the head's Ray Client server (ray://)

    def sessions(self) -> dict[int, str]:
        return {p.pid: name for name, p in self.nodes.items()}

    def run(self, cmd: list[str], timeout: float, **kw) -> subprocess.CompletedProcess:
        return subprocess.run([*self.nsenter, *cmd], capture_output=True, text=True,
                              timeout=timeout, env=_env(), **kw)

    def log_tails(self) -> str:
        return "\n".join(f"--- {name} ---\n{path.read_text(errors='replace')[-3000:]}"
                         for name, path in self.logs.items() if path.exists())


def _env() -> dict:
    env = dict(os.environ)
    env.pop(NETNS_ENV, None)                   # a wire flight makes a namespace of its own
    env["RAY_USAGE_STATS_ENABLED"] = "0"
    # `ray start --block` drains its node for 30 s on SIGTERM by default; off: the node
    # stops at once
    env["RAY_GRACEFUL_SHUTDOWN_DRAIN_TIMEOUT_S"] = "0"
    return env


def _node_args(temp_dir: Path, worker_ports: tuple[int, int], cpus: int = 1) -> list[str]:
    """One node's ports, each its own: two nodes share one network namespace here."""
    (node_manager, object_manager, agent_listen, agent_grpc, runtime_env,
     metrics) = _free_tcp_ports(6)
    return ["--node-ip-address", "127.0.0.1", "--num-cpus", str(cpus), "--block",
            "--disable-usage-stats", "--temp-dir", str(temp_dir),
            "--object-store-memory", str(200 * 1024 ** 2),
            "--min-worker-port", str(worker_ports[0]),
            "--max-worker-port", str(worker_ports[1]),
            "--node-manager-port", str(node_manager),
            "--object-manager-port", str(object_manager),
            "--dashboard-agent-listen-port", str(agent_listen),
            "--dashboard-agent-grpc-port", str(agent_grpc),
            "--runtime-env-agent-port", str(runtime_env),
            "--metrics-export-port", str(metrics)]


def _alive_nodes(cluster: Cluster) -> tuple[int, list[str], str]:
    probe = ("import json, ray\n"
             f"ray.init(address={cluster.address!r}, log_to_driver=False)\n"
             "print(json.dumps([n['NodeManagerAddress'] for n in ray.nodes() if n['Alive']]))\n")
    try:
        r = cluster.run([sys.executable, "-c", probe], timeout=60)
    except subprocess.TimeoutExpired:
        return 0, [], "the probe timed out"
    if r.returncode != 0:
        return 0, [], r.stderr[-1000:]
    ips = json.loads(r.stdout.strip().splitlines()[-1])
    return len(ips), ips, ""


def make_token(env: dict) -> str:
    """The cluster's token, made in env's HOME (docs/sweeps.md, "The cluster's token"):
    every node and driver of the test shares that HOME, as each machine of a cluster
    holds a copy of it."""
    proc = subprocess.run([*RAY, "get-auth-token", "--generate"], capture_output=True,
                          text=True, timeout=60, env=env)
    assert proc.returncode == 0 and proc.stdout, proc.stderr
    return proc.stdout


def start_cluster(temp_dir: Path, node2_cpus: int = 1, node2_prefix: tuple[str, ...] = ()
                  ) -> Cluster:
    """The head, then the second node (`node2_prefix`: what it is started under inside the
    cluster's namespace, e.g. a private mount namespace)."""
    gcs_port, client_port = _free_tcp_ports(2)
    env = _env()
    logs = {name: temp_dir / f"{name}.log" for name in ("head", "node2")}
    make_token(env)
    head_cmd = ["unshare", "-rn", "sh", "-c", NETNS_SETUP, *RAY, "start", "--head",
                "--port", str(gcs_port), "--include-dashboard", "false",
                "--ray-client-server-port", str(client_port),
                *_node_args(temp_dir, (20000, 20031))]
    with logs["head"].open("w") as log:
        head = subprocess.Popen(head_cmd, stdout=log, stderr=subprocess.STDOUT, env=env,
                                start_new_session=True, stdin=subprocess.DEVNULL)
    nsenter = ["nsenter", "--target", str(head.pid), "--user", "--net",
               "--preserve-credentials"]
    cluster = Cluster(f"127.0.0.1:{gcs_port}", nsenter, {"head": head}, temp_dir, logs,
                      client_port=client_port)
    # the namespace exists once unshare has exec'd: then the second node can enter it
    deadline = time.monotonic() + 10
    while os.readlink(f"/proc/{head.pid}/ns/net") == os.readlink("/proc/self/ns/net"):
        if head.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError(f"the head did not start:\n{cluster.log_tails()}")
        time.sleep(0.05)
    node2_cmd = [*nsenter, *node2_prefix, *RAY, "start", "--address", cluster.address,
                 *_node_args(temp_dir, (20100, 20131), node2_cpus)]
    with logs["node2"].open("w") as log:
        cluster.nodes["node2"] = subprocess.Popen(
            node2_cmd, stdout=log, stderr=subprocess.STDOUT, env=env,
            start_new_session=True, stdin=subprocess.DEVNULL)
    return cluster


class NodeStartTimedOut(Exception):
    """`ray start` gave up on its own node: Ray waits a fixed 30 s (not configurable,
    ray/_private/node.py) for the raylet to register with the GCS, which a loaded
    machine can miss. The cluster is then started anew."""


RAY_START_TIMEOUT = "The current node timed out during startup"


def wait_for_two_nodes(cluster: Cluster) -> list[str]:
    deadline = time.monotonic() + CLUSTER_START_S
    last = ""
    while time.monotonic() < deadline:
        for name, p in cluster.nodes.items():
            if p.poll() is not None:
                tails = cluster.log_tails()
                if RAY_START_TIMEOUT in cluster.logs[name].read_text(errors="replace"):
                    raise NodeStartTimedOut(f"the {name}'s `ray start` timed out:\n{tails}")
                pytest.fail(f"`ray start` of the {name} exited with {p.returncode}:\n"
                            f"{tails}", pytrace=False)
        n, ips, last = _alive_nodes(cluster)
        if n >= 2:
            return ips
        time.sleep(1.0)
    pytest.fail(f"the two-node cluster was not up within {CLUSTER_START_S:.0f} s "
                f"(last probe: {last or 'fewer than two nodes alive'}):\n"
                f"{cluster.log_tails()}", pytrace=False)


def stop_cluster(cluster: Cluster) -> None:
    """SIGTERM to each node's process group (the second node first), then SIGKILL to every
    process group still alive in the nodes' sessions; fails if anything of them is left."""
    sids = set(cluster.sessions())
    for name in ("node2", "head"):
        p = cluster.nodes.get(name)
        if p is not None and p.poll() is None:
            try:
                os.killpg(p.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + STOP_GRACE_S
    for p in cluster.nodes.values():
        try:
            p.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    while session_members(sids) and time.monotonic() < deadline:   # raylets' workers
        time.sleep(0.1)
    left = session_members(sids)
    for pgid in {pgid for pgid, _sid in left.values()}:
        try:
            os.killpg(pgid, signal.SIGKILL)    # a group of one of the two sessions only
        except ProcessLookupError:
            pass
    for p in cluster.nodes.values():
        try:
            p.wait(GONE_WITHIN_S)
        except subprocess.TimeoutExpired:
            pass
    deadline = time.monotonic() + GONE_WITHIN_S
    while (still := session_members(sids)) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not still, ("processes of the cluster left after SIGKILL: "
                       f"{[(pid, _cmdline(pid)) for pid in still]}")
    assert all(p.returncode is not None for p in cluster.nodes.values())


@contextlib.contextmanager
def two_node_cluster(**node2):
    for attempt in range(1, CLUSTER_ATTEMPTS + 1):
        temp_dir = Path(tempfile.mkdtemp(prefix="rq", dir="/tmp"))   # Ray's socket paths: short
        c = None
        try:
            c = start_cluster(temp_dir, **node2)
            try:
                c.ips = wait_for_two_nodes(c)
            except NodeStartTimedOut as e:
                if attempt == CLUSTER_ATTEMPTS:
                    pytest.fail(f"{e}\n(after {attempt} starts of the cluster)", pytrace=False)
                continue                        # the finally below stops what started
            yield c
            return
        finally:
            try:
                if c is not None:
                    stop_cluster(c)
            finally:
                shutil.rmtree(temp_dir, ignore_errors=True)


@pytest.fixture
def cluster():
    with two_node_cluster() as c:
        yield c


# -- where the flights ran -----------------------------------------------------------------
class FlightWatch(threading.Thread):
    """Watches the nodes' sessions while a sweep runs: which node ran a Ray task `fly`
    (its worker's title is `ray::fly`), and for a wire flight which node ran the flight of
    which id (its `quadarm-sitl run` names the flight's folder, quadarm-flight-<id>-...)."""

    ID = re.compile(r"quadarm-flight-([0-9a-f]{12})-")

    def __init__(self, sessions: dict[int, str]):
        super().__init__(daemon=True)
        self.sessions = sessions
        self.nodes_flying: set[str] = set()
        self.flight_node: dict[str, set[str]] = {}
        self._done = threading.Event()

    def run(self) -> None:
        while not self._done.is_set():
            for pid, (_pgid, sid) in session_members(set(self.sessions)).items():
                cmd = _cmdline(pid)
                node = self.sessions[sid]
                if cmd.startswith("ray::fly"):
                    self.nodes_flying.add(node)
                if "quadarm_sitl.cli run" in cmd and (m := self.ID.search(cmd)):
                    self.flight_node.setdefault(m.group(1), set()).add(node)
            self._done.wait(0.05)

    def stop(self) -> None:
        self._done.set()
        self.join(5)


# -- the comparison ------------------------------------------------------------------------
def _without_the_place(summary: dict) -> dict:
    config = dict(summary.get("config") or {})
    config["wire"] = {k: v for k, v in (config.get("wire") or {}).items()
                      if k not in WIRE_PLACE}
    return {**summary, "config": config}


def differences(swept: dict, alone: dict) -> list[str]:
    """Where a swept flight's summary differs from the same flight's alone, bit for bit
    (tests/identity.py), but for where a wire flight flew."""
    return summary_differences(_without_the_place(swept), _without_the_place(alone))


def fly_alone(run_toml: Path, transport: str, summary: Path) -> dict:
    proc = subprocess.run([*CLI, "run", "--config", str(run_toml), "--transport", transport,
                           "--quiet", "--no-log", "--summary", str(summary)],
                          capture_output=True, text=True, timeout=900, env=_env())
    assert summary.exists(), f"{run_toml} alone: exit {proc.returncode}\n{proc.stderr[-2000:]}"
    s = json.loads(summary.read_text())
    assert proc.returncode == (0 if s["stable"] else 1), proc.stderr[-2000:]
    return s


def test_a_sweep_on_a_two_node_cluster_flies_as_each_flight_alone(cluster, tmp_path):
    assert cluster.ips == ["127.0.0.1", "127.0.0.1"], cluster.ips
    problems = []
    for transport in ("inproc", "wire"):
        sweep_file = tmp_path / f"hop_{transport}.toml"
        sweep_file.write_text(SHORT_HOP.format(name=f"hop_{transport}", transport=transport))
        out = tmp_path / f"out_{transport}"
        watch = FlightWatch(cluster.sessions())
        watch.start()
        try:
            proc = cluster.run([*CLI, "sweep", str(sweep_file), "--out", str(out),
                                "--address", cluster.address, "--quiet"], timeout=900)
        finally:
            watch.stop()
        assert proc.returncode == 0, (f"sweep ({transport}): exit {proc.returncode}\n"
                                      f"{proc.stdout}\n{proc.stderr[-3000:]}\n"
                                      f"{cluster.log_tails()}")
        assert TWO_FLOWN in proc.stdout, proc.stdout
        for name in ("results.parquet", "results.csv", "report.md"):
            assert (out / name).exists(), name
        expected = {f.id: f.values for f in load_sweep(sweep_file).flights()}
        folders = sorted((out / "flights").iterdir())
        assert {f.name for f in folders} == set(expected)
        summaries = {}
        for folder in folders:
            assert json.loads((folder / "values.json").read_text()) == expected[folder.name]
            swept = json.loads((folder / "summary.json").read_text())
            assert not swept.get("error"), swept
            summaries[folder.name] = swept
            alone = fly_alone(folder / "run.toml", transport, tmp_path / f"{folder.name}.json")
            problems += [f"{transport} flight {folder.name} {expected[folder.name]}: {d}"
                         for d in differences(swept, alone)]
        a, b = summaries.values()
        assert a["ee_pos_err_max_m"] != b["ee_pos_err_max_m"], "the seeds made no difference"
        # with one CPU a node and two flights at once, the second goes to the other node
        assert watch.nodes_flying == {"head", "node2"}, \
            f"{transport}: flights seen running on {sorted(watch.nodes_flying)} only"
        if transport == "wire":
            assert set(watch.flight_node) == set(expected), watch.flight_node
            assert set().union(*watch.flight_node.values()) == {"head", "node2"}, \
                watch.flight_node
    assert not problems, "the sweep's summaries differ from the flights alone:\n" + \
        "\n".join(problems)


# -- a node lost ------------------------------------------------------------------------
HELIX_SWEEP = """\
[sweep]
name = "lost"
transport = "inproc"

[base]
scenario = "builtin:paper_helix"

[axes]
seed = [1, 2, 3, 4]
"""

HOP_TUNE = """\
[tune]
name = "lost"
trials = 3
parallel = 2
seeds = [1, 2]
fresh_seeds = [9]
pruner = "none"

[base]
scenario = "builtin:short_hop"

[objective]
ee_pos_err_max_m = 0.04

[params]
position_kp = {uniform = [2.5, 3.5]}
"""


def _flying_on(cluster: Cluster, node: str) -> int:
    """How many Ray workers of `node` are running a flight now (title `ray::fly`)."""
    sid = cluster.nodes[node].pid
    return sum(1 for pid in session_members({sid}) if _cmdline(pid).startswith("ray::fly"))


def kill_node(cluster: Cluster, node: str) -> None:
    """SIGKILL to every process group of the node's session: the machine is gone."""
    sid = cluster.nodes[node].pid
    for pgid in {pgid for pgid, _sid in session_members({sid}).values()}:
        try:
            os.killpg(pgid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    cluster.nodes[node].wait(GONE_WITHIN_S)


def test_a_node_lost_mid_sweep_and_mid_tune_costs_no_row_and_no_trial(tmp_path):
    """Node 2 (two CPUs) is killed while it flies flights of a sweep and of a tune running
    at once: Ray flies them again on the head, the sweep's every row is there and equal to
    its flight flown alone, and the tune finishes its trials."""
    import optuna
    sweep_file = tmp_path / "sweep.toml"
    sweep_file.write_text(HELIX_SWEEP)
    tune_file = tmp_path / "tune.toml"
    tune_file.write_text(HOP_TUNE)
    with two_node_cluster(node2_cpus=2) as cluster:
        drivers = {}
        for kind, path in (("sweep", sweep_file), ("tune", tune_file)):
            drivers[kind] = subprocess.Popen(
                [*cluster.nsenter, *CLI, kind, str(path), "--out", str(tmp_path / kind),
                 "--address", cluster.address, "--quiet"], stdout=subprocess.PIPE,
                stderr=subprocess.PIPE, text=True, env=_env(), start_new_session=True)
        try:
            deadline, most = time.monotonic() + 120, 0
            while time.monotonic() < deadline:       # node 2 busy, with two flights if it can
                most = max(most, _flying_on(cluster, "node2"))
                if most >= 2 or (most and time.monotonic() > deadline - 60):
                    break
                assert all(d.poll() is None for d in drivers.values()), \
                    {k: d.communicate() for k, d in drivers.items()}
                time.sleep(0.05)
            assert _flying_on(cluster, "node2"), "node 2 never flew a flight"
            kill_node(cluster, "node2")
            outputs = {k: d.communicate(timeout=900) for k, d in drivers.items()}
        finally:
            for d in drivers.values():
                if d.poll() is None:
                    os.killpg(d.pid, signal.SIGKILL)
                    d.wait()
    for kind, d in drivers.items():
        assert d.returncode == 0, (kind, outputs[kind])
    assert FOUR_FLOWN in outputs["sweep"][0], outputs
    problems = []
    for folder in sorted((tmp_path / "sweep" / "flights").iterdir()):
        swept = json.loads((folder / "summary.json").read_text())
        alone = fly_alone(folder / "run.toml", "inproc", tmp_path / f"{folder.name}.json")
        problems += [f"{folder.name}: {d}" for d in differences(swept, alone)]
    assert not problems, "\n".join(problems)
    study = optuna.load_study(study_name="lost",
                              storage=f"sqlite:///{tmp_path / 'tune' / 'study.db'}")
    finished = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(finished) == 3, [(t.number, t.state) for t in study.trials]
    assert (tmp_path / "tune" / "report.md").exists()



def test_a_node_that_cannot_see_the_drivers_files_flies_them_the_same(tmp_path):
    """Node 2 runs in a private mount namespace with an empty tmpfs over this test's
    folder (the sweep folder, the sweep file, its scenario file): it sees none of them.
    The scenario file is removed once the driver has loaded the sweep. The flights carry
    their files: node 2 flies its share, and every row equals its flight alone."""
    scenario = tmp_path / "hop.toml"
    scenario.write_text((Path(__file__).parents[1] / "quadarm_sitl" / "data" / "scenarios" /
                         "short_hop.toml").read_text())
    sweep_file = tmp_path / "sweep.toml"
    sweep_file.write_text(SHORT_HOP.format(name="private", transport="inproc").replace(
        'scenario = "builtin:short_hop"', 'scenario = "hop.toml"'))
    hide = ("unshare", "-m", "sh", "-c",
            f"mount -t tmpfs tmpfs {tmp_path} && exec \"$0\" \"$@\"")
    out = tmp_path / "out"
    with two_node_cluster(node2_prefix=hide) as cluster:
        seen = cluster.run(["unshare", "-m", "sh", "-c", f"mount -t tmpfs tmpfs {tmp_path} "
                            f"&& ls -A {tmp_path}"], timeout=30)
        assert seen.returncode == 0 and seen.stdout == "", seen      # what node 2 sees
        watch = FlightWatch(cluster.sessions())
        watch.start()
        driver = subprocess.Popen([*cluster.nsenter, *CLI, "sweep", str(sweep_file), "--out",
                                   str(out), "--address", cluster.address, "--quiet"],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                  env=_env(), start_new_session=True)
        try:
            banner = driver.stderr.readline()                # printed once the file loaded
            assert "quadarm-sitl sweep private: 2 flights" in banner, banner
            scenario.unlink()
            stdout, stderr = driver.communicate(timeout=600)
        finally:
            watch.stop()
            if driver.poll() is None:
                os.killpg(driver.pid, signal.SIGKILL)
                driver.wait()
    assert driver.returncode == 0, stdout + stderr
    assert TWO_FLOWN in stdout, stdout
    assert watch.nodes_flying == {"head", "node2"}, watch.nodes_flying
    problems = []
    for folder in sorted((out / "flights").iterdir()):
        swept = json.loads((folder / "summary.json").read_text())
        alone = fly_alone(folder / "run.toml", "inproc", tmp_path / f"{folder.name}.json")
        problems += [f"{folder.name}: {d}" for d in differences(swept, alone)]
    assert not problems, "\n".join(problems)


BRIDGE = Path(__file__).with_name("port_bridge.py")


def test_a_driver_on_a_machine_without_a_node_flies_through_ray_client(cluster, tmp_path):
    """The driver in a network namespace of its own (loopback only, no Ray node): its one
    way to the cluster is the head's Ray Client port, carried over a socket file.
    `--address ray://127.0.0.1:PORT` flies the sweep on the cluster's nodes."""
    sweep_file = tmp_path / "hop.toml"
    sweep_file.write_text(SHORT_HOP.format(name="client", transport="inproc"))
    sock = tmp_path / "client.sock"
    inside = subprocess.Popen([*cluster.nsenter, sys.executable, str(BRIDGE), "inside",
                               str(sock), str(cluster.client_port)], stdout=subprocess.PIPE,
                              text=True, env=_env(), start_new_session=True)
    out = tmp_path / "out"
    driver_ns = (f"ip link set lo up && {sys.executable} {BRIDGE} outside {sock} "
                 f"{cluster.client_port} >/dev/null 2>&1 & sleep 1; exec \"$0\" \"$@\"")
    driver = None
    try:
        assert inside.stdout.readline().strip() == "listening"
        watch = FlightWatch(cluster.sessions())
        watch.start()
        try:
            driver = subprocess.Popen(
                ["unshare", "-rn", "sh", "-c", driver_ns, *CLI, "sweep", str(sweep_file),
                 "--out", str(out), "--address", f"ray://127.0.0.1:{cluster.client_port}",
                 "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                env=_env(), start_new_session=True)
            stdout, stderr = driver.communicate(timeout=600)
        finally:
            watch.stop()
    finally:
        for proc in (driver, inside):       # the bridges: each its own group, ours only
            if proc is not None:
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                proc.wait()
        client_logs = "\n".join(p.read_text(errors="replace")[-2000:] for p in sorted(
            (cluster.temp_dir / "session_latest" / "logs").glob("ray_client_server*.err")))
    assert driver.returncode == 0, stdout + stderr[-3000:] + client_logs
    assert TWO_FLOWN in stdout, stdout
    assert watch.nodes_flying, "no flight ran on the cluster's nodes"


# -- the cluster's token: the recipe of docs/sweeps.md, each machine a HOME of its own -----
DOCS = Path(__file__).resolve().parents[1] / "docs" / "sweeps.md"
# what docs/sweeps.md's cluster recipe has each machine type, in its order
RECIPE = {
    "make the token (head)": "ray get-auth-token --generate",
    "put its copy in place (each other machine)":
        "mkdir -m 700 -p ~/.ray && install -m 600 auth_token ~/.ray/auth_token",
    "start the head": "ray start --head --port 6379 --num-cpus N",
    "join (a node)": "ray start --address HEAD_IP:6379 --num-cpus N",
    "check": "ray status --address HEAD_IP:6379",
    "fly": "quadarm-sitl sweep SWEEP.toml --out DIR --address HEAD_IP:6379",
}
HEAD = "127.0.0.1:6379"
# `ray start` here: in a namespace whose one interface is loopback, Ray cannot find the
# machine's address itself
ON_LOOPBACK = " --node-ip-address 127.0.0.1"
TOKEN_FIX = re.escape("copy the head's token (`ray get-auth-token` there) to ~/.ray/auth_token")


def cluster_recipe() -> list[str]:
    """RECIPE's commands, each checked to stand as a command line of the doc's cluster
    section, in RECIPE's order."""
    text = DOCS.read_text()
    section = text[text.index("\n## A Ray cluster of two"):]
    section = section[:section.index("\n## ", 1)]
    lines = [line.strip() for line in section.splitlines() if line.startswith("    ")]
    where = []
    for step, command in RECIPE.items():
        assert command in lines, f"docs/sweeps.md's cluster recipe: no `{command}` ({step})"
        where.append(lines.index(command))
    assert where == sorted(where), f"docs/sweeps.md: the recipe's steps out of order: {where}"
    return list(RECIPE.values())


def typed(command: str, **words: str) -> str:
    """A command of the doc as this test types it: `ray` and `quadarm-sitl` of this
    Python, `ray start` on loopback, and the doc's placeholders replaced by `words`."""
    for name, ours in (("ray", RAY), ("quadarm-sitl", CLI)):
        if command.startswith(name + " "):
            command = shlex.join(ours) + command[len(name):]
    if " start " in command:
        command += ON_LOOPBACK
    for word, value in words.items():
        command = command.replace(word, value)
    return command


@dataclass
class Machines:
    """Machines of a cluster on loopback: one private network and process namespace,
    each machine a HOME of its own (its ~/.ray/auth_token)."""
    nsenter: list[str]
    env: dict

    def type(self, command: str, home: Path, timeout: float = 300
             ) -> subprocess.CompletedProcess:
        home.mkdir(mode=0o700, exist_ok=True)
        return subprocess.run([*self.nsenter, f"--wd={home}", "sh", "-c", command],
                              capture_output=True, text=True, timeout=timeout,
                              env=dict(self.env, HOME=str(home)))


@contextlib.contextmanager
def machines_on_loopback():
    """Machines (above); at the end `ray stop` inside (it sees the namespace's processes
    only), then the namespace's first process killed, which ends any left."""
    ray_tmp = Path(tempfile.mkdtemp(prefix="rq", dir="/tmp"))   # Ray's socket paths: short
    holder = subprocess.Popen(["unshare", "-rnpf", "--mount-proc", "sh", "-c", NETNS_SETUP,
                               "sleep", "infinity"], stdin=subprocess.DEVNULL,
                              start_new_session=True)
    try:
        deadline = time.monotonic() + 10
        while not (first := Path(f"/proc/{holder.pid}/task/{holder.pid}/children")
                   .read_text().split()):
            assert holder.poll() is None and time.monotonic() < deadline, \
                "no private network and process namespace here (unshare -rnpf)"
            time.sleep(0.05)
        nsenter = ["nsenter", "--target", first[0], "--user", "--net", "--pid", "--mount",
                   "--preserve-credentials"]
        machines = Machines(nsenter, dict(_env(), RAY_TMPDIR=str(ray_tmp)))
        try:
            yield machines
        finally:
            machines.type(shlex.join([*RAY, "stop"]), ray_tmp / "stop", timeout=120)
            os.kill(int(first[0]), signal.SIGKILL)
    finally:
        holder.wait(GONE_WITHIN_S)
        shutil.rmtree(ray_tmp, ignore_errors=True)


def _typed_ok(machines: Machines, command: str, home: Path) -> subprocess.CompletedProcess:
    proc = machines.type(command, home)
    assert proc.returncode == 0, f"`{command}`: exit {proc.returncode}\n{proc.stdout}\n" \
                                 f"{proc.stderr[-3000:]}"
    return proc


ACTIVE_NODE = r"^ 1 node_[0-9a-f]+$"         # a line of `ray status`'s "Active:" list


def checked_until_both_nodes_are_there(machines: Machines, check: str, home: Path) -> str:
    """`ray status`, again until it lists two active nodes or CLUSTER_START_S have gone by:
    it shows what Ray's autoscaler last saw, which may lag a node that has just joined."""
    deadline = time.monotonic() + CLUSTER_START_S
    while True:
        status = _typed_ok(machines, check, home).stdout
        if len(re.findall(ACTIVE_NODE, status, re.M)) >= 2 or time.monotonic() > deadline:
            return status
        time.sleep(2.0)


def test_the_documented_token_steps_fly_a_sweep_from_fresh_machines(tmp_path):
    """docs/sweeps.md's cluster recipe as written, on two machines whose HOMEs start
    empty: the head makes the token, the other machine gets its copy (the test carries
    the file), the head starts, the other joins as a node, checks and flies a sweep."""
    make, place, start_head, join, check, fly = cluster_recipe()
    sweep_file = tmp_path / "hop.toml"
    sweep_file.write_text(SHORT_HOP.format(name="recipe", transport="inproc"))
    words = {"HEAD_IP": "127.0.0.1", "--num-cpus N": "--num-cpus 1",
             "SWEEP.toml": shlex.quote(str(sweep_file)), "DIR": shlex.quote(str(tmp_path / "out"))}
    head, node = tmp_path / "head", tmp_path / "node"
    with machines_on_loopback() as machines:
        token = _typed_ok(machines, typed(make), head).stdout
        node.mkdir(mode=0o700)
        (node / "auth_token").write_text(token)               # carried to the other machine
        _typed_ok(machines, typed(place), node)
        assert (node / ".ray" / "auth_token").read_text() == \
            (head / ".ray" / "auth_token").read_text() == token
        _typed_ok(machines, typed(start_head, **words), head)
        _typed_ok(machines, typed(join, **words), node)
        status = checked_until_both_nodes_are_there(machines, typed(check, **words), node)
        proc = _typed_ok(machines, typed(fly, **words), node)
    assert len(re.findall(ACTIVE_NODE, status, re.M)) == 2, status
    assert TWO_FLOWN in proc.stdout, proc.stdout


TUNE_ONE_TRIAL = HOP_TUNE.replace("trials = 3", "trials = 1")


def test_a_driver_without_the_clusters_token_stops_with_one_line_naming_the_fix(tmp_path):
    """A head with its token; drivers with none, with another machine's token, with
    RAY_AUTH_TOKEN_PATH naming no file, and with RAY_AUTH_MODE=disabled: `sweep` and
    `tune` exit 2 with one line naming the fix, and fly nothing."""
    sweep_file, tune_file = tmp_path / "hop.toml", tmp_path / "tune.toml"
    sweep_file.write_text(SHORT_HOP.format(name="refused", transport="inproc"))
    tune_file.write_text(TUNE_ONE_TRIAL)
    make, _place, start_head, *_ = cluster_recipe()
    head, other = tmp_path / "head", tmp_path / "other"
    refused = r"refused this machine's token \(from ~/\.ray/auth_token\): "
    cases = [   # (the driver's HOME, its environment, the command, what its line says)
        (tmp_path / "empty", "", "sweep", "no Ray token on this machine .*: " + TOKEN_FIX),
        (tmp_path / "empty", "", "tune", "no Ray token on this machine .*: " + TOKEN_FIX),
        (other, "", "sweep", refused + TOKEN_FIX),
        (other, "", "tune", refused + TOKEN_FIX),
        (other, "RAY_AUTH_TOKEN_PATH=/nonexistent/token ", "sweep",
         "RAY_AUTH_TOKEN_PATH=/nonexistent/token: no Ray token there: copy the head's token "
         r"\(`ray get-auth-token` there\) into that file"),
        (tmp_path / "empty", "RAY_AUTH_MODE=disabled ", "sweep",
         "runs with RAY_AUTH_MODE=disabled: unset RAY_AUTH_MODE and " + TOKEN_FIX),
    ]
    problems = []
    with machines_on_loopback() as machines:
        _typed_ok(machines, typed(make), head)
        _typed_ok(machines, typed(make), other)                # a token, not the head's
        _typed_ok(machines, typed(start_head, **{"--num-cpus N": "--num-cpus 1"}), head)
        for n, (home, env, kind, says) in enumerate(cases):
            path = sweep_file if kind == "sweep" else tune_file
            out = tmp_path / f"out{n}"
            proc = machines.type(f"{env}{shlex.join(CLI)} {kind} {path} --out {out} "
                                 f"--address {HEAD} --quiet", home)
            errors = [line for line in proc.stderr.splitlines()
                      if line.startswith("quadarm-sitl: configuration error: ")]
            line = errors[0] if errors else ""
            if (proc.returncode != 2 or len(errors) != 1 or "Traceback" in proc.stderr
                    or not re.search(says, line)
                    or list(out.glob("flights/*"))):
                problems.append(f"{env}{kind} from {home.name}: exit {proc.returncode}, "
                                f"{line or proc.stderr[-1500:]}")
    assert not problems, "\n".join(problems)
